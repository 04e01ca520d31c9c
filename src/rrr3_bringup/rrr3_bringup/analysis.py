"""Turn an MCAP recording of a run into `RunData` (the arrays the offline runner logs), and compare runs.

Rows are the control samples that the controller answered: every `joint_commands` stamp t_k with the
sensor sample, setpoint, poses, disturbance and AFC estimate of the same stamp. A recording without one
of the topics raises MissingTopicError naming it; a truncated or corrupt file raises RecordingError.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rrr3_bag.mcap_bag import MissingTopicError, open_recording

from rrr3_bringup.run_data import RunData

RUN_TOPICS = ("/joint_states", "/joint_accelerations", "/joint_setpoint", "/desired_pose", "/platform_pose",
              "/joint_commands", "/disturbance", "/afc_estimate")


def _ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _pose(msg: Any) -> list[float]:
    o = msg.pose.orientation
    return [msg.pose.position.x, msg.pose.position.y, 2.0 * math.atan2(o.z, o.w)]


def _by_stamp(rec: Any, topic: str, fields: Any) -> dict[int, Any]:
    out: dict[int, Any] = {}
    for _log, _pub, msg in rec.messages(topic):
        out[_ns(msg)] = fields(msg)  # a resent sample carries the same stamp and the same values
    return out


def load_run(path: str | Path, name: str | None = None) -> RunData:
    """RunData from a recording made by the experiment runner (or any run with the rrr3 topics)."""
    path = Path(path)
    with open_recording(path) as rec:
        missing = [t for t in RUN_TOPICS if t not in rec.topics()]
        if missing:
            raise MissingTopicError(
                f"recording '{path}' has no topic '{missing[0]}' (it has: {', '.join(sorted(rec.topics()))})")
        js = _by_stamp(rec, "/joint_states", lambda m: (list(m.position), list(m.velocity), list(m.effort)))
        acc = _by_stamp(rec, "/joint_accelerations", lambda m: list(m.points[0].accelerations))
        sp = _by_stamp(rec, "/joint_setpoint", lambda m: (list(m.points[0].positions), list(m.points[0].velocities)))
        pose_des = _by_stamp(rec, "/desired_pose", _pose)
        pose = _by_stamp(rec, "/platform_pose", _pose)
        cmd = _by_stamp(rec, "/joint_commands", lambda m: list(m.effort))
        dist = _by_stamp(rec, "/disturbance", lambda m: list(m.effort))
        afc = _by_stamp(rec, "/afc_estimate", lambda m: list(m.effort))
    stamps = sorted(k for k in cmd if k in js and k in acc and k in sp and k in pose and k in pose_des
                    and k in dist and k in afc)

    def col(d: dict[int, Any], i: int | None = None) -> np.ndarray:
        rows = [d[k] if i is None else d[k][i] for k in stamps]
        return np.asarray(rows, dtype=float).reshape(len(stamps), 3)

    return RunData(
        name=name or path.parent.name, t=np.asarray(stamps, dtype=float) * 1e-9,
        q_des=col(sp, 0), qd_des=col(sp, 1), q=col(js, 0), qd=col(js, 1), effort=col(js, 2),
        acceleration=col(acc), pose_des=col(pose_des), pose=col(pose), tau_cmd=col(cmd),
        disturbance=col(dist), q_star=col(afc), q_true=col(js, 0), qd_true=col(js, 1), tau_applied=col(cmd),
    )


def compare(ros: RunData, offline: RunData) -> dict[str, float]:
    """Largest differences over the samples both runs hold (matched by time, 1 us)."""
    k_ros = np.rint(ros.t * 1e6).astype(np.int64)
    k_off = np.rint(offline.t * 1e6).astype(np.int64)
    common, i_ros, i_off = np.intersect1d(k_ros, k_off, return_indices=True)
    out: dict[str, float] = {"samples": float(common.size)}
    for key in ("q", "qd", "tau_cmd", "pose", "q_star"):
        a, b = getattr(ros, key)[i_ros], getattr(offline, key)[i_off]
        out[f"max_abs_diff_{key}"] = float(np.max(np.abs(a - b))) if common.size else math.nan
    return out


def load_runs(paths: Sequence[str | Path]) -> list[RunData]:
    return [load_run(p) for p in paths]


LOOP_KEYS = ("period_p50_s", "period_max_s", "compute_mean_s", "latency_p50_s", "latency_p99_s", "missed_deadlines",
             "ticks")


def loop_diagnostics(path: str | Path) -> dict[str, np.ndarray]:
    """The controller's loop statistics over the run, one row per /diagnostics window (10 Hz wall).

    Arrays: `t` (log time, s, from the first window), and LOOP_KEYS. Raises MissingTopicError when the
    recording has no /diagnostics.
    """
    rows: list[list[float]] = []
    times: list[int] = []
    with open_recording(Path(path)) as rec:
        if "/diagnostics" not in rec.topics():
            raise MissingTopicError(f"recording '{path}' has no topic '/diagnostics'")
        for log_ns, _pub, msg in rec.messages("/diagnostics"):
            for st in msg.status:
                if not st.name.startswith("controller_node"):
                    continue
                values = {kv.key: kv.value for kv in st.values}
                if all(k in values for k in LOOP_KEYS):
                    times.append(log_ns)
                    rows.append([float(values[k]) for k in LOOP_KEYS])
    data = np.asarray(rows, dtype=float).reshape(-1, len(LOOP_KEYS))
    out = {k: data[:, i] for i, k in enumerate(LOOP_KEYS)}
    out["t"] = (np.asarray(times, dtype=float) - (times[0] if times else 0)) * 1e-9
    return out
