"""controller_node: PID or PID+AFC at a fixed rate from sensed signals only, as a ROS 2 node.

Subscribes to `joint_states` (angle, velocity, effort = sensed actuator torque), `joint_accelerations`
(accelerometer) and `joint_setpoint` (trajectory_msgs/JointTrajectory, one point); publishes
`joint_commands` (sensor_msgs/JointState, effort), `afc_estimate` (JointState effort = Q*) and loop
diagnostics on `/diagnostics` (10 Hz: achieved period, compute time, sensor-to-command latency,
missed deadlines).

lockstep: one command per sensor sample, computed when the JointState, the acceleration and the
setpoint with that sample's stamp have all arrived (driven by messages, never by a sim-time timer).
realtime: a wall-clock timer at `control_period` computes from the newest complete sensor sample and the
newest setpoint (newest-only subscriptions, so no backlog adds latency); a tick with no new sample since
the last command sends nothing (the plant holds the last command) and is counted as skipped. The
controller's and the plant's 1 kHz timers are not synchronised, as on hardware without a shared bus
clock, so they beat: some samples are never answered (the skipped ticks count them).
If sensor data are older than `stale_timeout` (wall time) the node stops commanding and says so.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rrr3_ros.messages import from_stamp, joint_state, vector
from rrr3_ros.node_main import RunnableNode, run_node
from rrr3_ros.params import declare_params, on_param_change
from rrr3_ros.qos import data_qos
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from rrr3_control.controller import JointController, JointMeasurement, JointSetpoint, Mode
from rrr3_control.controller_params import CONTROLLER_PARAMS, config_from_params
from rrr3_control.loop_stats import LoopStats

_KEEP = 64  # buffered samples/setpoints per stamp in lockstep


class ControllerNode(RunnableNode):
    def __init__(self) -> None:
        super().__init__("controller_node")
        self.params = declare_params(self, CONTROLLER_PARAMS)
        self.ctrl = JointController(config_from_params(self.params))
        on_param_change(self, CONTROLLER_PARAMS, self.apply_params)
        self.names = list(self.params["joint_names"])  # type: ignore[arg-type]
        self.lockstep = self.params["timing_mode"] == "lockstep"
        self.period = float(self.params["control_period"])  # type: ignore[arg-type]
        self.stale_timeout = float(self.params["stale_timeout"])  # type: ignore[arg-type]
        self.stats_file = str(self.params["stats_file"])
        self.min_subscribers = int(self.params["min_subscribers"])  # type: ignore[arg-type]
        q = data_qos()
        # realtime: only the newest sample matters (a backlog would add latency); lockstep: every one.
        qs = q if self.lockstep else data_qos(1)
        self.create_subscription(JointState, "joint_states", self.on_joint_state, qs)
        self.create_subscription(JointTrajectory, "joint_accelerations", self.on_acceleration, qs)
        self.create_subscription(JointTrajectory, "joint_setpoint", self.on_setpoint, qs)
        self.pub_cmd = self.create_publisher(JointState, "joint_commands", q)
        self.pub_afc = self.create_publisher(JointState, "afc_estimate", q)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", q)
        self.published = {"joint_commands": 0, "afc_estimate": 0, "/diagnostics": 0}
        self.js: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, float]] = {}
        self.acc: dict[int, np.ndarray] = {}
        self.sp: dict[int, JointSetpoint] = {}
        self.last_done = -1
        self.last_sensor_wall: float | None = None
        self.rejected = 0
        self.stale = False
        self.stats = LoopStats(self.period)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        if not self.lockstep:
            self.create_timer(self.period, self.realtime_tick, clock=wall)
        self.create_timer(0.1, self.watchdog, clock=wall)
        self.get_logger().info(f"controller {self.ctrl.mode.value}, {self.params['timing_mode']}, "
                               f"period {self.period} s")

    # --- parameters at run time -----------------------------------------------------------
    def apply_params(self, changed: dict[str, Any]) -> None:
        if not changed:
            return
        new = {**self.params, **changed}
        cfg = config_from_params(new)  # raises ValueError with the reason
        if set(changed) == {"mode"}:
            self.ctrl.set_mode(Mode(changed["mode"]))
        else:
            self.ctrl = JointController(cfg)  # new gains: fresh integrator and filter states
        self.params = new
        self.get_logger().info(f"parameters changed: {changed}")

    # --- inputs ---------------------------------------------------------------------------
    def reject(self, what: str, why: str) -> None:
        self.rejected += 1
        self.get_logger().warning(f"rejected {what} #{self.rejected}: {why}", throttle_duration_sec=1.0)

    def ordered(self, names: list[str], values: Any, what: str) -> np.ndarray:
        if sorted(names) != sorted(self.names) or len(set(names)) != len(names):
            raise ValueError(f"{what} names {names}, expected {self.names}")
        v = vector(values, len(names), what)
        return v[[names.index(n) for n in self.names]]

    def on_joint_state(self, msg: JointState) -> None:
        try:
            names = list(msg.name)
            q = self.ordered(names, msg.position, "joint_states.position")
            qd = self.ordered(names, msg.velocity, "joint_states.velocity")
            tau = self.ordered(names, msg.effort, "joint_states.effort")
        except ValueError as exc:
            self.reject("joint state", str(exc))
            return
        stamp = from_stamp(msg.header.stamp)
        self.js[stamp] = (q, qd, tau, time.monotonic())
        self.sensor_arrived()
        self.try_compute(stamp)

    @staticmethod
    def only_point(msg: JointTrajectory, what: str) -> JointTrajectoryPoint:
        """The one point of a streamed sample (accelerometer reading or setpoint)."""
        if len(msg.points) != 1:
            raise ValueError(f"{what} must carry one point, got {len(msg.points)}")
        return msg.points[0]

    def on_acceleration(self, msg: JointTrajectory) -> None:
        try:
            pt = self.only_point(msg, "joint_accelerations")
            qdd = self.ordered(list(msg.joint_names), pt.accelerations, "joint_accelerations")
        except ValueError as exc:
            self.reject("acceleration", str(exc))
            return
        stamp = from_stamp(msg.header.stamp)
        self.acc[stamp] = qdd
        self.try_compute(stamp)

    def on_setpoint(self, msg: JointTrajectory) -> None:
        try:
            names, pt = list(msg.joint_names), self.only_point(msg, "joint_setpoint")
            sp = JointSetpoint(self.ordered(names, pt.positions, "setpoint positions"),
                               self.ordered(names, pt.velocities, "setpoint velocities"),
                               self.ordered(names, pt.accelerations, "setpoint accelerations"))
        except ValueError as exc:
            self.reject("setpoint", str(exc))
            return
        stamp = from_stamp(msg.header.stamp)
        self.sp[stamp] = sp
        self.try_compute(stamp)

    def sensor_arrived(self) -> None:
        self.last_sensor_wall = time.monotonic()
        if self.stale:
            self.stale = False
            self.get_logger().info("sensor data fresh again: commanding")

    # --- control --------------------------------------------------------------------------
    def try_compute(self, stamp: int) -> None:
        """Lockstep: answer sample `stamp` once its JointState, acceleration and setpoint have arrived."""
        if not self.lockstep or self.pub_cmd.get_subscription_count() < self.min_subscribers:
            return  # not wired yet: the plant resends its first sample until it is answered
        if stamp > self.last_done and stamp in self.js and stamp in self.acc:
            sp = self.sp.get(stamp)
            if sp is not None:
                self.compute(stamp, sp)
                self.last_done = stamp
                for buf in (self.js, self.acc):
                    for k in [k for k in buf if k <= stamp]:
                        del buf[k]
                for k in [k for k in self.sp if k <= stamp]:
                    del self.sp[k]
        for buf in (self.js, self.acc, self.sp):
            while len(buf) > _KEEP:
                del buf[min(buf)]

    def realtime_tick(self) -> None:
        self.stats.tick(time.monotonic())
        complete = [k for k in self.js if k in self.acc and k > self.last_done]
        if self.stale or not complete or not self.sp:
            self.stats.skip()
            return
        stamp = max(complete)
        self.compute(stamp, self.sp[max(self.sp)])
        self.last_done = stamp
        self.js = {k: v for k, v in self.js.items() if k > stamp}
        self.acc = {k: v for k, v in self.acc.items() if k > stamp}
        self.sp = {max(self.sp): self.sp[max(self.sp)]}

    def compute(self, stamp: int, sp: JointSetpoint) -> None:
        t0 = time.perf_counter()
        q, qd, tau, received = self.js[stamp]
        out = self.ctrl.step(sp, JointMeasurement(q, qd, tau, self.acc[stamp]))
        self.pub_cmd.publish(joint_state(stamp, self.names, effort=out.tau_cmd))
        self.published["joint_commands"] += 1
        if self.pub_afc.get_subscription_count():  # analysis only: sent when someone listens
            self.pub_afc.publish(joint_state(stamp, self.names, effort=out.q_star))
            self.published["afc_estimate"] += 1
        done = time.monotonic()
        now_ns = self.get_clock().now().nanoseconds
        latency = done - received if self.lockstep else (now_ns - stamp) * 1e-9
        if self.lockstep:
            self.stats.tick(done)  # realtime: the timer ticks are the loop's iterations
        self.stats.record(time.perf_counter() - t0, latency)

    # --- supervision ----------------------------------------------------------------------
    def watchdog(self) -> None:
        now = time.monotonic()
        if (self.last_sensor_wall is not None and not self.stale
                and now - self.last_sensor_wall > self.stale_timeout):
            self.stale = True
            self.get_logger().error(
                f"sensor data stale: nothing on joint_states for {now - self.last_sensor_wall:.3f} s "
                f"(stale_timeout {self.stale_timeout} s): no commands until it returns")
        self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        if self.pub_diag.get_subscription_count() == 0:
            return  # nobody listens yet (a recorder still discovering us): nothing is published, or lost
        w = self.stats.window()
        level = DiagnosticStatus.ERROR if self.stale else DiagnosticStatus.OK
        st = DiagnosticStatus(level=level, name="controller_node: loop", hardware_id="rrr3_control",
                              message=("STALE sensor data" if self.stale else "running") + f", {self.ctrl.mode.value}")
        st.values = [KeyValue(key=k, value=f"{v:.9g}" if isinstance(v, float) else str(v)) for k, v in w.items()]
        st.values.append(KeyValue(key="rejected", value=str(self.rejected)))
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)
        self.published["/diagnostics"] += 1

    def on_shutdown(self) -> None:
        summary = {"node": "controller_node", "mode": self.ctrl.mode.value, "stale": self.stale,
                   "rejected": self.rejected, "loop": self.stats.total(), "published": self.published}
        self.get_logger().info(f"exit: {json.dumps(summary)}")
        if self.stats_file:
            Path(self.stats_file).write_text(json.dumps(summary, indent=2))


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(ControllerNode, args))


if __name__ == "__main__":
    main()
