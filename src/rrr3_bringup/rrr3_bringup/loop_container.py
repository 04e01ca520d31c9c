"""loop_container: the loop's nodes in one process under one executor (the composed mode).

``ros2 run rrr3_bringup loop_container [--nodes plant_node,controller_node,trajectory_node[,recorder]]
--ros-args --params-file ...`` builds the listed nodes in one rclpy context, as a ROS 2 component
container does for C++ components, and spins them on one EventsExecutor: a sample goes from the plant
to the controller and back without leaving the process, at several times the rate of separate
processes. Each node reads its own section of the parameter files by node name (the recorder's is
`recorder:`). The nodes and
their topics are exactly those of the separate executables; the process exits with the plant's status
(0 done, 3 singular, 4 failed) once it ends the run, after every node's shutdown (the recorder's last).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from rclpy.node import Node
from rrr3_ros.node_main import EXIT_STARTUP_ERROR, run_nodes

NODES = {
    "plant_node": "rrr3_sim.plant_node:PlantNode",
    "controller_node": "rrr3_control.controller_node:ControllerNode",
    "trajectory_node": "rrr3_trajectory.trajectory_node:TrajectoryNode",
    "recorder": "rrr3_bag.recorder_node:RecorderNode",
}
DEFAULT_NODES = ("plant_node", "controller_node", "trajectory_node")


def node_class(name: str) -> Callable[[], Node]:
    module, _, cls = NODES[name].partition(":")
    return getattr(importlib.import_module(module), cls)


def parse_nodes(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in NODES]
    if unknown or not names or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"--nodes must list distinct nodes of {', '.join(NODES)}, got {text!r}")
    return names


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    cut = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    parser = argparse.ArgumentParser(prog="loop_container", description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=parse_nodes, default=list(DEFAULT_NODES),
                        help=f"comma-separated, in shutdown order (default {','.join(DEFAULT_NODES)})")
    try:
        args = parser.parse_args(argv[1:cut])
    except SystemExit as exc:
        return int(exc.code or EXIT_STARTUP_ERROR)
    return run_nodes([node_class(n) for n in args.nodes], [argv[0], *argv[cut:]])


if __name__ == "__main__":
    sys.exit(main())
