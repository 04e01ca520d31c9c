"""Bare two-process lockstep ping-pong with the rrr3 suite's messages, for bench_lockstep.py.

``python bench/pingpong_nodes.py {ping,pong} --set {pair,plant} [--ros-args ...]``. Both nodes run
under ``rrr3_ros.node_main.run_node``, the suite's spin loop, executor and transport settings (the
EventsExecutor; on a localhost graph Fast DDS's shared memory alone). Messages are built once and only
their stamps change, so the rate is transport + executor:

* ``pair``: ping sends one JointState like ``joint_states`` (3 names, position/velocity/effort);
  pong answers each with one JointState like ``joint_commands`` (3 names, effort).
* ``plant``: ping sends per tick what plant_node sends (``/clock``, ``joint_states``,
  ``joint_accelerations``, ``platform_pose``, ``disturbance``); pong subscribes to the two the
  controller needs and answers with the controller's two (``joint_commands``, ``afc_estimate``)
  once both have arrived for the tick.

ping logs ``round trips/s: <rate>`` after ``seconds`` (parameter) of round trips and exits 0.
"""

from __future__ import annotations

import argparse
import sys
import time

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from rrr3_ros.messages import joint_point, joint_state, pose_stamped, to_stamp
from rrr3_ros.node_main import RunnableNode, run_node
from rrr3_ros.qos import clock_qos, data_qos
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

NAMES = ("joint1", "joint2", "joint3")
THREE = (0.1, -0.2, 0.3)  # any finite values: only the sizes matter
SETS = ("pair", "plant")
RATE_PREFIX = "round trips/s: "


def _stamp(msg: object, stamp: Time) -> None:
    msg.header.stamp = stamp  # type: ignore[attr-defined]


class Ping(RunnableNode):
    """The plant's side: sends a sample, waits for the answer with its stamp, sends the next."""

    def __init__(self, message_set: str) -> None:
        super().__init__("bench_ping")
        self._seconds = float(self.declare_parameter("seconds", 3.0).value)
        q = data_qos()
        self._js = joint_state(0, NAMES, THREE, THREE, THREE)
        self._pub_js = self.create_publisher(JointState, "joint_states", q)
        self._extra: list[tuple[object, object]] = []  # (publisher, message) sent after joint_states
        if message_set == "plant":
            self._clock_msg = Clock()
            self._pub_clock = self.create_publisher(Clock, "/clock", clock_qos())
            self._extra = [
                (self.create_publisher(JointTrajectory, "joint_accelerations", q),
                 joint_point(0, NAMES, accelerations=THREE)),
                (self.create_publisher(PoseStamped, "platform_pose", q), pose_stamped(0, THREE)),
                (self.create_publisher(JointState, "disturbance", q), joint_state(0, NAMES, effort=THREE)),
            ]
        else:
            self._pub_clock = None
        self.create_subscription(JointState, "joint_commands", self._on_answer, q)
        self._count = 0
        self._start = 0.0
        self._kick_timer = self.create_timer(0.05, self._kick)

    def _send(self, ns: int) -> None:
        stamp = to_stamp(ns)
        if self._pub_clock is not None:
            self._clock_msg.clock = stamp
            self._pub_clock.publish(self._clock_msg)
        _stamp(self._js, stamp)
        self._pub_js.publish(self._js)
        for pub, msg in self._extra:
            _stamp(msg, stamp)
            pub.publish(msg)  # type: ignore[attr-defined]

    def _kick(self) -> None:
        # Start once both directions are matched, otherwise the first sample is lost.
        if self._pub_js.get_subscription_count() and self.count_publishers("joint_commands"):
            self._kick_timer.cancel()
            self._start = time.perf_counter()
            self._send(0)

    def _on_answer(self, msg: JointState) -> None:
        self._count += 1
        elapsed = time.perf_counter() - self._start
        if elapsed >= self._seconds:
            self.get_logger().info(f"{RATE_PREFIX}{self._count / elapsed:.1f}")
            self.request_exit(0)
            return
        self._send(self._count * 1_000_000)


class Pong(RunnableNode):
    """The controller's side: answers a sample (and, for 'plant', its acceleration) with commands."""

    def __init__(self, message_set: str) -> None:
        super().__init__("bench_pong")
        q = data_qos()
        self._cmd = joint_state(0, NAMES, effort=THREE)
        self._afc = joint_state(0, NAMES, effort=THREE)
        self._pub_cmd = self.create_publisher(JointState, "joint_commands", q)
        self._pub_afc = self.create_publisher(JointState, "afc_estimate", q) if message_set == "plant" else None
        self._needed = 2 if message_set == "plant" else 1
        self._seen: dict[tuple[int, int], int] = {}
        self.create_subscription(JointState, "joint_states", self._on_input, q)
        if message_set == "plant":
            self.create_subscription(JointTrajectory, "joint_accelerations", self._on_input, q)

    def _on_input(self, msg: JointState | JointTrajectory) -> None:
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        n = self._seen.pop(key, 0) + 1
        if n < self._needed:
            self._seen[key] = n
            return
        _stamp(self._cmd, msg.header.stamp)
        self._pub_cmd.publish(self._cmd)
        if self._pub_afc is not None:
            _stamp(self._afc, msg.header.stamp)
            self._pub_afc.publish(self._afc)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("role", choices=("ping", "pong"))
    parser.add_argument("--set", dest="message_set", choices=SETS, default="pair")
    args, ros_args = parser.parse_known_args()
    node_cls = Ping if args.role == "ping" else Pong
    sys.exit(run_node(lambda: node_cls(args.message_set), [sys.argv[0], *ros_args]))


if __name__ == "__main__":
    main()
