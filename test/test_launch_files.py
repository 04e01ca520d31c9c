"""The launch files of rrr3_bringup: what they start (rrr3_bringup.launch_plan, tested everywhere) and
real launches through the `launch` API, where `launch` and `launch_ros` are importable (a ROS install;
they are not on the package index, so here and in CI those tests are skipped)."""

from __future__ import annotations

import importlib.util
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from ament_index_python.packages import get_package_share_directory
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rrr3_bringup.analysis import compare, load_run
from rrr3_bringup.launch_plan import ARGUMENTS, PATH_END, VIEWER, loop_launch
from rrr3_bringup.matrix import config_dir
from rrr3_bringup.offline import Scenario, load_scenario, run_offline
from rrr3_ros.launch import find_executable, isolated_env
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

HAVE_LAUNCH = all(importlib.util.find_spec(m) is not None for m in ("launch", "launch_ros"))
needs_launch = pytest.mark.skipif(
    not HAVE_LAUNCH, reason="launch/launch_ros are not importable here (they come with a ROS install, not from "
    "the package index); the launch files' choices are tested through rrr3_bringup.launch_plan")
LAUNCH_DIR = Path(get_package_share_directory("rrr3_bringup")) / "launch"
# Runs the launch files through the launch API, as `ros2 launch` does: path, then name:=value arguments.
RUN_LAUNCH = """
import sys
from launch import LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
service = LaunchService()
args = [tuple(a.split(":=", 1)) for a in sys.argv[2:]]
service.include_launch_description(IncludeLaunchDescription(PythonLaunchDescriptionSource(sys.argv[1]),
                                                            launch_arguments=args))
sys.exit(service.run())
"""


def _params(plan) -> dict:
    return {node: body["ros__parameters"] for node, body in yaml.safe_load(plan.params_yaml).items()}


# --- what the launch files start (no launch needed) ---------------------------------------------------

def test_default_launch_is_the_paper_scenario_in_lockstep_until_the_path_ends(tmp_path):
    plan = loop_launch({}, tmp_path)
    assert plan.nodes == ("controller_node", "trajectory_node", "plant_node")
    assert not plan.composed and plan.params_path == tmp_path / "params.yaml"
    d = config_dir()
    assert plan.scenario.param_files == (d / "common.yaml", d / "path_triangle.yaml", d / "dist_constant.yaml",
                                         d / "ctrl_pid_afc.yaml")
    p = _params(plan)
    assert {p[n]["timing_mode"] for n in ("plant_node", "controller_node", "trajectory_node")} == {"lockstep"}
    setup = load_scenario(plan.scenario)
    # the plant's last sample is the path's last, k = n - 1, as the runner's and the offline runner's
    assert p["plant_node"]["duration"] == pytest.approx((setup.n_samples - 1) * setup.plant.config.control_period)
    assert p["plant_node"]["duration"] > 1.0
    assert (p["plant_node"]["min_subscribers"], p["controller_node"]["min_subscribers"],
            p["trajectory_node"]["min_subscribers"]) == (2, 1, 1)
    assert p["plant_node"]["disturbance.constant"] == [5.0, 5.0, 5.0]  # the dist_constant layer
    assert p["controller_node"]["mode"] == "pid_afc"


def test_layers_mode_and_duration_come_from_the_arguments(tmp_path):
    own = tmp_path / "mine.yaml"
    own.write_text("controller_node:\n  ros__parameters:\n    kp: [40.0, 40.0, 40.0]\n")
    plan = loop_launch({"path": "rectangle", "disturbance": "harmonic", "controller": "pid", "gravity": "true",
                        "params_file": str(own), "mode": "realtime", "duration": "2.5"}, tmp_path)
    d = config_dir()
    assert plan.scenario.param_files == (d / "common.yaml", d / "path_rectangle.yaml", d / "dist_harmonic.yaml",
                                         d / "ctrl_pid.yaml", d / "gravity.yaml", own)
    p = _params(plan)
    assert p["controller_node"]["kp"] == [40.0, 40.0, 40.0] and p["controller_node"]["mode"] == "pid"
    assert p["plant_node"]["gravity"] == [0.0, -9.81]
    assert p["plant_node"]["duration"] == 2.5
    assert {p[n]["timing_mode"] for n in ("plant_node", "controller_node", "trajectory_node")} == {"realtime"}


def test_recording_adds_the_recorder_and_every_writer_waits_for_it(tmp_path):
    plan = loop_launch({"record": str(tmp_path / "run" / "run.mcap"), "duration": "0"}, tmp_path / "unused")
    assert plan.nodes[0] == "recorder"
    assert plan.params_path == tmp_path / "run" / "params.yaml"
    p = _params(plan)
    assert p["recorder"]["output"] == str(tmp_path / "run" / "run.mcap")
    assert {"/joint_states", "/joint_commands", "/platform_pose"} <= set(p["recorder"]["topics"])
    assert (p["plant_node"]["min_subscribers"], p["controller_node"]["min_subscribers"],
            p["trajectory_node"]["min_subscribers"]) == (3, 2, 2)
    assert p["plant_node"]["duration"] == 0.0  # until stopped
    assert "publish_time" not in p["recorder"]  # the DDS source stamp, the default, in either layout


def test_own_controller_starts_no_controller_node(tmp_path):
    plan = loop_launch({"controller_node": "false", "composed": "true", "record": str(tmp_path / "r.mcap")},
                       tmp_path)
    assert plan.nodes == ("recorder", "trajectory_node", "plant_node")
    assert plan.composed
    assert "publish_time" not in _params(plan)["recorder"]  # the recorder takes the source time in-process too


@pytest.mark.parametrize(("args", "message"), [
    ({"mode": "fast"}, "launch argument mode must be lockstep or realtime, got 'fast'"),
    ({"gravity": "yes"}, "launch argument gravity must be true or false, got 'yes'"),
    ({"duration": "-1"}, "launch argument duration must be path_end or seconds >= 0, got '-1'"),
    ({"duration": "soon"}, "launch argument duration must be path_end or seconds >= 0, got 'soon'"),
    ({"record": "/tmp/run.bag"}, "launch argument record must name a .mcap file, got '/tmp/run.bag'"),
    ({"params_file": "/nonexistent/mine.yaml"}, "launch argument params_file: no such file '/nonexistent/mine.yaml'"),
    ({"path": "circle"}, "unknown path 'circle' (one of triangle, rectangle)"),
    ({"durtion": "1"}, "unknown launch argument(s) durtion (known: " + ", ".join(ARGUMENTS) + ")"),
])
def test_bad_arguments_are_refused_naming_them(args, message, tmp_path):
    with pytest.raises(ValueError) as err:
        loop_launch(args, tmp_path)
    assert str(err.value) == message


def test_a_bad_layer_is_refused_before_anything_starts(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("controller_node:\n  ros__parameters:\n    kp: [1e9, 0.0, 0.0]\n")
    with pytest.raises(ValueError, match="kp"):
        loop_launch({"params_file": str(bad)}, tmp_path)


def test_launch_files_are_installed_and_declare_the_plan_arguments():
    text = (LAUNCH_DIR / "scenario.launch.py").read_text()
    assert "ARGUMENTS.items()" in text and "loop_launch(" in text
    assert (LAUNCH_DIR / "own_controller.launch.py").is_file()
    assert PATH_END == ARGUMENTS["duration"][0]


def test_viewer_adds_rviz_with_the_installed_view_and_a_world_frame(tmp_path):
    """viewer:=true: RViz on the installed view (frame world, the mechanism markers and both poses) and a
    static transform that makes frame world known to TF. Started for real only on a full ROS install."""
    assert not loop_launch({}, tmp_path).viewer
    assert loop_launch({"viewer": "true"}, tmp_path).viewer
    (tf_pkg, tf_exe, tf_args), (rviz_pkg, rviz_exe, rviz_args) = VIEWER
    assert (rviz_pkg, rviz_exe) == ("rviz2", "rviz2")
    assert (tf_pkg, tf_exe) == ("tf2_ros", "static_transform_publisher") and "world" in tf_args
    view = LAUNCH_DIR.parent / "rviz" / "rrr3.rviz"
    assert rviz_args[1].replace("<share>", str(LAUNCH_DIR.parent)) == str(view)
    text = view.read_text()
    for needle in ("Fixed Frame: world", "/mechanism_markers", "/platform_pose", "/desired_pose"):
        assert needle in text, needle


# --- real launches ---------------------------------------------------------------------------------

def _launch(file: str, args: list[str], env: dict[str, str], timeout: float = 180.0) -> tuple[int, str]:
    """Run a launch file to its end in its own process group (killed whole if it overruns)."""
    proc = subprocess.Popen([sys.executable, "-c", RUN_LAUNCH, str(LAUNCH_DIR / file), *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        pytest.fail(f"{file} did not end within {timeout} s:\n{out[-3000:]}")
    return proc.returncode, out


def _same_as_offline(mcap: Path, samples: int) -> None:
    run = load_run(mcap, "launched")
    assert len(run) == samples
    offline = run_offline(load_scenario(Scenario("launched", (mcap.parent / "params.yaml",))), n_samples=len(run))
    d = compare(run, offline)
    assert d["max_abs_diff_q"] == 0.0 and d["max_abs_diff_tau_cmd"] == 0.0, d


@needs_launch
def test_scenario_launch_runs_records_and_ends_with_the_plant(tmp_path):
    mcap = tmp_path / "run" / "run.mcap"
    rc, out = _launch("scenario.launch.py", ["duration:=0.3", f"record:={mcap}"], isolated_env())
    assert rc == 0, out[-3000:]
    assert "rrr3: plant_node-" in out and "finished; stopping the launch" in out, out[-3000:]
    for node in ("recorder_node", "controller_node", "trajectory_node"):
        assert f"[{node}-" in out and "process has finished cleanly" in out
    _same_as_offline(mcap, 301)  # samples k = 0..300 of 0.3 s at 1 kHz, bit-identical to offline


@needs_launch
def test_a_bad_argument_stops_the_launch_with_its_reason(tmp_path):
    rc, out = _launch("scenario.launch.py", ["mode:=fast"], isolated_env(), timeout=60.0)
    assert rc != 0
    assert "launch argument mode must be lockstep or realtime, got 'fast'" in out
    assert "process started" not in out


class _MyPD(Node):
    """A controller of one's own: PD on each joint's setpoint, answering a sample once it has both the
    sample and the setpoint of that stamp (as lockstep requires), stamped with the sample's stamp."""

    def __init__(self, context: Context) -> None:
        super().__init__("my_controller", context=context)
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.samples: dict[tuple[int, int], JointState] = {}
        self.setpoints: dict[tuple[int, int], JointTrajectory] = {}
        self.answered = 0
        self.pub = self.create_publisher(JointState, "joint_commands", qos)
        self.create_subscription(JointState, "joint_states", self.on_sample, qos)
        self.create_subscription(JointTrajectory, "joint_setpoint", self.on_setpoint, qos)

    def on_sample(self, msg: JointState) -> None:
        self.samples[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = msg
        self.answer()

    def on_setpoint(self, msg: JointTrajectory) -> None:
        self.setpoints[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = msg
        self.answer()

    def answer(self) -> None:
        for stamp in sorted(self.samples.keys() & self.setpoints.keys()):
            sample, sp = self.samples.pop(stamp), self.setpoints.pop(stamp).points[0]
            error = np.asarray(sp.positions) - np.asarray(sample.position)
            cmd = JointState()
            cmd.header.stamp = sample.header.stamp
            cmd.name = list(sample.name)
            cmd.effort = (30.0 * error - 5.0 * np.asarray(sample.velocity)).tolist()
            self.pub.publish(cmd)
            self.answered += 1


@needs_launch
def test_own_controller_launch_closes_the_loop_with_a_controller_of_ones_own(tmp_path):
    env = isolated_env()
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ.update({k: env[k] for k in saved})
    context = Context()
    rclpy.init(context=context)
    node = _MyPD(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    try:
        rc, out = _launch("own_controller.launch.py", ["duration:=0.2", "disturbance:=none"], env)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        spin.join(timeout=5.0)
        for k, v in saved.items():
            os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)
    assert rc == 0, out[-3000:]
    assert "[controller_node-" not in out
    assert '"commands": 201' in out, out[-3000:]  # one answer per sample k = 0..200 applied by the plant
    assert re.search(r'"/joint_setpoint": 20[1-9]', out), out[-3000:]  # the trajectory served our controller
    assert node.answered >= 201


@needs_launch
def test_composed_launch_runs_every_node_in_one_process(tmp_path):
    try:
        find_executable("rrr3_bringup", "loop_container")
    except Exception as exc:
        pytest.skip(f"rrr3_bringup loop_container is not installed yet: {exc}")
    mcap = tmp_path / "run" / "run.mcap"
    t0 = time.monotonic()
    rc, out = _launch("scenario.launch.py", ["duration:=0.3", f"record:={mcap}", "composed:=true"], isolated_env())
    assert rc == 0, out[-3000:]
    assert out.count("process started") == 1, out[-3000:]
    assert time.monotonic() - t0 < 180.0
    _same_as_offline(mcap, 301)
