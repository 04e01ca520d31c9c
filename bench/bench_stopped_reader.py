"""A recorder in its own process stopped (SIGSTOP) beside a running loop: does the loop wait for it?
(a benchmark: figures, no pass/fail).

Usage (after ``. scripts/env.sh``)::

    python bench/bench_stopped_reader.py [--runs 3] [--stop 4] [--mode realtime] [--workdir DIR]

Each run, on its own isolated graph: recorder_node (its own process), then controller_node,
trajectory_node and plant_node in separate processes (``--mode``, 8 s of path), the recorder stopped for
``--stop`` s one second after the plant starts. Two recorders in turn:

* ``udp``: recorder_node as shipped: its readers receive over UDP (rrr3_bag.transport);
* ``shm``: the same recorder given a Fast DDS profile of its own without the reader locators, so that it
  receives over shared memory like any other reader on this host.

Prints per run the plant's missed deadlines, its longest period, the ticks without a fresh command and the
safe stops (realtime), or its ticks/s and longest wait (lockstep), and what the recorder kept.
"""

from __future__ import annotations

import argparse
import json
import signal
import tempfile
import time
from pathlib import Path

from bench_lockstep import NODES  # the loop's three nodes, the plant last
from rrr3_bag.mcap_bag import open_recording
from rrr3_bringup.matrix import parse_scenario_name
from rrr3_ros.launch import NodeProcess, isolated_env

SHM_PROFILE = ('<?xml version="1.0" encoding="UTF-8" ?>\n<dds xmlns="http://www.eprosima.com"><profiles>'
               '<participant profile_name="own" is_default_profile="true"><rtps/></participant></profiles></dds>\n')


def one_run(workdir: Path, tag: str, mode: str, stop: float, shm: bool) -> dict[str, object]:
    files = list(parse_scenario_name("triangle-constant-pid_afc").param_files)
    layer = workdir / f"{tag}.yaml"
    layer.write_text("\n".join(
        [f"{n}:\n  ros__parameters:\n    timing_mode: {mode}" for n in ("controller_node", "trajectory_node")]
        + [f"plant_node:\n  ros__parameters:\n    timing_mode: {mode}\n    duration: 8.0\n    min_subscribers: 2\n"
           f"    stats_file: {workdir / (tag + '_plant.json')}",
           f"recorder:\n  ros__parameters:\n    output: {workdir / (tag + '.mcap')}\n    overwrite: true\n"
           "    topics: [/joint_states, /joint_accelerations, /joint_setpoint, /joint_commands]\n"]))
    env = isolated_env()
    rec_env = dict(env)
    if shm:
        profile = workdir / "own_profile.xml"
        profile.write_text(SHM_PROFILE)
        rec_env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
    recorder = NodeProcess.from_package("rrr3_bag", "recorder_node", workdir / f"{tag}_recorder.log", env=rec_env,
                                        params_files=[layer])
    procs = []
    try:
        recorder.wait_for_log("ready: spinning", timeout=60.0)
        procs = [NodeProcess.from_package(p, e, workdir / f"{tag}_{e}.log", env=env, params_files=[*files, layer])
                 for p, e in NODES]
        procs[-1].wait_for_log("loop wired", timeout=60.0)
        time.sleep(1.0)
        recorder.send_signal(signal.SIGSTOP)
        time.sleep(stop)
        recorder.send_signal(signal.SIGCONT)
        code = procs[-1].wait(timeout=120.0)
    finally:
        for p in procs:
            p.stop(timeout=10.0)
        recorder.send_signal(signal.SIGCONT)
        recorder.stop(timeout=20.0)
    plant = json.loads((workdir / f"{tag}_plant.json").read_text())
    with open_recording(workdir / f"{tag}.mcap") as rec:
        kept = rec.counts().get("/joint_states", 0)
    return {"exit": code, "plant": plant, "recorded": kept}


def describe(mode: str, res: dict[str, object]) -> str:
    plant = res["plant"]
    assert isinstance(plant, dict)
    kept = f"recorder kept {res['recorded']} of {plant['published']['/joint_states']} joint_states"
    if mode == "realtime":
        rt = plant["realtime"]
        return (f"missed deadlines {rt['missed_deadlines']}, longest period {1e3 * rt['period_max_s']:.1f} ms, "
                f"ticks without a fresh command {plant['stale_ticks']}, safe stops {plant['safe_stops']}; {kept}")
    return f"{plant['ticks_per_s']} ticks/s, state {plant['state']}; {kept}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="runs of each recorder, in turn")
    parser.add_argument("--stop", type=float, default=4.0, help="how long the recorder is stopped, s")
    parser.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    parser.add_argument("--workdir", type=Path, default=None, help="keep logs, stats and recordings here")
    args = parser.parse_args()
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="rrr3_bench_stopped_reader_"))
    workdir.mkdir(parents=True, exist_ok=True)
    print(f"{args.mode}, separate processes, recorder stopped {args.stop} s from 1 s after the start (8 s path)")
    for i in range(args.runs):
        for kind in ("udp", "shm"):
            res = one_run(workdir, f"{kind}{i}", args.mode, args.stop, kind == "shm")
            print(f"  run {i + 1} {kind}: {describe(args.mode, res)}", flush=True)
    print(f"work directory: {workdir}")


if __name__ == "__main__":
    main()
