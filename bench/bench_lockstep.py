"""Lockstep loop speed of the rrr3 node suite beside a bare ping-pong, a per-node profile, realtime jitter.

Usage (after ``. scripts/env.sh``)::

    python bench/bench_lockstep.py [--sim-seconds 3] [--pingpong-seconds 3] [--profile-seconds 2]
                                   [--realtime-seconds 60] [--realtime-scenario triangle-none-pid]
                                   [--executor single|events] [--no-controller-sim-time] [--top 8] [--workdir DIR]

One run, four parts, each on its own isolated ROS graph (fresh ROS_DOMAIN_ID, localhost discovery):

a) lockstep: plant_node + controller_node + trajectory_node (paper scenario triangle-constant-pid_afc)
   for ``--sim-seconds`` of sim time; ticks/s = 1 / mean command period from the controller's stats_file.
b) bare ping-pong (bench/pingpong_nodes.py, same executor and messages, no work): 'pair' = one
   joint_states out, one joint_commands back; 'plant' = the plant's five messages out, the
   controller's two back. Prints suite / bare ratios.
profile: the lockstep graph again with every node under ``python -m cProfile -o`` (run as
   ``python -m <package>.<node>``); top functions by own time, rrr3 functions by cumulative time.
c) realtime: the three nodes on wall-clock timers at 1 kHz for ``--realtime-seconds`` (0 skips it) on
   ``--realtime-scenario`` (default triangle-none-pid; a run that reaches a singularity is reported, not fatal);
   period p50/p99/max, missed deadlines (period > 1.5 T) and latency from the controller's stats_file.

Logs, stats files and .prof files stay in the work directory (printed at the end).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pstats
import re
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from rrr3_bringup.matrix import parse_scenario_name
from rrr3_ros.launch import NodeProcess, ParamValue, isolated_env
from rrr3_ros.node_main import EXECUTOR_ENV, EXECUTORS, READY_TEXT

HERE = Path(__file__).resolve().parent
SCENARIO = ("triangle", "constant", "pid_afc")
EXIT_SINGULAR = 3  # plant_node's status when the motion reaches the singularity margin
RATE_LINE = re.compile(r"round trips/s: ([0-9.]+)")


@dataclass(frozen=True)
class NodeRole:
    key: str  # short name for files and tables
    package: str
    executable: str

    @property
    def module(self) -> str:
        return f"{self.package}.{self.executable}"


PLANT = NodeRole("plant", "rrr3_sim", "plant_node")
CONTROLLER = NodeRole("controller", "rrr3_control", "controller_node")
TRAJECTORY = NodeRole("trajectory", "rrr3_trajectory", "trajectory_node")


def _positive(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return value


def _non_negative(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text!r}")
    return value


def _start(role: NodeRole, workdir: Path, tag: str, env: dict[str, str], params: dict[str, ParamValue],
           profile: bool, files: tuple[Path, ...]) -> NodeProcess:
    """One suite node with the scenario's parameter ``files``; under cProfile when ``profile``."""
    stats = {"stats_file": str(workdir / f"{tag}_{role.key}.json")}
    log = workdir / f"{tag}_{role.key}.log"
    if profile:
        prof = workdir / f"{tag}_{role.key}.prof"
        argv = [sys.executable, "-m", "cProfile", "-o", str(prof), "-m", role.module]
        return NodeProcess(argv, log, params_files=files, parameters=params | stats, env=env)
    return NodeProcess.from_package(role.package, role.executable, log, params_files=files,
                                    parameters=params | stats, env=env)


def run_graph(workdir: Path, tag: str, mode: str, seconds: float, profile: bool = False, executor: str = "single",
              controller_sim_time: bool = True, name: str = "-".join(SCENARIO),
              exit_ok: tuple[int, ...] = (0,)) -> dict[str, dict]:
    """Run plant, controller, trajectory until the plant reaches ``seconds`` of sim time; their stats.

    lockstep: the plant starts last (it waits for its readers anyway). realtime: plant, controller, then
    trajectory, each once the previous one spins, so the path's t = 0 (the trajectory's first tick) finds
    the plant braked at rest on the first vertex instead of seconds behind a running setpoint.
    ``name``: the paper scenario; ``exit_ok``: plant exit statuses accepted (3 = stopped at a singularity).
    """
    files = parse_scenario_name(name).param_files
    env = isolated_env() | {EXECUTOR_ENV: executor}
    lockstep = mode == "lockstep"
    common: dict[str, ParamValue] = {"timing_mode": mode}
    follower = common | {"use_sim_time": lockstep}
    controller = common | {"use_sim_time": lockstep and controller_sim_time}
    plant_params = common | {"duration": seconds}
    order = ((CONTROLLER, controller), (TRAJECTORY, follower), (PLANT, plant_params)) if lockstep else (
        (PLANT, plant_params), (CONTROLLER, controller), (TRAJECTORY, follower))
    procs: dict[str, NodeProcess] = {}
    try:
        for role, params in order:
            procs[role.key] = _start(role, workdir, tag, env, params, profile, files)
            procs[role.key].wait_for_log(READY_TEXT, timeout=120.0)
        plant = procs[PLANT.key]
        # lockstep under cProfile runs a few times slower; realtime takes >= seconds of wall time.
        status = plant.wait(timeout=60.0 + seconds * (40.0 if profile else 5.0))
        if status not in exit_ok:
            raise RuntimeError(f"{tag}: plant_node exited with {status}:\n{plant.log_tail()}")
    finally:
        codes = {key: p.stop(timeout=10.0) for key, p in reversed(procs.items())}
    bad = {key: code for key, code in codes.items() if code not in (exit_ok if key == PLANT.key else (0,))}
    if bad:
        raise RuntimeError(f"{tag}: nodes exited with {bad}; logs in {workdir}")
    return {r.key: json.loads((workdir / f"{tag}_{r.key}.json").read_text())
            for r in (PLANT, CONTROLLER, TRAJECTORY)}


def run_pingpong(workdir: Path, message_set: str, seconds: float, executor: str = "single") -> float:
    """Round trips/s of the bare ping-pong with ``message_set`` ('pair' or 'plant')."""
    env = isolated_env() | {EXECUTOR_ENV: executor}
    script = [sys.executable, str(HERE / "pingpong_nodes.py")]
    with NodeProcess([*script, "pong", "--set", message_set], workdir / f"pong_{message_set}.log",
                     env=env) as pong:
        pong.wait_for_log(READY_TEXT, timeout=60.0)
        with NodeProcess([*script, "ping", "--set", message_set], workdir / f"ping_{message_set}.log",
                         env=env, parameters={"seconds": seconds}) as ping:
            ping.wait(timeout=seconds + 60.0)
            match = RATE_LINE.search(ping.log_text())
            if match is None:
                raise RuntimeError(f"ping ({message_set}) printed no rate:\n{ping.log_tail()}")
            return float(match.group(1))


def loop_rate(stats: dict) -> float:
    """Ticks/s of the lockstep loop: 1 / mean period between the controller's commands."""
    return 1.0 / float(stats["controller"]["loop"]["period_mean_s"])


def _label(func: tuple[str, int, str]) -> str:
    filename, line, name = func
    if filename == "~":
        return name  # a C function: pstats writes "{method 'x' of 'y' objects}"
    parts = Path(filename).parts
    short = "/".join(parts[-2:]) if len(parts) >= 2 else filename
    return f"{short}:{line}({name})"


def _loop_shares(rows: dict, ticks: int) -> Callable[[tuple], float]:
    """share(f): the fraction of f's cumulative time spent on behalf of the spin loop's hot callers.

    Hot: called at least once a tick, or node_main's spin loop itself; everything else is start-up.
    pstats keeps time per caller edge only: a function called from a cold caller (start-up) and from
    the loop gets its time split by edge, and that split is passed down to its callees in proportion.
    """
    memo: dict[tuple, float] = {f: 1.0 for f in rows if f[2] == "_spin_until_stopped"}  # the loop's root

    def share(f: tuple) -> float:
        if f in memo:
            return memo[f]
        memo[f] = 1.0  # a cycle counts as in the loop
        row = rows.get(f)
        if row is None:
            return 1.0
        if row[1] < ticks:
            memo[f] = 0.0
            return 0.0
        edges = row[4]  # caller -> (primitive calls, calls, own time, cumulative time)
        total = sum(e[3] for e in edges.values())
        if total > 0:
            memo[f] = sum(e[3] * share(c) for c, e in edges.items()) / total
        return memo[f]

    return share


def profile_summary(prof: Path, ticks: int, top: int) -> str:
    """Where one node's time goes: idle wait, start-up, and per tick the hot functions (called >= once a tick).

    Own time ranks everything (rclpy, numpy, rrr3); cumulative time ranks the rrr3 functions, so a
    callback's cost shows with what it calls, without what start-up called (e.g. the JIT compile in
    Plant.warm_up, see _loop_shares). Per-tick figures include cProfile's own overhead.
    """
    st = pstats.Stats(str(prof))
    total = st.total_tt  # type: ignore[attr-defined]
    rows = st.stats  # type: ignore[attr-defined]  # func -> (primitive calls, calls, own time, cumulative, callers)
    wait = sum(v[2] for f, v in rows.items() if f[2] == "<built-in method rclpy._rclpy_pybind11.wait>")
    spin = sum(v[3] for f, v in rows.items() if f[2] == "_spin_until_stopped")
    hot = {f: v for f, v in rows.items() if v[1] >= ticks and f[2] != "<built-in method rclpy._rclpy_pybind11.wait>"}
    own = sorted(hot.items(), key=lambda kv: kv[1][2], reverse=True)[:top]
    in_loop = _loop_shares(rows, ticks)
    ours = sorted(((f, v[1], v[3] * in_loop(f)) for f, v in hot.items() if "/rrr3_" in f[0]),
                  key=lambda row: row[2], reverse=True)[:top]
    us = 1e6 / ticks
    lines = [f"  profiled {total:.2f} s: start-up and shutdown {total - spin:.2f} s, spin loop {spin:.2f} s of which "
             f"idle in rcl wait {wait:.2f} s, busy {spin - wait:.2f} s = {us * (spin - wait):.0f} us/tick "
             f"({ticks} ticks)",
             "  hot functions by own time, us/tick (calls/tick):"]
    lines += [f"    {us * v[2]:8.1f}  ({v[1] / ticks:4.1f})  {_label(f)}" for f, v in own]
    lines.append("  hot rrr3 functions by cumulative time, us/tick (calls/tick):")
    lines += [f"    {us * ct:8.1f}  ({nc / ticks:4.1f})  {_label(f)}" for f, nc, ct in ours]
    return "\n".join(lines)


def _ms(seconds: float) -> str:
    return f"{1e3 * seconds:.3f} ms"


def realtime_summary(stats: dict) -> str:
    loop = stats["controller"]["loop"]
    return (f"  controller ticks {loop['ticks']}, skipped {loop['skipped_ticks']}; period p50 "
            f"{_ms(loop['period_p50_s'])}, p99 {_ms(loop['period_p99_s'])}, max {_ms(loop['period_max_s'])}; "
            f"missed deadlines (> 1.5 T) {loop['missed_deadlines']} "
            f"({100 * loop['missed_deadlines'] / max(loop['ticks'] - 1, 1):.2f}%)\n"
            f"  sensor-to-command latency p50 {_ms(loop['latency_p50_s'])}, p99 {_ms(loop['latency_p99_s'])}, "
            f"max {_ms(loop['latency_max_s'])}; compute mean {_ms(loop['compute_mean_s'])}, "
            f"max {_ms(loop['compute_max_s'])}; plant commands {stats['plant']['commands']}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-seconds", type=_positive, default=3.0, help="lockstep sim time, s")
    parser.add_argument("--pingpong-seconds", type=_positive, default=3.0, help="wall time per ping-pong, s")
    parser.add_argument("--profile-seconds", type=_non_negative, default=2.0,
                        help="sim time of the profiled lockstep run, s (0 = no profile)")
    parser.add_argument("--realtime-seconds", type=_non_negative, default=60.0,
                        help="realtime run length (plant sim time at 1 kHz), s (0 = no realtime run)")
    parser.add_argument("--realtime-scenario", default="triangle-none-pid",
                        help="paper scenario of the realtime run (a dropped tick holds the last command)")
    parser.add_argument("--top", type=int, default=8, help="functions listed per node in the profile")
    parser.add_argument("--executor", choices=EXECUTORS, default="single",
                        help="executor of every node, suite and ping-pong ($RRR3_EXECUTOR)")
    parser.add_argument("--no-controller-sim-time", action="store_true",
                        help="lockstep controller without use_sim_time (no /clock subscription of its own)")
    parser.add_argument("--workdir", type=Path, default=None, help="keep logs/stats/profiles here")
    args = parser.parse_args()
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="rrr3_bench_lockstep_"))
    workdir.mkdir(parents=True, exist_ok=True)

    print("load average (1, 5, 15 min) at start: {:.2f} {:.2f} {:.2f} on {} cores".format(
        *os.getloadavg(), os.cpu_count()), flush=True)
    t0 = time.perf_counter()
    stats = run_graph(workdir, "lockstep", "lockstep", args.sim_seconds, executor=args.executor,
                      controller_sim_time=not args.no_controller_sim_time)
    wall = time.perf_counter() - t0
    suite = loop_rate(stats)
    loop = stats["controller"]["loop"]
    print(f"(a) lockstep suite ({args.executor} executor, controller use_sim_time "
          f"{not args.no_controller_sim_time}), {'-'.join(SCENARIO)}, {args.sim_seconds} s sim: {suite:8.1f} ticks/s "
          f"(period mean {_ms(loop['period_mean_s'])}, p50 {_ms(loop['period_p50_s'])}, "
          f"p99 {_ms(loop['period_p99_s'])}; controller compute mean {_ms(loop['compute_mean_s'])}; "
          f"{loop['ticks']} ticks, {wall:.1f} s wall incl. start-up)", flush=True)
    for message_set in ("pair", "plant"):
        bare = run_pingpong(workdir, message_set, args.pingpong_seconds, args.executor)
        print(f"(b) bare ping-pong '{message_set}': {bare:8.1f} round trips/s; suite / bare = "
              f"{suite / bare:.3f} (bare period {_ms(1 / bare)}, suite overhead "
              f"{_ms(1 / suite - 1 / bare)} per tick)", flush=True)
    if args.profile_seconds > 0:
        prof_stats = run_graph(workdir, "profile", "lockstep", args.profile_seconds, profile=True,
                               executor=args.executor, controller_sim_time=not args.no_controller_sim_time)
        print(f"profile (cProfile, {args.profile_seconds} s sim, "
              f"{loop_rate(prof_stats):.1f} ticks/s under the profiler):")
        for role in (PLANT, CONTROLLER, TRAJECTORY):
            prof = workdir / f"profile_{role.key}.prof"
            print(f" {role.executable}:\n{profile_summary(prof, prof_stats['plant']['commands'], args.top)}")
    if args.realtime_seconds > 0:
        rt = run_graph(workdir, "realtime", "realtime", args.realtime_seconds, executor=args.executor,
                       name=args.realtime_scenario, exit_ok=(0, EXIT_SINGULAR))
        plant = rt["plant"]
        print(f"(c) realtime 1 kHz, {args.realtime_scenario}, {args.realtime_seconds} s asked: plant {plant['state']} "
              f"at sim time {plant['sim_time']:.3f} s {plant['message']}\n{realtime_summary(rt)}")
    print("load average at end: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    print(f"work directory: {workdir}")


if __name__ == "__main__":
    main()
