"""Turn an MCAP recording of a run into `RunData` (the arrays the offline runner logs), and compare runs.

Only what the loop could have accepted is read. The window and the rows:

* The sample grid is s_k = s_0 + k*T. T is the recording's `rrr3.control_period` (else the most common step
  between the plant's stamps); s_0 is 0 in lockstep (`rrr3.mode`), else the stamp of the first plant
  sample received. `RunData.t` is s_k - s_0.
* The analysed window is k = 0 .. `rrr3.n_samples` - 1 when the recording has that metadata (the runner
  writes the path's samples there), else every sample recorded. `rrr3 analyse` and `rrr3 paper` both read
  it through `load_run`, so they give the same numbers for the same file.
* Rows are the plant's samples (`/joint_states`) in that window. Each row gets the command answering it
  (equal stamp; NaN if none came), the setpoint with its stamp or else the newest earlier one (the one in
  force), and the true state and applied torque (`/joint_states_true`), poses, disturbance, accelerometer
  reading and AFC estimate of the same stamp (NaN where missing).

Every message is checked before it is used: joint names (reordered to the run's order, `rrr3.joint_names`
or the first valid `/joint_states`), sizes, finiteness, one trajectory point, a stamp on the grid. Resent
samples (same stamp, same values) collapse into one; of conflicting commands (same stamp, other values)
the one the plant applied is kept (`/joint_states_true` effort; NaN when none is), of other conflicting
messages the first received. Everything set aside is counted per topic in `RunData.audit` (reasons in
`run_data.REJECTED` and `NOTED`), with what the recorder itself could not record; the report states it.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter, defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rrr3_bag.mcap_bag import MissingTopicError, open_recording
from rrr3_bag.session import read_loss

from rrr3_bringup.run_data import RunData

JOINT_STATES = "/joint_states"
TRUE_STATES = "/joint_states_true"
SETPOINT = "/joint_setpoint"
RUN_TOPICS = (JOINT_STATES, TRUE_STATES, "/joint_accelerations", SETPOINT, "/desired_pose", "/platform_pose",
              "/joint_commands", "/disturbance", "/afc_estimate")
OPTIONAL_TOPICS = (TRUE_STATES,)  # analysis only: recordings made before the plant published it still load
DEFAULT_PERIOD_NS = 1_000_000
GRID_TOLERANCE_NS = 1_000  # stamps are integer ns; s_0 + k*T may be rounded to the ns on the way


class RecordingContentError(ValueError):
    """The recording's metadata or messages cannot define a run (e.g. a malformed rrr3.* entry)."""


def _ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


# --- one message -> its values, or the reason it is refused --------------------------------------------------


class JointOrder:
    """Maps a message's joint names onto the run's order (cached per name tuple); None if not a permutation."""

    def __init__(self, names: Sequence[str]) -> None:
        self.names = tuple(names)
        self.identity = tuple(range(len(self.names)))
        self._cache: dict[tuple[str, ...], tuple[int, ...] | None] = {}

    def index(self, names: Sequence[str]) -> tuple[int, ...] | None:
        key = tuple(names)
        if key not in self._cache:
            ok = len(key) == len(self.names) and set(key) == set(self.names)
            self._cache[key] = tuple(key.index(n) for n in self.names) if ok else None
        return self._cache[key]


@dataclass(frozen=True)
class TopicSpec:
    """What a topic's message holds: ``joints`` (JointState fields), ``point`` (fields of a one-point
    JointTrajectory) or ``pose`` (PoseStamped -> x, y, rotation about z)."""

    kind: str
    fields: tuple[str, ...] = ()

    def shape(self, n_joints: int) -> tuple[int, int]:
        return (1, 3) if self.kind == "pose" else (len(self.fields), n_joints)

    def extract(self, msg: Any, order: JointOrder) -> tuple[tuple[int, ...], list[Any]] | str:
        """(joint permutation, values per field) or the refusal reason; checks names, sizes, points."""
        if self.kind == "pose":
            p, o = msg.pose.position, msg.pose.orientation
            return order.identity, [(p.x, p.y, 2.0 * math.atan2(o.z, o.w))]
        index = order.index(msg.name if self.kind == "joints" else msg.joint_names)
        if index is None:
            return "wrong_names"
        if self.kind == "point":
            if len(msg.points) != 1:
                return "no_point"
            msg = msg.points[0]
        values = [getattr(msg, f) for f in self.fields]
        if any(len(v) != len(index) for v in values):
            return "wrong_size"
        return index, values


SPECS = {
    JOINT_STATES: TopicSpec("joints", ("position", "velocity", "effort")),
    TRUE_STATES: TopicSpec("joints", ("position", "velocity", "effort")),
    "/joint_commands": TopicSpec("joints", ("effort",)),
    "/disturbance": TopicSpec("joints", ("effort",)),
    "/afc_estimate": TopicSpec("joints", ("effort",)),
    "/joint_accelerations": TopicSpec("point", ("accelerations",)),
    SETPOINT: TopicSpec("point", ("positions", "velocities")),
    "/desired_pose": TopicSpec("pose"),
    "/platform_pose": TopicSpec("pose"),
}


# --- the sample grid ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Grid:
    """s_k = s0 + k * period_ns for k in [0, n); n None: as many as recorded."""

    s0: int
    period_ns: int
    n: int | None

    def sample(self, stamp: int) -> int | str:
        """k of ``stamp``, or why it is not a sample of the window."""
        k = round((stamp - self.s0) / self.period_ns)
        if abs(stamp - self.s0 - k * self.period_ns) > GRID_TOLERANCE_NS:
            return "off_grid"
        if k < 0:
            return "before_start"
        if self.n is not None and k >= self.n:
            return "outside_window"
        return k


def _meta_number(custom: Mapping[str, str], key: str, kind: type) -> Any:
    if key not in custom:
        return None
    try:
        value = kind(custom[key])
    except ValueError:
        raise RecordingContentError(f"custom_data {key}={custom[key]!r} is not a {kind.__name__}") from None
    if not value > 0 or (kind is float and not math.isfinite(value)):
        raise RecordingContentError(f"custom_data {key}={custom[key]!r} must be > 0")
    return value


def _grid(custom: Mapping[str, str], stamps: Sequence[int]) -> Grid:
    """The grid from the metadata, else from the plant's stamps in reception order."""
    period_s = _meta_number(custom, "rrr3.control_period", float)
    if period_s is not None:
        period_ns = round(period_s * 1e9)
    else:  # the most common step between consecutive distinct stamps: a few forged ones do not move it
        distinct = sorted(set(stamps))
        steps = Counter(b - a for a, b in itertools.pairwise(distinct))
        period_ns = steps.most_common(1)[0][0] if steps else DEFAULT_PERIOD_NS
    s0 = 0 if custom.get("rrr3.mode") == "lockstep" or not stamps else stamps[0]
    return Grid(s0, period_ns, _meta_number(custom, "rrr3.n_samples", int))


# --- a topic's accepted samples -----------------------------------------------------------------------------


@dataclass
class Series:
    """One topic's accepted values: sample indices ``ks`` (sorted, distinct) and ``vals`` (len(ks), fields,
    joints), and the count of every message set aside, by reason."""

    ks: np.ndarray
    vals: np.ndarray
    audit: Counter[str]
    # Samples whose messages conflicted: every distinct value received for it, the kept one first.
    conflicts: dict[int, list[np.ndarray]] = field(default_factory=dict)

    def column(self, rows: np.ndarray) -> tuple[np.ndarray, int]:
        """Values at the rows' sample indices (NaN where none), and how many rows had none."""
        out = np.full((len(rows), *self.vals.shape[1:]), np.nan)
        pos = np.minimum(np.searchsorted(self.ks, rows), max(len(self.ks) - 1, 0))
        hit = self.ks[pos] == rows if len(self.ks) else np.zeros(len(rows), bool)
        out[hit] = self.vals[pos[hit]]
        return out, int(np.count_nonzero(~hit))

    def in_force(self, rows: np.ndarray) -> tuple[np.ndarray, int, int, int]:
        """Per row the value stamped for it, else the newest earlier one (the setpoint in force): (values, rows
        held from an earlier sample, rows with none yet, values used)."""
        out = np.full((len(rows), *self.vals.shape[1:]), np.nan)
        pos = np.searchsorted(self.ks, rows, side="right") - 1
        have = pos >= 0
        out[have] = self.vals[pos[have]]
        held = int(np.count_nonzero(self.ks[pos[have]] != rows[have]))
        return out, held, int(np.count_nonzero(~have)), len(np.unique(pos[have]))


def _series(messages: Sequence[Any], spec: TopicSpec, order: JointOrder, grid: Grid) -> Series:
    """Check every message of a topic (names, sizes, points, grid, finiteness), reorder joints to the run's
    order, and collapse messages of one sample: identical ones are resends, others conflict (first kept)."""
    audit: Counter[str] = Counter()
    ks: list[int] = []
    perms: list[tuple[int, ...]] = []
    values: list[list[Any]] = []
    for msg in messages:
        got = spec.extract(msg, order)
        if isinstance(got, str):
            audit[got] += 1
            continue
        k = grid.sample(_ns(msg))
        if isinstance(k, str):
            audit[k] += 1
            continue
        ks.append(k)
        perms.append(got[0])
        values.append(got[1])
    shape = spec.shape(len(order.names))
    if not ks:
        return Series(np.zeros(0, np.int64), np.zeros((0, *shape)), audit)
    vals = np.array(values, dtype=float).reshape(len(ks), *shape)
    for perm in set(perms) - {order.identity}:  # messages listing the joints in another order
        rows = [i for i, p in enumerate(perms) if p == perm]
        vals[rows] = vals[rows][:, :, list(perm)]
    finite = np.isfinite(vals).all(axis=(1, 2))
    audit["non_finite"] += int(np.count_nonzero(~finite))
    k_arr, vals = np.asarray(ks, dtype=np.int64)[finite], vals[finite]
    unique, first = np.unique(k_arr, return_index=True)  # first = the earliest received of each sample
    later = np.setdiff1d(np.arange(len(k_arr)), first)
    conflicts: dict[int, list[np.ndarray]] = {}
    if len(later):
        kept = vals[first[np.searchsorted(unique, k_arr[later])]]
        same = np.all(vals[later] == kept, axis=(1, 2))
        audit["resent"] += int(np.count_nonzero(same))
        audit["conflicting"] += int(np.count_nonzero(~same))
        for i, keep in zip(later[~same], kept[~same], strict=True):
            seen = conflicts.setdefault(int(k_arr[i]), [keep])
            if not any(np.array_equal(vals[i], v) for v in seen):
                seen.append(vals[i])
    return Series(unique, vals[first], audit, conflicts)


def _applied_command(cmd: np.ndarray, rows: np.ndarray, conflicts: dict[int, list[np.ndarray]],
                     applied: np.ndarray) -> int:
    """Where commands for one sample conflicted, keep (in place) the one the plant applied over that period
    (`/joint_states_true` effort), not the first received: a refused forgery may have come first. Rows where
    none of them is the applied torque become NaN. How many rows had no applied candidate."""
    unresolved = 0
    for k, candidates in conflicts.items():
        hits = np.flatnonzero(rows == k)
        if not len(hits):
            continue
        at = int(hits[0])
        match = [c for c in candidates if np.array_equal(c[0], applied[at])]
        if match:
            cmd[at] = match[0]
        else:
            cmd[at] = np.nan
            unresolved += 1
    return unresolved


def _run_joint_names(custom: Mapping[str, str], joint_states: Sequence[Any]) -> tuple[str, ...]:
    if "rrr3.joint_names" in custom:
        names = tuple(n.strip() for n in custom["rrr3.joint_names"].split(","))
        if not all(names) or len(set(names)) != len(names):
            raise RecordingContentError(f"custom_data rrr3.joint_names={custom['rrr3.joint_names']!r} is not "
                                        "a list of distinct names")
        return names
    for msg in joint_states:  # the first plausible sample's names
        names = tuple(msg.name)
        if names and all(names) and len(set(names)) == len(names) and len(msg.position) == len(names):
            return names
    return ("joint1", "joint2", "joint3")


def load_run(path: str | Path, name: str | None = None) -> RunData:
    """RunData of a recording made by the experiment runner (or any run with the rrr3 topics); see the module
    docstring for the window, the pairing and the checks. A recording without one of `RUN_TOPICS` (except
    `OPTIONAL_TOPICS`) raises MissingTopicError naming it; a truncated or corrupt file RecordingError."""
    path = Path(path)
    with open_recording(path) as rec:
        present = rec.topics()
        missing = [t for t in RUN_TOPICS if t not in present and t not in OPTIONAL_TOPICS]
        if missing:
            raise MissingTopicError(
                f"recording '{path}' has no topic '{missing[0]}' (it has: {', '.join(sorted(present))})")
        custom = rec.custom_data()
        messages: dict[str, list[Any]] = defaultdict(list)
        for topic, _log_ns, msg in rec.decoded([t for t in RUN_TOPICS if t in present]):
            messages[topic].append(msg)
    order = JointOrder(_run_joint_names(custom, messages[JOINT_STATES]))
    js_spec = SPECS[JOINT_STATES]
    # s_0 (realtime) is the stamp of the first plausible plant sample received.
    grid = _grid(custom, [_ns(m) for m in messages[JOINT_STATES] if not isinstance(js_spec.extract(m, order), str)])
    series = {t: _series(messages[t], SPECS[t], order, grid) for t in RUN_TOPICS}
    rows = series[JOINT_STATES].ks
    audit: dict[str, Counter[str]] = {t: s.audit for t, s in series.items()}
    expected = grid.n if grid.n is not None else (int(rows[-1]) + 1 if len(rows) else 0)
    audit[JOINT_STATES]["missing"] += expected - len(rows)
    cols: dict[str, np.ndarray] = {}
    for topic, s in series.items():
        if topic not in present:
            audit[topic]["absent"] += 1
        if topic == SETPOINT:
            cols[topic], held, none_yet, used = s.in_force(rows)
            audit[topic].update(held=held, missing=none_yet, unmatched=len(s.ks) - used)
            continue
        cols[topic], miss = s.column(rows)
        audit[topic].update(missing=miss if topic != JOINT_STATES and topic in present else 0,
                            unmatched=len(np.setdiff1d(s.ks, rows)))
    for topic, loss in read_loss(custom).items():
        if topic in audit:
            audit[topic]["not_recorded"] += loss["missed"] + loss["before_first"] + loss["too_large"]
    js, true, sp = cols[JOINT_STATES], cols[TRUE_STATES], cols[SETPOINT]
    audit["/joint_commands"]["conflicting_unresolved"] += _applied_command(
        cols["/joint_commands"], rows, series["/joint_commands"].conflicts, true[:, 2])

    def first(topic: str) -> np.ndarray:
        return cols[topic][:, 0, :]

    meta = {k.removeprefix("rrr3."): v for k, v in custom.items() if k.startswith("rrr3.")}
    meta |= {"recording": str(path), "s0_ns": str(grid.s0), "period_ns": str(grid.period_ns)}
    status, message = ("completed", "") if len(rows) else ("failed", f"no plant samples in {path}")
    return RunData(
        name=name or custom.get("rrr3.scenario") or (path.parent.name if path.name == "run.mcap" else path.stem),
        t=(rows * grid.period_ns) / 1e9,  # s_k - s_0 as a receiver reads a stamp (rrr3_ros.timebase)
        q_des=sp[:, 0], qd_des=sp[:, 1], q=js[:, 0], qd=js[:, 1], effort=js[:, 2],
        acceleration=first("/joint_accelerations"), pose_des=first("/desired_pose"), pose=first("/platform_pose"),
        tau_cmd=first("/joint_commands"), disturbance=first("/disturbance"), q_star=first("/afc_estimate"),
        q_true=true[:, 0], qd_true=true[:, 1], tau_applied=true[:, 2], status=status, message=message, meta=meta,
        audit={t: {k: v for k, v in c.items() if v} for t, c in audit.items()},
    )


def compare(ros: RunData, offline: RunData) -> dict[str, float]:
    """Largest differences over the samples both runs hold (matched by time, 1 us); NaN values are skipped."""
    k_ros = np.rint(ros.t * 1e6).astype(np.int64)
    k_off = np.rint(offline.t * 1e6).astype(np.int64)
    common, i_ros, i_off = np.intersect1d(k_ros, k_off, return_indices=True)
    out: dict[str, float] = {"samples": float(common.size)}
    for key in ("q", "qd", "tau_cmd", "pose", "q_star"):
        diff = np.abs(getattr(ros, key)[i_ros] - getattr(offline, key)[i_off])
        out[f"max_abs_diff_{key}"] = float(np.nanmax(diff)) if np.any(np.isfinite(diff)) else math.nan
    return out


def loop_diagnostics(path: str | Path, node: str = "controller_node") -> dict[str, np.ndarray]:
    """One node's /diagnostics over the run, one row per status it published: `t` (log time, s, from the first
    one) and every key whose value reads as a number (NaN in rows without that key), whatever the key set of
    the node's timing mode. Raises MissingTopicError when the recording has no /diagnostics."""
    rows: list[dict[str, float]] = []
    times: list[int] = []
    with open_recording(Path(path)) as rec:
        if "/diagnostics" not in rec.topics():
            raise MissingTopicError(f"recording '{path}' has no topic '/diagnostics'")
        for _topic, log_ns, msg in rec.decoded(["/diagnostics"]):
            for st in msg.status:
                if not st.name.startswith(node):
                    continue
                times.append(log_ns)
                rows.append({kv.key: _number(kv.value) for kv in st.values})
    keys = sorted({k for r in rows for k, v in r.items() if not math.isnan(v)})
    out = {k: np.array([r.get(k, math.nan) for r in rows]) for k in keys}
    out["t"] = (np.asarray(times, dtype=float) - (times[0] if times else 0)) * 1e-9
    return out


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan
