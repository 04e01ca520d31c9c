"""Metrics against hand-computed values on synthetic runs, and the report folder's contents."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rrr3_bringup.metrics import afc_ratios, csv_table, markdown_table, run_metrics, split_name
from rrr3_bringup.report import write_report
from rrr3_bringup.run_data import RunData


def synthetic(name: str, pos_err: float, phi_err: float, n: int = 101) -> RunData:
    t = np.linspace(0.0, 1.0, n)
    pose_des = np.stack([0.5 + 0.1 * t, 0.3 + 0 * t, 0 * t], axis=1)
    pose = pose_des + np.array([pos_err, 0.0, phi_err])
    z = np.zeros((n, 3))
    tau = np.tile([3.0, -4.0, 0.0], (n, 1))
    return RunData(name=name, t=t, q_des=z, qd_des=z, q=z + 0.002, qd=z, effort=tau, acceleration=z,
                   pose_des=pose_des, pose=pose, tau_cmd=tau, disturbance=z + 5.0, q_star=z - 5.0,
                   q_true=z, qd_true=z, tau_applied=tau)


def test_metrics_hand_computed():
    m = run_metrics(synthetic("triangle-constant-pid", 0.003, 0.01))
    assert m.pos_rms_mm == pytest.approx(3.0) and m.pos_max_mm == pytest.approx(3.0)
    assert m.orient_rms_mrad == pytest.approx(10.0) and m.orient_max_mrad == pytest.approx(10.0)
    assert m.joint_rms_mrad == pytest.approx(2.0)
    assert m.torque_rms_nm == pytest.approx(np.sqrt((9 + 16) / 3))
    assert m.torque_peak_nm == pytest.approx(4.0)


def test_names_and_ratios():
    assert split_name("rectangle-harmonic-pid_afc-gravity") == ("rectangle-harmonic-gravity", "pid_afc")
    assert split_name("triangle-none-pid") == ("triangle-none", "pid")
    ms = [run_metrics(synthetic("a-b-pid", 0.004, 0.0)), run_metrics(synthetic("a-b-pid_afc", 0.001, 0.0))]
    assert afc_ratios(ms) == {"a-b": pytest.approx(0.25)}
    assert "0.250" in markdown_table(ms)
    assert csv_table(ms).splitlines()[2].endswith("0.25,")


def test_report_writes_tables_and_figures(tmp_path):
    runs = [synthetic("tri-constant-pid", 0.004, 0.2), synthetic("tri-constant-pid_afc", 0.001, 0.001)]
    write_report(runs, tmp_path)
    for name in ("metrics.md", "metrics.csv", "metrics.json", "path_tri-constant.png", "error_tri-constant.png",
                 "disturbance_tri-constant-pid_afc.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert data["afc_over_pid_pos_rms"]["tri-constant"] == pytest.approx(0.25)
    assert (tmp_path / "path_tri-constant.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
