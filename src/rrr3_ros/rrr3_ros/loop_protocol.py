"""The loop protocol between plant, controller and trajectory: run states, stamp matching, watchdogs
and the ledger of refused input (no rclpy import; the nodes call these classes from their callbacks).

Samples lie on a grid of stamps s_k = s_0 + k T (lockstep: s_0 = 0, sim time; realtime: s_0 = the
system time at the first sample). Every message of sample k carries s_k: the plant's joint state and
acceleration, the trajectory's setpoint for it, the controller's command that answers it.

Lockstep (deterministic): the plant publishes sample k and integrates [s_k, s_k + T) only with the
command stamped s_k. Wall time never enters the physics: it only decides when an unanswered sample is
resent (a lost message is recovered: the controller answers a resend of the sample it last answered
with the same command) and when the run gives up (a peer silent for `peer_timeout` fails the run
loudly, exit 4). A slow, loaded or briefly stopped peer only slows the run.

Realtime (the plant is the hardware clock): ticks keep absolute deadlines; the tick that closes period
[s_k, s_k + T) applies the command stamped s_k if it arrived in time (fresh), else the command held
from before (stale); no fresh command for `command_timeout` is a SAFE_STOP (drives off, brakes on).

Input from outside the loop is refused and counted: a second publisher on a loop input topic (its
input is refused while it is there), stamps outside the plausible window, and two different messages
for one stamp (the first is kept). A run with any of these, or a safe stop, is not 'completed'.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from enum import Enum, StrEnum
from typing import Generic, TypeVar

EXIT_DONE = 0
EXIT_SINGULAR = 3  # the motion reached the singularity margin
EXIT_FAILED = 4  # the loop could not go on (a peer silent past peer_timeout, a foreign graph)

T = TypeVar("T")
# Realtime holds its rate when at least this share of ticks gets a fresh command (and at most this share of
# answers is computed with a held setpoint) and at most REALTIME_MAX_MISSED of the deadlines are missed: the
# nodes warn, and the runner's 'completed' requires it.
REALTIME_MIN_FRESH = 0.99
REALTIME_MAX_MISSED = 0.01
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # what the graph gives for a publisher whose node is not discovered yet


class RunState(StrEnum):
    """The plant's run state; see TRANSITIONS for the allowed moves."""

    WAITING = "WAITING"  # the loop is not wired yet: nothing published
    RUNNING = "RUNNING"
    SAFE_STOP = "SAFE_STOP"  # realtime: no fresh command for command_timeout; drives off, brakes on
    DONE = "DONE"  # the run's duration was reached
    SINGULAR = "SINGULAR"  # the motion reached the singularity margin
    FAILED = "FAILED"  # the loop could not go on (see the message)


TRANSITIONS: dict[RunState, frozenset[RunState]] = {
    RunState.WAITING: frozenset({RunState.RUNNING, RunState.FAILED}),
    RunState.RUNNING: frozenset({RunState.SAFE_STOP, RunState.DONE, RunState.SINGULAR, RunState.FAILED}),
    RunState.SAFE_STOP: frozenset({RunState.RUNNING, RunState.DONE, RunState.FAILED}),
    RunState.DONE: frozenset(),
    RunState.SINGULAR: frozenset(),
    RunState.FAILED: frozenset(),
}
EXIT_CODES = {RunState.DONE: EXIT_DONE, RunState.SINGULAR: EXIT_SINGULAR, RunState.FAILED: EXIT_FAILED}


class TransitionError(RuntimeError):
    """A run state change that TRANSITIONS does not allow (a bug in the caller, not bad input)."""


class RunStateMachine:
    """The plant's run state, its last reason, and how many safe-stop episodes the run had."""

    def __init__(self) -> None:
        self.state = RunState.WAITING
        self.message = ""
        self.safe_stops = 0

    def to(self, new: RunState, message: str = "") -> None:
        if new not in TRANSITIONS[self.state]:
            raise TransitionError(f"run state {self.state} cannot go to {new}")
        if new is RunState.SAFE_STOP:
            self.safe_stops += 1
        self.state, self.message = new, message

    @property
    def ended(self) -> bool:
        return not TRANSITIONS[self.state]

    @property
    def exit_code(self) -> int | None:
        return EXIT_CODES.get(self.state)


class Verdict(Enum):
    """What became of one incoming message."""

    ACCEPTED = "accepted"
    RESEND = "resend"  # a resent sample the controller already answered: send the same answer again
    DUPLICATE = "duplicate"  # the same message again (loss recovery): ignored
    STALE = "stale"  # older than what the loop has moved past (a late duplicate): ignored
    CONFLICT = "conflict"  # a different message for a stamp already held: refused, the first is kept
    IMPLAUSIBLE = "implausible"  # a stamp outside the window the loop can produce: refused

    @property
    def foreign(self) -> bool:
        """Evidence of input from outside the loop (the run cannot be 'completed')."""
        return self in (Verdict.CONFLICT, Verdict.IMPLAUSIBLE)


@dataclass
class InputLedger:
    """Per topic: messages refused (by reason), benign repeats, and foreign publishers seen."""

    refused: Counter[str] = field(default_factory=Counter)  # "topic: reason" -> count
    repeats: Counter[str] = field(default_factory=Counter)  # "topic: duplicate|stale|resend" -> count
    # topic -> publishers seen, by node name, each as often as it was there at once (two nodes may share a name)
    foreign_publishers: dict[str, Counter[str]] = field(default_factory=dict)

    def refuse(self, topic: str, reason: str) -> int:
        key = f"{topic}: {reason}"
        self.refused[key] += 1
        return self.refused[key]

    def note(self, topic: str, verdict: Verdict) -> None:
        """Count a verdict: foreign ones as refused, benign repeats apart."""
        if verdict.foreign:
            self.refuse(topic, verdict.value)
        elif verdict is not Verdict.ACCEPTED:
            self.repeats[f"{topic}: {verdict.value}"] += 1

    def foreign(self, topic: str, publishers: Iterable[str], count: int = 0) -> None:
        """Publishers seen on `topic` while it had `count` of them; a placeholder for a node not yet discovered
        is dropped once that many are named."""
        seen = self.foreign_publishers.setdefault(topic, Counter())
        for name, n in Counter(publishers).items():
            seen[name] = max(seen[name], n)
        if sum(n for name, n in seen.items() if UNKNOWN_NODE not in name) >= max(count, 2):
            for name in [name for name in seen if UNKNOWN_NODE in name]:
                del seen[name]

    @property
    def clean(self) -> bool:
        """No input from outside the loop reached or was refused by this node."""
        return not self.refused and not self.foreign_publishers

    def summary(self) -> dict[str, object]:
        return {"refused": dict(self.refused), "repeats": dict(self.repeats),
                "foreign_publishers": {t: sorted(p.elements()) for t, p in self.foreign_publishers.items()}}


class PublisherGuard:
    """One loop topic has exactly one publisher (the peer, or the node itself for its outputs); while more
    are there, input on it is refused.

    The node feeds it the number of publishers its subscription has matched (the middleware keeps that
    count; DDS delivers no sample from a writer it has not matched, so a check per message leaves no
    window) and, now and then, their node names from the graph (for the record and the diagnostics).
    """

    def __init__(self, topic: str, ledger: InputLedger) -> None:
        self.topic = topic
        self.ledger = ledger
        self.publishers: list[str] = []
        self.count = 0
        self.names_read_at = -math.inf  # monotonic time the names were last read from the graph

    @property
    def foreign(self) -> bool:
        return self.count > 1

    @property
    def unnamed(self) -> bool:
        """Foreign, with a publisher the graph could not name yet (discovery still under way)."""
        return self.foreign and (len(self.publishers) < self.count or any(UNKNOWN_NODE in n for n in self.publishers))

    def names_pending(self, now: float, every: float = 0.1) -> bool:
        """Whether to read the names again now: unnamed, and not read for `every` s."""
        return self.unnamed and now - self.names_read_at >= every

    def update(self, publishers: Sequence[str], count: int | None = None) -> bool:
        """Record the current publishers (names, and the matched count if known, which may run ahead of
        the names while discovery completes); True when the foreign state changed."""
        was = self.foreign
        self.publishers = sorted(publishers)
        self.count = max(len(self.publishers), count or 0)
        if self.foreign:
            self.ledger.foreign(self.topic, self.publishers, self.count)
        return was != self.foreign

    def describe(self) -> str:
        return f"{self.topic} has {self.count} publishers ({', '.join(self.publishers)}): input refused"


@dataclass(frozen=True)
class SampleGrid:
    """s_k = start + k * period (integer nanoseconds)."""

    period_ns: int
    start_ns: int = 0

    def stamp(self, k: int) -> int:
        return self.start_ns + k * self.period_ns

    def on_grid(self, stamp: int) -> bool:
        return stamp >= self.start_ns and (stamp - self.start_ns) % self.period_ns == 0


class StampedBuffer(Generic[T]):
    """Messages by stamp, bounded; the first message for a stamp wins, a different second one is a conflict."""

    def __init__(self, keep: int, same: Callable[[T, T], bool]) -> None:
        self.keep = keep
        self.same = same
        self.items: dict[int, T] = {}

    def put(self, stamp: int, value: T) -> Verdict:
        held = self.items.get(stamp)
        if held is not None:
            return Verdict.DUPLICATE if self.same(held, value) else Verdict.CONFLICT
        self.items[stamp] = value
        if len(self.items) > self.keep:
            del self.items[min(self.items)]
        return Verdict.ACCEPTED

    def get(self, stamp: int) -> T | None:
        return self.items.get(stamp)

    def in_force(self, stamp: int) -> T | None:
        """The value for `stamp`, else the newest one before it (None if there is none)."""
        held = self.items.get(stamp)
        if held is not None:
            return held
        earlier = [s for s in self.items if s < stamp]
        return self.items[max(earlier)] if earlier else None

    def drop_before(self, stamp: int) -> None:
        for s in [s for s in self.items if s < stamp]:
            del self.items[s]


def same_values(a: Sequence[float], b: Sequence[float]) -> bool:
    return len(a) == len(b) and all(x == y for x, y in zip(a, b, strict=True))


class LockstepPlantGate:
    """Plant side of lockstep: the command that answers the sample waiting for its answer."""

    def __init__(self) -> None:
        self.waiting: int | None = None  # stamp of the published, unanswered sample
        self.answered: dict[int, tuple[float, ...]] = {}  # the last few answers, to tell repeats from conflicts

    def published(self, stamp: int) -> None:
        self.waiting = stamp

    def offer(self, stamp: int, effort: tuple[float, ...]) -> Verdict:
        if self.waiting is not None and stamp == self.waiting:
            self.answered[stamp] = effort
            if len(self.answered) > 8:
                del self.answered[min(self.answered)]
            self.waiting = None
            return Verdict.ACCEPTED
        held = self.answered.get(stamp)
        if held is not None:
            return Verdict.DUPLICATE if held == effort else Verdict.CONFLICT
        newest = max(self.answered, default=-1)
        if stamp < newest:
            return Verdict.STALE
        return Verdict.IMPLAUSIBLE  # a stamp the plant has not published (yet): it cannot be an answer


class RealtimePlantGate:
    """Plant side of realtime: commands by the sample they answer; the tick closing a period takes its own.

    A command that arrives after the tick closing its sample's period is late: it is dropped (the plant
    held the previous command over that period) and counted as stale.
    """

    def __init__(self, keep: int = 16) -> None:
        self.keep = keep
        self.published_stamps: list[int] = []
        self.pending: dict[int, tuple[float, ...]] = {}
        self.taken: dict[int, tuple[float, ...]] = {}
        self.closed_through: int | None = None  # the newest sample whose period is integrated

    def published(self, stamp: int) -> None:
        self.published_stamps.append(stamp)
        if len(self.published_stamps) > self.keep:
            del self.published_stamps[0]

    def offer(self, stamp: int, effort: tuple[float, ...]) -> Verdict:
        for held in (self.pending.get(stamp), self.taken.get(stamp)):
            if held is not None:
                return Verdict.DUPLICATE if held == effort else Verdict.CONFLICT
        if self.closed_through is not None and stamp <= self.closed_through:
            return Verdict.STALE if self._published_once(stamp) else Verdict.IMPLAUSIBLE
        if stamp not in self.published_stamps:
            return Verdict.IMPLAUSIBLE  # the plant never published this sample: no controller answers it
        self.pending[stamp] = effort
        return Verdict.ACCEPTED

    def _published_once(self, stamp: int) -> bool:
        """Whether `stamp` is a recent sample stamp, or older than the window kept."""
        return not self.published_stamps or stamp < self.published_stamps[0] or stamp in self.published_stamps

    def take(self, stamp: int) -> tuple[float, ...] | None:
        """The command answering sample `stamp`, at the tick closing its period (None: not in time)."""
        effort = self.pending.pop(stamp, None)
        for s in [s for s in self.pending if s < stamp]:
            del self.pending[s]
        self.closed_through = stamp
        if effort is not None:
            self.taken[stamp] = effort
            if len(self.taken) > self.keep:
                del self.taken[min(self.taken)]
        return effort


class AnswerWatchdog:
    """Lockstep, wall time: when to resend the unanswered sample, and when to give up on the peer.

    Neither changes the physics: a resend repeats the same sample; giving up fails the run loudly.
    """

    def __init__(self, resend_period: float, peer_timeout: float) -> None:
        self.resend_period = resend_period
        self.peer_timeout = peer_timeout
        self.since: float | None = None  # when the waiting sample was first sent
        self.last_sent = 0.0
        self.resends = 0

    def sent(self, now: float) -> None:
        """A new sample went out."""
        self.since = self.last_sent = now

    def answered(self) -> None:
        self.since = None

    def poll(self, now: float) -> str | None:
        """'fail' past peer_timeout, 'resend' every resend_period, else None."""
        if self.since is None:
            return None
        if now - self.since > self.peer_timeout:
            return "fail"
        if now - self.last_sent >= self.resend_period:
            self.last_sent = now
            self.resends += 1
            return "resend"
        return None

    def waited(self, now: float) -> float:
        return 0.0 if self.since is None else now - self.since


class CommandTimeout:
    """Realtime, wall time: SAFE_STOP once no fresh command came for `timeout`; a fresh one resumes."""

    def __init__(self, timeout: float) -> None:
        self.timeout = timeout
        self.last_fresh: float | None = None

    def started(self, now: float) -> None:
        self.last_fresh = now

    def fresh(self, now: float) -> None:
        self.last_fresh = now

    def expired(self, now: float) -> bool:
        return self.last_fresh is not None and now - self.last_fresh > self.timeout

    def silent_for(self, now: float) -> float:
        return 0.0 if self.last_fresh is None else now - self.last_fresh


@dataclass(frozen=True)
class SensorSample(Generic[T]):
    """What the controller needs of one sample: the joint state and the acceleration (opaque values)."""

    state: T
    acceleration: T


class SampleMatcher(Generic[T]):
    """Controller side: a sample is answered once its joint state, acceleration and setpoint are there.

    Lockstep: samples are answered strictly in order, k after k-1, each with the setpoint of its own stamp;
    a resend of the sample last answered asks for the same answer again. Realtime: the newest complete
    sample is answered with the setpoint in force (its own stamp, else the newest before it, counted in
    `held_setpoints`); older unanswered ones are skipped. Stamps outside the window the loop can produce are refused:
    samples not after the last answer (lockstep: not the next one), setpoints more than `lead` periods
    ahead of the newest sample, and (realtime) anything later than `now + lead` periods.
    """

    def __init__(self, period_ns: int, lockstep: bool, same: Callable[[T, T], bool], keep: int = 64,
                 lead: int = 4) -> None:
        self.period_ns = period_ns
        self.lockstep = lockstep
        self.lead_ns = lead * period_ns
        self.states: StampedBuffer[T] = StampedBuffer(keep, same)
        self.accelerations: StampedBuffer[T] = StampedBuffer(keep, same)
        self.setpoints: StampedBuffer[T] = StampedBuffer(keep, same)
        self.last_answered: int | None = None
        self.newest_sample: int | None = None
        self.held_setpoints = 0  # realtime answers computed with an earlier sample's setpoint (trajectory behind)
        self._answered_inputs: tuple[T | None, T | None] = (None, None)

    def _sample_verdict(self, stamp: int, now_ns: int | None) -> Verdict | None:
        """A verdict for a sample stamp outside the acceptable window, else None."""
        last = self.last_answered
        if last is not None and stamp < last:
            return Verdict.STALE
        if self.lockstep:
            if last is not None and stamp > last + self.period_ns:
                return Verdict.IMPLAUSIBLE  # the plant publishes sample k+1 only after the answer to k
            if stamp % self.period_ns:
                return Verdict.IMPLAUSIBLE
        elif now_ns is not None and stamp > now_ns + self.lead_ns:
            return Verdict.IMPLAUSIBLE
        return None

    def _add_sample_part(self, buffer: StampedBuffer[T], index: int, stamp: int, value: T,
                         now_ns: int | None) -> Verdict:
        early = self._sample_verdict(stamp, now_ns)
        if early is not None:
            return early
        if stamp == self.last_answered:
            held = self._answered_inputs[index]
            if held is not None and not buffer.same(held, value):
                return Verdict.CONFLICT
            return Verdict.RESEND if index == 0 else Verdict.DUPLICATE
        verdict = buffer.put(stamp, value)
        if verdict is Verdict.ACCEPTED and (self.newest_sample is None or stamp > self.newest_sample):
            self.newest_sample = stamp
        return verdict

    def add_state(self, stamp: int, value: T, now_ns: int | None = None) -> Verdict:
        return self._add_sample_part(self.states, 0, stamp, value, now_ns)

    def add_acceleration(self, stamp: int, value: T, now_ns: int | None = None) -> Verdict:
        return self._add_sample_part(self.accelerations, 1, stamp, value, now_ns)

    def add_setpoint(self, stamp: int, value: T, now_ns: int | None = None) -> Verdict:
        last = self.last_answered
        if last is not None and stamp < last:
            return Verdict.STALE
        horizon = now_ns if not self.lockstep and now_ns is not None else self.newest_sample
        if horizon is not None and stamp > max(horizon, last or 0) + self.lead_ns:
            return Verdict.IMPLAUSIBLE
        if self.lockstep and stamp % self.period_ns:
            return Verdict.IMPLAUSIBLE
        return self.setpoints.put(stamp, value)

    def ready(self) -> int | None:
        """The stamp of the sample to answer now, or None."""
        complete = [s for s in self.states.items if s in self.accelerations.items]
        if not complete:
            return None
        stamp = min(complete) if self.lockstep else max(complete)
        if self.lockstep:
            if self.setpoints.get(stamp) is None:
                return None
        elif self.setpoints.in_force(stamp) is None:
            return None
        return stamp

    def take(self, stamp: int) -> tuple[T, T, T]:
        """(state, acceleration, setpoint) of sample `stamp` (from `ready`), which is now answered."""
        state = self.states.items.pop(stamp)
        acc = self.accelerations.items.pop(stamp)
        setpoint = self.setpoints.get(stamp)
        if setpoint is None and not self.lockstep:
            setpoint = self.setpoints.in_force(stamp)
            self.held_setpoints += 1
        assert setpoint is not None  # ready() checked it
        self.last_answered = stamp
        self._answered_inputs = (state, acc)
        for buf in (self.states, self.accelerations):
            buf.drop_before(stamp)
        # Keep the setpoint in force (realtime) and every later one.
        newest_used = max((s for s in self.setpoints.items if s <= stamp), default=stamp)
        self.setpoints.drop_before(newest_used)
        return state, acc, setpoint


class SetpointSchedule:
    """Trajectory side: which setpoints to publish for each sample it sees.

    For sample k it publishes the setpoints up to k + `ahead` not sent yet, so that they are on the wire
    before their samples (the controller then never waits for the trajectory), and the setpoint for k itself
    when that was not sent yet (the first sample) or when sample k came again (a resend: its setpoint, or
    those ahead of it, may have been the lost message). `ahead` stays within the controller's window
    (SampleMatcher's `lead`). Path time: lockstep t = s_k (sim time from 0, as offline); realtime
    t = s_k - s_0 of the first sample seen. Samples outside the window the plant can produce are refused
    (`verdict`): one forged sample far ahead would otherwise move the path to its end.
    """

    def __init__(self, period_ns: int, lockstep: bool, ahead: int = 1, lead: int = 4) -> None:
        if ahead < 1:
            raise ValueError(f"ahead must be >= 1 period, got {ahead}")
        self.period_ns = period_ns
        self.lockstep = lockstep
        self.ahead = ahead
        self.start_ns: int | None = None
        self.sent_through: int | None = None  # the newest setpoint stamp published
        self.last_sample: int | None = None
        self.lead_ns = lead * period_ns

    def verdict(self, stamp: int, now_ns: int | None = None) -> Verdict | None:
        """Why a sample stamp is not one to schedule from (None: it is). Lockstep: on the grid, not before
        the newest sample, at most one period after the newest setpoint sent (the controller answers sample k
        only with k's setpoint, and the plant sends k + 1 only once k is answered; samples refused meanwhile,
        from a foreign publisher's presence, leave gaps); realtime: not before the newest, not later than
        `now_ns` + `lead` periods. Negative: never."""
        if stamp < 0:
            return Verdict.IMPLAUSIBLE
        last = self.last_sample
        if last is not None and stamp < last:
            return Verdict.STALE
        if self.lockstep:
            newest = self.sent_through if self.sent_through is not None else 0
            if stamp % self.period_ns or stamp > newest + self.period_ns:
                return Verdict.IMPLAUSIBLE
        elif now_ns is not None and stamp > now_ns + self.lead_ns:
            return Verdict.IMPLAUSIBLE
        return None

    def on_sample(self, stamp: int) -> list[int]:
        """The setpoint stamps to publish now, in order; [] for a sample older than the newest seen."""
        if self.last_sample is not None and stamp < self.last_sample:
            return []
        if self.start_ns is None:
            self.start_ns = 0 if self.lockstep else stamp
        wanted = [stamp + i * self.period_ns for i in range(self.ahead + 1)]
        resend = stamp == self.last_sample
        out = [s for s in wanted if resend or self.sent_through is None or s > self.sent_through]
        self.last_sample = stamp
        self.sent_through = max(wanted[-1], self.sent_through or wanted[-1])
        return out

    def path_time(self, stamp: int) -> float:
        return (stamp - (self.start_ns or 0)) * 1e-9


@dataclass
class TickStats:
    """Wall-clock timing of a periodic loop: period error against the nominal period, lateness against
    absolute deadlines, misses, achieved rate. `window()` summarises since the last call."""

    period: float
    ticks: int = 0
    missed: int = 0  # deadlines passed by more than a whole period: samples skipped
    periods: list[float] = field(default_factory=list)
    lateness: list[float] = field(default_factory=list)
    _last: float | None = None
    _mark: int = 0
    _missed_mark: int = 0
    _start: float | None = None

    def tick(self, now: float, late: float = 0.0, skipped: int = 0) -> None:
        if self._last is not None:
            self.periods.append(now - self._last)
        else:
            self._start = now
        self._last = now
        self.lateness.append(late)
        self.ticks += 1
        self.missed += skipped

    @staticmethod
    def _pct(values: Sequence[float], q: float) -> float:
        if not values:
            return math.nan
        ordered = sorted(values)
        return ordered[min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1)))]

    def _summary(self, periods: Sequence[float], lateness: Sequence[float], missed: int, wall: float) -> dict:
        err = [abs(p - self.period) for p in periods]
        n = len(lateness)
        return {"ticks": n, "rate_hz": (len(periods) / wall) if wall > 0 else math.nan,
                "period_p50_s": self._pct(periods, 50), "period_p99_s": self._pct(periods, 99),
                "period_max_s": max(periods, default=math.nan), "period_error_p99_s": self._pct(err, 99),
                "late_p99_s": self._pct(lateness, 99), "late_max_s": max(lateness, default=math.nan),
                "missed_deadlines": missed}

    def window(self) -> dict:
        m = self._mark
        periods = self.periods[max(m - 1, 0):]
        out = self._summary(periods, self.lateness[m:], self.missed - self._missed_mark, sum(periods))
        self._mark, self._missed_mark = len(self.lateness), self.missed
        return out

    def total(self) -> dict:
        return self._summary(self.periods, self.lateness, self.missed, sum(self.periods))
