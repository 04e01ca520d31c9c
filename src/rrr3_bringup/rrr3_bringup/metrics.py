"""Tracking metrics of a run and the paper's comparison table (no rclpy import)."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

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


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def run_metrics(run: RunData) -> Metrics:
    pos_err = np.hypot(*(run.pose[:, :2] - run.pose_des[:, :2]).T)
    orient_err = np.angle(np.exp(1j * (run.pose[:, 2] - run.pose_des[:, 2])))
    return Metrics(
        name=run.name,
        status=run.status,
        duration_s=float(run.t[-1] - run.t[0]) if len(run) else 0.0,
        pos_rms_mm=1e3 * _rms(pos_err),
        pos_max_mm=1e3 * float(np.max(pos_err)) if len(run) else math.nan,
        orient_rms_mrad=1e3 * _rms(orient_err),
        orient_max_mrad=1e3 * float(np.max(np.abs(orient_err))) if len(run) else math.nan,
        joint_rms_mrad=1e3 * _rms(run.q - run.q_des),
        torque_rms_nm=_rms(run.tau_cmd),
        torque_peak_nm=float(np.max(np.abs(run.tau_cmd))) if len(run) else math.nan,
    )


def split_name(name: str) -> tuple[str, str]:
    """'triangle-constant-pid_afc' -> ('triangle-constant', 'pid_afc'): scenario names join their parts with '-'."""
    parts = name.split("-")
    ctrl = next((p for p in parts if p in ("pid", "pid_afc")), "")
    return "-".join(p for p in parts if p != ctrl), ctrl


def afc_ratios(metrics: Sequence[Metrics]) -> dict[str, float]:
    """RMS position error of PID+AFC over PID for each pair of runs that differ only in the controller."""
    by_base: dict[str, dict[str, Metrics]] = {}
    for m in metrics:
        base, ctrl = split_name(m.name)
        by_base.setdefault(base, {})[ctrl] = m
    out = {}
    for base, pair in by_base.items():
        if "pid" in pair and "pid_afc" in pair and pair["pid"].pos_rms_mm > 0:
            out[base] = pair["pid_afc"].pos_rms_mm / pair["pid"].pos_rms_mm
    return out


_COLUMNS = (
    ("scenario", "{}"), ("status", "{}"), ("pos RMS (mm)", "{:.3f}"), ("pos max (mm)", "{:.3f}"),
    ("orient RMS (mrad)", "{:.3f}"), ("orient max (mrad)", "{:.3f}"), ("joint RMS (mrad)", "{:.3f}"),
    ("torque RMS (Nm)", "{:.3f}"), ("torque peak (Nm)", "{:.3f}"), ("AFC/PID pos RMS", "{}"),
)


def table_rows(metrics: Sequence[Metrics]) -> list[list[str]]:
    ratios = afc_ratios(metrics)
    rows = []
    for m in metrics:
        base, ctrl = split_name(m.name)
        ratio = f"{ratios[base]:.3f}" if ctrl == "pid_afc" and base in ratios else ""
        values = (m.name, m.status, m.pos_rms_mm, m.pos_max_mm, m.orient_rms_mrad, m.orient_max_mrad,
                  m.joint_rms_mrad, m.torque_rms_nm, m.torque_peak_nm, ratio)
        rows.append([fmt.format(v) for (_, fmt), v in zip(_COLUMNS, values, strict=True)])
    return rows


def markdown_table(metrics: Sequence[Metrics]) -> str:
    head = [c for c, _ in _COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in table_rows(metrics)]
    return "\n".join(lines) + "\n"


def csv_table(metrics: Sequence[Metrics]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow([f.name for f in Metrics.__dataclass_fields__.values()] + ["afc_over_pid_pos_rms"])
    ratios = afc_ratios(metrics)
    for m in metrics:
        base, ctrl = split_name(m.name)
        w.writerow([*asdict(m).values(), ratios.get(base, "") if ctrl == "pid_afc" else ""])
    return buf.getvalue()


def json_table(metrics: Sequence[Metrics]) -> str:
    return json.dumps({"runs": [asdict(m) for m in metrics], "afc_over_pid_pos_rms": afc_ratios(metrics)}, indent=2)
