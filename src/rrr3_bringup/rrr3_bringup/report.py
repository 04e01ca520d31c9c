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

from rrr3_bringup.metrics import (
    Metrics,
    csv_table,
    json_table,
    markdown_table,
    run_metrics,
    split_name,
    window_ratios,
)
from rrr3_bringup.run_data import NOTED, RunData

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


def _mark_stop(ax: plt.Axes, run: RunData) -> None:
    if run.status != "completed" and len(run):
        x, y = 1e3 * run.pose[-1, 0], 1e3 * run.pose[-1, 1]
        ax.plot([x], [y], "kx", ms=10)
        ax.annotate(f"{run.status} at t={run.t[-1]:.2f} s", (x, y), fontsize=8)


def path_figure(base: str, pair: dict[str, RunData], out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(5.5, 5))
    ref = next(iter(pair.values()))
    ax.plot(1e3 * ref.pose_des[:, 0], 1e3 * ref.pose_des[:, 1], "k--", lw=1.5, label="desired")
    for ctrl, run in sorted(pair.items()):
        label, color, ls = _STYLE.get(ctrl, (ctrl, "tab:gray", "-"))
        ax.plot(1e3 * run.pose[:, 0], 1e3 * run.pose[:, 1], color=color, ls=ls, lw=1.2, label=label)
        _mark_stop(ax, run)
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
        if a.get_legend_handles_labels()[0]:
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


# The loop diagnostics a figure shows, where the recording has them: (key, panel, label).
LOOP_CURVES = (
    ("period_p50_s", 0, "period p50"), ("period_max_s", 0, "period max"),
    ("latency_p50_s", 1, "latency p50"), ("latency_p99_s", 1, "latency p99"), ("compute_mean_s", 1, "compute mean"),
    ("missed_deadlines", 2, "missed deadlines"),
)


def loop_figure(name: str, diag: dict[str, np.ndarray], period: float, out: Path) -> Path | None:
    """The controller's loop diagnostics per /diagnostics window (achieved period, latency, missed deadlines):
    the curves whose keys the recording has; None if it has none of them."""
    present = [c for c in LOOP_CURVES if c[0] in diag and np.any(np.isfinite(diag[c[0]]))]
    if not present or not diag["t"].size:
        return None
    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    t = diag["t"]
    for key, panel, label in present:
        scale = 1.0 if key == "missed_deadlines" else 1e3
        axes[panel].plot(t, scale * diag[key], label=label)
    axes[0].axhline(1e3 * period, color="k", ls="--", lw=0.8, label="nominal")
    for ax, unit in zip(axes, ("period (ms)", "ms", "per window"), strict=True):
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:  # a panel the mode has no figure for stays empty
            ax.legend(fontsize=8)
    axes[-1].set_xlabel("wall time of the window (s)")
    axes[0].set_title(f"Controller loop: {name}")
    return _save(fig, out / f"loop_{name}.png")


def write_report(runs: Sequence[RunData], out: Path, title: str = "rrr3 results") -> list[Metrics]:
    """Write metrics.md/.csv/.json and every figure into `out`; returns the metrics."""
    out.mkdir(parents=True, exist_ok=True)
    metrics = [run_metrics(r) for r in runs]
    windows = window_ratios(runs)
    figures: list[Path] = []
    for base, pair in _groups(runs).items():
        figures.append(path_figure(base, pair, out))
        figures.append(error_figure(base, pair, out))
        if "pid_afc" in pair and np.any(pair["pid_afc"].disturbance != 0):
            figures.append(disturbance_figure(pair["pid_afc"], out))
    notes = [f"- `{r.name}`: {r.status}: {r.message}" for r in runs if r.status != "completed"]
    audits = [f"- `{r.name}`: {r.audit_summary()}" for r in runs if r.audit_summary()]
    noted = [f"- `{r.name}`: {r.audit_summary(NOTED)}" for r in runs if r.audit_summary(NOTED)]
    md = [f"# {title}\n", markdown_table(metrics, windows)]
    if any(not w.whole for w in windows.values()):
        md.append("AFC/PID: position RMS of PID+AFC over PID over the time both runs cover; marked where that is "
                  "less than the runs (a run stopped early), n/a where they share no sample.\n")
    if notes:
        md += ["\nRuns stopped early:\n", *notes, ""]
    if audits:
        md += ["\nRecorded messages refused, or values lacking (per topic and reason; `rrr3_bringup.analysis`):\n",
               *audits, ""]
    if noted:
        md += ["\nNoted while reading the recordings (setpoints held, resends, messages beyond the window):\n",
               *noted, ""]
    md += ["\n## Figures\n", *[f"![{p.stem}]({p.name})" for p in figures]]
    (out / "metrics.md").write_text("\n".join(md) + "\n")
    (out / "metrics.csv").write_text(csv_table(metrics, windows))
    (out / "metrics.json").write_text(json_table(metrics, windows))
    return metrics
