"""The loop protocol without ROS: run states, stamp gates, watchdogs, the controller's matcher, and a
simulated lossy lockstep loop that must end bit-identical to a lossless one without deadlocking."""

from __future__ import annotations

import random

import pytest
from rrr3_ros.loop_protocol import (
    EXIT_FAILED,
    EXIT_SINGULAR,
    AnswerWatchdog,
    CommandTimeout,
    InputLedger,
    LockstepPlantGate,
    PublisherGuard,
    RealtimePlantGate,
    RunState,
    RunStateMachine,
    SampleGrid,
    SampleMatcher,
    SetpointSchedule,
    TickStats,
    TransitionError,
    Verdict,
    same_values,
)

T = 1_000_000  # 1 ms in ns


def test_run_state_transitions_and_exit_codes():
    m = RunStateMachine()
    assert m.state is RunState.WAITING and not m.ended and m.exit_code is None
    with pytest.raises(TransitionError, match="WAITING cannot go to SAFE_STOP"):
        m.to(RunState.SAFE_STOP)
    m.to(RunState.RUNNING)
    m.to(RunState.SAFE_STOP, "no command")
    m.to(RunState.RUNNING)
    m.to(RunState.SAFE_STOP, "again")
    assert m.safe_stops == 2 and m.message == "again"
    m.to(RunState.FAILED, "peer gone")
    assert m.ended and m.exit_code == EXIT_FAILED
    with pytest.raises(TransitionError):
        m.to(RunState.RUNNING)
    s = RunStateMachine()
    s.to(RunState.RUNNING)
    s.to(RunState.SINGULAR, "margin")
    assert s.exit_code == EXIT_SINGULAR


def test_lockstep_gate_answers_only_the_waiting_sample():
    g = LockstepPlantGate()
    assert g.offer(0, (1.0,)) is Verdict.IMPLAUSIBLE  # nothing published yet
    g.published(0)
    assert g.offer(T, (1.0,)) is Verdict.IMPLAUSIBLE  # a stamp one period ahead: forged
    assert g.offer(0, (1.0,)) is Verdict.ACCEPTED
    assert g.offer(0, (1.0,)) is Verdict.DUPLICATE  # the answer to a resend
    assert g.offer(0, (2.0,)) is Verdict.CONFLICT  # a second commander
    for k in range(1, 20):
        g.published(k * T)
        assert g.offer(k * T, (float(k),)) is Verdict.ACCEPTED
    assert g.offer(2 * T, (9.0,)) is Verdict.STALE  # older than the answers kept


def test_realtime_gate_fresh_late_and_unknown():
    g = RealtimePlantGate()
    g.published(100 * T)
    assert g.offer(100 * T + 5, (1.0,)) is Verdict.IMPLAUSIBLE  # not a sample stamp
    assert g.offer(2000 * T, (1.0,)) is Verdict.IMPLAUSIBLE  # a stamp far ahead (+1.9 s)
    assert g.offer(100 * T, (1.0,)) is Verdict.ACCEPTED
    assert g.offer(100 * T, (2.0,)) is Verdict.CONFLICT
    g.published(101 * T)
    assert g.take(100 * T) == (1.0,)  # fresh at the tick closing period 100
    g.published(102 * T)
    assert g.take(101 * T) is None  # nothing came for sample 101: the plant holds the last command
    assert g.offer(101 * T, (3.0,)) is Verdict.STALE  # late: its period is already integrated
    assert g.offer(102 * T, (4.0,)) is Verdict.ACCEPTED
    assert g.take(102 * T) == (4.0,)


def test_answer_watchdog_resends_then_fails():
    w = AnswerWatchdog(resend_period=0.1, peer_timeout=1.0)
    assert w.poll(0.0) is None
    w.sent(0.0)
    assert w.poll(0.05) is None
    assert w.poll(0.1) == "resend"
    assert w.poll(0.15) is None
    assert w.poll(0.21) == "resend"
    assert w.poll(1.01) == "fail" and w.waited(1.01) == pytest.approx(1.01)
    w.answered()
    assert w.poll(5.0) is None and w.resends == 2


def test_command_timeout():
    c = CommandTimeout(0.1)
    assert not c.expired(100.0)  # not started
    c.started(0.0)
    assert not c.expired(0.1) and c.expired(0.1001)
    c.fresh(0.2)
    assert not c.expired(0.25) and c.silent_for(0.25) == pytest.approx(0.05)


def test_publisher_guard_counts_foreign_publishers():
    ledger = InputLedger()
    g = PublisherGuard("/joint_commands", ledger)
    assert not g.update(["/controller_node"]) and not g.foreign and ledger.clean
    assert g.update(["/controller_node", "/intruder"]) and g.foreign
    assert "2 publishers (/controller_node, /intruder)" in g.describe()
    assert g.update(["/controller_node"]) and not g.foreign
    assert not ledger.clean  # the episode stays on record
    assert ledger.summary()["foreign_publishers"] == {"/joint_commands": ["/controller_node", "/intruder"]}
    twins = InputLedger()  # a second node of the same name: both on record
    PublisherGuard("/joint_commands", twins).update(["/controller_node", "/controller_node"], 2)
    assert twins.summary()["foreign_publishers"] == {"/joint_commands": ["/controller_node", "/controller_node"]}


def test_ledger_counts_foreign_verdicts_apart_from_repeats():
    ledger = InputLedger()
    ledger.note("/joint_states", Verdict.DUPLICATE)
    ledger.note("/joint_states", Verdict.RESEND)
    assert ledger.clean
    ledger.note("/joint_states", Verdict.CONFLICT)
    ledger.note("/joint_setpoint", Verdict.IMPLAUSIBLE)
    assert not ledger.clean
    assert ledger.summary()["refused"] == {"/joint_states: conflict": 1, "/joint_setpoint: implausible": 1}


def matcher(lockstep: bool = True) -> SampleMatcher[tuple[float, ...]]:
    return SampleMatcher(T, lockstep, same_values)


def test_lockstep_matcher_answers_in_order_with_the_setpoint_of_its_stamp():
    m = matcher()
    assert m.add_setpoint(0, (0.0,)) is Verdict.ACCEPTED
    assert m.add_setpoint(T, (0.1,)) is Verdict.ACCEPTED
    assert m.add_state(0, (1.0,)) is Verdict.ACCEPTED
    assert m.ready() is None  # no acceleration yet
    assert m.add_acceleration(0, (2.0,)) is Verdict.ACCEPTED
    assert m.ready() == 0
    assert m.take(0) == ((1.0,), (2.0,), (0.0,))
    assert m.ready() is None
    # A resend of sample 0: the controller answers it again; a different one is a conflict.
    assert m.add_state(0, (1.0,)) is Verdict.RESEND
    assert m.add_acceleration(0, (2.0,)) is Verdict.DUPLICATE
    assert m.add_state(0, (1.5,)) is Verdict.CONFLICT
    # Sample 2 cannot come before the answer to 1: forged.
    assert m.add_state(2 * T, (1.0,)) is Verdict.IMPLAUSIBLE
    assert m.add_state(T + 7, (1.0,)) is Verdict.IMPLAUSIBLE  # off the grid
    assert m.add_state(T, (3.0,)) is Verdict.ACCEPTED
    assert m.add_state(T, (3.5,)) is Verdict.CONFLICT  # a second plant: the first sample is kept
    assert m.add_acceleration(T, (4.0,)) is Verdict.ACCEPTED
    assert m.take(m.ready()) == ((3.0,), (4.0,), (0.1,))
    assert m.add_state(0, (1.0,)) is Verdict.STALE  # a late copy of an answered sample


def test_lockstep_matcher_waits_for_its_own_setpoint_and_refuses_far_ones():
    m = matcher()
    m.add_state(0, (1.0,))
    m.add_acceleration(0, (2.0,))
    assert m.ready() is None  # the setpoint for 0 is not there
    assert m.add_setpoint(1000 * T, (9.0,)) is Verdict.IMPLAUSIBLE  # 1 s ahead of the newest sample
    assert m.add_setpoint(0, (0.0,)) is Verdict.ACCEPTED
    assert m.add_setpoint(0, (0.5,)) is Verdict.CONFLICT
    assert m.ready() == 0


def test_realtime_matcher_answers_the_newest_sample_with_the_setpoint_in_force():
    m = matcher(lockstep=False)
    now = 5_000 * T
    assert m.add_setpoint(now, (0.0,), now) is Verdict.ACCEPTED
    assert m.add_setpoint(now + 1000 * 10**9, (9.0,), now) is Verdict.IMPLAUSIBLE  # +1000 s
    assert m.add_state(now + 1000 * 10**9, (9.0,), now) is Verdict.IMPLAUSIBLE  # cannot freeze the loop
    for k in (1, 2):
        m.add_state(now + k * T, (float(k),), now + k * T)
        m.add_acceleration(now + k * T, (float(k),), now + k * T)
    assert m.ready() == now + 2 * T  # sample 1 is skipped: it is older than the newest complete one
    state, _acc, sp = m.take(now + 2 * T)
    assert state == (2.0,) and sp == (0.0,)  # no setpoint stamped for 2: the one in force
    assert m.held_setpoints == 1  # counted: the trajectory was behind
    assert m.add_state(now + T, (1.0,), now + 3 * T) is Verdict.STALE
    m.add_setpoint(now + 3 * T, (3.0,), now + 3 * T)
    m.add_state(now + 3 * T, (3.0,), now + 3 * T)
    m.add_acceleration(now + 3 * T, (3.0,), now + 3 * T)
    assert m.take(m.ready())[2] == (3.0,) and m.held_setpoints == 1  # its own setpoint: not held


def test_setpoint_schedule_streams_one_ahead_and_repeats_on_resend():
    s = SetpointSchedule(T, lockstep=True)
    assert s.on_sample(0) == [0, T]
    assert s.on_sample(T) == [2 * T]
    assert s.on_sample(T) == [T, 2 * T]  # a resend of sample 1: its setpoint may have been lost
    assert s.on_sample(0) == []  # an old duplicate
    assert s.path_time(3 * T) == pytest.approx(0.003)
    r = SetpointSchedule(T, lockstep=False)
    assert r.on_sample(10**12) == [10**12, 10**12 + T]
    assert r.path_time(10**12 + 5 * T) == pytest.approx(0.005)


def test_setpoint_schedule_runs_ahead():
    """Three periods ahead: each setpoint once, before its sample; a resend repeats the sample's and those
    ahead of it; a sample skipped in realtime leaves no hole."""
    s = SetpointSchedule(T, lockstep=True, ahead=3)
    assert s.on_sample(0) == [0, T, 2 * T, 3 * T]
    assert s.on_sample(T) == [4 * T]
    assert s.on_sample(T) == [T, 2 * T, 3 * T, 4 * T]
    assert s.on_sample(2 * T) == [5 * T]
    r = SetpointSchedule(T, lockstep=False, ahead=3)
    r.on_sample(0)
    assert r.on_sample(T) == [4 * T]
    assert r.on_sample(6 * T) == [6 * T, 7 * T, 8 * T, 9 * T]  # 4T and 5T went out already; 6T onwards are new
    with pytest.raises(ValueError, match="ahead"):
        SetpointSchedule(T, lockstep=True, ahead=0)


def test_setpoint_schedule_refuses_samples_the_plant_cannot_have_sent():
    """A forged joint_states far ahead would otherwise run the path to its end (and stop the setpoints)."""
    s = SetpointSchedule(T, lockstep=True, ahead=3)
    assert s.verdict(0) is None
    assert s.verdict(2 * T) is Verdict.IMPLAUSIBLE  # before any setpoint: only sample 0 or T
    s.on_sample(0)  # setpoints 0..3T out: the plant can reach sample 4T at most
    assert s.verdict(T) is None and s.verdict(0) is None  # the next one; a resend
    assert s.verdict(4 * T) is None  # samples 1..3 refused meanwhile (a foreign publisher was there)
    for forged in (5 * T, 10**12, T + 1, -T):  # ahead, 1000 s ahead, off the grid, negative
        assert s.verdict(forged) is Verdict.IMPLAUSIBLE, forged
    s.on_sample(T)
    assert s.verdict(0) is Verdict.STALE  # an old duplicate: benign, not scheduled
    r = SetpointSchedule(T, lockstep=False, ahead=3)
    now = 5 * 10**18
    assert r.verdict(now, now) is None and r.verdict(now + 4 * T, now) is None
    assert r.verdict(now + 1000 * 10**9, now) is Verdict.IMPLAUSIBLE  # 1000 s in the future
    r.on_sample(now)
    assert r.verdict(now - T, now) is Verdict.STALE and r.verdict(-1, now) is Verdict.IMPLAUSIBLE


def test_tick_stats_summary():
    st = TickStats(0.001)
    t = 0.0
    for _ in range(100):
        st.tick(t)
        t += 0.001
    st.tick(t + 0.0025, late=0.0025, skipped=2)
    total = st.total()
    assert total["ticks"] == 101 and total["missed_deadlines"] == 2
    assert total["period_max_s"] == pytest.approx(0.0035)
    assert total["late_max_s"] == pytest.approx(0.0025)
    assert st.window()["ticks"] == 101 and st.window()["ticks"] == 0


def test_grid():
    g = SampleGrid(T, start_ns=7)
    assert g.stamp(3) == 7 + 3 * T and g.on_grid(7 + 3 * T) and not g.on_grid(8)


def _simulated_lockstep_run(drop: float, duplicate: float, seed: int, n: int = 300) -> tuple[list[float], int]:
    """A toy plant x' = x + u, controller u = sp - x, trajectory sp_k = sin(k): all messages pass through
    a channel that loses `drop` and duplicates `duplicate` of them; wall time advances 1 ms per step and the
    plant's watchdog resends. Returns the states and the number of steps taken (deadlock = too many)."""
    import math

    rng = random.Random(seed)
    plant_gate, watchdog = LockstepPlantGate(), AnswerWatchdog(resend_period=0.005, peer_timeout=10.0)
    ctrl, sched = matcher(), SetpointSchedule(T, lockstep=True)
    answers: dict[int, float] = {}
    x, k, now, steps = 0.0, 0, 0.0, 0
    states = [x]
    inbox: list[tuple[str, int, float]] = []

    def send(kind: str, stamp: int, value: float) -> None:
        if rng.random() >= drop:
            inbox.append((kind, stamp, value))
            if rng.random() < duplicate:
                inbox.append((kind, stamp, value))

    def publish_sample() -> None:
        plant_gate.published(k * T)
        for kind in ("state", "acc", "clock"):
            send(kind, k * T, x)

    publish_sample()
    watchdog.sent(now)
    while k < n:
        steps += 1
        assert steps < 100 * n, "deadlock"
        now += 0.001
        rng.shuffle(inbox)
        batch, inbox[:] = list(inbox), []
        for kind, stamp, value in batch:
            if kind == "clock":
                for s in sched.on_sample(stamp):
                    send("setpoint", s, math.sin(s / T))
            elif kind == "command":
                if plant_gate.offer(stamp, (value,)) is Verdict.ACCEPTED:
                    x += value
                    k += 1
                    states.append(x)
                    watchdog.answered()
                    publish_sample()
                    watchdog.sent(now)
            else:
                add = {"state": ctrl.add_state, "acc": ctrl.add_acceleration, "setpoint": ctrl.add_setpoint}[kind]
                verdict = add(stamp, (value,))
                assert not verdict.foreign, (kind, stamp, verdict)
                if verdict is Verdict.RESEND:
                    send("command", stamp, answers[stamp])
                stamp_ready = ctrl.ready()
                if stamp_ready is not None:
                    (xs,), _acc, (sp,) = ctrl.take(stamp_ready)
                    answers[stamp_ready] = sp - xs
                    send("command", stamp_ready, answers[stamp_ready])
        if watchdog.poll(now) == "resend":
            publish_sample()
    return states, steps


@pytest.mark.parametrize("seed", range(5))
def test_lossy_lockstep_loop_recovers_bit_identically(seed: int):
    """Lost and duplicated messages only slow a lockstep run: the states are bit-identical, no deadlock."""
    clean, clean_steps = _simulated_lockstep_run(0.0, 0.0, seed)
    lossy, lossy_steps = _simulated_lockstep_run(0.2, 0.2, seed)
    assert lossy == clean
    assert lossy_steps > clean_steps  # the losses really happened and were recovered by resends
    assert max(abs(v) for v in clean) > 0.5  # the toy loop really moved


def test_a_foreign_publisher_is_named_once_discovery_names_it():
    """The matched count comes first, the node's name later: the guard asks for the names again (at most every
    0.1 s) until the graph gives them, and the record keeps the names, not the placeholder."""
    ledger = InputLedger()
    g = PublisherGuard("/joint_commands", ledger)
    unknown = "_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_"
    assert g.update(["/controller_node"], 1) is False and not g.names_pending(10.0)
    assert g.update(["/controller_node", unknown], 2) is True
    g.names_read_at = 10.0
    assert not g.names_pending(10.05) and g.names_pending(10.2)
    g.update(["/controller_node", "/intruder"], 2)
    assert not g.names_pending(20.0)
    assert ledger.summary()["foreign_publishers"] == {"/joint_commands": ["/controller_node", "/intruder"]}
    twins = InputLedger()  # a second node of the same name: both on record
    PublisherGuard("/joint_commands", twins).update(["/controller_node", "/controller_node"], 2)
    assert twins.summary()["foreign_publishers"] == {"/joint_commands": ["/controller_node", "/controller_node"]}
