"""trajectory_node: streams the triangle or rectangle joint setpoints, driven by the plant's samples.

Subscribes to `joint_states` for its stamps only; publishes `joint_setpoint` (trajectory_msgs/JointTrajectory
with one point: positions, velocities, accelerations), `desired_pose` (geometry_msgs/PoseStamped) and, once
the path is complete, `trajectory_done` (std_msgs/Bool true, transient local, so a late listener sees it).
For sample k it sends the setpoint for k+3, stamped s_k + 3T, so that it is on the wire well before that
sample (rrr3_ros.loop_protocol.SetpointSchedule): in separate processes the controller then never waits for
this node, whose own round trip is as long as the loop's. Path time: lockstep t = s_k (sim time, as the offline runner);
realtime t = s_k - s_0, from the first sample it receives: the path starts when the plant starts.
Setpoints are computed in blocks by the vectorised generator, the same call as the offline runner makes.
An unreachable or near-singular path is refused at start-up (exit status 2, the reason on stderr).
"""

from __future__ import annotations

import sys
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rrr3_ros.graph import refresh_guard
from rrr3_ros.loop_protocol import InputLedger, PublisherGuard, SetpointSchedule
from rrr3_ros.messages import JointPointOut, JointStateOut, PoseOut, WireReader
from rrr3_ros.node_main import RunnableNode, run_node
from rrr3_ros.params import declare_params
from rrr3_ros.qos import data_qos
from rrr3_ros.timebase import seconds_to_ns
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from trajectory_msgs.msg import JointTrajectory

from rrr3_trajectory.setpoints import JointSetpoints
from rrr3_trajectory.trajectory_params import TrajectoryParams, trajectory_setup

BLOCK = 100  # setpoints computed per vectorised call (about 0.25 ms here)
BLOCK_COST_S = 0.0004  # slack needed to compute a block ahead
AHEAD = 3  # periods the setpoints run ahead of the samples (the controller accepts up to its lead, 4)
SAMPLES = "/joint_states"


def _stamp_only(_msg: JointState) -> tuple[tuple[float, ...], ...]:
    return ()  # the samples' values are not this node's business: only their stamps


class TrajectoryNode(RunnableNode):
    def __init__(self, **kwargs: object) -> None:
        super().__init__("trajectory_node", **kwargs)
        p = declare_params(self, TrajectoryParams)
        self.traj = trajectory_setup(p)
        self.names = list(p.joint_names)
        self.stats_file = p.stats_file
        self.min_subscribers = p.min_subscribers
        self.lockstep = p.timing_mode == "lockstep"
        self.period_ns = seconds_to_ns(p.publish_period)
        self.schedule = SetpointSchedule(self.period_ns, self.lockstep, AHEAD)
        self.ledger = InputLedger()
        self.guard = PublisherGuard(SAMPLES, self.ledger)
        q = data_qos()
        self.pub_sp = self.create_publisher(JointTrajectory, "joint_setpoint", q)
        self.pub_pose = self.create_publisher(PoseStamped, "desired_pose", q)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_done = self.create_publisher(Bool, "trajectory_done", latched)
        self.out_sp = JointPointOut(self.names, ("positions", "velocities", "accelerations"))
        self.out_pose = PoseOut()
        self.published = {"/joint_setpoint": 0, "/desired_pose": 0, "/trajectory_done": 0}
        self.announced = False
        self.blocks: dict[int, JointSetpoints] = {}  # first sample index -> its block (the current and next)
        self.current = 0  # the block of the newest setpoint published
        # Every sample, in both modes: in realtime the first ones may come in a burst (late first ticks) and
        # the path starts at the first (a keep-last-1 queue would start it at the burst's last).
        # As CDR bytes: only the stamp is read, without decoding when it is the plant's own layout.
        self.sub_js = self.create_subscription(JointState, "joint_states", self.on_sample, q, raw=True)
        self.reader = WireReader(JointStateOut(self.names))
        # Realtime stamps are the plant's wall clock, whatever use_sim_time says (the path runs on stamps).
        self.wall = Clock(clock_type=ClockType.SYSTEM_TIME)
        self.setpoints(0)  # the first block now, not inside the first control period
        self.get_logger().info(
            f"{p.path} path, {p.timing} timing, duration {self.traj.duration:.3f} s, "
            f"min singularity measures {self.traj.measures.parallel.min():.3f} (parallel), "
            f"{self.traj.measures.serial.min():.3f} (serial)")

    def on_sample(self, data: bytes) -> None:
        try:
            stamp, _ = self.reader.read_or_decode(data, JointState, SAMPLES, _stamp_only)
        except ValueError as exc:
            self.ledger.refuse(SAMPLES, "malformed")
            self.get_logger().warning(f"refused {SAMPLES}: {exc}", throttle_duration_sec=1.0)
            return
        refresh_guard(self, self.guard, self.sub_js.get_publisher_count())
        if self.guard.foreign:
            self.ledger.refuse(SAMPLES, "foreign publisher")
            return
        verdict = self.schedule.verdict(stamp, None if self.lockstep else self.wall.now().nanoseconds)
        if verdict is not None:
            self.ledger.note(SAMPLES, verdict)
            if verdict.foreign:
                self.get_logger().warning(f"refused joint_states stamped {stamp} ns: {verdict.value}",
                                          throttle_duration_sec=1.0)
            return
        if self.pub_sp.get_subscription_count() < self.min_subscribers:
            return  # not wired yet: the plant resends its first sample until it is answered
        for ns in self.schedule.on_sample(stamp):
            self.publish(ns)

    def block(self, start: int) -> JointSetpoints:
        """The setpoints of sample indices start .. start + BLOCK - 1 (start on the block grid), computed once."""
        block = self.blocks.get(start)
        if block is None:
            # t_i = i T from integer nanoseconds: the times the offline runner reads off the same stamps.
            block = self.traj.sample_many(np.arange(start, start + BLOCK) * self.period_ns / 1e9)
            self.blocks = {s: b for s, b in self.blocks.items() if s >= start - BLOCK} | {start: block}
        return block

    def setpoints(self, i: int) -> tuple[int, JointSetpoints]:
        """The block holding sample index i (on the grid from the path's start) and i's row in it."""
        start = i - i % BLOCK
        self.current = start
        return i - start, self.block(start)

    def on_idle(self, until: float) -> None:
        """In a process that keeps deadlines (a composed realtime loop): the next block in the slack, so that
        no sample waits for it."""
        if self.current + BLOCK not in self.blocks and until - time.monotonic() > BLOCK_COST_S:
            self.block(self.current + BLOCK)

    def publish(self, ns: int) -> None:
        offset = ns - (self.schedule.start_ns or 0)
        if offset % self.period_ns == 0 and offset >= 0:
            row, sp = self.setpoints(offset // self.period_ns)
            q, qd, qdd, pose, t = sp.q[row], sp.qd[row], sp.qdd[row], sp.pose[row], float(sp.t[row])
        else:  # a sample off the grid (a realtime plant that restarted): evaluate it directly
            t = self.schedule.path_time(ns)
            one = self.traj.sample(t)
            q, qd, qdd, pose = one.q, one.qd, one.qdd, one.pose
        self.pub_sp.publish(self.out_sp.fill(ns, q, qd, qdd))
        self.published["/joint_setpoint"] += 1
        if self.pub_pose.get_subscription_count():  # for analysis and viewers: sent when someone listens
            self.pub_pose.publish(self.out_pose.fill(ns, pose))
            self.published["/desired_pose"] += 1
        if not self.announced and self.traj.done(t):
            self.announced = True
            self.pub_done.publish(Bool(data=True))
            self.published["/trajectory_done"] += 1
            self.get_logger().info(f"path complete at t = {t:.6f} s")

    def on_shutdown(self) -> None:
        summary = {"node": "trajectory_node", "done": self.announced, "ledger": self.ledger.summary(),
                   "published": self.published}
        self.report_exit(summary, self.stats_file)


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(TrajectoryNode, args))


if __name__ == "__main__":
    main()
