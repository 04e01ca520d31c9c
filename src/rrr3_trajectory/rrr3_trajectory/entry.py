"""Console-script entry point of rrr3_trajectory (light: the node's imports run after the early signal handler)."""

from rrr3_ros.entry import run


def trajectory_node() -> None:
    run("rrr3_trajectory.trajectory_node:main")
