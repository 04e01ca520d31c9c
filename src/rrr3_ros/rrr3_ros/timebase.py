"""Time stamps: integer nanoseconds on the wire, float seconds in the cores (no rclpy import).

Every node and the offline runner convert with these two functions, so a lockstep ROS run and the
offline run evaluate setpoints and disturbances at bit-identical times.
"""

from __future__ import annotations


def seconds_to_ns(t: float) -> int:
    return round(t * 1e9)


def ns_to_seconds(ns: int) -> float:
    return ns / 1e9


def wire_time(t: float) -> float:
    """The float seconds a receiver reconstructs from the stamp of time `t`."""
    return ns_to_seconds(seconds_to_ns(t))
