"""Console-script entry points of rrr3_bringup (light: the imports run after the early signal handler)."""

from rrr3_ros.entry import run


def loop_container() -> None:
    run("rrr3_bringup.loop_container:main")
