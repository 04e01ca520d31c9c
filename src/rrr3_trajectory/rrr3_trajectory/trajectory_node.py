"""trajectory_node: streams the triangle or rectangle joint setpoints, as a ROS 2 node.

Publishes `joint_setpoint` (trajectory_msgs/JointTrajectory with one point: positions, velocities,
accelerations), `desired_pose` (geometry_msgs/PoseStamped) and, once the path is complete,
`trajectory_done` (std_msgs/Bool true, transient local, so a late orchestrator sees it too).
lockstep: one setpoint per `/clock` message, stamped with it (driven by messages: sim-time timers
skip ticks when /clock runs fast). realtime: a wall timer at `publish_period`; the path holds its start
point until a plant publishes joint_states, and t runs from then.
An unreachable or near-singular path is refused at start-up (exit status 2, the reason on stderr).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from rrr3_model.params import load_robot
from rrr3_ros.messages import from_stamp, joint_point, pose_stamped
from rrr3_ros.node_main import RunnableNode, run_node
from rrr3_ros.params import declare_params
from rrr3_ros.qos import clock_qos, data_qos
from rrr3_ros.timebase import ns_to_seconds, seconds_to_ns
from std_msgs.msg import Bool
from trajectory_msgs.msg import JointTrajectory

from rrr3_trajectory.config import trajectory_from_config
from rrr3_trajectory.trajectory_params import TRAJECTORY_PARAMS, path_config


class TrajectoryNode(RunnableNode):
    def __init__(self) -> None:
        super().__init__("trajectory_node")
        p = declare_params(self, TRAJECTORY_PARAMS)
        self.traj = trajectory_from_config(path_config(p), load_robot(str(p["robot_file"]) or None))
        self.names = list(p["joint_names"])  # type: ignore[arg-type]
        self.stats_file = str(p["stats_file"])
        self.min_subscribers = int(p["min_subscribers"])  # type: ignore[arg-type]
        q = data_qos()
        self.pub_sp = self.create_publisher(JointTrajectory, "joint_setpoint", q)
        self.pub_pose = self.create_publisher(PoseStamped, "desired_pose", q)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_done = self.create_publisher(Bool, "trajectory_done", latched)
        self.published = {"joint_setpoint": 0, "desired_pose": 0, "trajectory_done": 0}
        self.announced = False
        self.start_ns: int | None = None
        self.period_ns = seconds_to_ns(float(p["publish_period"]))  # type: ignore[arg-type]
        self.ahead_ns = -1
        self.last_clock_ns = -1
        if p["timing_mode"] == "lockstep":
            self.create_subscription(ClockMsg, "/clock", self.on_clock, clock_qos())
        else:
            self.create_timer(float(p["publish_period"]), self.on_timer)  # type: ignore[arg-type]
        self.get_logger().info(
            f"{p['path']} path, {p['timing']} timing, duration {self.traj.duration:.3f} s, "
            f"min singularity measures {self.traj.measures.parallel.min():.3f} (parallel), "
            f"{self.traj.measures.serial.min():.3f} (serial)")

    def on_clock(self, msg: ClockMsg) -> None:
        """Stream one period ahead: the setpoint for the next tick is on the wire before that tick's
        sample, so the controller never waits for this node (the current one only if it was not sent:
        the first tick, or a resent sample nobody answered)."""
        ns = from_stamp(msg.clock)
        if self.pub_sp.get_subscription_count() < self.min_subscribers:
            return  # not wired yet: the plant resends its first sample until it is answered
        if ns != self.ahead_ns or ns == self.last_clock_ns:
            self.publish(ns, ns_to_seconds(ns))
        self.last_clock_ns = ns
        self.ahead_ns = ns + self.period_ns
        self.publish(self.ahead_ns, ns_to_seconds(self.ahead_ns))

    def on_timer(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self.start_ns is None:
            if self.count_publishers("joint_states") == 0:
                self.publish(now, 0.0)  # hold the start point until the plant runs
                return
            self.start_ns = now
        self.publish(now, ns_to_seconds(now - self.start_ns))

    def publish(self, ns: int, t: float) -> None:
        sp = self.traj.sample(t)
        self.pub_sp.publish(joint_point(ns, self.names, sp.q, sp.qd, sp.qdd))
        self.pub_pose.publish(pose_stamped(ns, sp.pose))
        self.published["joint_setpoint"] += 1
        self.published["desired_pose"] += 1
        if not self.announced and self.traj.done(t):
            self.announced = True
            self.pub_done.publish(Bool(data=True))
            self.published["trajectory_done"] += 1
            self.get_logger().info(f"path complete at t = {t:.6f} s")

    def on_shutdown(self) -> None:
        summary = {"node": "trajectory_node", "done": self.announced, "published": self.published}
        self.get_logger().info(f"exit: {json.dumps(summary)}")
        if self.stats_file:
            Path(self.stats_file).write_text(json.dumps(summary, indent=2))


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(TrajectoryNode, args))


if __name__ == "__main__":
    main()
