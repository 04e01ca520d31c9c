"""Tracking metrics of a run and the paper's comparison table (no rclpy import).

Values a recorded run lacks (NaN: a command that never came, a pose not recorded) are left out of the
statistics; `RunData.audit` says how many, and the report prints it. The AFC/PID column compares the two
controllers over the same window: over the whole runs when they cover the same time, else over the time both
cover (marked), else n/a.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from rrr3_bringup.run_data import RunData


@dataclass(frozen=True)
class Metrics:
    name: str
    status: str
    duration_s: float
    pos_rms_mm: float  # platform centre position error
    pos_max_mm: float
    orient_rms_mrad: float  # platform orientation error
    orient_max_mrad: float
    joint_rms_mrad: float  # all three actuated joints
    torque_rms_nm: float
    torque_peak_nm: float


def _finite(x: np.ndarray) -> np.ndarray:
    return x[np.isfinite(x)]


def _rms(x: np.ndarray) -> float:
    x = _finite(x)
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def _peak(x: np.ndarray) -> float:
    x = _finite(np.abs(x))
    return float(np.max(x)) if x.size else math.nan


def position_error(run: RunData) -> np.ndarray:
    """Platform centre error per sample, m."""
    return np.hypot(*(run.pose[:, :2] - run.pose_des[:, :2]).T)


def run_metrics(run: RunData) -> Metrics:
    pos_err = position_error(run)
    orient_err = np.angle(np.exp(1j * (run.pose[:, 2] - run.pose_des[:, 2])))
    return Metrics(
        name=run.name,
        status=run.status,
        duration_s=float(run.t[-1] - run.t[0]) if len(run) else 0.0,
        pos_rms_mm=1e3 * _rms(pos_err),
        pos_max_mm=1e3 * _peak(pos_err),
        orient_rms_mrad=1e3 * _rms(orient_err),
        orient_max_mrad=1e3 * _peak(orient_err),
        joint_rms_mrad=1e3 * _rms(run.q - run.q_des),
        torque_rms_nm=_rms(run.tau_cmd),
        torque_peak_nm=_peak(run.tau_cmd),
    )


def split_name(name: str) -> tuple[str, str]:
    """'triangle-constant-pid_afc' -> ('triangle-constant', 'pid_afc'): scenario names join their parts with '-'."""
    parts = name.split("-")
    ctrl = next((p for p in parts if p in ("pid", "pid_afc")), "")
    return "-".join(p for p in parts if p != ctrl), ctrl


def _pairs(items: Sequence[Metrics] | Sequence[RunData]) -> dict[str, dict[str, Any]]:
    by_base: dict[str, dict[str, Any]] = {}
    for m in items:
        base, ctrl = split_name(m.name)
        by_base.setdefault(base, {})[ctrl] = m
    return {b: p for b, p in by_base.items() if "pid" in p and "pid_afc" in p}


def afc_ratios(metrics: Sequence[Metrics]) -> dict[str, float]:
    """RMS position error of PID+AFC over PID for each pair of runs that differ only in the controller and
    cover the same time (pairs over different windows are left out: see `window_ratios`)."""
    out = {}
    for base, pair in _pairs(metrics).items():
        pid, afc = pair["pid"], pair["pid_afc"]
        if pid.pos_rms_mm > 0 and math.isclose(pid.duration_s, afc.duration_s, abs_tol=1e-9):
            out[base] = afc.pos_rms_mm / pid.pos_rms_mm
    return out


@dataclass(frozen=True)
class WindowRatio:
    """PID+AFC / PID position RMS over the samples both runs hold; `whole` when those are all of both runs."""

    ratio: float
    window_s: float
    whole: bool

    def cell(self) -> str:
        if not math.isfinite(self.ratio):
            return "n/a"
        return f"{self.ratio:.3f}" if self.whole else f"{self.ratio:.3f} (first {self.window_s:.2f} s)"


def window_ratios(runs: Sequence[RunData]) -> dict[str, WindowRatio]:
    """For each PID / PID+AFC pair of runs, the ratio over the time both cover (matched by time, 1 us)."""
    out = {}
    for base, pair in _pairs(runs).items():
        pid, afc = pair["pid"], pair["pid_afc"]
        common, i_pid, i_afc = np.intersect1d(np.rint(pid.t * 1e6), np.rint(afc.t * 1e6), return_indices=True)
        pid_rms, afc_rms = _rms(position_error(pid)[i_pid]), _rms(position_error(afc)[i_afc])
        ratio = afc_rms / pid_rms if common.size and pid_rms > 0 else math.nan
        window = (common[-1] - common[0]) * 1e-6 if common.size else 0.0
        out[base] = WindowRatio(ratio, window, common.size == len(pid) == len(afc))
    return out


_COLUMNS = (
    ("scenario", "{}"), ("status", "{}"), ("pos RMS (mm)", "{:.3f}"), ("pos max (mm)", "{:.3f}"),
    ("orient RMS (mrad)", "{:.3f}"), ("orient max (mrad)", "{:.3f}"), ("joint RMS (mrad)", "{:.3f}"),
    ("torque RMS (Nm)", "{:.3f}"), ("torque peak (Nm)", "{:.3f}"), ("AFC/PID pos RMS", "{}"),
)


def ratio_cells(metrics: Sequence[Metrics], windows: Mapping[str, WindowRatio] | None = None) -> dict[str, str]:
    """The AFC/PID column per pair: from `windows` (the runs themselves) if given, else from the metrics of
    runs over the same time; 'n/a' where the two runs cannot be compared."""
    if windows is not None:
        return {base: w.cell() for base, w in windows.items()}
    ratios = afc_ratios(metrics)
    return {base: f"{ratios[base]:.3f}" if base in ratios else "n/a" for base in _pairs(metrics)}


def _value(fmt: str, v: object) -> str:
    return "n/a" if isinstance(v, float) and math.isnan(v) else fmt.format(v)


def table_rows(metrics: Sequence[Metrics], windows: Mapping[str, WindowRatio] | None = None) -> list[list[str]]:
    cells = ratio_cells(metrics, windows)
    rows = []
    for m in metrics:
        base, ctrl = split_name(m.name)
        ratio = cells.get(base, "") if ctrl == "pid_afc" else ""
        values = (m.name, m.status, m.pos_rms_mm, m.pos_max_mm, m.orient_rms_mrad, m.orient_max_mrad,
                  m.joint_rms_mrad, m.torque_rms_nm, m.torque_peak_nm, ratio)
        rows.append([_value(fmt, v) for (_, fmt), v in zip(_COLUMNS, values, strict=True)])
    return rows


def markdown_table(metrics: Sequence[Metrics], windows: Mapping[str, WindowRatio] | None = None) -> str:
    head = [c for c, _ in _COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in table_rows(metrics, windows)]
    return "\n".join(lines) + "\n"


def csv_table(metrics: Sequence[Metrics], windows: Mapping[str, WindowRatio] | None = None) -> str:
    """One row per run; the AFC/PID ratio (over the common window when `windows` is given) on PID+AFC rows."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow([*Metrics.__dataclass_fields__, "afc_over_pid_pos_rms", "afc_over_pid_window_s"])
    ratios = {b: (r, "") for b, r in afc_ratios(metrics).items()}
    if windows is not None:
        ratios = {b: (x.ratio, x.window_s) for b, x in windows.items()}
    for m in metrics:
        base, ctrl = split_name(m.name)
        ratio, window = ratios.get(base, ("", "")) if ctrl == "pid_afc" else ("", "")
        w.writerow([*asdict(m).values(), ratio, window])
    return buf.getvalue()


def json_table(metrics: Sequence[Metrics], windows: Mapping[str, WindowRatio] | None = None) -> str:
    data: dict[str, Any] = {"runs": [asdict(m) for m in metrics], "afc_over_pid_pos_rms": afc_ratios(metrics)}
    if windows is not None:
        data["afc_over_pid_pos_rms_common_window"] = {b: asdict(x) for b, x in windows.items()}
    return json.dumps(data, indent=2)
