"""Console-script entry point of rrr3_control (light: the node's imports run after the early signal handler)."""

from rrr3_ros.entry import run


def controller_node() -> None:
    run("rrr3_control.controller_node:main")
