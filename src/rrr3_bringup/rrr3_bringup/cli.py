"""`rrr3` command line: run the paper matrix offline or through ROS, analyse recordings."""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import asdict, replace
from pathlib import Path
from typing import TYPE_CHECKING

from rrr3_ros.loop_protocol import REALTIME_MIN_FRESH

from rrr3_bringup.matrix import paper_matrix, parse_scenario_name
from rrr3_bringup.metrics import markdown_table, window_ratios
from rrr3_bringup.offline import Scenario, load_scenario, run_offline
from rrr3_bringup.report import write_report
from rrr3_bringup.run_data import RunData
from rrr3_bringup.study import register as register_study

if TYPE_CHECKING:
    from rrr3_bringup.experiment import RunResult


def _reports(runs: Sequence[RunData], out: Path, title: str) -> str:
    """Reports of the horizontal set in `out` and of the gravity set in `out`/gravity; their tables."""
    text = []
    flat = [r for r in runs if "gravity" not in r.name]
    grav = [r for r in runs if "gravity" in r.name]
    if flat:
        text.append(markdown_table(write_report(flat, out, f"{title}, g = 0"), window_ratios(flat)))
    if grav:
        text.append("With gravity (0, -9.81) m/s^2:\n\n" + markdown_table(
            write_report(grav, out / "gravity", f"{title}, gravity -y"), window_ratios(grav)))
    return "\n".join(text)


def _run_one(sc: Scenario) -> RunData:
    return run_offline(load_scenario(sc))


def run_parallel(scenarios: Sequence[Scenario], jobs: int) -> list[RunData]:
    """Offline runs on `jobs` processes (each run is deterministic, so the order of completion is irrelevant)."""
    runs: dict[str, RunData] = {}
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {pool.submit(_run_one, sc): sc for sc in scenarios}
        for i, fut in enumerate(as_completed(futures), 1):
            run = fut.result()
            runs[run.name] = run
            print(f"[{i}/{len(scenarios)}] {run.name}: {run.status} ({len(run)} samples)", file=sys.stderr, flush=True)
    return [runs[sc.name] for sc in scenarios]


def _offline(args: argparse.Namespace) -> int:
    scenarios = [parse_scenario_name(n) for n in args.scenario] if args.scenario else paper_matrix(False)
    if args.gravity and not args.scenario:
        scenarios += paper_matrix(True)
    for sc in scenarios:
        load_scenario(sc)  # refuse a bad file before any run starts
    t0 = time.perf_counter()
    runs = run_parallel(scenarios, args.jobs)
    elapsed = time.perf_counter() - t0
    out = Path(args.out)
    print(_reports(runs, out, "rrr3 offline: paper matrix"))
    print(f"offline: {len(runs)} runs in {elapsed:.1f} s; report in {out}/metrics.md", file=sys.stderr)
    return 0


def _progress(i: int, n: int, text: str) -> None:
    """A progress bar on a terminal; one plain line per step when stderr is a file or a pipe."""
    if not sys.stderr.isatty():
        print(f"[{i}/{n}] {text}", file=sys.stderr, flush=True)
        return
    width = 30
    filled = round(width * i / n) if n else width
    print(f"\r[{'#' * filled}{'.' * (width - filled)}] {i}/{n} {text:<60}", end="" if i < n else "\n",
          file=sys.stderr, flush=True)


ROS_TABLE = ["| scenario | status | samples | max abs diff q (rad) | max abs diff tau (Nm) | messages not as published "
             "| wall (s) | domain |", "|---|---|---|---|---|---|---|---|"]


def _read_back(sc: Scenario, mcap: str) -> tuple[RunData, dict[str, float]]:
    """A finished run's recording as RunData, and its comparison with the offline run of its scenario."""
    from rrr3_bringup.analysis import compare, load_run

    run = load_run(Path(mcap), sc.name)
    return run, compare(run, run_offline(load_scenario(sc), n_samples=max(len(run), 1)))


def check_lockstep(res: RunResult, d: dict[str, float], n_read: int) -> None:
    """A lockstep run is the offline loop: one that differs from it (or whose recording lacks samples) was
    disturbed in a way no node saw, and is not 'completed'. Marks it `degraded`, in its summary.json too."""
    if res.status != "completed" or (d["max_abs_diff_q"] == 0 and d["max_abs_diff_tau_cmd"] == 0
                                     and n_read == res.n_samples):
        return
    res.reasons.append(f"differs from the offline run: max |dq| {d['max_abs_diff_q']:.3g} rad, max |dtau| "
                       f"{d['max_abs_diff_tau_cmd']:.3g} N m over {n_read} of {res.n_samples} samples")
    res.status, res.message = "degraded", "; ".join(res.reasons)
    (Path(res.folder) / "summary.json").write_text(json.dumps(asdict(res), indent=2))


def _ros(args: argparse.Namespace) -> int:
    """The main job: the matrix (or given scenarios) through the ROS nodes, recorded, then the report.

    Lockstep: two runs at a time, and each run's recording is read back and compared with offline in worker
    processes as soon as the run ends, while the next runs go on (its result cannot depend on the load).
    Realtime: one run at a time, read back after the last (a realtime loop keeps a core busy; anything beside
    it costs it fresh commands). Exit status 0 when every run is 'completed' (or 'singular': the scenario's
    physics), else 1."""
    from rrr3_bringup.experiment import interrupt

    def stop(signum: int, _frame: object) -> None:  # Ctrl-C or SIGTERM: stop the nodes, report what ran
        print(f"rrr3: {signal.Signals(signum).name}: stopping the runs", file=sys.stderr, flush=True)
        interrupt()

    # Only while the runs go on: a caller's own handlers (rrr3 driven from Python) are back afterwards.
    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _paper_runs(args)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _paper_runs(args: argparse.Namespace) -> int:
    """_ros's runs, read-backs and report (its signal handlers installed)."""
    from rrr3_bringup.experiment import run_scenarios

    scenarios = [parse_scenario_name(n) for n in args.scenario] if args.scenario else paper_matrix(False)
    if args.gravity and not args.scenario:
        scenarios += paper_matrix(True)
    out = Path(args.out)
    fixed_domain = args.domain is not None or bool(os.environ.get("ROS_DOMAIN_ID", "").strip())
    realtime = args.mode == "realtime"
    jobs = args.jobs if args.jobs is not None else (1 if fixed_domain or realtime else min(2, os.cpu_count() or 1))
    by_name = {sc.name: sc for sc in scenarios}
    done: list[RunResult] = []
    # Spawned, not forked: the runner's threads are running when the first worker starts.
    readers = ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=multiprocessing.get_context("spawn"))
    read_back: dict[str, Future[tuple[RunData, dict[str, float]]]] = {}
    later: list[RunResult] = []  # realtime: read back once the loop no longer runs

    def started(name: str, domain: int) -> None:
        print(f"rrr3: {name}: ROS_DOMAIN_ID={domain} ({args.mode}, {args.layout})", file=sys.stderr, flush=True)

    def finished(res: RunResult) -> None:
        done.append(res)
        if res.status != "failed":
            if realtime:
                later.append(res)
            else:
                read_back[res.name] = readers.submit(_read_back, by_name[res.name], str(res.mcap))
        _progress(len(done), len(scenarios), f"{res.name}: {res.status} ({res.wall_s:.1f} s)")

    t0 = time.perf_counter()
    with readers:
        results = run_scenarios(scenarios, out / "runs", jobs=jobs, on_done=finished, on_start=started,
                                mode=args.mode, duration=args.duration, domain_id=args.domain, layout=args.layout)
        elapsed = time.perf_counter() - t0
        for res in later:
            read_back[res.name] = readers.submit(_read_back, by_name[res.name], str(res.mcap))
        runs: list[RunData] = []
        lines = list(ROS_TABLE)
        for sc, res in zip(scenarios, results, strict=True):
            delivery = ", ".join(f"{t} " + " ".join(f"{k} {v}" for k, v in d.items() if v)
                                 for t, d in res.delivery().items()) or "0"
            if res.status == "failed":
                print(f"rrr3: {sc.name} failed: {res.message}", file=sys.stderr)
                lines.append(f"| {sc.name} | failed | | | | {delivery} | {res.wall_s:.1f} | {res.domain_id} |")
                continue
            run, d = read_back[sc.name].result()
            if args.mode == "lockstep":
                check_lockstep(res, d, len(run))
            runs.append(replace(run, status=res.status, message=res.message))
            lines.append(f"| {sc.name} | {res.status} | {len(run)} | {d['max_abs_diff_q']:.3g} | "
                         f"{d['max_abs_diff_tau_cmd']:.3g} | {delivery} | {res.wall_s:.1f} | {res.domain_id} |")
            if res.status == "degraded":
                print(f"rrr3: {sc.name} degraded: {res.message}", file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    text = _reports(runs, out, f"rrr3 through ROS ({args.mode})") if runs else ""
    (out / "ros_vs_offline.md").write_text("# ROS run vs offline runner, same scenario\n\n" + "\n".join(lines) + "\n")
    print(text)
    print("\n".join(lines))
    bad = [r for r in results if r.status not in ("completed", "singular")]
    print(f"{len(results)} runs through ROS in {elapsed:.0f} s ({jobs} at a time, {args.layout}), report "
          f"{time.perf_counter() - t0 - elapsed:.0f} s more; {len(bad)} not completed; report in {out}/metrics.md",
          file=sys.stderr)
    return 1 if bad else 0


ANSWERS = ("/joint_commands", "/afc_estimate")  # the controller's: one per sample answered


def judged(run: RunData, path: Path) -> RunData:
    """The run with the status its recording supports. In a runner's folder (summary.json beside run.mcap):
    the runner's status and reasons, which count what every node saw. Else from the recording alone:
    'failed' without samples; 'degraded' when a message was refused or lacks (realtime: commands lacking on
    more than 1% of samples), naming the counts; else 'completed'."""
    summary = path.parent / "summary.json"
    if path.name == "run.mcap" and summary.is_file():
        try:
            given = json.loads(summary.read_text())
            return replace(run, status=str(given["status"]), message=str(given["message"]))
        except (ValueError, KeyError, TypeError):
            pass  # unreadable: judge the recording itself
    if not len(run):
        return run
    # Realtime: a sample goes unanswered on a stale tick, which a run that held its rate may have.
    allowed = (1.0 - REALTIME_MIN_FRESH) * len(run) if run.meta.get("mode") == "realtime" else 0.0
    audit = {t: {k: v for k, v in c.items() if not (k == "missing" and t in ANSWERS and v <= allowed)}
             for t, c in run.audit.items()}
    lacking = replace(run, audit=audit).audit_summary()
    return replace(run, status="degraded", message=f"refused or lacking: {lacking}") if lacking else run


def _analyse(args: argparse.Namespace) -> int:
    """Report (tables, figures, loop diagnostics) from recordings; with --offline, the comparison too.

    Each run's status is what its recording supports (`judged`). Exit status 1 if a recording holds no plant
    sample (its row reads n/a) or any run is not 'completed' (or 'singular'), else 0."""
    from rrr3_bringup.analysis import compare, load_run, loop_diagnostics
    from rrr3_bringup.report import loop_figure

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    lines = ["| run | samples | max abs diff q (rad) | max abs diff tau (Nm) |", "|---|---|---|---|"]
    for f in args.recording:
        path = Path(f).resolve()
        run = judged(load_run(path), path)  # named by its rrr3.scenario, else its folder (run.mcap) or file name
        runs.append(run)
        if not len(run):
            print(f"rrr3 analyse: {run.name}: {run.message}", file=sys.stderr)
        elif run.audit_summary():
            print(f"rrr3 analyse: {run.name}: refused or lacking: {run.audit_summary()}", file=sys.stderr)
        try:
            period = float(run.meta.get("period_ns", "1e6")) * 1e-9
            loop_figure(run.name, loop_diagnostics(path), period, out)
        except ValueError as exc:
            print(f"rrr3 analyse: {run.name}: no loop diagnostics: {exc}", file=sys.stderr)
        if args.offline:
            params = path.parent / "params.yaml"
            if not params.is_file():
                raise ValueError(f"--offline needs the run's params.yaml beside '{path}'")
            off = run_offline(load_scenario(Scenario(run.name, (params,))), n_samples=max(len(run), 1))
            d = compare(run, off)
            lines.append(f"| {run.name} | {len(run)} | {d['max_abs_diff_q']:.3g} | {d['max_abs_diff_tau_cmd']:.3g} |")
    write_report(runs, out, "rrr3 analysis of recordings")
    print((out / "metrics.md").read_text().split("\n## Figures")[0])  # the tables and notes, not the figure list
    if args.offline:
        (out / "ros_vs_offline.md").write_text("\n".join(lines) + "\n")
        print("\n".join(lines))
    return 1 if any(not len(r) or r.status not in ("completed", "singular") for r in runs) else 0


def parameter_tables() -> str:
    """Every node's parameter table (name, default, allowed values, meaning), from the nodes' schemas."""
    from rrr3_bag.playback_node import PlayerParams
    from rrr3_bag.recorder_node import RecorderParams
    from rrr3_control.controller_params import ControllerParams
    from rrr3_ros.param_spec import markdown_table
    from rrr3_sim.plant_params import PlantParams
    from rrr3_trajectory.trajectory_params import TrajectoryParams

    schemas = (("plant_node", PlantParams), ("controller_node", ControllerParams),
               ("trajectory_node", TrajectoryParams), ("recorder", RecorderParams), ("playback_node", PlayerParams))
    return "\n\n".join(markdown_table(node, schema.specs()) for node, schema in schemas) + "\n"


def _params(_args: argparse.Namespace) -> int:
    print(parameter_tables(), end="")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="rrr3", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    off = sub.add_parser("offline", help="run the paper matrix (or given scenarios) without ROS and write the report")
    off.add_argument("scenario", nargs="*", help="names like triangle-constant-pid_afc[-gravity]; default: all")
    off.add_argument("--gravity", action="store_true", help="also run the second set with gravity along -y")
    off.add_argument("--out", default="results/offline", help="results folder (default results/offline)")
    off.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel runs (default: cores)")
    off.set_defaults(func=_offline)
    ros = sub.add_parser("paper", help="the paper matrix (or given scenarios) through the ROS nodes, recorded to "
                         "MCAP, then the report and the comparison with the offline runner (the main job)")
    ros.add_argument("scenario", nargs="*", help="names like triangle-constant-pid_afc[-gravity]; default: all")
    ros.add_argument("--gravity", action="store_true", help="also run the second set with gravity along -y")
    ros.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    ros.add_argument("--layout", choices=("composed", "separate"), default="composed",
                     help="composed: the loop's nodes and the recorder in one process (default); separate: one "
                     "process per node, as ros2 run starts them")
    ros.add_argument("--duration", type=float, default=0.0, help="stop each run at this sim time (0: path end)")
    ros.add_argument("--domain", type=int, default=None,
                     help="ROS domain of every run (default: $ROS_DOMAIN_ID, else a fresh domain per run)")
    ros.add_argument("--jobs", type=int, default=None,
                     help="runs at a time, each on its own domain (default: 2; 1 with a fixed domain or in realtime)")
    ros.add_argument("--out", default="results/paper", help="results folder (default results/paper)")
    ros.set_defaults(func=_ros)
    ana = sub.add_parser("analyse", help="metrics, figures and loop diagnostics from MCAP recordings")
    ana.add_argument("recording", nargs="+", help="run.mcap files (a run folder's params.yaml is used by --offline)")
    ana.add_argument("--offline", action="store_true", help="compare each run with the offline runner")
    ana.add_argument("--out", default="results/analysis", help="results folder (default results/analysis)")
    ana.set_defaults(func=_analyse)
    register_study(sub)  # rrr3 study STUDY.yaml (rrr3_bringup.study)
    par = sub.add_parser("params", help="print every node's parameter table (from the schemas), as docs/parameters.md")
    par.set_defaults(func=_params)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, OSError) as exc:
        print(f"rrr3 {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
