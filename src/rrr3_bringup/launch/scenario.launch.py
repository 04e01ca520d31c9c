"""One paper scenario through the ROS nodes: the parameter layers of config/paper chosen by launch
arguments, lockstep or realtime, optionally recorded, optionally composed into one process.

    ros2 launch rrr3_bringup scenario.launch.py path:=rectangle disturbance:=harmonic controller:=pid
    ros2 launch rrr3_bringup scenario.launch.py mode:=realtime duration:=5.0 record:=/tmp/run/run.mcap
    ros2 launch rrr3_bringup scenario.launch.py --show-args

The launch ends when the plant does (its `duration`, by default the path's, or a singularity), and
as soon as any node exits: a node that fails to start does not leave the others waiting for it.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.events.process import ProcessExited
from launch_ros.actions import Node
from rrr3_bringup.launch_plan import ARGUMENTS, NODES, VIEWER, loop_launch
from rrr3_ros.loop_protocol import EXIT_FAILED, EXIT_SINGULAR


def _on_exit(event: ProcessExited, context: LaunchContext) -> list:
    if context.is_shutdown:
        return []  # one of the others, stopping as told
    why = {0: "finished", EXIT_SINGULAR: "stopped at the singularity margin",
           EXIT_FAILED: "stopped: the loop could not go on (see its log)"}.get(
        event.returncode, f"failed with exit status {event.returncode}")
    return [LogInfo(msg=f"rrr3: {event.action.name} {why}; stopping the launch"),
            EmitEvent(event=Shutdown(reason=f"{event.action.name} {why}"))]


def _start(context: LaunchContext) -> list:
    scratch = Path(tempfile.gettempdir()) / f"rrr3_launch_{os.getpid()}"  # used only when not recording
    plan = loop_launch({name: context.launch_configurations[name] for name in ARGUMENTS}, scratch)
    params = plan.params_path
    params.write_text(plan.params_yaml)
    if plan.composed:
        procs = [Node(package="rrr3_bringup", executable="loop_container", arguments=["--nodes", ",".join(plan.nodes)],
                      parameters=[str(params)], output="screen")]
    else:
        procs = [Node(package=NODES[n][0], executable=NODES[n][1], name=n, parameters=[str(params)], output="screen")
                 for n in plan.nodes]
    share = get_package_share_directory("rrr3_bringup")
    viewer = [Node(package=pkg, executable=exe, arguments=[a.replace("<share>", share) for a in args], output="log")
              for pkg, exe, args in VIEWER] if plan.viewer else []
    return [LogInfo(msg=f"rrr3: {plan.scenario.name}, nodes {', '.join(plan.nodes)}, parameters {params}"),
            *procs, *viewer, *(RegisterEventHandler(OnProcessExit(target_action=p, on_exit=_on_exit)) for p in procs)]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, (default, text) in ARGUMENTS.items()),
        OpaqueFunction(function=_start),
    ])
