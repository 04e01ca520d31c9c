"""plant_node: the emulated 3-RRR robot with its sensors, as a ROS 2 node: the hardware of the loop.

Publishes, every sample k with stamp s_k: `joint_states` (sensor_msgs/JointState: encoder angle,
velocity, effort = force/current sensor torque), `joint_accelerations` (trajectory_msgs/JointTrajectory,
one point whose `accelerations` are the accelerometer reading), and `/clock` in lockstep; to listeners
only: `platform_pose` (geometry_msgs/PoseStamped, true pose), `disturbance` (JointState effort = the true
injected torque), `joint_states_true` (JointState: true angle and velocity at s_k, effort = the torque
applied over [s_k, s_k + T), published once that period is integrated) and `mechanism_markers`
(visualization_msgs/MarkerArray, about 30 Hz of sim time). `/diagnostics` once a second and on every
state change. Subscribes to `joint_commands` (sensor_msgs/JointState effort, stamped with the sample it
answers).

The loop protocol (rrr3_ros.loop_protocol) decides what is accepted: lockstep integrates [s_k, s_k + T)
only with the command stamped s_k, resends an unanswered sample after `resend_period` and fails the run
(exit 4) when a sample stays unanswered for `peer_timeout`; realtime ticks on absolute deadlines, applies
the command answering s_k when it came in time and holds the previous one otherwise, and goes to
SAFE_STOP (zero torque, brakes on; time goes on) after `command_timeout` without a fresh command.
The run starts once `min_subscribers` joint_states readers and one joint_commands publisher matched and
no other publisher is on the loop's topics (another run on this domain fails the start). It ends after
the period of the sample at `duration` (exit 0), at the singularity margin (exit 3), or on failure (exit 4).
"""

from __future__ import annotations

import math
import os
import sys
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock as ClockMsg
from rrr3_model.kinematics import SingularityError, elbows, platform_joints
from rrr3_ros.graph import refresh_guard
from rrr3_ros.loop_protocol import (
    REALTIME_MAX_MISSED,
    REALTIME_MIN_FRESH,
    AnswerWatchdog,
    CommandTimeout,
    InputLedger,
    LockstepPlantGate,
    PublisherGuard,
    RealtimePlantGate,
    RunState,
    RunStateMachine,
    TickStats,
    Verdict,
)
from rrr3_ros.messages import (
    JointOrder,
    JointPointOut,
    JointStateOut,
    MarkersOut,
    PoseOut,
    WireReader,
)
from rrr3_ros.node_main import RunnableNode, run_node, when_spare
from rrr3_ros.params import declare_params
from rrr3_ros.qos import clock_qos, data_qos
from rrr3_ros.timebase import seconds_to_ns
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from rrr3_sim.plant import PlantSample
from rrr3_sim.plant_params import PlantParams, plant_setup

MARKER_PERIOD_S = 1.0 / 30.0  # mechanism markers at about 30 Hz of simulated time, for a viewer
WATCH_PERIOD_S = 0.01  # wall: start-up check, lockstep resend/peer watchdog
GRAPH_PERIOD_S = 0.1  # wall: who publishes on the loop's topics
COMMANDS = "/joint_commands"
# Realtime diagnostics turn WARN when the window falls below these (the loop does not hold its rate).
RT_MIN_RATE = 0.97
GRAPH_COST_S = 0.0003  # about what check_graph takes here
DIAGNOSTICS_COST_S = 0.0004  # about what publish_diagnostics takes here
SPARE_UNANSWERED = 0.5  # of a period: what is left before a tick when an unanswered sample gives way
SPARE_GUARD = 0.2  # of a period: work that may wait ends this long before a realtime tick


class PlantNode(RunnableNode):
    def __init__(self, **kwargs: object) -> None:
        super().__init__("plant_node", **kwargs)
        p = declare_params(self, PlantParams)
        self.setup = plant_setup(p)
        self.plant = self.setup.make_plant()
        self.plant.warm_up()  # compile (or load) the integrator now, not inside the first control period
        self.names = list(p.joint_names)
        self.order = JointOrder(self.names)
        self.lockstep = p.timing_mode == "lockstep"
        self.period = self.plant.config.control_period
        self.period_ns = seconds_to_ns(self.period)
        # The last sample of the run (None: until stopped).
        self.last_k = round(p.duration / self.period) if p.duration > 0 else None
        self.min_subscribers = p.min_subscribers
        self.start_delay = p.start_delay
        self.poll = p.realtime_poll
        self.stats_file = p.stats_file
        self.run = RunStateMachine()
        self.ledger = InputLedger()
        self.lock_gate = LockstepPlantGate()
        self.rt_gate = RealtimePlantGate()
        self.watchdog = AnswerWatchdog(p.resend_period, p.peer_timeout)
        self.timeout = CommandTimeout(p.command_timeout)
        self.ticks = TickStats(self.period)
        self.fresh = self.stale = 0
        self._window_fresh = self._window_stale = 0
        self.commands = 0
        q = data_qos()
        self.listened: dict[str, Any] = {}
        self.published: dict[str, int] = {}
        self.pub_js = self._publisher(JointState, "joint_states", q)
        self.pub_acc = self._publisher(JointTrajectory, "joint_accelerations", q)
        self.pub_pose = self._publisher(PoseStamped, "platform_pose", q)
        self.pub_dist = self._publisher(JointState, "disturbance", q)
        self.pub_true = self._publisher(JointState, "joint_states_true", q)
        self.pub_markers = self._publisher(MarkerArray, "mechanism_markers", q)
        self.pub_diag = self._publisher(DiagnosticArray, "/diagnostics", q)
        self.pub_clock = self._publisher(ClockMsg, "/clock", clock_qos()) if self.lockstep else None
        self.out_js = JointStateOut(self.names)
        self.out_acc = JointPointOut(self.names, ("accelerations",))
        self.out_pose = PoseOut()
        self.out_dist = JointStateOut(self.names, ("effort",))
        self.out_true = JointStateOut(self.names)
        self.out_markers = MarkersOut()
        self.clock_msg = ClockMsg()
        self.wire_js = self.wire_acc = self.wire_true = b""  # the current sample's and period's CDR bytes
        self.marker_every = max(1, round(MARKER_PERIOD_S / self.period))
        # The loop's inputs and outputs each have one publisher; more is another run or an intruder.
        guarded = [COMMANDS, "/joint_states", "/joint_accelerations"] + (["/clock"] if self.lockstep else [])
        self.input_guards = {t: PublisherGuard(t, self.ledger) for t in guarded}
        # As CDR bytes: commands in the layout the suite's controller sends are read without decoding.
        self.sub_cmd = self.create_subscription(JointState, "joint_commands", self.on_command,
                                                q if self.lockstep else data_qos(1), raw=True)
        self.reader_cmd = WireReader(JointStateOut(self.names, ("effort",)))
        self.k = 0  # index of the current sample (published, its period open)
        self.sample: PlantSample | None = None
        self.sample_due = self.truth_due = False  # analysis topics of the sample / of the closed period not sent yet
        self.held = np.zeros(3)  # realtime: the torque applied until a fresh command replaces it
        self.wired_since: float | None = None
        self.wiring: tuple[int, ...] = ()  # the graph as last seen while waiting to start
        self.start_ns = 0  # s_0
        self.start_wall = 0.0  # monotonic time of sample 0 (realtime deadlines)
        self.deadline: float | None = None
        self.prepared = False  # realtime: the current period closed early, sample k + 1 waits for its tick
        self.wall_start = self.wall_end = 0.0
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(WATCH_PERIOD_S, self.watch, clock=steady)
        # Work that may wait for the slack of a realtime period (node_main.when_spare).
        self.create_timer(GRAPH_PERIOD_S, lambda: when_spare(self.check_graph, GRAPH_COST_S), clock=steady)
        self.create_timer(1.0, lambda: when_spare(self.publish_diagnostics, DIAGNOSTICS_COST_S), clock=steady)
        priority = p.realtime_priority
        if priority and not self.lockstep:
            try:  # the main thread runs the ticks; the middleware's threads keep their scheduling
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            except OSError as exc:
                raise ValueError(f"parameter 'realtime_priority' = {priority}: SCHED_FIFO refused by the OS "
                                 f"({exc.strerror}; needs CAP_SYS_NICE): use 0") from None
        self.get_logger().info(
            f"plant {p.timing_mode}: period {self.period} s, physics {self.plant.config.physics_dt} s, "
            f"disturbance {self.setup.disturbance.describe()}, backend {self.plant.backend}")

    def _publisher(self, msg_type: type, topic: str, qos: QoSProfile) -> Any:
        key = topic.lstrip("/")
        self.published[key] = 0
        pub = self.create_publisher(msg_type, topic, qos)
        self.listened[key] = pub.get_subscription_count  # the middleware's matched count: no graph query
        return pub

    def _send(self, key: str, pub: Any, msg: Any) -> None:
        pub.publish(msg)
        self.published[key] += 1

    # --- who else is on the loop's topics ------------------------------------------------------
    def check_graph(self) -> None:
        """Publisher counts of the loop's topics (the names only when a count changed)."""
        for topic, guard in self.input_guards.items():
            count = self.sub_cmd.get_publisher_count() if topic == COMMANDS else self.count_publishers(topic)
            if refresh_guard(self, guard, count):
                self.publish_diagnostics()

    def foreign_topics(self) -> list[str]:
        return [g.describe() for g in self.input_guards.values() if g.foreign]

    # --- commands ---------------------------------------------------------------------------
    def refuse(self, reason: str, detail: str) -> None:
        n = self.ledger.refuse(COMMANDS, reason)
        self.get_logger().warning(f"refused joint_commands #{n} ({reason}): {detail}", throttle_duration_sec=1.0)

    def _parse_command(self, msg: JointState) -> tuple[tuple[float, ...]]:
        return (self.order.values(msg.effort, self.order.order(msg.name), "joint_commands.effort"),)

    def on_command(self, data: bytes) -> None:
        try:
            stamp, (effort,) = self.reader_cmd.read_or_decode(data, JointState, COMMANDS, self._parse_command)
        except ValueError as exc:
            self.refuse("malformed", str(exc))
            return
        guard = self.input_guards[COMMANDS]
        refresh_guard(self, guard, self.sub_cmd.get_publisher_count())  # a second commander: refused from its first
        if guard.foreign:
            self.refuse("foreign publisher", guard.describe())
            return
        verdict = (self.lock_gate if self.lockstep else self.rt_gate).offer(stamp, effort)
        self.ledger.note(COMMANDS, verdict)
        if verdict.foreign:
            self.get_logger().warning(f"refused joint_commands stamped {stamp} ns: {verdict.value}",
                                      throttle_duration_sec=1.0)
        if verdict is Verdict.ACCEPTED:
            self.commands += 1
            if self.lockstep and self.run.state is RunState.RUNNING:
                self.watchdog.answered()
                if self.close_period(np.array(effort)):
                    self.send_sample()
            elif not self.lockstep and self.deadline is not None and not self.prepared:
                self.close_early(time.monotonic())

    # --- start --------------------------------------------------------------------------------
    def watch(self) -> None:
        now = time.monotonic()
        if self.run.state is RunState.WAITING:
            self.try_start(now)
        elif self.lockstep and self.run.state is RunState.RUNNING:
            action = self.watchdog.poll(now)
            if action == "resend":
                self.publish_loop_topics()
            elif action == "fail":
                why = (f"no command answered sample {self.k} (t = {self.plant.time:.3f} s) for "
                       f"{self.watchdog.peer_timeout} s; {COMMANDS} publishers: "
                       f"{self.input_guards[COMMANDS].publishers or 'none'}")
                self.end(RunState.FAILED, why)

    def try_start(self, now: float) -> None:
        """Leave WAITING once the loop is wired (readers and a commander matched, then start_delay);
        refuse to start where another publisher already is on the loop's topics."""
        self.check_graph()
        graph = (self.pub_js.get_subscription_count(), *(g.count for g in self.input_guards.values()))
        if graph[0] < self.min_subscribers or not self.input_guards[COMMANDS].count or graph != self.wiring:
            self.wired_since, self.wiring = None, graph  # not wired, or the graph still changes: wait on
            return
        self.wired_since = self.wired_since or now
        if now - self.wired_since < self.start_delay:
            return
        foreign = self.foreign_topics()
        if foreign:
            self.end(RunState.FAILED, "another publisher is on this ROS domain's loop topics (another run?): "
                     + "; ".join(foreign))
            return
        self.run.to(RunState.RUNNING, "loop wired")
        # s_0 and the first deadline from one instant (the graph checks above took a while since `now`), so
        # that stamps and deadlines agree and the controller's stamp-based latency is the real one.
        now = time.monotonic()
        self.start_ns = 0 if self.lockstep else self.get_clock().now().nanoseconds
        self.wall_start = self.start_wall = now
        self.get_logger().info(f"loop wired: sample 0 at stamp {self.start_ns} ns")
        self.timeout.started(now)
        self.prepare_sample()
        self.send_sample()
        if not self.lockstep:
            self.deadline = self.start_wall + self.period

    # --- the periodic close of [s_k, s_k + T) ----------------------------------------------------
    def close_period(self, tau: np.ndarray) -> bool:
        """Integrate the current period with `tau` (or hold it braked in SAFE_STOP), keep its truth, then end
        the run or read the next sample (sent by send_sample). False when the run ended."""
        sample = self.sample
        assert sample is not None
        stamp = self.stamp(self.k)
        try:
            if self.run.state is RunState.SAFE_STOP:
                self.plant.hold()
            else:
                self.plant.step(tau)
        except SingularityError as exc:
            self.plant.safe_stop()
            self.end(RunState.SINGULAR, f"simulation stopped: {exc}")
            return False
        if self.listened["joint_states_true"]():
            self.wire_true = self.out_true.fill(stamp, sample.true_position, sample.true_velocity, self.plant.applied)
            self.truth_due = True
        if self.last_k is not None and self.k >= self.last_k:
            self.publish_analysis()
            self.end(RunState.DONE, f"duration reached: {self.k + 1} samples")
            return False
        self.k += 1
        self.prepare_sample()
        return True

    def next_deadline(self) -> float | None:
        return self.deadline

    def poll_window(self) -> float:
        return self.poll

    def spare_time(self, now: float) -> float:
        """Realtime: how long other work in this process (a recorder's drain) may take now. Nothing while the
        controller works on this period's sample (its answer comes first; an answer later than that is not
        waited for), else what is left before the tick less a guard. Lockstep: any (there is no deadline)."""
        if self.deadline is None:
            return math.inf
        left = self.deadline - now
        if left > SPARE_UNANSWERED * self.period and not self.prepared:
            return 0.0
        return max(0.0, left - SPARE_GUARD * self.period)

    def close_early(self, now: float) -> None:
        """Realtime: the command answering s_k came before the tick closing its period. The period is
        integrated now, in the slack after the answer, as the tick would have done it (the command applies
        over the whole period either way), so that the tick itself only publishes sample k + 1: the
        controller gets its sample a plant step sooner after the tick."""
        self.publish_analysis()  # the sample is answered: its analysis topics may go now
        self.take_fresh(self.rt_gate.take(self.stamp(self.k)), now)
        self.prepared = self.close_period(self.held)

    def take_fresh(self, effort: tuple[float, ...] | None, now: float) -> None:
        """Account the command of the period that closes: fresh (it is held from now on) or stale."""
        if effort is None:
            self.stale += 1
            self._window_stale += 1
            return
        self.fresh += 1
        self._window_fresh += 1
        self.held = np.array(effort)
        self.timeout.fresh(now)
        if self.run.state is RunState.SAFE_STOP:
            self.run.to(RunState.RUNNING, "fresh commands again")
            self.get_logger().info("fresh commands again: leaving SAFE_STOP")
            self.publish_diagnostics()

    def on_deadline(self, now: float) -> None:
        """Realtime tick: publish sample k + 1 if its period closed early (close_early), else close the
        period of sample k with the command held; periods whose deadline also passed (missed deadlines) are
        closed in turn with the command held."""
        assert self.deadline is not None
        late = now - self.deadline
        missed = int(late // self.period)
        self.ticks.tick(now, late, missed)
        closes = 1 + missed
        if self.prepared:
            self.prepared = False
            self.send_sample()
            closes -= 1
        for _ in range(closes):
            self.publish_analysis()  # of the sample whose period closes now, if no answer let it out yet
            self.take_fresh(self.rt_gate.take(self.stamp(self.k)), now)
            if self.run.state is RunState.RUNNING and self.timeout.expired(now):
                self.enter_safe_stop(now)
            if not self.close_period(self.held):
                return
            self.send_sample()
        self.deadline = self.start_wall + (self.k + 1) * self.period

    def enter_safe_stop(self, now: float) -> None:
        why = (f"no fresh command for {self.timeout.silent_for(now):.3f} s (command_timeout "
               f"{self.timeout.timeout} s): zero torque, brakes on")
        self.get_logger().error(f"SAFE_STOP: {why}")
        self.plant.safe_stop()
        self.held = np.zeros(3)
        self.run.to(RunState.SAFE_STOP, why)
        self.publish_diagnostics()

    def end(self, state: RunState, why: str) -> None:
        if state is RunState.DONE:  # one call site per severity: rclpy's logger refuses to mix them
            self.get_logger().info(f"{state}: {why}")
        else:
            self.get_logger().error(f"{state}: {why}")
        self.run.to(state, why)
        self.deadline = None
        self.wall_end = time.monotonic()
        self.publish_diagnostics()
        self.request_exit(self.run.exit_code or 0)

    # --- publishing -----------------------------------------------------------------------------
    def stamp(self, k: int) -> int:
        return self.start_ns + k * self.period_ns

    def prepare_sample(self) -> None:
        """Read the sensors for sample k and build its messages (sent by send_sample)."""
        s = self.plant.sample()
        self.sample = s
        ns = self.stamp(self.k)
        self.clock_msg.clock.sec, self.clock_msg.clock.nanosec = divmod(ns, 1_000_000_000)
        self.wire_js = self.out_js.fill(ns, s.position, s.velocity, s.effort)
        self.wire_acc = self.out_acc.fill(ns, s.acceleration)

    def send_sample(self) -> None:
        """Publish sample k. The analysis-only topics follow (publish_analysis): lockstep at once; realtime
        once the sample is answered (or at the next tick), so that nothing comes between the sample and its
        answer in a composed process."""
        (self.lock_gate if self.lockstep else self.rt_gate).published(self.stamp(self.k))
        self.publish_loop_topics()
        self.watchdog.sent(time.monotonic())
        self.sample_due = True
        if self.lockstep:
            self.publish_analysis()

    def publish_analysis(self) -> None:
        """To listeners only: the truth of the period closed last, then the pose, disturbance and markers of
        the current sample (each once)."""
        if self.truth_due:
            self.truth_due = False
            self._send("joint_states_true", self.pub_true, self.wire_true)
        if not self.sample_due:
            return
        self.sample_due = False
        s, ns = self.sample, self.stamp(self.k)
        assert s is not None
        if self.listened["platform_pose"]():
            self._send("platform_pose", self.pub_pose, self.out_pose.fill(ns, s.pose))
        if self.listened["disturbance"]():
            self._send("disturbance", self.pub_dist, self.out_dist.fill(ns, s.disturbance))
        if self.k % self.marker_every == 0 and self.listened["mechanism_markers"]():
            robot = self.plant.robot
            self._send("mechanism_markers", self.pub_markers, self.out_markers.fill(
                ns, robot.base_joints, elbows(robot, s.true_position), platform_joints(robot, s.pose)))

    def publish_loop_topics(self) -> None:
        """/clock (lockstep), joint_accelerations and joint_states of the current sample (again, on a resend).
        joint_states last: it completes the controller's sample, and the trajectory's work on it comes after."""
        if self.pub_clock is not None and self.listened["clock"]():  # sim-time followers: viewers, a recorder
            self._send("clock", self.pub_clock, self.clock_msg)
        self._send("joint_accelerations", self.pub_acc, self.wire_acc)
        self._send("joint_states", self.pub_js, self.wire_js)

    # --- diagnostics and summary ------------------------------------------------------------------
    def loop_values(self) -> dict[str, object]:
        """What means something in this timing mode (lockstep: progress and recovery; realtime: timing)."""
        refused = sum(self.ledger.refused.values())
        values: dict[str, object] = {"timing_mode": "lockstep" if self.lockstep else "realtime",
                                     "sim_time": round(self.plant.time, 9), "samples": self.k + 1 if self.sample else 0,
                                     "commands": self.commands, "refused_input": refused,
                                     "safe_stops": self.run.safe_stops}
        if self.lockstep:
            wall = (self.wall_end or time.monotonic()) - self.wall_start if self.wall_start else 0.0
            values |= {"resends": self.watchdog.resends, "ticks_per_s": round(self.k / wall, 1) if wall else 0.0,
                       "waiting_s": round(self.watchdog.waited(time.monotonic()), 3)}
        else:
            values |= {"fresh_commands": self.fresh, "stale_ticks": self.stale}
        return values

    def _realtime_window(self) -> tuple[dict[str, object], list[str]]:
        w = self.ticks.window()
        n = self._window_fresh + self._window_stale
        fresh = self._window_fresh / n if n else math.nan
        self._window_fresh = self._window_stale = 0
        warnings = []
        if n and fresh < REALTIME_MIN_FRESH:
            warnings.append(f"fresh commands on {100 * fresh:.1f}% of ticks")
        if w["ticks"] > 1 and w["rate_hz"] < RT_MIN_RATE / self.period:
            warnings.append(f"tick rate {w['rate_hz']:.0f} Hz of {1 / self.period:.0f}")
        if w["ticks"] and w["missed_deadlines"] > REALTIME_MAX_MISSED * w["ticks"]:
            warnings.append(f"{w['missed_deadlines']} missed deadlines in {w['ticks']} ticks")
        return {"window_fresh_ratio": round(fresh, 4), **{f"window_{k}": v for k, v in w.items()}}, warnings

    def publish_diagnostics(self) -> None:
        if not self.listened["diagnostics"]():
            return  # nobody listens yet (a recorder still discovering us): nothing is published, or lost
        values = self.loop_values()
        warnings = self.foreign_topics()
        if not self.lockstep and self.run.state in (RunState.RUNNING, RunState.SAFE_STOP):
            window, late = self._realtime_window()
            values |= window
            warnings += late
        level = {RunState.SINGULAR: DiagnosticStatus.ERROR, RunState.FAILED: DiagnosticStatus.ERROR,
                 RunState.SAFE_STOP: DiagnosticStatus.WARN}.get(self.run.state, DiagnosticStatus.OK)
        if warnings and level == DiagnosticStatus.OK:
            level = DiagnosticStatus.WARN
        text = ": ".join(x for x in (str(self.run.state), self.run.message) if x)
        st = DiagnosticStatus(level=level, name="plant_node: plant", hardware_id="rrr3_sim",
                              message="; ".join([text, *warnings]))
        st.values = [KeyValue(key=k, value=f"{v:.9g}" if isinstance(v, float) else str(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._send("diagnostics", self.pub_diag, msg)

    def on_shutdown(self) -> None:
        self.plant.safe_stop()
        summary = {"node": "plant_node", "state": str(self.run.state), "message": self.run.message,
                   "exit_code": self.run.exit_code, **self.loop_values(), "ledger": self.ledger.summary(),
                   "published": {("/" + k): v for k, v in self.published.items()}}
        if not self.lockstep:
            summary["realtime"] = self.ticks.total()
        self.report_exit(summary, self.stats_file)


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(PlantNode, args))


if __name__ == "__main__":
    main()
