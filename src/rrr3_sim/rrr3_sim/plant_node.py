"""plant_node: the emulated 3-RRR robot with its sensors, as a ROS 2 node.

Topics (see the workspace README): publishes `joint_states` (sensor_msgs/JointState: encoder angle,
velocity, effort = force/current sensor torque), `joint_accelerations` (trajectory_msgs/JointTrajectory,
one point whose `accelerations` are the accelerometer reading, same stamp), `platform_pose`
(geometry_msgs/PoseStamped, true pose by forward kinematics), `disturbance` (JointState effort = the
true injected torque, for analysis only), `/clock` in lockstep and `/diagnostics`; subscribes to
`joint_commands` (sensor_msgs/JointState, effort per named joint). When a viewer listens,
`mechanism_markers` (visualization_msgs/MarkerArray, legs and platform as lines) at about 30 Hz.

Timing: lockstep advances one control period per valid command whose stamp answers the current
sample (deterministic); realtime steps on a wall timer with the latest command held. Both start
(WAITING -> RUNNING) once `min_subscribers` joint_states readers and a joint_commands publisher matched.
Safe state: when no valid command arrives for `command_timeout` (wall time), the drives are disabled
(zero torque) and the brakes hold the mechanism still: integration pauses, the frozen sample (velocity
and effort zero) is republished at 10 Hz, and /diagnostics says SAFE_STOP. A valid command resumes.
A motion reaching the singularity margin stops the node with exit status 3 and a clear error.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from rrr3_model.kinematics import SingularityError, elbows, platform_joints
from rrr3_ros.messages import from_stamp, joint_point, joint_state, mechanism_markers, pose_stamped, to_stamp
from rrr3_ros.node_main import RunnableNode, run_node
from rrr3_ros.params import declare_params
from rrr3_ros.qos import clock_qos, data_qos
from rrr3_ros.timebase import seconds_to_ns
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from rrr3_sim.plant import PlantSample
from rrr3_sim.plant_params import PLANT_PARAMS, plant_setup

EXIT_SINGULAR = 3
RESEND_AFTER_S = 0.5  # lockstep: resend the first sample if nobody answered (late joiners)
SAFE_REPUBLISH_S = 0.1
MARKER_PERIOD_S = 1.0 / 30.0  # mechanism markers at about 30 Hz of simulated time, for a viewer


class PlantNode(RunnableNode):
    def __init__(self) -> None:
        super().__init__("plant_node")
        p = declare_params(self, PLANT_PARAMS)
        self.setup = plant_setup(p)
        self.plant = self.setup.make_plant()
        self.plant.warm_up()  # compile the integrator now, not inside the first control period
        self.names = list(p["joint_names"])  # type: ignore[arg-type]
        self.lockstep = p["timing_mode"] == "lockstep"
        self.timeout = float(p["command_timeout"])  # type: ignore[arg-type]
        self.duration = float(p["duration"])  # type: ignore[arg-type]
        self.min_subscribers = int(p["min_subscribers"])  # type: ignore[arg-type]
        self.start_delay = float(p["start_delay"])  # type: ignore[arg-type]
        self.readers_seen = 0.0
        self.stats_file = str(p["stats_file"])
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)
        q = data_qos()
        self.pub_js = self.create_publisher(JointState, "joint_states", q)
        self.pub_acc = self.create_publisher(JointTrajectory, "joint_accelerations", q)
        self.pub_pose = self.create_publisher(PoseStamped, "platform_pose", q)
        self.pub_dist = self.create_publisher(JointState, "disturbance", q)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", q)
        self.pub_markers = self.create_publisher(MarkerArray, "mechanism_markers", q)
        self.marker_every = max(1, round(MARKER_PERIOD_S / self.plant.config.control_period))
        self.pub_clock = self.create_publisher(ClockMsg, "/clock", clock_qos()) if self.lockstep else None
        # realtime: only the newest command matters (a backlog would add latency); lockstep: every one.
        self.create_subscription(JointState, "joint_commands", self.on_command, q if self.lockstep else data_qos(1))
        self.published = {"joint_states": 0, "joint_accelerations": 0, "platform_pose": 0, "disturbance": 0,
                          "/clock": 0, "/diagnostics": 0, "mechanism_markers": 0}
        self.rejected = 0
        self.safe_stops = 0
        self.state = "WAITING"  # WAITING -> RUNNING <-> SAFE_STOP, or SINGULAR / DONE
        self.sample_ns = 0
        self.last_sample_wall = 0.0
        self.last_command_wall = time.monotonic()
        self.commands = 0
        self.latest = np.zeros(3)
        if self.lockstep:
            self.create_timer(0.02, self.lockstep_watchdog, clock=self.wall)
        else:
            self.create_timer(self.plant.config.control_period, self.realtime_tick, clock=self.wall)
        self.create_timer(1.0, self.publish_diagnostics, clock=self.wall)
        self.get_logger().info(
            f"plant {p['timing_mode']}: period {self.plant.config.control_period} s, physics "
            f"{self.plant.config.physics_dt} s, disturbance {self.setup.disturbance.describe()}"
        )

    # --- commands -------------------------------------------------------------------------
    def parse_command(self, msg: JointState) -> np.ndarray:
        names = list(msg.name)
        if len(names) != len(set(names)):
            raise ValueError(f"command names joints twice: {names}")
        unknown = [n for n in names if n not in self.names]
        if unknown:
            raise ValueError(f"command for unknown joint(s) {unknown} (plant joints: {self.names})")
        if sorted(names) != sorted(self.names):
            raise ValueError(f"command must name all joints {self.names}, got {names}")
        if len(msg.effort) != len(names):
            raise ValueError(f"command has {len(msg.effort)} efforts for {len(names)} joints")
        effort = np.asarray(msg.effort, dtype=float)
        if not np.all(np.isfinite(effort)):
            raise ValueError(f"command effort is not finite: {list(msg.effort)}")
        order = [names.index(n) for n in self.names]
        return effort[order]

    def reject(self, why: str) -> None:
        self.rejected += 1
        self.get_logger().warning(f"rejected command #{self.rejected}: {why}", throttle_duration_sec=1.0)

    def on_command(self, msg: JointState) -> None:
        try:
            tau = self.parse_command(msg)
        except ValueError as exc:
            self.reject(str(exc))
            return
        if self.state in ("SINGULAR", "DONE"):
            return
        if self.lockstep:
            stamp = from_stamp(msg.header.stamp)
            if stamp != self.sample_ns or self.state == "WAITING":
                self.reject(f"stamp {stamp} ns does not answer the current sample {self.sample_ns} ns")
                return
        self.commands += 1
        self.last_command_wall = time.monotonic()
        if self.state == "SAFE_STOP":
            self.get_logger().info("valid commands again: leaving SAFE_STOP")
            self.set_state("RUNNING")
        if self.lockstep:
            self.advance(tau)
        else:
            self.latest = tau

    # --- stepping -------------------------------------------------------------------------
    def advance(self, tau: np.ndarray) -> None:
        try:
            self.plant.step(tau)
        except SingularityError as exc:
            self.get_logger().error(f"simulation stopped: {exc}")
            self.set_state("SINGULAR", str(exc))
            self.plant.safe_stop()
            self.request_exit(EXIT_SINGULAR)
            return
        if self.duration > 0 and self.plant.time >= self.duration - 1e-12:
            self.publish_sample()
            self.set_state("DONE", f"duration {self.duration} s reached")
            self.request_exit(0)
            return
        self.publish_sample()

    def lockstep_watchdog(self) -> None:
        now = time.monotonic()
        if self.state == "WAITING":
            self.start_when_wired(now)
            return
        if self.state == "RUNNING":
            if self.commands == 0:
                if now - self.last_sample_wall > RESEND_AFTER_S:
                    self.publish_sample()  # the first sample may have gone out before every reader matched
            elif now - self.last_sample_wall > self.timeout:
                self.enter_safe_stop(now - self.last_sample_wall)  # the sample stays unanswered
        elif self.state == "SAFE_STOP" and now - self.last_sample_wall > SAFE_REPUBLISH_S:
            self.publish_sample()

    def start_when_wired(self, now: float) -> None:
        """Leave WAITING once the loop is wired (readers and a commander matched, then start_delay):
        starting earlier loses samples (lockstep) or runs into the command timeout (realtime)."""
        if (self.pub_js.get_subscription_count() >= self.min_subscribers
                and self.count_publishers("joint_commands") >= 1):
            self.readers_seen = self.readers_seen or now
        if self.readers_seen and now - self.readers_seen >= self.start_delay:
            self.set_state("RUNNING")
            self.last_command_wall = now
            self.get_logger().info("loop wired: first sample published")
            self.publish_sample()

    def realtime_tick(self) -> None:
        now = time.monotonic()
        if self.state == "WAITING":
            self.start_when_wired(now)
            return
        if self.state == "RUNNING" and now - self.last_command_wall > self.timeout:
            self.enter_safe_stop(now - self.last_command_wall)
        if self.state == "RUNNING":
            self.advance(self.latest)
        elif self.state == "SAFE_STOP" and now - self.last_sample_wall > SAFE_REPUBLISH_S:
            self.publish_sample()

    def enter_safe_stop(self, silent_s: float) -> None:
        why = f"no valid command for {silent_s:.3f} s (timeout {self.timeout} s)"
        self.get_logger().error(f"SAFE_STOP: {why}: zero torque, brakes on")
        self.plant.safe_stop()
        self.latest = np.zeros(3)
        self.safe_stops += 1
        self.set_state("SAFE_STOP", why)
        self.publish_sample()

    # --- publishing -----------------------------------------------------------------------
    def stamp_ns(self, s: PlantSample) -> int:
        return seconds_to_ns(s.t) if self.lockstep else self.get_clock().now().nanoseconds

    def publish_sample(self) -> None:
        s = self.plant.sample()
        ns = self.stamp_ns(s)
        self.sample_ns = ns
        self.last_sample_wall = time.monotonic()
        if self.pub_clock is not None:
            self.pub_clock.publish(ClockMsg(clock=to_stamp(ns)))
            self.published["/clock"] += 1
        self.pub_js.publish(joint_state(ns, self.names, s.position, s.velocity, s.effort))
        self.pub_acc.publish(joint_point(ns, self.names, accelerations=s.acceleration))
        self.published["joint_states"] += 1
        self.published["joint_accelerations"] += 1
        # Analysis-only topics go out only when someone (a recorder, a viewer) listens: two fewer
        # messages per period for an unrecorded realtime loop.
        if self.pub_pose.get_subscription_count():
            self.pub_pose.publish(pose_stamped(ns, s.pose))
            self.published["platform_pose"] += 1
        if self.pub_dist.get_subscription_count():
            self.pub_dist.publish(joint_state(ns, self.names, effort=s.disturbance))
            self.published["disturbance"] += 1
        if self.plant.steps % self.marker_every == 0 and self.pub_markers.get_subscription_count():
            robot = self.plant.robot
            self.pub_markers.publish(mechanism_markers(ns, robot.base_joints, elbows(robot, s.true_position),
                                                       platform_joints(robot, s.pose)))
            self.published["mechanism_markers"] += 1

    def set_state(self, state: str, message: str = "") -> None:
        self.state = state
        self.status_message = message
        self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        if self.pub_diag.get_subscription_count() == 0:
            return  # nobody listens yet (a recorder still discovering us): nothing is published, or lost
        level = {"SINGULAR": DiagnosticStatus.ERROR, "SAFE_STOP": DiagnosticStatus.WARN}.get(
            self.state, DiagnosticStatus.OK)
        st = DiagnosticStatus(level=level, name="plant_node: plant", hardware_id="rrr3_sim",
                              message=f"{self.state}: {getattr(self, 'status_message', '')}".rstrip(": "))
        st.values = [KeyValue(key="sim_time", value=f"{self.plant.time:.6f}"),
                     KeyValue(key="commands", value=str(self.commands)),
                     KeyValue(key="rejected_commands", value=str(self.rejected))]
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)
        self.published["/diagnostics"] += 1

    def on_shutdown(self) -> None:
        self.plant.safe_stop()
        summary = {"node": "plant_node", "state": self.state, "message": getattr(self, "status_message", ""),
                   "sim_time": self.plant.time, "commands": self.commands, "rejected_commands": self.rejected,
                   "safe_stops": self.safe_stops, "published": self.published}
        self.get_logger().info(f"exit: {json.dumps(summary)}")
        if self.stats_file:
            Path(self.stats_file).write_text(json.dumps(summary, indent=2))


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(PlantNode, args))


if __name__ == "__main__":
    main()
