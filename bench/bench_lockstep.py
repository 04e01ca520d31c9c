"""The ROS loop's speed and timing beside its transport, in one run (a benchmark: figures, no pass/fail).

Usage (after ``. scripts/env.sh``)::

    python bench/bench_lockstep.py [--sim-seconds 5] [--pingpong-seconds 5] [--realtime-seconds 60]
                                   [--pairs 4] [--startup-runs 3] [--scenario triangle-constant-pid_afc] [--workdir DIR]

Each part on its own isolated ROS graph (fresh ROS_DOMAIN_ID, localhost discovery):

(a) lockstep, separate processes: plant_node, controller_node, trajectory_node as ``ros2 run`` starts them,
    for ``--sim-seconds``; ticks/s = samples / wall time of the run (the plant's own count). Every part has
    the runner's transport: localhost discovery, under which rmw_fastrtps uses Fast DDS's shared memory
    between processes (and UDP on 127.0.0.1 where a reader asks for it).
(b) the bare two-process ping-pong with the plant's message set (bench/pingpong_nodes.py: messages built once,
    no work; the same executor): round trips/s, and (a) / (b). (a) and (b) run in turn ``--pairs`` times (4),
    which goes first alternating: each pair's ratio, then their median and range. For each, the CPU time
    (user + system, all threads) each process spends per tick or round trip, sampled over CPU_WINDOW_S of
    the steady run: what the two cores do between processes.
(c) lockstep, composed: the same three nodes in one loop_container process; with and without the recorder.
(d) the main job's start-up: a recorded composed run of one sample through the runner, wall time from
    start to the end of the run (what each of the paper's 12 runs pays beyond its simulated time).
(e) realtime, composed, recorded, for ``--realtime-seconds``: plant tick period and its error against 1 ms,
    share of ticks with a fresh command, missed deadlines, sensor-to-command latency (the controller's);
    the loop's thread polls instead of sleeping (realtime_poll, the runner's choice for a composed loop).
(f) realtime as (e) without the recorder (loop_container with the three nodes only): what the recorder costs.

Absolute figures depend on the machine and its load (printed at start and end); compare the ratios.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

from rrr3_bringup.experiment import run_scenario
from rrr3_bringup.matrix import parse_scenario_name
from rrr3_ros.launch import LaunchError, NodeProcess, find_executable, isolated_env
from rrr3_ros.node_main import READY_TEXT

HERE = Path(__file__).resolve().parent
CPU_WINDOW_S = 1.5  # steady part of a run over which each process's CPU time is sampled (10 ms clock ticks)
RATE_LINE = re.compile(r"round trips/s: ([0-9.]+)")
NODES = (("rrr3_control", "controller_node"), ("rrr3_trajectory", "trajectory_node"), ("rrr3_sim", "plant_node"))


def _positive(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return value


def _plant_overrides(workdir: Path, tag: str, seconds: float, mode: str, readers: int, poll: float = 0.0) -> Path:
    """A parameter layer for the run: duration, stats files, readers to wait for, realtime polling."""
    f = workdir / f"{tag}.yaml"
    f.write_text(
        f"plant_node:\n  ros__parameters:\n    duration: {seconds}\n    timing_mode: {mode}\n"
        f"    realtime_poll: {poll}\n"
        f"    min_subscribers: {readers}\n    stats_file: {workdir / (tag + '_plant.json')}\n"
        f"controller_node:\n  ros__parameters:\n    timing_mode: {mode}\n"
        f"    stats_file: {workdir / (tag + '_controller.json')}\n"
        f"trajectory_node:\n  ros__parameters:\n    timing_mode: {mode}\n"
        f"    stats_file: {workdir / (tag + '_trajectory.json')}\n")
    return f


def _stats(workdir: Path, tag: str) -> dict[str, dict]:
    return {k: json.loads((workdir / f"{tag}_{k}.json").read_text()) for k in ("plant", "controller")}


def _cpu_s(pid: int) -> float:
    """CPU time (user + system, every thread) of process `pid` so far, s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class CpuWindow(threading.Thread):
    """Once `started` says the run is under way (and 0.3 s more), each process's CPU seconds per wall second
    over CPU_WINDOW_S; empty if a process ended first (the run was too short to sample)."""

    def __init__(self, procs: dict[str, NodeProcess], started: NodeProcess, text: str) -> None:
        super().__init__(daemon=True)
        self.procs, self.started, self.text = procs, started, text
        self.cores: dict[str, float] = {}

    def run(self) -> None:
        try:
            self.started.wait_for_log(self.text, timeout=120.0)
            time.sleep(0.3)
            t0, c0 = time.monotonic(), {n: _cpu_s(p.pid) for n, p in self.procs.items()}
            time.sleep(CPU_WINDOW_S)
            c1, dt = {n: _cpu_s(p.pid) for n, p in self.procs.items()}, time.monotonic() - t0
        except (OSError, LaunchError):
            return
        if all(p.poll() is None for p in self.procs.values()):
            self.cores = {n: (c1[n] - c0[n]) / dt for n in c0}

    def per(self, rate: float, unit: str) -> str:
        """The CPU time per `unit` (a tick, a round trip) at `rate` per second, per process."""
        if not self.cores:
            return "CPU not sampled (run too short)"
        return f"CPU per {unit}: " + ", ".join(f"{n} {1e6 * c / rate:.0f} us" for n, c in self.cores.items())


def lockstep_separate(workdir: Path, scenario: str, seconds: float) -> tuple[dict[str, dict], CpuWindow]:
    files = [*parse_scenario_name(scenario).param_files, _plant_overrides(workdir, "sep", seconds, "lockstep", 2)]
    env = isolated_env()  # the runner's graph: fresh domain, localhost discovery
    procs = {exe: NodeProcess.from_package(pkg, exe, workdir / f"sep_{exe}.log", env=env, params_files=files)
             for pkg, exe in NODES}
    cpu = CpuWindow({n.split("_")[0]: p for n, p in procs.items()}, procs["plant_node"], "loop wired")
    cpu.start()
    try:
        code = procs["plant_node"].wait(timeout=120 + 20 * seconds)
        if code != 0:
            raise RuntimeError(f"plant_node exited with {code}:\n{procs['plant_node'].log_tail()}")
    finally:
        for p in procs.values():
            p.stop(timeout=10.0)
    cpu.join()
    return _stats(workdir, "sep"), cpu


def lockstep_composed(workdir: Path, scenario: str, seconds: float, record: bool,
                      mode: str = "lockstep") -> dict[str, dict]:
    tag = ("comp_rec" if record else "comp") + ("_rt" if mode == "realtime" else "")
    poll = 0.002 if mode == "realtime" else 0.0  # as the runner's composed realtime
    files = [*parse_scenario_name(scenario).param_files, _plant_overrides(workdir, tag, seconds, mode, 2, poll)]
    nodes = "plant_node,controller_node,trajectory_node"
    if record:
        rec = workdir / f"{tag}_recorder.yaml"
        rec.write_text(f"recorder:\n  ros__parameters:\n    output: {workdir / (tag + '.mcap')}\n    overwrite: true\n"
                       "    topics: [/joint_states, /joint_accelerations, /joint_setpoint, /desired_pose, "
                       "/joint_commands, /platform_pose, /disturbance, /joint_states_true, /afc_estimate]\n")
        files.append(rec)
        nodes += ",recorder"
    env = isolated_env()  # the runner's graph: fresh domain, localhost discovery
    exe = find_executable("rrr3_bringup", "loop_container", env)
    with NodeProcess([exe, "--nodes", nodes], workdir / f"{tag}.log", env=env, params_files=files) as proc:
        code = proc.wait(timeout=120 + 20 * seconds)
        if code != 0:
            raise RuntimeError(f"loop_container exited with {code}:\n{proc.log_tail()}")
    return _stats(workdir, tag)


def pingpong(workdir: Path, seconds: float) -> tuple[float, CpuWindow]:
    """Round trips/s of the bare ping-pong with the plant's message set, and its processes' CPU."""
    env = isolated_env()  # the runner's graph: fresh domain, localhost discovery
    script = [sys.executable, str(HERE / "pingpong_nodes.py")]
    with NodeProcess([*script, "pong", "--set", "plant"], workdir / "pong.log", env=env) as pong:
        pong.wait_for_log(READY_TEXT, timeout=60.0)
        with NodeProcess([*script, "ping", "--set", "plant"], workdir / "ping.log", env=env,
                         parameters={"seconds": seconds}) as ping:
            cpu = CpuWindow({"ping": ping, "pong": pong}, ping, READY_TEXT)
            cpu.start()
            ping.wait(timeout=seconds + 60.0)
            cpu.join()
            match = RATE_LINE.search(ping.log_text())
            if match is None:
                raise RuntimeError(f"ping printed no rate:\n{ping.log_tail()}")
            return float(match.group(1)), cpu


def _ms(seconds: float) -> str:
    return f"{1e3 * seconds:.3f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-seconds", type=_positive, default=5.0, help="lockstep sim time per run, s")
    parser.add_argument("--pingpong-seconds", type=_positive, default=5.0, help="wall time of the ping-pong, s")
    parser.add_argument("--realtime-seconds", type=float, default=60.0, help="realtime run, s (0 = skip)")
    parser.add_argument("--pairs", type=int, default=4, help="(a), (b) in turn this often (even: each first as often)")
    parser.add_argument("--startup-runs", type=int, default=3, help="one-sample runs timed for the start-up")
    parser.add_argument("--scenario", default="triangle-constant-pid_afc", help="paper scenario")
    parser.add_argument("--workdir", type=Path, default=None, help="keep logs and stats here")
    args = parser.parse_args()
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="rrr3_bench_lockstep_"))
    workdir.mkdir(parents=True, exist_ok=True)
    print("load average (1, 5, 15 min) at start: {:.2f} {:.2f} {:.2f} on {} cores".format(
        *os.getloadavg(), os.cpu_count()), flush=True)

    pairs = []  # (a) and (b) in turn: the machine's speed drifts over minutes, a pair shares its moment
    for i in range(args.pairs):
        # Which goes first alternates: the second of two back-to-back runs was often the faster one here.
        if i % 2:
            bare, bare_cpu = pingpong(workdir, args.pingpong_seconds)
            stats, sep_cpu = lockstep_separate(workdir, args.scenario, args.sim_seconds)
        else:
            stats, sep_cpu = lockstep_separate(workdir, args.scenario, args.sim_seconds)
            bare, bare_cpu = pingpong(workdir, args.pingpong_seconds)
        sep = stats["plant"]["ticks_per_s"]
        pairs.append((sep, bare))
        print(f"(a) lockstep, separate processes: {sep:8.1f} ticks/s; (b) bare two-process ping-pong, plant's "
              f"message set: {bare:8.1f} round trips/s; (a) / (b) = {sep / bare:.3f}  [pair {i + 1}, "
              f"{'(b) first' if i % 2 else '(a) first'}]\n    (a) {sep_cpu.per(sep, 'tick')}; "
              f"(b) {bare_cpu.per(bare, 'round trip')}", flush=True)
    ratios = sorted(a / b for a, b in pairs)
    print(f"(a) / (b) over {len(pairs)} pairs: median {statistics.median(ratios):.3f}, "
          f"range {ratios[0]:.3f}-{ratios[-1]:.3f}", flush=True)
    comp = lockstep_composed(workdir, args.scenario, args.sim_seconds, record=False)
    comp_rec = lockstep_composed(workdir, args.scenario, args.sim_seconds, record=True)
    print(f"(c) lockstep, composed: {comp['plant']['ticks_per_s']:8.1f} ticks/s "
          f"({comp['plant']['ticks_per_s'] / 1000:.1f}x real time); with the recorder in the process: "
          f"{comp_rec['plant']['ticks_per_s']:8.1f} ticks/s; controller compute mean "
          f"{_ms(comp['controller']['compute_mean_s'])}", flush=True)

    sc = parse_scenario_name(args.scenario)
    walls = []
    for i in range(args.startup_runs):
        res = run_scenario(sc, workdir / f"startup{i}", duration=0.001)
        if res.status != "completed":
            raise RuntimeError(f"start-up run: {res.status}: {res.message}")
        walls.append(res.wall_s)
    print(f"(d) main job, one recorded composed run of 2 samples, wall from start to end: "
          f"{', '.join(f'{w:.2f}' for w in walls)} s (median {sorted(walls)[len(walls) // 2]:.2f} s)", flush=True)

    if args.realtime_seconds > 0:
        res = run_scenario(sc, workdir / "realtime", mode="realtime", duration=args.realtime_seconds)
        plant, ctrl = res.nodes["plant_node"], res.nodes["controller_node"]
        rt = plant["realtime"]
        ticks = plant["fresh_commands"] + plant["stale_ticks"]
        print(f"(e) realtime 1 kHz, composed, recorded, {args.realtime_seconds} s, "
              f"polling: status {res.status}"
              f"{' (' + res.message + ')' if res.reasons else ''}\n"
              f"    plant: {rt['ticks']} ticks on time of {ticks} periods; period p50 {_ms(rt['period_p50_s'])}, "
              f"p99 {_ms(rt['period_p99_s'])}, max {_ms(rt['period_max_s'])}; |period - 1 ms| p99 "
              f"{_ms(rt['period_error_p99_s'])}; lateness p99 {_ms(rt['late_p99_s'])}; missed deadlines "
              f"{rt['missed_deadlines']} ({100 * rt['missed_deadlines'] / max(ticks, 1):.2f}%)\n"
              f"    fresh command on {100 * plant['fresh_commands'] / max(ticks, 1):.2f}% of ticks; safe stops "
              f"{plant['safe_stops']}\n"
              f"    controller: sensor-to-command latency p50 {_ms(ctrl['loop']['latency_p50_s'])}, "
              f"p99 {_ms(ctrl['loop']['latency_p99_s'])}, max {_ms(ctrl['loop']['latency_max_s'])}; "
              f"compute mean {_ms(ctrl['loop']['compute_mean_s'])}", flush=True)
        bare_rt = lockstep_composed(workdir, args.scenario, args.realtime_seconds, record=False, mode="realtime")
        p, c = bare_rt["plant"], bare_rt["controller"]
        print(f"(f) the same without the recorder: fresh command on "
              f"{100 * p['fresh_commands'] / max(p['fresh_commands'] + p['stale_ticks'], 1):.2f}% of ticks; "
              f"missed deadlines {p['realtime']['missed_deadlines']}; latency p50 {_ms(c['loop']['latency_p50_s'])}, "
              f"p99 {_ms(c['loop']['latency_p99_s'])}", flush=True)
    print("load average at end: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    print(f"work directory: {workdir}")


if __name__ == "__main__":
    main()
