"""Run a scenario through the ROS nodes, recorded, on its own ROS domain, and say truthfully how it went.

Layouts: `composed` (default: plant, controller, trajectory and recorder in one `loop_container` process
under one executor, the fastest and, being one process, the start-up is one import) or `separate` (one
process per node, as `ros2 run` starts them). The plant ends the run by itself after the path's last sample
(k = 0..n-1, the offline runner's samples), so the recording holds exactly the analysed window; the runner
learns the end from the exit status and checks the rest from what every node and the recorder counted.

Each run leaves a folder: `run.mcap`, `params.yaml` (the exact parameters of every node), `summary.json`
(status, reasons, counts) and the logs. Status:
- `completed`: the plant covered the whole path, no safe stop, no input refused or foreign publisher seen
  by any node, the trajectory finished, every sample recorded with all its topics and the recording holds
  exactly what the nodes published (realtime: the loop also held its rate and the trajectory kept up);
- `degraded`: the run ended, but something of that list did not hold (`reasons` names each, with counts);
- `singular`: the motion reached the singularity margin (the scenario's physics, e.g. PID under gravity);
- `failed`: the loop could not finish (a node failed to start or died, a peer fell silent, a busy domain,
  the time limit); `message` says which, with the log tail.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import random
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from rrr3_bag.mcap_bag import open_recording
from rrr3_control.controller_params import CONTROLLER_PARAMS
from rrr3_ros.launch import DOMAIN_ID_RANGE, LaunchError, NodeProcess, find_executable, isolated_env
from rrr3_ros.loop_protocol import EXIT_DONE, EXIT_FAILED, EXIT_SINGULAR, REALTIME_MAX_MISSED, REALTIME_MIN_FRESH
from rrr3_ros.param_spec import dump_param_file, load_param_files, validate_params
from rrr3_sim.plant_params import PLANT_PARAMS
from rrr3_trajectory.trajectory_params import TRAJECTORY_PARAMS

from rrr3_bringup.offline import Scenario, load_scenario

MODES = ("lockstep", "realtime")
LAYOUTS = ("composed", "separate")
# Per sample, each of these carries the sample's stamp exactly once (the analysed rows).
# The plant's analysis topics: one message per sample, exactly (the controller's /afc_estimate goes with each
# answer, resends included, so it is checked against what the controller published, as every topic is).
SAMPLE_TOPICS = ("/platform_pose", "/disturbance", "/joint_states_true")
RECORD_TOPICS = ("/joint_states", "/joint_accelerations", "/joint_setpoint", "/desired_pose", "/joint_commands",
                 *SAMPLE_TOPICS, "/afc_estimate", "/trajectory_done", "/diagnostics", "/mechanism_markers")
LOOP_NODES = ("plant_node", "controller_node", "trajectory_node")
_SPECS = {"plant_node": PLANT_PARAMS, "controller_node": CONTROLLER_PARAMS, "trajectory_node": TRAJECTORY_PARAMS}
_PACKAGES = {"plant_node": "rrr3_sim", "controller_node": "rrr3_control", "trajectory_node": "rrr3_trajectory"}
# Wall seconds the plant waits once wired: every endpoint of the graph matches, and a foreign participant on
# the domain (another run) is discovered before the first sample, so a busy domain is refused at the start.
# Composed, the process's participant has been announcing itself since before its nodes were built (the
# plant's construction alone takes most of a second), so a short wait for a stable graph is enough.
START_DELAY = {"composed": 0.1, "separate": 1.0}
# Realtime has no resend: every peer must be wired (the trajectory and the controller see their readers,
# the recorder's among them) before sample 0, which the longer wait gives them.
REALTIME_START_DELAY = {"composed": 0.3, "separate": 1.0}
# Realtime, separate processes: the plant's tick loop runs SCHED_FIFO at this priority when the OS allows
# it, so other processes cannot delay a tick. Composed, the loop's thread polls instead (realtime_poll; the
# two together are refused: the kernel throttles a FIFO thread that never sleeps). Composed, the recorder
# drains in the slack of each period (node_main's on_idle), its timer only a fallback (a period prime to the
# plant's, so that it cannot lock onto the part of the period that is never spare), and closes small chunks
# (a flush of 20 ms of messages fits in the slack; one of 0.5 s would take milliseconds).
REALTIME_PRIORITY = 20
REALTIME_RECORDER = {"drain_period_s": 0.0047, "flush_period_s": 0.02}
_domains_in_use: set[int] = set()
_domains_lock = threading.Lock()
_interrupted = threading.Event()  # set by interrupt(): every run stops its nodes, no new run starts
INTERRUPTED = "interrupted: the runner was asked to stop (SIGINT/SIGTERM)"


_under_way = [0]  # run_scenario and run_scenarios calls not returned yet (guarded by _domains_lock)


def interrupt() -> None:
    """Stop the runs in progress (their nodes get SIGINT, as at a normal end) and start no new one until every
    run_scenario and run_scenarios call under way has returned; safe to call from a signal handler. With
    nothing under way it has no effect."""
    _interrupted.set()


@contextlib.contextmanager
def _under_way_call() -> Iterator[None]:
    """A runner call: the first one clears an interrupt left from before; the last one to return ends the
    interrupt it saw."""
    with _domains_lock:
        if _under_way[0] == 0:
            _interrupted.clear()
        _under_way[0] += 1
    try:
        yield
    finally:
        with _domains_lock:
            _under_way[0] -= 1
            if _under_way[0] == 0:
                _interrupted.clear()


class ExperimentError(ValueError):
    """A scenario or option the runner refuses before anything starts."""


@dataclass
class RunResult:
    name: str
    folder: str
    status: str  # completed | degraded | singular | failed
    message: str = ""
    reasons: list[str] = field(default_factory=list)
    mode: str = "lockstep"
    layout: str = "composed"
    domain_id: int = 0
    n_samples: int = 0
    whole_path: bool = True  # the run covers the path's samples (not a shorter `duration`)
    wall_s: float = 0.0
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    nodes: dict[str, dict[str, Any]] = field(default_factory=dict)  # each node's summary (stats file)
    published: dict[str, int] = field(default_factory=dict)  # per topic, summed over the nodes
    recorded: dict[str, int] = field(default_factory=dict)

    @property
    def mcap(self) -> Path:
        return Path(self.folder) / "run.mcap"

    def delivery(self) -> dict[str, dict[str, int]]:
        """Per topic where the recording differs from what the nodes published: messages `lost` (published,
        not recorded) and `extra` (recorded, not published by the loop's nodes: someone else's)."""
        out = {}
        for topic in sorted((set(self.published) | set(self.recorded)) & set(RECORD_TOPICS)):
            sent, got = self.published.get(topic, 0), self.recorded.get(topic, 0)
            if sent != got:
                out[topic] = {"lost": max(sent - got, 0), "extra": max(got - sent, 0)}
        return out


def used_parameters(scenario: Scenario, overrides: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Every loop node's full validated parameter set (files layered, then `overrides` per node)."""
    out = {}
    for node, specs in _SPECS.items():
        values = {**load_param_files(scenario.param_files, node), **overrides.get(node, {})}
        values.pop("use_sim_time", None)
        out[node] = validate_params(specs, values, node)
    return out


@functools.cache
def realtime_priority_allowed() -> bool:
    """Whether this process may run a thread SCHED_FIFO (root or CAP_SYS_NICE, and nothing refusing it), tried
    on a short-lived thread of its own (scheduling is per thread, so nothing else changes)."""
    allowed: list[bool] = []

    def probe() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            allowed.append(True)
        except (OSError, AttributeError):
            allowed.append(False)

    thread = threading.Thread(target=probe, name="rrr3-sched-probe")
    thread.start()
    thread.join()
    return allowed == [True]


def run_parameters(scenario: Scenario, mode: str, n_samples: int, folder: Path, layout: str,
                   record: Path | None) -> dict[str, dict[str, Any]]:
    """The parameters of every node of one run, recorder included when `record` is a path."""
    setup = load_scenario(scenario)
    period = setup.plant.config.control_period
    readers = 2 if record else 1  # the peer, and the recorder, so that no first message goes unrecorded
    stats = {n: str(folder / f"{n}.stats.json") for n in LOOP_NODES}
    overrides: dict[str, dict[str, Any]] = {
        "plant_node": {"timing_mode": mode, "duration": (n_samples - 1) * period, "stats_file": stats["plant_node"],
                       "min_subscribers": 2 + (record is not None),
                       "start_delay": (START_DELAY if mode == "lockstep" else REALTIME_START_DELAY)[layout]},
        "controller_node": {"timing_mode": mode, "stats_file": stats["controller_node"], "min_subscribers": readers},
        "trajectory_node": {"timing_mode": mode, "stats_file": stats["trajectory_node"], "min_subscribers": readers},
    }
    if mode == "realtime" and layout == "composed":  # the loop's thread polls: its answers come twice as fast
        overrides["plant_node"]["realtime_poll"] = 2.0 * period
    elif mode == "realtime" and realtime_priority_allowed():
        overrides["plant_node"]["realtime_priority"] = REALTIME_PRIORITY
    params: dict[str, dict[str, Any]] = used_parameters(scenario, overrides)
    if record is not None:
        custom = {"rrr3.mode": mode, "rrr3.control_period": repr(period), "rrr3.n_samples": str(n_samples),
                  "rrr3.scenario": scenario.name, "rrr3.joint_names": ",".join(params["plant_node"]["joint_names"])}
        params["recorder"] = {
            "output": str(record), "topics": list(RECORD_TOPICS), "overwrite": True,
            "custom_data": [f"{k}={v}" for k, v in custom.items()],
            **(REALTIME_RECORDER if mode == "realtime" else {}),
        }
    return params


def pick_domain(domain_id: int | None) -> tuple[int, bool]:
    """(domain, chosen here): the given one, else $ROS_DOMAIN_ID, else a fresh one not used by this runner."""
    if domain_id is None and os.environ.get("ROS_DOMAIN_ID", "").strip():
        text = os.environ["ROS_DOMAIN_ID"].strip()
        if not text.isdigit():
            raise ExperimentError(f"ROS_DOMAIN_ID={text!r} is not a domain id")
        domain_id = int(text)
    if domain_id is not None:
        low, high = DOMAIN_ID_RANGE
        if not low <= domain_id <= high:
            raise ExperimentError(f"domain {domain_id} is outside {low}..{high}")
        return domain_id, False
    with _domains_lock:
        free = [d for d in range(DOMAIN_ID_RANGE[0], DOMAIN_ID_RANGE[1] + 1) if d not in _domains_in_use]
        domain = random.SystemRandom().choice(free)
        _domains_in_use.add(domain)
    return domain, True


def _release(domain: int) -> None:
    with _domains_lock:
        _domains_in_use.discard(domain)


def run_scenario(scenario: Scenario, out_root: Path, mode: str = "lockstep", duration: float = 0.0,
                 timeout: float | None = None, domain_id: int | None = None, layout: str = "composed",
                 on_start: Callable[[str, int], None] | None = None) -> RunResult:
    """Run one scenario through ROS (`duration` 0: the whole path; else that many seconds of sim time).

    The domain is `domain_id`, else $ROS_DOMAIN_ID, else a fresh one (a busy fresh one is replaced, up to
    three times). `on_start(name, domain)` is called when the nodes start. Never raises for what happens in
    the run: the status says it; ExperimentError only for a bad scenario or option.
    """
    if mode not in MODES:
        raise ExperimentError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    if layout not in LAYOUTS:
        raise ExperimentError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    setup = load_scenario(scenario)  # refuse a bad scenario before starting anything
    period = setup.plant.config.control_period
    n_samples = setup.n_samples if duration <= 0 else round(duration / period) + 1
    sim_seconds = (n_samples - 1) * period
    limit = timeout if timeout is not None else (60.0 + 30.0 * sim_seconds if mode == "lockstep" else
                                                  60.0 + 2.0 * sim_seconds)
    folder = out_root / scenario.name
    folder.mkdir(parents=True, exist_ok=True)
    with _under_way_call():
        if _interrupted.is_set():  # not started: no summary
            return RunResult(scenario.name, str(folder), "failed", message=INTERRUPTED, mode=mode, layout=layout)
        result = _run_on_a_domain(scenario, folder, mode, layout, n_samples, domain_id, limit,
                                  n_samples == setup.n_samples, on_start)
    (folder / "summary.json").write_text(json.dumps(asdict(result), indent=2))
    return result


def _run_on_a_domain(scenario: Scenario, folder: Path, mode: str, layout: str, n_samples: int,
                     domain_id: int | None, limit: float, whole_path: bool,
                     on_start: Callable[[str, int], None] | None) -> RunResult:
    """One run, on a fresh domain again while the chosen one turns out busy (up to three times)."""
    for attempt in range(3):
        domain, chosen = pick_domain(domain_id)
        try:
            if on_start is not None:
                on_start(scenario.name, domain)
            result = _run_once(scenario, folder, mode, layout, n_samples, domain, limit, whole_path)
        finally:
            if chosen:
                _release(domain)
        if not (chosen and result.status == "failed" and "another publisher" in result.message and attempt < 2):
            break
    return result


def run_scenarios(scenarios: Sequence[Scenario], out_root: Path, jobs: int = 1,
                  on_done: Callable[[RunResult], None] | None = None, **kwargs: Any) -> list[RunResult]:
    """Several runs, `jobs` at a time, each on its own domain (a given domain allows one job only)."""
    if jobs > 1 and (kwargs.get("domain_id") is not None or os.environ.get("ROS_DOMAIN_ID", "").strip()):
        raise ExperimentError("runs in parallel need a domain each: with --domain or ROS_DOMAIN_ID use one job")
    for sc in scenarios:
        load_scenario(sc)  # refuse a bad file before any run starts

    def one(sc: Scenario) -> RunResult:
        res = run_scenario(sc, out_root, **kwargs)
        if on_done is not None:
            on_done(res)
        return res

    with _under_way_call(), ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        return list(pool.map(one, scenarios))


def _run_once(scenario: Scenario, folder: Path, mode: str, layout: str, n_samples: int, domain: int,
              limit: float, whole_path: bool) -> RunResult:
    mcap = folder / "run.mcap"
    mcap.unlink(missing_ok=True)
    stats = {n: folder / f"{n}.stats.json" for n in LOOP_NODES}
    for f in stats.values():
        f.unlink(missing_ok=True)
    params_file = folder / "params.yaml"
    params_file.write_text(dump_param_file(run_parameters(scenario, mode, n_samples, folder, layout, mcap)))
    env = isolated_env(domain)
    result = RunResult(scenario.name, str(folder), "failed", mode=mode, layout=layout, domain_id=domain,
                       n_samples=n_samples, whole_path=whole_path)
    procs: dict[str, NodeProcess] = {}
    t0 = time.monotonic()
    try:
        if layout == "composed":
            container = find_executable("rrr3_bringup", "loop_container", env)
            procs["loop_container"] = NodeProcess(
                [container, "--nodes", ",".join((*LOOP_NODES, "recorder"))], folder / "loop_container.log",
                env=env, params_files=[params_file])
            plant = procs["loop_container"]
        else:
            procs["recorder"] = NodeProcess.from_package("rrr3_bag", "recorder_node", folder / "recorder.log",
                                                         env=env, name="recorder", params_files=[params_file])
            for node, pkg in _PACKAGES.items():
                procs[node] = NodeProcess.from_package(pkg, node, folder / f"{node}.log", env=env,
                                                       params_files=[params_file])
            plant = procs["plant_node"]
        rc = _wait(plant, procs, limit)
    except LaunchError as exc:
        rc, result.message = None, str(exc)
    finally:
        result.exit_codes = _stop_all(procs)
        result.wall_s = time.monotonic() - t0
    for n, f in stats.items():
        if f.is_file():
            try:
                result.nodes[n] = json.loads(f.read_text())
            except (OSError, ValueError) as exc:  # cut short (a full disk): that node left no summary
                result.reasons.append(f"{n}'s summary {f} is unreadable: {type(exc).__name__}: {exc}")
    for summary in result.nodes.values():
        for topic, n in summary.get("published", {}).items():
            result.published[topic] = result.published.get(topic, 0) + n
    if mcap.is_file():
        try:
            with open_recording(mcap) as rec:
                result.recorded = rec.counts()
        except ValueError as exc:
            result.reasons.append(f"recording unreadable: {exc}")
    _judge(result, rc, procs)
    return result


def _wait(plant: NodeProcess, procs: dict[str, NodeProcess], limit: float) -> int | None:
    """The plant's exit status once it ends the run; None when the limit passed or another node died first."""
    deadline = time.monotonic() + limit
    while True:
        rc = plant.poll()
        if rc is not None:  # a plant that ended gives the run's status, even if an interrupt came meanwhile
            return rc
        if time.monotonic() >= deadline or _interrupted.is_set():
            return None
        if any(p.poll() is not None for p in procs.values()):
            return None  # a node died under a running plant: the loop cannot finish
        time.sleep(0.02)


def _stop_all(procs: dict[str, NodeProcess]) -> dict[str, int | None]:
    """Plant first (no new samples), then controller and trajectory, the recorder last, after a drain."""
    codes: dict[str, int | None] = {}
    for name in ("loop_container", "plant_node", "controller_node", "trajectory_node"):
        if name in procs:
            codes[name] = procs[name].stop(timeout=5.0)
    if "recorder" in procs:
        time.sleep(0.3)  # what the others sent last is still on its way to the recorder
        codes["recorder"] = procs["recorder"].stop(timeout=10.0)
    return codes


def _judge(result: RunResult, rc: int | None, procs: dict[str, NodeProcess]) -> None:
    """Set status, message and reasons from the exit statuses and what every node counted."""
    plant = result.nodes.get("plant_node", {})
    died = {n: c for n, c in result.exit_codes.items() if c not in (0, None) and n not in ("plant_node",
                                                                                              "loop_container")}
    if _interrupted.is_set() and rc is None:
        result.status, result.message = "failed", INTERRUPTED
        return
    if rc == EXIT_SINGULAR:
        result.status, result.message = "singular", plant.get("message", "singularity margin reached")
        return
    if rc != EXIT_DONE or died:
        result.status = "failed"
        if rc == EXIT_FAILED:
            result.message = plant.get("message", "the plant failed the run")
        elif rc is None and not result.message:
            dead = {n: p.returncode for n, p in procs.items() if p.returncode not in (None, 0)}
            result.message = f"{', '.join(f'{n} exited with {c}' for n, c in dead.items())}" if dead else (
                "no end of the run within the time limit")
        elif not result.message:
            result.message = f"the plant exited with {rc}" if not died else (
                ", ".join(f"{n} exited with {c}" for n, c in died.items()))
        culprit = next((n for n, p in procs.items() if p.returncode not in (0, None)), next(iter(procs), None))
        if culprit is not None:
            result.message += f"\n--- last lines of {culprit} ---\n{procs[culprit].log_tail(15)}"
        return
    result.reasons += _loop_reasons(result)
    result.status = "degraded" if result.reasons else "completed"
    result.message = "; ".join(result.reasons) or f"{result.n_samples} samples, nothing refused or lost"


def _loop_reasons(result: RunResult) -> list[str]:
    """Everything that keeps a finished run from being 'completed', each with its count."""
    reasons = []
    plant = result.nodes.get("plant_node", {})
    if plant.get("samples") != result.n_samples:
        reasons.append(f"the plant published {plant.get('samples')} of {result.n_samples} samples")
    if plant.get("safe_stops"):
        reasons.append(f"{plant['safe_stops']} safe stop(s)")
    for node in LOOP_NODES:
        summary = result.nodes.get(node)
        if summary is None:
            reasons.append(f"{node} left no summary")
            continue
        ledger = summary.get("ledger", {})
        if ledger.get("refused"):
            reasons.append(f"{node} refused input: " + ", ".join(f"{k} {v}" for k, v in ledger["refused"].items()))
        if summary.get("parameter_changes"):
            reasons.append(f"{node} parameters changed while running: "
                           + ", ".join(json.dumps(c) for c in summary["parameter_changes"]))
        if ledger.get("foreign_publishers"):
            reasons.append(f"{node} saw foreign publishers: " + "; ".join(
                f"{t} {', '.join(p)}" for t, p in ledger["foreign_publishers"].items()))
    if result.whole_path and not result.nodes.get("trajectory_node", {}).get("done", False):
        reasons.append("the trajectory did not reach the end of its path")
    for topic, d in result.delivery().items():
        if d["lost"]:
            reasons.append(f"recorder lost {d['lost']} message(s) on {topic}")
        if d["extra"]:
            reasons.append(f"{d['extra']} message(s) on {topic} recorded that the loop's nodes did not publish")
    for topic in SAMPLE_TOPICS:
        if result.recorded and result.recorded.get(topic, 0) != result.n_samples:
            reasons.append(f"{topic} recorded for {result.recorded.get(topic, 0)} of {result.n_samples} samples")
    if result.mode == "realtime":
        fresh, stale = plant.get("fresh_commands", 0), plant.get("stale_ticks", 0)
        ticks = fresh + stale
        missed = plant.get("realtime", {}).get("missed_deadlines", 0)
        if ticks and fresh / ticks < REALTIME_MIN_FRESH:
            reasons.append(f"realtime: fresh commands on {100 * fresh / ticks:.1f}% of ticks")
        if ticks and missed > REALTIME_MAX_MISSED * ticks:
            reasons.append(f"realtime: {missed} missed deadlines in {ticks} ticks")
        held = result.nodes.get("controller_node", {}).get("held_setpoints", 0)
        if ticks and held > (1.0 - REALTIME_MIN_FRESH) * ticks:
            reasons.append(f"realtime: {held} commands computed with a held setpoint (the trajectory fell behind)")
    return reasons
