"""Console-script entry point of rrr3_sim (light: the node's imports run after the early signal handler)."""

from rrr3_ros.entry import run


def plant_node() -> None:
    run("rrr3_sim.plant_node:main")
