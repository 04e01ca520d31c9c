"""Test publisher: one message per tick on four topics of the project's types, values from k.

Topics: /joint_states (JointState: position [k, k + 0.5, -k]), /effort_controller/commands
(Float64MultiArray: [k, 2k]), /platform_pose (PoseStamped: x = k / 1000), /clock (Clock:
k * clock_step_s). Parameters: ``count`` ticks (0 = until stopped), ``rate_hz``,
``clock_subscribers`` (start once every topic has a subscriber and /clock that many: a
use_sim_time node adds one), ``journal`` (file written at shutdown,
one ``topic,k,publish_ns`` line per message). After ``count`` ticks it waits until every
message is acknowledged, then exits 0.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from geometry_msgs.msg import PoseStamped
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock
from rrr3_ros.node_main import RunnableNode, run_node
from rrr3_ros.qos import clock_qos, data_qos
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

TOPICS = {
    "/joint_states": JointState,
    "/effort_controller/commands": Float64MultiArray,
    "/platform_pose": PoseStamped,
    "/clock": Clock,
}


class SamplePublisher(RunnableNode):
    def __init__(self) -> None:
        super().__init__("sample_publisher")
        self._count = int(self.declare_parameter("count", 10).value)
        rate_hz = float(self.declare_parameter("rate_hz", 100.0).value)
        self._needed = {name: 1 for name in TOPICS}
        self._needed["/clock"] = int(self.declare_parameter("clock_subscribers", 1).value)
        self._journal = str(self.declare_parameter("journal", "").value)
        self._clock_step_ns = int(float(self.declare_parameter("clock_step_s", 0.01).value) * 1e9)
        if rate_hz <= 0.0:
            raise ValueError(f"parameter 'rate_hz' must be > 0, got {rate_hz}")
        self._pubs = {
            name: self.create_publisher(cls, name, clock_qos() if name == "/clock" else data_qos())
            for name, cls in TOPICS.items()
        }
        self._k = 0
        self._started = False
        self._log: list[tuple[str, int, int]] = []
        self._timer = self.create_timer(1.0 / rate_hz, self._tick)

    def _messages(self, k: int) -> dict[str, object]:
        stamp = self.get_clock().now().to_msg()
        joints = JointState(name=["j1", "j2", "j3"], position=[float(k), k + 0.5, -float(k)])
        joints.header.stamp = stamp
        pose = PoseStamped()
        pose.header.stamp = stamp
        pose.header.frame_id = "base"
        pose.pose.position.x = k / 1000.0
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod((k + 1) * self._clock_step_ns, 10**9)
        return {
            "/joint_states": joints,
            "/effort_controller/commands": Float64MultiArray(data=[float(k), 2.0 * k]),
            "/platform_pose": pose,
            "/clock": clock,
        }

    def _tick(self) -> None:
        if not self._started:
            if any(p.get_subscription_count() < self._needed[n] for n, p in self._pubs.items()):
                return
            self._started = True
            self.get_logger().info("subscribers matched: publishing")
        for name, msg in self._messages(self._k).items():
            self._pubs[name].publish(msg)
            self._log.append((name, self._k, time.time_ns()))
        self._k += 1
        if self._count and self._k >= self._count:
            self._timer.cancel()
            acked = all(p.wait_for_all_acked(Duration(seconds=5)) for p in self._pubs.values())
            self.get_logger().info(f"published {self._k} per topic, all acked: {acked}")
            self.request_exit(0 if acked else 3)

    def on_shutdown(self) -> None:
        if self._journal:
            lines = [f"{name},{k},{t}\n" for name, k, t in self._log]
            Path(self._journal).write_text("".join(lines))


if __name__ == "__main__":
    sys.exit(run_node(SamplePublisher))
