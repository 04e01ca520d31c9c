"""Figures of a study's table: a 1-D curve with a band over seeds, a 2-D heatmap, the stability boundary.

Plot entries of a study file (`plots:`):
    {kind: curve, x: AXIS, y: METRIC, by: scenario, log_x: false, log_y: true, bound: true}
    {kind: heatmap, x: AXIS, y: AXIS, z: METRIC, by: scenario}
    {kind: boundary, x: AXIS, y: AXIS (optional), by: scenario, bound: true}
    {kind: curve, ..., delay_line: true}        with x = a disturbance frequency: the pure one-sample-delay residual
    {kind: bound_along_path}                      the AFC bound 2 lambda_min(M - Kd dt/4) along each scenario's path
    {kind: inertia_convergence, scenario: NAME, law: rls, duration: 8}   IN_k of an estimated-IN run against M(q)
A curve is the median over repeats with the min-max band, of completed runs only (diverged and singular
points are marked along the bottom); a heatmap shows the median, cells with any unstable run hatched; a
boundary is the fraction of runs that completed without diverging, 1-D as curves, 2-D as a map with the
0.5 contour. `bound: true` (x = controller_node.inertia_estimate) draws each scenario's full-robot AFC bound
(rrr3_bringup.stability). `by` splits into one line or panel per value of a column (scenario, inertia, or
an axis); several columns join with '+'.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

if TYPE_CHECKING:
    import pandas as pd

    from rrr3_bringup.study import Study

KINDS = {"curve": ("x", "y"), "heatmap": ("x", "y", "z"), "boundary": ("x",), "bound_along_path": (),
         "inertia_convergence": ("scenario", "law")}
_OPTIONAL = {"by", "log_x", "log_y", "bound", "title", "file", "y", "duration", "delay_line"}
IN_PARAM = "controller_node.inertia_estimate"


def _fail(i: int, key: str, what: str) -> ValueError:
    from rrr3_bringup.study import StudyError

    return StudyError(f"study key 'plots[{i}].{key}': {what}")


def check_plots(study: Study) -> None:
    """Every plot names known columns; StudyError naming the key otherwise."""
    from rrr3_bringup.study import COLUMNS_AFTER, COLUMNS_BEFORE

    known_x = {*study.axes, *COLUMNS_BEFORE}
    known_y = {*COLUMNS_AFTER} - {"outcome", "status", "message"}
    for i, plot in enumerate(study.plots):
        kind = plot.get("kind")
        if kind not in KINDS:
            raise _fail(i, "kind", f"must be one of {', '.join(KINDS)}, got {kind!r}")
        unknown = set(plot) - {"kind", *KINDS[kind], *_OPTIONAL}
        if unknown:
            raise _fail(i, sorted(unknown)[0], "unknown")
        for key in KINDS[kind]:
            if key not in plot:
                raise _fail(i, key, "missing")
        if kind == "inertia_convergence" and plot["law"] not in ("rls", "model_diagonal", "model_full"):
            raise _fail(i, "law", f"must be an estimated-IN law, got {plot['law']!r}")
        if kind in ("bound_along_path", "inertia_convergence"):
            continue
        for key in ("x",) + (("y",) if kind in ("heatmap", "boundary") else ()):
            if key in plot and plot[key] not in known_x:
                raise _fail(i, key, f"must be an axis or one of {', '.join(COLUMNS_BEFORE)}, got {plot[key]!r}")
        metric = plot.get("z" if kind == "heatmap" else "y") if kind != "boundary" else None
        if metric is not None and metric not in known_y:
            raise _fail(i, "z" if kind == "heatmap" else "y", f"must be a metric column, got {metric!r}")
        for part in str(plot.get("by", "scenario")).split("+"):
            if part not in known_x:
                raise _fail(i, "by", f"must be columns among {', '.join(sorted(known_x))}, got {part!r}")
        if plot.get("bound") and plot["x"] != IN_PARAM:
            raise _fail(i, "bound", f"needs x = {IN_PARAM}")


def _groups(df: pd.DataFrame, by: str) -> list[tuple[str, pd.DataFrame]]:
    cols = by.split("+")
    out = []
    for key, sub in df.groupby(cols, sort=True):
        label = " ".join(str(k) for k in (key if isinstance(key, tuple) else (key,)))
        out.append((label, sub))
    return out


def _stable(df: pd.DataFrame) -> pd.Series:
    return df["outcome"] == "completed"


def _bounds(study: Study, scenarios: Sequence[str]) -> dict[str, float]:
    """Each scenario's full-robot AFC bound with the study's fixed parameters (first point's other axes)."""
    from rrr3_bringup.stability import afc_bound
    from rrr3_bringup.study import RunSpec, build_setup

    out = {}
    for sc in scenarios:
        point = tuple((k, v) for k, v in zip(study.axes, study.points[0], strict=True) if k != IN_PARAM)
        out[sc] = afc_bound(build_setup(RunSpec(0, sc, "constant", 0, point), study.fixed)).worst
    return out


def _draw_bounds(ax: plt.Axes, study: Study, df: pd.DataFrame) -> None:
    for j, (sc, b) in enumerate(_bounds(study, sorted(df["scenario"].unique())).items()):
        ax.axvline(b, color=f"C{j}", ls=":", lw=1.2)
        ax.annotate(f"bound {sc.split('-')[0]}: {b:.4f}", (b, 0.98 - 0.07 * j), xycoords=("data", "axes fraction"),
                    fontsize=7, ha="right", color=f"C{j}")


def curve(study: Study, df: pd.DataFrame, plot: dict[str, Any], ax: plt.Axes) -> None:
    x, y = plot["x"], plot["y"]
    for j, (label, sub) in enumerate(_groups(df, plot.get("by", "scenario"))):
        ok = sub[_stable(sub)]
        stats = ok.groupby(x)[y].agg(["median", "min", "max"]).sort_index()
        color = f"C{j}"
        ax.plot(stats.index, stats["median"], "-o", ms=3, color=color, label=label)
        ax.fill_between(stats.index, stats["min"], stats["max"], color=color, alpha=0.2, lw=0)
        bad = sub[~_stable(sub)][x].unique()
        if len(bad):
            ax.plot(bad, np.zeros(len(bad)), "x", color=color, transform=ax.get_xaxis_transform(), ms=6,
                    clip_on=False)
    _axes(ax, plot, x, y)
    if plot.get("bound"):
        _draw_bounds(ax, study, df)
    if plot.get("delay_line"):  # |1 - exp(-j omega dt)|: what a one-sample-old estimate leaves of a sine
        w = np.geomspace(float(df[x].min()), float(df[x].max()), 200)
        ax.plot(w, 2 * np.abs(np.sin(w * 1e-3 / 2)), "k:", lw=1, label="one-sample delay, 2|sin(omega dt/2)|")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, title="x: diverged/singular" if (~_stable(df)).any() else None, title_fontsize=7)


def _axes(ax: plt.Axes, plot: dict[str, Any], x: str, y: str) -> None:
    """Axis labels, and log scales where the plot asks for them."""
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    if plot.get("log_x"):
        ax.set_xscale("log")
    if plot.get("log_y"):
        ax.set_yscale("log")


def _grid(sub: pd.DataFrame, x: str, y: str, values: pd.Series) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    table = values.groupby([sub[y], sub[x]]).median().unstack()
    return table.columns.to_numpy(float), table.index.to_numpy(float), table.to_numpy(float)


def _edges(v: np.ndarray, log: bool) -> np.ndarray:
    w = np.log(v) if log else v
    mid = (w[1:] + w[:-1]) / 2 if len(w) > 1 else np.array([])
    first = w[0] - (mid[0] - w[0] if len(mid) else 0.5)
    last = w[-1] + (w[-1] - mid[-1] if len(mid) else 0.5)
    e = np.concatenate(([first], mid, [last]))
    return np.exp(e) if log else e


def heatmap(study: Study, df: pd.DataFrame, plot: dict[str, Any], ax: plt.Axes) -> None:
    x, y, z = plot["x"], plot["y"], plot["z"]
    xs, ys, zz = _grid(df, x, y, df[z].where(_stable(df)))
    _, _, stable = _grid(df, x, y, _stable(df).astype(float))
    mesh = ax.pcolormesh(_edges(xs, plot.get("log_x", False)), _edges(ys, plot.get("log_y", False)), zz,
                         shading="flat", cmap="viridis")
    plt.colorbar(mesh, ax=ax, label=f"{z} (median over repeats)")
    bad = np.argwhere(stable < 1.0)
    for iy, ix in bad:
        ax.text(xs[ix], ys[iy], "x", ha="center", va="center", color="red", fontsize=8)
    _axes(ax, plot, x, y)


def boundary(study: Study, df: pd.DataFrame, plot: dict[str, Any], ax: plt.Axes) -> None:
    x, y = plot["x"], plot.get("y")
    if y is None:
        for j, (label, sub) in enumerate(_groups(df, plot.get("by", "scenario"))):
            frac = _stable(sub).groupby(sub[x]).mean().sort_index()
            ax.step(frac.index, frac.to_numpy(), where="mid", color=f"C{j}", label=label)
        ax.set_ylabel("fraction of runs stable")
        ax.set_ylim(-0.05, 1.05)
        ax.legend(fontsize=8)
    else:
        xs, ys, frac = _grid(df, x, y, _stable(df).astype(float))
        mesh = ax.pcolormesh(_edges(xs, plot.get("log_x", False)), _edges(ys, plot.get("log_y", False)), frac,
                             shading="flat", cmap="RdYlGn", vmin=0, vmax=1)
        plt.colorbar(mesh, ax=ax, label="fraction of runs stable")
        if frac.shape[0] > 1 and frac.shape[1] > 1:
            ax.contour(xs, ys, frac, levels=[0.5], colors="k", linewidths=1.5)
        ax.set_ylabel(y)
    ax.set_xlabel(x)
    if plot.get("log_x"):
        ax.set_xscale("log")
    if plot.get("bound"):
        _draw_bounds(ax, study, df)
    ax.grid(alpha=0.3)


def bound_along_path(study: Study, df: pd.DataFrame, plot: dict[str, Any], ax: plt.Axes) -> None:
    from rrr3_bringup.stability import afc_bound
    from rrr3_bringup.study import RunSpec, build_setup

    for j, sc in enumerate(study.scenarios):
        setup = build_setup(RunSpec(0, sc, "constant", 0, ()), study.fixed)
        b = afc_bound(setup)
        ax.plot(b.t, b.bound, color=f"C{j}", label=f"{sc.split('-')[0]}: 2 lambda_min(M - Kd dt/4), min {b.worst:.4f}")
        ax.plot(b.t, 2 * b.lambda_min, color=f"C{j}", ls=":", lw=0.8)
    ax.set_xlabel("t along the path (s)")
    ax.set_ylabel("largest stable uniform IN (kg m^2)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, title="dotted: 2 lambda_min(M)", title_fontsize=7)


def inertia_convergence(study: Study, df: pd.DataFrame, plot: dict[str, Any], ax: plt.Axes) -> None:
    """One run of an estimated-IN law: its IN_k (the diagonal) against the true M_ii(q(t)) of the robot."""
    from rrr3_model.dynamics import noc_dynamics

    from rrr3_bringup.offline import run_offline
    from rrr3_bringup.study import RunSpec, _controller_factory, build_setup

    setup = build_setup(RunSpec(0, plot["scenario"], plot["law"], 0, ()), study.fixed)
    built = []
    factory = _controller_factory(plot["law"], setup)
    n = round(float(plot.get("duration", setup.trajectory.duration)) / setup.controller.dt) + 1
    run = run_offline(setup, n, controller=lambda cfg: built.append(factory(cfg)) or built[-1])
    h = built[0].inertia_history
    diag = np.diagonal(h, axis1=1, axis2=2) if h.ndim == 3 else h
    m = noc_dynamics(setup.plant.robot, run.q_true, np.zeros_like(run.q_true), run.pose).M
    for j in range(3):
        ax.plot(run.t, diag[:, j], color=f"C{j}", label=f"estimate, joint {j + 1}")
        ax.plot(run.t, m[:, j, j], color=f"C{j}", ls="--", lw=0.8, label=f"M_{j + 1}{j + 1}(q(t))")
    ax.axhline(float(np.mean(setup.controller.inertia_estimate)), color="k", ls=":", lw=0.8, label="start (paper IN)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("IN (kg m^2)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)


_DRAW = {"curve": curve, "heatmap": heatmap, "boundary": boundary, "bound_along_path": bound_along_path,
         "inertia_convergence": inertia_convergence}


def plot_study(study: Study, table: Path, out: Path) -> list[Path]:
    """One PNG per plot entry in `out` (a heatmap: one panel per `by` group); the paths written."""
    from rrr3_bringup.study import read_table

    df = read_table(table)
    paths = []
    for i, plot in enumerate(study.plots):
        kind = plot["kind"]
        panels = _groups(df, plot["by"]) if kind == "heatmap" and "by" in plot else [("", df)]
        fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4.5), squeeze=False)
        for ax, (label, sub) in zip(axes[0], panels, strict=True):
            _DRAW[kind](study, sub, plot, ax)
            ax.set_title(plot.get("title", f"{study.name}: {kind}") + (f" ({label})" if label else ""), fontsize=9)
        fig.tight_layout()
        path = out / plot.get("file", f"{study.name}_{i}_{kind}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
