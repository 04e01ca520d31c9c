"""Why run_nodes defaults to rclpy's EventsExecutor: a JointState ping-pong between two nodes in one process,
under each executor, side by side (a benchmark: figures, no pass/fail).

Usage: ``python bench/bench_executor.py [--seconds 3]`` (after ``. scripts/env.sh``).
"""

from __future__ import annotations

import argparse
import os
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rrr3_ros.launch import isolated_env
from rrr3_ros.messages import joint_state
from rrr3_ros.qos import data_qos
from sensor_msgs.msg import JointState


def round_trips(kind: str, seconds: float, domain: int) -> float:
    """Round trips/s of ping -> pong -> ping between two nodes of one context under executor `kind`."""
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        a = rclpy.create_node("bench_ping", context=context)
        b = rclpy.create_node("bench_pong", context=context)
        ex = EventsExecutor(context=context) if kind == "events" else SingleThreadedExecutor(context=context)
        ex.add_node(a)
        ex.add_node(b)
        q = data_qos()
        ping, pong = a.create_publisher(JointState, "ping", q), b.create_publisher(JointState, "pong", q)
        count = [0]
        b.create_subscription(JointState, "ping", pong.publish, q)

        def back(msg: JointState) -> None:
            count[0] += 1
            ping.publish(msg)

        a.create_subscription(JointState, "pong", back, q)
        while not (ping.get_subscription_count() and pong.get_subscription_count()):
            ex.spin_once(timeout_sec=0.01)
        msg = joint_state(0, ["joint1", "joint2", "joint3"], (0.1, 0.2, 0.3), (0.1, 0.2, 0.3), (0.1, 0.2, 0.3))
        ping.publish(msg)
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            ex.spin_once(timeout_sec=0.05)
        rate = count[0] / (time.perf_counter() - t0)
        ex.shutdown(timeout_sec=1.0)
        return rate
    finally:
        rclpy.try_shutdown(context=context)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    domain = int(isolated_env()["ROS_DOMAIN_ID"])
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    print("load average at start: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    rates = {kind: round_trips(kind, args.seconds, domain) for kind in ("events", "single")}
    for kind, rate in rates.items():
        print(f"{kind:>7} executor, two nodes in one process: {rate:8.0f} round trips/s")
    print(f"events / single = {rates['events'] / rates['single']:.1f}")


if __name__ == "__main__":
    main()
