"""Run a scenario through the ROS nodes: recorder, controller, trajectory and plant as separate processes
on an isolated ROS graph, wait for the path to complete, stop everything, check every exit status.

Each run leaves a folder: `run.mcap` (the recording), `params.yaml` (the exact parameters every node
used), `summary.json` (status, exit codes, messages published per node and recorded per topic) and one
log per node. A node that fails to start or dies stops the run: the others are stopped, the partial
recording kept, and `ExperimentError` names the node with its last log lines.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from rrr3_bag.mcap_bag import open_recording
from rrr3_control.controller_params import CONTROLLER_PARAMS
from rrr3_ros.launch import NodeProcess, isolated_env
from rrr3_ros.node_main import READY_TEXT
from rrr3_ros.param_spec import dump_param_file, load_param_files, validate_params
from rrr3_sim.plant_params import PLANT_PARAMS
from rrr3_trajectory.trajectory_params import TRAJECTORY_PARAMS

from rrr3_bringup.analysis import RUN_TOPICS
from rrr3_bringup.offline import Scenario, load_scenario

RECORD_TOPICS = (*RUN_TOPICS, "/clock", "/trajectory_done", "/diagnostics", "/mechanism_markers")
LOCKSTEP_TIMEOUT = 5.0  # s of wall time
EXIT_SINGULAR = 3  # plant_node's status when the motion reached the singularity margin
_SPECS = {"plant_node": PLANT_PARAMS, "controller_node": CONTROLLER_PARAMS, "trajectory_node": TRAJECTORY_PARAMS}
_PACKAGES = {"controller_node": "rrr3_control", "trajectory_node": "rrr3_trajectory", "plant_node": "rrr3_sim"}


class ExperimentError(RuntimeError):
    """A node failed to start or died during a run (the message names it and shows its log tail)."""


@dataclass
class RunResult:
    name: str
    folder: str
    status: str  # completed | singular | failed
    message: str = ""
    wall_s: float = 0.0
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    published: dict[str, dict[str, int]] = field(default_factory=dict)
    recorded: dict[str, int] = field(default_factory=dict)

    @property
    def mcap(self) -> Path:
        return Path(self.folder) / "run.mcap"

    def lost(self) -> dict[str, int]:
        """Messages published but not in the recording, per topic (empty: nothing lost)."""
        published: dict[str, int] = {}
        for counts in self.published.values():
            for topic, n in counts.items():
                key = topic if topic.startswith("/") else f"/{topic}"
                published[key] = published.get(key, 0) + n
        return {t: n - self.recorded.get(t, 0) for t, n in published.items() if n != self.recorded.get(t, 0)}


def used_parameters(scenario: Scenario, overrides: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Every node's full validated parameter set for this run (files layered, then the runner's overrides)."""
    out = {}
    for node, specs in _SPECS.items():
        values = {**load_param_files(scenario.param_files, node), **overrides.get(node, {})}
        values.pop("use_sim_time", None)
        out[node] = validate_params(specs, values, node)
    return out


def _wait_ready(p: NodeProcess, timeout: float) -> None:
    try:
        p.wait_for_log(READY_TEXT, timeout=timeout)
    except Exception as exc:
        raise ExperimentError(f"{p.name} did not start: {exc}") from None


def run_scenario(scenario: Scenario, out_root: Path, mode: str = "lockstep", duration: float = 0.0,
                 timeout: float = 600.0, domain_id: int | None = None, executor: str = "events") -> RunResult:
    """Run one scenario through ROS; returns the result (status 'failed' raises ExperimentError after cleanup).

    `executor`: the rclpy executor of plant, controller and trajectory (`events` measured 1.6x faster in
    lockstep than `single`, bench/bench_lockstep.py; the recorder always uses `single`, as it needs the
    message info that this EventsExecutor cannot give).
    """
    if mode not in ("lockstep", "realtime"):
        raise ValueError(f"mode must be lockstep or realtime, got {mode!r}")
    load_scenario(scenario)  # refuse a bad scenario before starting anything
    folder = out_root / scenario.name
    folder.mkdir(parents=True, exist_ok=True)
    lock = mode == "lockstep"
    stats = {n: folder / f"{n}.stats.json" for n in _PACKAGES}
    for f in stats.values():
        f.unlink(missing_ok=True)
    # Lockstep is a simulation: a loop that stalls for a while on a busy machine is no dead controller,
    # so the wall-time watchdogs get LOCKSTEP_TIMEOUT there (the hardware-like defaults stay for realtime).
    watch = {"command_timeout": LOCKSTEP_TIMEOUT} if lock else {}
    stale = {"stale_timeout": LOCKSTEP_TIMEOUT} if lock else {}
    overrides: dict[str, dict[str, Any]] = {
        "plant_node": {"timing_mode": mode, "min_subscribers": 2, "start_delay": 1.0, "duration": duration,
                       "stats_file": str(stats["plant_node"]), **watch},
        # Every writer waits for the recorder too (2 readers), so that no first message goes unrecorded.
        "controller_node": {"timing_mode": mode, "stats_file": str(stats["controller_node"]), "min_subscribers": 2,
                            **stale},
        "trajectory_node": {"timing_mode": mode, "stats_file": str(stats["trajectory_node"]), "min_subscribers": 2},
    }
    params = used_parameters(scenario, overrides)
    (folder / "params.yaml").write_text(dump_param_file(params))
    env = isolated_env(domain_id)
    mcap = folder / "run.mcap"
    mcap.unlink(missing_ok=True)
    result = RunResult(scenario.name, str(folder), "failed")
    procs: dict[str, NodeProcess] = {}
    t0 = time.monotonic()
    try:
        procs["recorder"] = NodeProcess.from_package(
            "rrr3_bag", "recorder_node", folder / "recorder.log", env=env, name="recorder",
            parameters={"output": str(mcap), "topics": list(RECORD_TOPICS), "use_sim_time": lock})
        _wait_ready(procs["recorder"], 30.0)
        for node, pkg in _PACKAGES.items():
            sim = {"use_sim_time": True} if lock and node != "plant_node" else {}
            procs[node] = NodeProcess.from_package(
                pkg, node, folder / f"{node}.log", env={**env, "RRR3_EXECUTOR": executor}, name=node,
                params_files=[folder / "params.yaml"], parameters=sim)
        for node in _PACKAGES:
            _wait_ready(procs[node], 60.0)
        result.status, result.message = _wait_for_end(procs, timeout)
    finally:
        result.exit_codes = _stop_all(procs)
        result.wall_s = time.monotonic() - t0
        result.published = {n: json.loads(f.read_text()).get("published", {}) for n, f in stats.items() if f.is_file()}
        if mcap.is_file():
            try:
                with open_recording(mcap) as rec:
                    result.recorded = rec.counts()
            except ValueError as exc:
                result.message += f" (recording unreadable: {exc})"
        (folder / "summary.json").write_text(json.dumps(asdict(result), indent=2))
    bad = {n: c for n, c in result.exit_codes.items() if c not in (0, EXIT_SINGULAR if n == "plant_node" else 0)}
    if result.status == "failed" or bad:
        name = next(iter(bad), "run")
        tail = procs[name].log_tail(15) if name in procs else ""
        raise ExperimentError(f"{scenario.name}: {result.message or f'{name} exited with {bad[name]}'}\n"
                              f"--- last lines of {name} ---\n{tail}")
    return result


def _wait_for_end(procs: dict[str, NodeProcess], timeout: float) -> tuple[str, str]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for name, p in procs.items():
            rc = p.poll()
            if rc is None:
                continue
            if name == "plant_node" and rc == 0:
                return "completed", "plant duration reached"
            if name == "plant_node" and rc == EXIT_SINGULAR:
                return "singular", _last_error(p)
            return "failed", f"{name} died with exit status {rc}"
        if "path complete" in procs["trajectory_node"].log_text():
            return "completed", "path complete"
        time.sleep(0.05)
    return "failed", f"no end of run within {timeout} s"


def _last_error(p: NodeProcess) -> str:
    lines = [ln for ln in p.log_text().splitlines() if "simulation stopped" in ln]
    return lines[-1].split("simulation stopped: ", 1)[-1] if lines else "singularity"


def _stop_all(procs: dict[str, NodeProcess]) -> dict[str, int | None]:
    """Plant first (no new samples), then controller and trajectory, the recorder last, after a drain."""
    codes: dict[str, int | None] = {}
    for name in ("plant_node", "controller_node", "trajectory_node"):
        if name in procs:
            codes[name] = procs[name].stop(timeout=5.0)
    if "recorder" in procs:
        time.sleep(0.5)  # let the recorder drain its queues before it closes the file
        codes["recorder"] = procs["recorder"].stop(timeout=10.0)
    return codes
