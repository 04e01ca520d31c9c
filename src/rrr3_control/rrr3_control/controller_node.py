"""controller_node: PID or PID+AFC from sensed signals only, answering every sample, as a ROS 2 node.

Subscribes to `joint_states` (angle, velocity, effort = sensed actuator torque), `joint_accelerations`
(accelerometer) and `joint_setpoint` (trajectory_msgs/JointTrajectory, one point); publishes
`joint_commands` (sensor_msgs/JointState effort, stamped with the sample it answers), `afc_estimate`
(JointState effort = Q*, to listeners only) and `/diagnostics` at 10 Hz.

Both timing modes answer each sample as soon as its joint state, acceleration and setpoint are there, like
a controller synchronised to its fieldbus (rrr3_ros.loop_protocol.SampleMatcher): lockstep answers the
samples in order with the setpoint of their own stamp and answers a resent sample again with the same
command; realtime answers the newest complete sample with the setpoint in force. Input that the loop
cannot have produced (a second publisher on an input topic, a stamp outside the plausible window, two
different messages for one stamp) is refused and counted. In realtime, sensor data older than
`stale_timeout` are reported (the node answers samples, so it has nothing to send without them), and so
is every answer computed with an earlier sample's setpoint (`held_setpoints`: the trajectory fell behind).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rrr3_ros.graph import refresh_guard
from rrr3_ros.loop_protocol import REALTIME_MAX_MISSED, InputLedger, PublisherGuard, SampleMatcher, Verdict
from rrr3_ros.messages import JointOrder, JointPointOut, JointStateOut, Values, WireReader
from rrr3_ros.node_main import RunnableNode, run_node, when_spare
from rrr3_ros.params import declare_params, on_param_change
from rrr3_ros.qos import data_qos
from rrr3_ros.timebase import seconds_to_ns
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from rrr3_control.controller import JointController, JointMeasurement, JointSetpoint, Mode
from rrr3_control.controller_params import ControllerParams, config_from_params
from rrr3_control.loop_stats import LoopStats

INPUTS = ("/joint_states", "/joint_accelerations", "/joint_setpoint")
SETPOINT_FIELDS = ("positions", "velocities", "accelerations")
KEEP_ANSWERS = 8  # answers kept for resends of recent samples
DIAGNOSTICS_COST_S = 0.0004  # about what publish_diagnostics takes here


class ControllerNode(RunnableNode):
    def __init__(self, **kwargs: object) -> None:
        super().__init__("controller_node", **kwargs)
        p = declare_params(self, ControllerParams)
        self.params: dict[str, Any] = dict(p)  # the values in force, run-time changes applied
        self.param_changes: list[dict[str, Any]] = []  # what was changed while running (the run is not the file's)
        self.ctrl = JointController(config_from_params(p))
        on_param_change(self, ControllerParams, self.apply_params)
        self.names = list(p.joint_names)
        self.order = JointOrder(self.names)
        self.lockstep = p.timing_mode == "lockstep"
        self.period = p.control_period
        self.stale_timeout = p.stale_timeout
        self.stats_file = p.stats_file
        self.min_subscribers = p.min_subscribers
        self.ledger = InputLedger()
        self.matcher: SampleMatcher[Values] = SampleMatcher(seconds_to_ns(self.period), self.lockstep, _same)
        self.input_guards = {t: PublisherGuard(t, self.ledger) for t in INPUTS}
        # realtime: only the newest matters (a backlog would add latency; a setpoint lost this way is one sent
        # ahead, the one in force is used and counted); lockstep: every one.
        q = data_qos()
        qs = q if self.lockstep else data_qos(1)
        # Publisher counts come from the middleware per message, not from match events: with match-event
        # callbacks on its subscriptions this EventsExecutor crashed (SIGSEGV) when a publisher came and went.
        # Inputs arrive as CDR bytes: those in the layout the suite's peers send are read without decoding.
        self.subs = {topic: self.create_subscription(msg_type, topic[1:], handler, qs, raw=True)
                     for msg_type, topic, handler in ((JointState, "/joint_states", self.on_joint_state),
                                                      (JointTrajectory, "/joint_accelerations", self.on_acceleration),
                                                      (JointTrajectory, "/joint_setpoint", self.on_setpoint))}
        self.readers = {"/joint_states": WireReader(JointStateOut(self.names)),
                        "/joint_accelerations": WireReader(JointPointOut(self.names, ("accelerations",))),
                        "/joint_setpoint": WireReader(JointPointOut(self.names, SETPOINT_FIELDS))}
        self.pub_cmd = self.create_publisher(JointState, "joint_commands", q)
        self.pub_afc = self.create_publisher(JointState, "afc_estimate", q)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", q)
        self.out_cmd = JointStateOut(self.names, ("effort",))
        self.out_afc = JointStateOut(self.names, ("effort",))
        self.published = {"/joint_commands": 0, "/afc_estimate": 0, "/diagnostics": 0}
        self.answers: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # stamp -> (tau_cmd, Q*)
        self.resent = 0
        self.last_sensor_wall: float | None = None
        self.stale = False
        self.stats = LoopStats(self.period)
        # Realtime stamps are the plant's wall clock: compared with this one whatever use_sim_time says (the
        # node is driven by stamps; sim time would refuse every sample as from the future).
        self.wall = Clock(clock_type=ClockType.SYSTEM_TIME)
        self.create_timer(0.1, self.watchdog, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"controller {self.ctrl.mode.value}, {p.timing_mode}, "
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
        self.param_changes.append({k: v if isinstance(v, (bool, int, float, str)) else list(v)
                                   for k, v in changed.items()})
        self.get_logger().info(f"parameters changed: {changed}")

    # --- inputs ---------------------------------------------------------------------------
    def _input(self, topic: str, data: bytes, msg_type: type, parse: Callable[[Any], Values],
               add: Callable[[int, Values, int | None], Verdict]) -> None:
        """The one boundary of every input: read or decode and check, refuse what the loop cannot have sent."""
        try:
            stamp, values = self.readers[topic].read_or_decode(data, msg_type, topic, parse)
        except ValueError as exc:
            self._refuse(topic, "malformed", str(exc))
            return
        guard = self.input_guards[topic]
        refresh_guard(self, guard, self.subs[topic].get_publisher_count())  # a second publisher: refused at once
        if guard.foreign:
            self._refuse(topic, "foreign publisher", guard.describe())
            return
        verdict = add(stamp, values, None if self.lockstep else self.wall.now().nanoseconds)
        self.ledger.note(topic, verdict)
        if verdict.foreign:
            self.get_logger().warning(f"refused {topic} stamped {stamp} ns: {verdict.value}", throttle_duration_sec=1.0)
        elif verdict is Verdict.RESEND:
            self.answer_again(stamp)
        elif verdict in (Verdict.ACCEPTED, Verdict.DUPLICATE):
            self.answer_ready()  # a repeat too: the sample may have come before joint_commands had its readers

    def _refuse(self, topic: str, reason: str, detail: str) -> None:
        n = self.ledger.refuse(topic, reason)
        self.get_logger().warning(f"refused {topic} #{n} ({reason}): {detail}", throttle_duration_sec=1.0)

    def on_joint_state(self, data: bytes) -> None:
        self.last_sensor_wall = time.monotonic()
        if self.stale:
            self.stale = False
            self.get_logger().info("sensor data fresh again")
        self._input("/joint_states", data, JointState, self._parse_state, self.matcher.add_state)

    def on_acceleration(self, data: bytes) -> None:
        self._input("/joint_accelerations", data, JointTrajectory, self._parse_acceleration,
                    self.matcher.add_acceleration)

    def on_setpoint(self, data: bytes) -> None:
        self._input("/joint_setpoint", data, JointTrajectory, self._parse_setpoint, self.matcher.add_setpoint)

    def _parse_state(self, msg: JointState) -> Values:
        o, order = self.order, self.order.order(msg.name)
        return (o.values(msg.position, order, "joint_states.position"),
                o.values(msg.velocity, order, "joint_states.velocity"),
                o.values(msg.effort, order, "joint_states.effort"))

    def _parse_acceleration(self, msg: JointTrajectory) -> Values:
        pt = _only_point(msg, "joint_accelerations")
        return (self.order.values(pt.accelerations, self.order.order(msg.joint_names), "joint_accelerations"),)

    def _parse_setpoint(self, msg: JointTrajectory) -> Values:
        pt = _only_point(msg, "joint_setpoint")
        o, order = self.order, self.order.order(msg.joint_names)
        return tuple(o.values(getattr(pt, f), order, f"joint_setpoint.{f}") for f in SETPOINT_FIELDS)

    # --- control --------------------------------------------------------------------------
    def answer_ready(self) -> None:
        """Answer the sample the matcher has complete, once joint_commands has its readers."""
        if self.pub_cmd.get_subscription_count() < self.min_subscribers:
            return  # not wired yet: the plant resends its first sample until it is answered
        stamp = self.matcher.ready()
        if stamp is None:
            return
        t0 = time.perf_counter()
        (q, qd, tau), (qdd,), (q_des, qd_des, qdd_des) = self.matcher.take(stamp)
        out = self.ctrl.step(JointSetpoint(np.array(q_des), np.array(qd_des), np.array(qdd_des)),
                             JointMeasurement(np.array(q), np.array(qd), np.array(tau), np.array(qdd)))
        self.answers[stamp] = (out.tau_cmd, out.q_star)
        if len(self.answers) > KEEP_ANSWERS:
            del self.answers[min(self.answers)]
        self.publish_answer(stamp)
        self.stats.tick(time.monotonic())
        latency = 0.0 if self.lockstep else (self.wall.now().nanoseconds - stamp) * 1e-9
        self.stats.record(time.perf_counter() - t0, latency)

    def answer_again(self, stamp: int) -> None:
        """A resent sample (its answer was lost): the same command again, computed once."""
        if stamp in self.answers:
            self.resent += 1
            self.publish_answer(stamp)

    def publish_answer(self, stamp: int) -> None:
        tau_cmd, q_star = self.answers[stamp]
        self.pub_cmd.publish(self.out_cmd.fill(stamp, tau_cmd))
        self.published["/joint_commands"] += 1
        if self.pub_afc.get_subscription_count():  # analysis only: sent when someone listens
            self.pub_afc.publish(self.out_afc.fill(stamp, q_star))
            self.published["/afc_estimate"] += 1

    # --- supervision ----------------------------------------------------------------------
    def watchdog(self) -> None:
        now = time.monotonic()
        if (not self.lockstep and self.last_sensor_wall is not None and not self.stale
                and now - self.last_sensor_wall > self.stale_timeout):
            self.stale = True
            self.get_logger().error(f"sensor data stale: nothing on joint_states for "
                                    f"{now - self.last_sensor_wall:.3f} s (stale_timeout {self.stale_timeout} s)")
        when_spare(self.publish_diagnostics, DIAGNOSTICS_COST_S)  # composed with a realtime plant: in its slack

    def loop_values(self, window: bool) -> dict[str, object]:
        """What means something in this timing mode: lockstep answers and compute time; realtime also the
        answer rate, the sensor-to-command latency and missed periods."""
        w = self.stats.window() if window else self.stats.total()
        values: dict[str, object] = {"timing_mode": "lockstep" if self.lockstep else "realtime",
                                     "answers": w["ticks"], "compute_mean_s": w["compute_mean_s"],
                                     "compute_max_s": w["compute_max_s"], "resent_answers": self.resent,
                                     "refused_input": sum(self.ledger.refused.values())}
        if not self.lockstep:
            values["held_setpoints"] = self.matcher.held_setpoints
            values |= {k: w[k] for k in ("period_p50_s", "period_p99_s", "period_max_s", "missed_deadlines",
                                         "latency_p50_s", "latency_p99_s", "latency_max_s")}
        return values

    def late(self, window: dict[str, Any]) -> list[str]:
        """Realtime: what in this window says the loop does not hold its rate (nothing in lockstep)."""
        if self.lockstep or not window["answers"]:
            return []
        out = []
        if window["missed_deadlines"] > REALTIME_MAX_MISSED * window["answers"]:
            out.append(f"{window['missed_deadlines']} missed deadlines in {window['answers']} answers")
        if window["latency_p99_s"] > self.period:
            out.append(f"latency p99 {1e3 * window['latency_p99_s']:.2f} ms over the period")
        return out

    def loop_totals(self) -> dict[str, object]:
        """The run's loop statistics: in lockstep the answers and compute time only (periods, misses and
        latency are wall-clock figures that mean nothing there)."""
        total = self.stats.total()
        if self.lockstep:
            return {k: v for k, v in total.items() if k == "ticks" or k.startswith("compute")}
        return total

    def publish_diagnostics(self) -> None:
        if not self.pub_diag.get_subscription_count():
            return  # nobody listens yet (a recorder still discovering us): nothing is published, or lost
        values = self.loop_values(window=True)
        warnings = [g.describe() for g in self.input_guards.values() if g.foreign] + self.late(values)
        level = DiagnosticStatus.ERROR if self.stale else (DiagnosticStatus.WARN if warnings else DiagnosticStatus.OK)
        text = "; ".join([("STALE sensor data" if self.stale else "running") + f", {self.ctrl.mode.value}", *warnings])
        st = DiagnosticStatus(level=level, name="controller_node: loop", hardware_id="rrr3_control", message=text)
        st.values = [KeyValue(key=k, value=f"{v:.9g}" if isinstance(v, float) else str(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)
        self.published["/diagnostics"] += 1

    def on_shutdown(self) -> None:
        summary = {"node": "controller_node", "mode": self.ctrl.mode.value, "stale": self.stale,
                   "loop": self.loop_totals(), **self.loop_values(window=False), "ledger": self.ledger.summary(),
                   "published": self.published, "parameter_changes": self.param_changes}
        self.report_exit(summary, self.stats_file)


def _only_point(msg: JointTrajectory, what: str) -> Any:
    """The one point of a streamed sample (accelerometer reading or setpoint)."""
    if len(msg.points) != 1:
        raise ValueError(f"{what} must carry one point, got {len(msg.points)}")
    return msg.points[0]


def _same(a: Values, b: Values) -> bool:
    return a == b


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(ControllerNode, args))


if __name__ == "__main__":
    main()
