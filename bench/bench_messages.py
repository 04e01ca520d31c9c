"""Publishing a sample: rclpy's message conversion against rrr3's prebuilt CDR bytes (a benchmark: figures).

Usage (after ``. scripts/env.sh``): ``python bench/bench_messages.py [--n 20000]``

Per message type of the loop, the time of ``Publisher.publish`` with the message updated in place (what the
nodes did before) and with ``JointStateOut``/``JointPointOut``/``PoseOut`` bytes (what they do now),
measured side by side on one publisher with one subscriber in the process (no executor spins it).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rrr3_ros.launch import isolated_env
from rrr3_ros.messages import JointPointOut, JointStateOut, PoseOut, joint_point, joint_state, pose_stamped
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

NAMES = ["joint1", "joint2", "joint3"]


def _per_call_us(f: Callable[[int], object], n: int) -> float:
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for i in range(n):
            f(i)
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    return best


def _in_place(msg: object, fields: list[object]) -> Callable[[int, list[np.ndarray]], object]:
    """The message updated in place through numpy views of its float64[] fields (the nodes' former way)."""
    views = [np.frombuffer(f, dtype=np.float64) for f in fields]
    stamp = msg.header.stamp  # type: ignore[attr-defined]

    def fill(ns: int, values: list[np.ndarray]) -> object:
        stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)
        for view, value in zip(views, values, strict=True):
            view[:] = value
        return msg

    return fill


def _pose_in_place(msg: PoseStamped) -> Callable[[int, list[np.ndarray]], object]:
    def fill(ns: int, values: list[np.ndarray]) -> object:
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        x, y, phi = (float(c) for c in values[0])
        msg.pose.position.x, msg.pose.position.y = x, y
        msg.pose.orientation.z, msg.pose.orientation.w = np.sin(0.5 * phi), np.cos(0.5 * phi)
        return msg

    return fill


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000, help="publishes per measurement (best of 3)")
    args = parser.parse_args()
    context = Context()
    rclpy.init(context=context, domain_id=int(isolated_env()["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("bench_messages", context=context)
    v = np.array([0.1, -0.2, 0.3])
    cases = [
        ("joint_states", JointState, lambda ns: joint_state(ns, NAMES, v, v, v), JointStateOut(NAMES)),
        ("joint_commands", JointState, lambda ns: joint_state(ns, NAMES, effort=v), JointStateOut(NAMES, ("effort",))),
        ("joint_accelerations", JointTrajectory, lambda ns: joint_point(ns, NAMES, accelerations=v),
         JointPointOut(NAMES, ("accelerations",))),
        ("platform_pose", PoseStamped, lambda ns: pose_stamped(ns, v), PoseOut()),
    ]
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for i, (topic, msg_type, build, out) in enumerate(cases):
        pub = node.create_publisher(msg_type, f"{topic}_{i}", 10)
        node.create_subscription(msg_type, f"{topic}_{i}", lambda _m: None, 10)
        msg = build(0)
        if isinstance(msg, PoseStamped):
            values = [v]
            fill = _pose_in_place(msg)
        else:
            values = [v] * len(out.views)
            holder = msg.points[0] if isinstance(msg, JointTrajectory) else msg
            fill = _in_place(msg, [getattr(holder, f) for f, kind in holder.get_fields_and_field_types().items()
                                   if kind == "sequence<double>" and len(getattr(holder, f)) == 3])
        as_msg = _per_call_us(lambda k: pub.publish(fill(k, values)), args.n)  # noqa: B023 - measured at once
        as_bytes = _per_call_us(lambda k: pub.publish(out.fill(k, *values)), args.n)  # noqa: B023
        print(f"{topic:20s} message updated in place + publish {as_msg:6.2f} us, prebuilt bytes + publish "
              f"{as_bytes:6.2f} us: {as_msg / as_bytes:.1f}x")
    rclpy.shutdown(context=context)


if __name__ == "__main__":
    main()
