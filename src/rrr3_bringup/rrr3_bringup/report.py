"""The results folder of a set of runs: metrics tables (Markdown, CSV, JSON) and the paper's figures.

Figures (PNG): for every path and disturbance, the desired path with the PID and PID+AFC paths on one
plot (the paper's Figs. 5-8), the position and orientation errors against time, and for PID+AFC runs
the AFC estimate beside the true disturbance. The same code serves offline runs and ROS recordings.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from rrr3_bringup.metrics import Metrics, csv_table, json_table, markdown_table, run_metrics, split_name
from rrr3_bringup.run_data import RunData

_STYLE = {"pid": ("PID", "tab:red", "-"), "pid_afc": ("PID+AFC", "tab:blue", "-")}


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _groups(runs: Sequence[RunData]) -> dict[str, dict[str, RunData]]:
    out: dict[str, dict[str, RunData]] = {}
    for r in runs:
        base, ctrl = split_name(r.name)
        out.setdefault(base, {})[ctrl] = r
    return out


def _mark_stop(ax: plt.Axes, run: RunData, x: float, y: float) -> None:
    if run.status != "completed":
        ax.plot([x], [y], "kx", ms=10)
        ax.annotate(f"{run.status} at t={run.t[-1]:.2f} s", (x, y), fontsize=8)


def path_figure(base: str, pair: dict[str, RunData], out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(5.5, 5))
    ref = next(iter(pair.values()))
    ax.plot(1e3 * ref.pose_des[:, 0], 1e3 * ref.pose_des[:, 1], "k--", lw=1.5, label="desired")
    for ctrl, run in sorted(pair.items()):
        label, color, ls = _STYLE.get(ctrl, (ctrl, "tab:gray", "-"))
        ax.plot(1e3 * run.pose[:, 0], 1e3 * run.pose[:, 1], color=color, ls=ls, lw=1.2, label=label)
        _mark_stop(ax, run, 1e3 * run.pose[-1, 0], 1e3 * run.pose[-1, 1])
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=9)
    ax.set_title(f"Tracked path: {base}")
    path = out / f"path_{base}.png"
    return _save(fig, path)


def error_figure(base: str, pair: dict[str, RunData], out: Path) -> Path:
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for ctrl, run in sorted(pair.items()):
        label, color, _ = _STYLE.get(ctrl, (ctrl, "tab:gray", "-"))
        e = 1e3 * np.hypot(*(run.pose[:, :2] - run.pose_des[:, :2]).T)
        o = 1e3 * np.angle(np.exp(1j * (run.pose[:, 2] - run.pose_des[:, 2])))
        a1.plot(run.t, e, color=color, label=label)
        a2.plot(run.t, o, color=color, label=label)
    a1.set_ylabel("centre error (mm)")
    a2.set_ylabel("orientation error (mrad)")
    a2.set_xlabel("t (s)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    a1.set_title(f"Tracking error: {base}")
    path = out / f"error_{base}.png"
    return _save(fig, path)


def disturbance_figure(run: RunData, out: Path) -> Path:
    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(run.t, run.disturbance[:, j], "k-", lw=1.5, label="true disturbance $\\tau_d$")
        ax.plot(run.t, -run.q_star[:, j], "tab:blue", lw=1, label="AFC estimate $-Q^*$")
        ax.set_ylabel(f"joint {j + 1} (Nm)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t (s)")
    axes[0].set_title(f"Estimated vs true disturbance: {run.name}")
    path = out / f"disturbance_{run.name}.png"
    return _save(fig, path)


def loop_figure(name: str, diag: dict[str, np.ndarray], period: float, out: Path) -> Path:
    """The controller's loop diagnostics: achieved period, latency and missed deadlines per window."""
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    t = diag["t"]
    a1.plot(t, 1e3 * diag["period_p50_s"], label="period p50")
    a1.plot(t, 1e3 * diag["period_max_s"], label="period max", alpha=0.7)
    a1.axhline(1e3 * period, color="k", ls="--", lw=0.8, label="nominal")
    a1.set_ylabel("period (ms)")
    a2.plot(t, 1e3 * diag["latency_p50_s"], label="latency p50")
    a2.plot(t, 1e3 * diag["latency_p99_s"], label="latency p99", alpha=0.7)
    a2.plot(t, 1e3 * diag["compute_mean_s"], label="compute mean", alpha=0.7)
    a2.set_ylabel("ms")
    a3.bar(t, diag["missed_deadlines"], width=0.08, color="tab:red")
    a3.set_ylabel("missed / window")
    a3.set_xlabel("wall time of the window (s)")
    for a in (a1, a2):
        a.legend(fontsize=8)
    for a in (a1, a2, a3):
        a.grid(alpha=0.3)
    a1.set_title(f"Controller loop: {name}")
    path = out / f"loop_{name}.png"
    return _save(fig, path)


def write_report(runs: Sequence[RunData], out: Path, title: str = "rrr3 results") -> list[Metrics]:
    """Write metrics.md/.csv/.json and every figure into `out`; returns the metrics."""
    out.mkdir(parents=True, exist_ok=True)
    metrics = [run_metrics(r) for r in runs]
    figures: list[Path] = []
    for base, pair in _groups(runs).items():
        figures.append(path_figure(base, pair, out))
        figures.append(error_figure(base, pair, out))
        if "pid_afc" in pair and np.any(pair["pid_afc"].disturbance != 0):
            figures.append(disturbance_figure(pair["pid_afc"], out))
    notes = [f"- `{r.name}`: {r.status}: {r.message}" for r in runs if r.status != "completed"]
    md = [f"# {title}\n", markdown_table(metrics)]
    if notes:
        md += ["\nRuns stopped early:\n", *notes, ""]
    md += ["\n## Figures\n", *[f"![{p.stem}]({p.name})" for p in figures]]
    (out / "metrics.md").write_text("\n".join(md) + "\n")
    (out / "metrics.csv").write_text(csv_table(metrics))
    (out / "metrics.json").write_text(json_table(metrics))
    return metrics
