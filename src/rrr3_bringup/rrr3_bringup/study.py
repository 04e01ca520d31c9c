"""Studies: many offline runs over axes of scenario parameters, on Dask, into one tidy table (`rrr3 study`).

A study file (YAML) names paper scenarios and the parameters to vary:

    name: in_sweep
    scenarios: [triangle-none-pid_afc, rectangle-none-pid_afc]    # each run starts from one of these
    set: {plant_node.sensors.acceleration.noise_std: 0.1}         # the same for every run
    axes:                                                        # the grid: every combination
      controller_node.inertia_estimate: {linspace: [0.02, 0.4, 20]}   # or a list, or {logspace: [a, b, n]}
    sample: {method: lhs, n: 40, seed: 0}   # instead of the grid: axes as {low: a, high: b, log: false}
    repeats: 3            # each point with plant_node.sensors.seed = 0, 1, 2 (noise realisations)
    inertia: [constant, model_diagonal, rls]   # IN laws (rrr3_control.inertia_estimation; beyond the paper)
    duration: 4.0         # s per run (default: the whole path)
    diverged_torque: 50.0 # N m: a command beyond this marks the run diverged (AFC's instability saturates it)
    chunk: 16             # runs per task and per results file
    plots: [{kind: curve, x: controller_node.inertia_estimate, y: pos_rms_mm}]   # see study_plots.py

An axis is any node parameter `node.name` of the schemas; a number given for a per-joint list parameter
applies to every joint. Every value is checked against the node's schema before anything runs.

Results: `<out>/chunks/chunk-NNNNN.csv`, each written atomically when its task ends, and `<out>/results.csv`,
one row per run: run, scenario, inertia, repeat, the axis values, outcome (completed / diverged / singular /
failed), outcome_time_s, status, message and the paper table's metrics. A killed study started again with
the same file and folder skips the chunks already written.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import re
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rrr3_ros.param_spec import ParamError, load_param_files

from rrr3_bringup.matrix import parse_scenario_name
from rrr3_bringup.metrics import Metrics, run_metrics
from rrr3_bringup.offline import NODES, Scenario, ScenarioSetup, run_offline, setup_from_params
from rrr3_bringup.run_data import RunData

SEED_PARAM = "plant_node.sensors.seed"
INERTIA_LAWS = ("constant", "model_diagonal", "model_full", "rls")
OUTCOMES = ("completed", "diverged", "singular", "failed")
_KEYS = {"name", "description", "scenarios", "set", "axes", "sample", "repeats", "inertia", "duration",
         "diverged_torque", "chunk", "plots"}
METRIC_COLUMNS = tuple(f for f in Metrics.__dataclass_fields__ if f not in ("name", "status"))
COLUMNS_BEFORE = ("run", "scenario", "inertia", "repeat")
COLUMNS_AFTER = ("outcome", "outcome_time_s", "status", "message", "samples", *METRIC_COLUMNS, "afc_residual")


class StudyError(ValueError):
    """A study file or folder is wrong; the message names the key."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a study: its index, base scenario, IN law, repeat and {node.param: value} overrides."""

    index: int
    scenario: str
    inertia: str
    repeat: int
    point: tuple[tuple[str, Any], ...]  # the axis values, in the study's axis order

    def overrides(self, fixed: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for key, value in (*fixed.items(), *self.point, (SEED_PARAM, self.repeat)):
            node, name = key.split(".", 1)
            out.setdefault(node, {})[name] = value
        return out


@dataclass(frozen=True)
class Study:
    name: str
    scenarios: tuple[str, ...]
    fixed: dict[str, Any]
    axes: tuple[str, ...]
    points: tuple[tuple[Any, ...], ...]
    repeats: int
    inertia: tuple[str, ...]
    duration: float | None
    diverged_torque: float
    chunk: int
    plots: tuple[dict[str, Any], ...] = field(default_factory=tuple)
    source: str = ""

    def runs(self) -> list[RunSpec]:
        combos = itertools.product(self.scenarios, self.points, self.inertia, range(self.repeats))
        return [RunSpec(i, sc, law, rep, tuple(zip(self.axes, point, strict=True)))
                for i, (sc, point, law, rep) in enumerate(combos)]

    def chunks(self) -> list[list[RunSpec]]:
        runs = self.runs()
        return [runs[i:i + self.chunk] for i in range(0, len(runs), self.chunk)]

    def fingerprint(self) -> str:
        """What decides the results: two studies with equal fingerprints produce the same table."""
        keyed = {k: v for k, v in asdict(self).items() if k not in ("plots", "source", "chunk")}
        keyed["columns"] = COLUMNS_AFTER  # a table of another layout is another table
        return hashlib.sha256(json.dumps(keyed, sort_keys=True, default=str).encode()).hexdigest()[:16]


# ---------------------------------------------------------------- reading and checking a study file

def _fail(key: str, what: str) -> StudyError:
    return StudyError(f"study key '{key}': {what}")


def _number(key: str, value: Any, low: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _fail(key, f"must be a finite number, got {value!r}")
    if low is not None and value < low:
        raise _fail(key, f"must be >= {low}, got {value!r}")
    return float(value)


def _count(key: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise _fail(key, f"must be an integer >= {low}, got {value!r}")
    return value


def _axis_values(key: str, spec: Any) -> list[Any]:
    """A list as given, or {linspace: [a, b, n]} / {logspace: [a, b, n]} (a and b the end values)."""
    if isinstance(spec, list):
        if not spec:
            raise _fail(key, "has no values")
        seen = [json.dumps(v, sort_keys=True, default=str) for v in spec]
        if len(set(seen)) != len(seen):
            raise _fail(key, f"lists a value twice: {spec!r}")
        return spec
    if isinstance(spec, Mapping) and len(spec) == 1 and next(iter(spec)) in ("linspace", "logspace"):
        kind, args = next(iter(spec.items()))
        if not (isinstance(args, list) and len(args) == 3):
            raise _fail(f"{key}.{kind}", f"must be [first, last, count], got {args!r}")
        a, b = _number(f"{key}.{kind}[0]", args[0]), _number(f"{key}.{kind}[1]", args[1])
        n = _count(f"{key}.{kind}[2]", args[2], 2)  # a count of 1 would drop the last value
        if kind == "logspace":
            if a <= 0 or b <= 0:
                raise _fail(f"{key}.logspace", f"needs first and last > 0, got {a!r}, {b!r}")
            return [float(v) for v in np.geomspace(a, b, n)]
        return [float(v) for v in np.linspace(a, b, n)]
    raise _fail(key, f"must be a list of values, {{linspace: [a, b, n]}} or {{logspace: [a, b, n]}}, got {spec!r}")


def _sampled_points(axes: Mapping[str, Any], sample: Any) -> tuple[tuple[str, ...], list[tuple[float, ...]]]:
    """Seeded random or Latin-hypercube points; axes as {low: a, high: b, log: false}."""
    if not isinstance(sample, Mapping) or set(sample) - {"method", "n", "seed"}:
        raise _fail("sample", f"must be {{method: random|lhs, n: N, seed: S}}, got {sample!r}")
    method = sample.get("method", "lhs")
    if method not in ("random", "lhs"):
        raise _fail("sample.method", f"must be 'random' or 'lhs', got {method!r}")
    n = _count("sample.n", sample.get("n"), 1)
    seed = _count("sample.seed", sample.get("seed", 0), 0)
    names, lows, highs, logs = [], [], [], []
    for key, spec in axes.items():
        if not isinstance(spec, Mapping) or not {"low", "high"} <= set(spec) or set(spec) - {"low", "high", "log"}:
            raise _fail(f"axes.{key}", f"with 'sample' must be {{low: a, high: b, log: false}}, got {spec!r}")
        lo, hi = _number(f"axes.{key}.low", spec["low"]), _number(f"axes.{key}.high", spec["high"])
        log = spec.get("log", False)
        if not isinstance(log, bool):
            raise _fail(f"axes.{key}.log", f"must be true or false, got {log!r}")
        if not hi > lo or (log and lo <= 0):
            raise _fail(f"axes.{key}", f"needs high > low{' > 0 (log)' if log else ''}, got {lo!r}, {hi!r}")
        names.append(key)
        lows.append(math.log(lo) if log else lo)
        highs.append(math.log(hi) if log else hi)
        logs.append(log)
    rng = np.random.default_rng(seed)
    d = len(names)
    if method == "lhs":  # one point in each of n equal strata per axis, strata shuffled independently
        u = (np.argsort(rng.random((d, n)), axis=1).T + rng.random((n, d))) / n
    else:
        u = rng.random((n, d))
    x = np.asarray(lows) + u * (np.asarray(highs) - np.asarray(lows))
    x = np.where(logs, np.exp(x), x)
    return tuple(names), [tuple(float(v) for v in row) for row in x]


def _node_specs() -> dict[str, tuple[Any, ...]]:
    from rrr3_control.controller_params import CONTROLLER_PARAMS
    from rrr3_sim.plant_params import PLANT_PARAMS
    from rrr3_trajectory.trajectory_params import TRAJECTORY_PARAMS

    return {"plant_node": PLANT_PARAMS, "controller_node": CONTROLLER_PARAMS, "trajectory_node": TRAJECTORY_PARAMS}


def _schemas() -> dict[str, Callable[[Mapping[str, Any]], Any]]:
    """node -> a function checking {param: value} against the node's schema (ParamError naming the key)."""
    from rrr3_ros.param_spec import validate_params

    return {node: (lambda values, s=s, node=node: validate_params(s, values, node))
            for node, s in _node_specs().items()}


def _spec_of(key: str) -> Any:
    """The ParamSpec of `node.param` (for broadcasting a number onto a per-joint list)."""
    table = _node_specs()
    node, _, name = key.partition(".")
    if node not in table:
        raise _fail(key, f"must be <node>.<parameter> with node one of {', '.join(table)}")
    specs = {s.name: s for s in table[node]}
    if name not in specs:
        raise _fail(key, f"'{name}' is not a parameter of {node}")
    return specs[name]


def _broadcast(key: str, value: Any) -> Any:
    """A number for a per-joint list parameter applies to every joint; anything else as given (checked later)."""
    spec = _spec_of(key)
    if isinstance(value, int | float) and not isinstance(value, bool) and isinstance(spec.default, list):
        n = spec.length or len(spec.default)
        return [float(value)] * n if spec.kind == "float[]" else [value] * n
    return value


def _check_value(schemas: Mapping[str, Any], key: str, value: Any, where: str) -> None:
    node, _, name = key.partition(".")
    try:
        schemas[node]({name: value})
    except (ParamError, ValueError) as exc:
        raise StudyError(f"study key '{where}': {exc}") from None


def parse_study(data: Any, source: str = "") -> Study:
    """A checked Study from the parsed YAML; StudyError naming the key on anything wrong."""
    if not isinstance(data, Mapping):
        raise StudyError(f"study file {source or ''} must be a mapping of study keys, got {type(data).__name__}")
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise _fail(unknown[0], f"unknown (known: {', '.join(sorted(_KEYS))})")
    name = data.get("name", Path(source).stem if source else "study")
    if not isinstance(name, str) or not name or "/" in name or "\\" in name or name in (".", ".."):
        raise _fail("name", f"must be a folder name (not '.' or '..', no '/'), got {name!r}")
    scenarios = data.get("scenarios")
    if isinstance(scenarios, str):
        scenarios = [scenarios]
    if not isinstance(scenarios, list) or not scenarios:
        raise _fail("scenarios", "must list paper scenario names like triangle-none-pid_afc")
    for i, sc in enumerate(scenarios):
        try:
            parse_scenario_name(str(sc))
        except ValueError as exc:
            raise _fail(f"scenarios[{i}]", str(exc)) from None
        if str(sc) in map(str, scenarios[:i]):
            raise _fail(f"scenarios[{i}]", f"'{sc}' is listed twice")
    schemas = _schemas()
    fixed_raw = data.get("set", {}) or {}
    if not isinstance(fixed_raw, Mapping):
        raise _fail("set", f"must map node.parameter to a value, got {fixed_raw!r}")
    fixed = {}
    for key, value in fixed_raw.items():
        _spec_of_checked(f"set.{key}", key)
        fixed[key] = _broadcast(key, value)
        _check_value(schemas, key, fixed[key], f"set.{key}")
    axes_raw = data.get("axes", {})
    if not isinstance(axes_raw, Mapping):
        raise _fail("axes", f"must map node.parameter to its values, got {axes_raw!r}")
    if "axes" in data and not axes_raw:  # a grid written but left empty would run the baseline alone
        raise _fail("axes", "is empty: give it a parameter and its values, or leave the key out to run the "
                    "scenarios as they are")
    for key in axes_raw:
        _spec_of_checked(f"axes.{key}", key)
        if key in fixed:
            raise _fail(f"axes.{key}", "is also under 'set'")
    if "sample" in data:
        if not axes_raw:
            raise _fail("sample", "needs axes to sample")
        axes, raw_points = _sampled_points(axes_raw, data["sample"])
    else:
        axes = tuple(axes_raw)
        raw_points = list(itertools.product(*(_axis_values(f"axes.{k}", axes_raw[k]) for k in axes)))
    points = []
    checked: set[tuple[str, str]] = set()
    for raw in raw_points:
        point = tuple(_broadcast(k, v) for k, v in zip(axes, raw, strict=True))
        for k, v in zip(axes, point, strict=True):
            if (k, repr(v)) not in checked:  # each distinct value once: a grid repeats them
                _check_value(schemas, k, v, f"axes.{k}")
                checked.add((k, repr(v)))
        points.append(point)
    repeats = _count("repeats", data.get("repeats", 1), 1)
    inertia = data.get("inertia", ["constant"])
    inertia = [inertia] if isinstance(inertia, str) else inertia
    if not isinstance(inertia, list) or not inertia or any(law not in INERTIA_LAWS for law in inertia):
        raise _fail("inertia", f"must list IN laws among {', '.join(INERTIA_LAWS)}, got {inertia!r}")
    duration = data.get("duration")
    if duration is not None:
        duration = _number("duration", duration, low=1e-3)
    torque = _number("diverged_torque", data.get("diverged_torque", 50.0), low=0.0)
    chunk = _count("chunk", data.get("chunk", 16), 1)
    plots = data.get("plots", []) or []
    if not isinstance(plots, list) or not all(isinstance(p, Mapping) for p in plots):
        raise _fail("plots", f"must be a list of plot mappings, got {plots!r}")
    study = Study(name, tuple(str(s) for s in scenarios), fixed, axes, tuple(points), repeats, tuple(inertia),
                  duration, torque, chunk, tuple(dict(p) for p in plots), source)
    from rrr3_bringup.study_plots import check_plots

    check_plots(study)
    _first_runs_load(study)
    return study


# Parameters of the ROS loop only (timing, supervision, files): a study runs offline, where they change nothing.
ROS_ONLY = frozenset({
    *(f"{node}.{name}" for node in ("plant_node", "controller_node", "trajectory_node")
      for name in ("timing_mode", "min_subscribers", "stats_file", "use_sim_time")),
    *(f"plant_node.{name}" for name in ("command_timeout", "start_delay", "resend_period", "peer_timeout",
                                        "realtime_priority", "realtime_poll", "duration")),
    "controller_node.stale_timeout", "trajectory_node.publish_period"})


def _spec_of_checked(where: str, key: str) -> None:
    try:
        _spec_of(key)
    except StudyError as exc:
        raise StudyError(str(exc).replace(f"study key '{key}'", f"study key '{where}'")) from None
    if key in ROS_ONLY:
        raise _fail(where, "is a parameter of the ROS loop only: a study runs offline, where it changes nothing")
    if key == SEED_PARAM:
        raise _fail(where, "is set by 'repeats' (seeds 0 .. repeats-1)")


def _first_runs_load(study: Study) -> None:
    """Cross-parameter rules (physics_dt divides control_period, a reachable path, ...) on the first point of
    every scenario, so that a study broken everywhere stops before it starts."""
    for sc in study.scenarios:
        spec = RunSpec(0, sc, study.inertia[0], 0, tuple(zip(study.axes, study.points[0], strict=True)))
        try:
            build_setup(spec, study.fixed)
        except (ValueError, OSError) as exc:
            where = "set" if study.fixed else "axes"
            raise StudyError(f"study key '{where}' (first run of {sc}): {exc}") from None


class _StudyLoader(yaml.SafeLoader):
    """YAML with the numbers rcl reads in parameter files: `1e9` is a float, not the string YAML 1.1 makes it."""


def _unique_keys(loader: _StudyLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    """A mapping whose keys are all different (YAML would keep the last of two silently)."""
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node)
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"key {key!r} appears twice", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node)


_StudyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_keys)
_StudyLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789"))


def load_study(path: str | Path) -> Study:
    p = Path(path)
    if not p.is_file():
        raise StudyError(f"study file '{p}' does not exist")
    try:
        data = yaml.load(p.read_text(), Loader=_StudyLoader)  # a SafeLoader: no arbitrary objects
    except UnicodeDecodeError:
        raise StudyError(f"study file '{p}' is not text (UTF-8)") from None
    except yaml.YAMLError as exc:
        raise StudyError(f"study file '{p}' is not valid YAML: {' '.join(str(exc).split())}") from None
    return parse_study(data, str(p))


# ---------------------------------------------------------------- running (on a worker)

_BASE: dict[str, dict[str, dict[str, Any]]] = {}  # scenario name -> the values each node gets from its files
_TRAJECTORIES: dict[str, Any] = {}


def build_setup(spec: RunSpec, fixed: Mapping[str, Any]) -> ScenarioSetup:
    """The run's setup: its scenario's files (parsed once per process) with the overrides layered on top."""
    base = _BASE.get(spec.scenario)
    if base is None:
        files = parse_scenario_name(spec.scenario).param_files
        base = _BASE[spec.scenario] = {node: load_param_files(files, node) for node in NODES}
    over = spec.overrides(fixed)
    params = {node: {**base[node], **over.get(node, {})} for node in NODES}
    name = f"{spec.scenario}#{spec.index}"
    return setup_from_params(Scenario(name, ()), params, _TRAJECTORIES)


def classify(run: RunData, diverged_torque: float) -> tuple[str, float]:
    """(outcome, time): 'diverged' at the first command beyond `diverged_torque` (the AFC loop's instability
    grows the command sample by sample until it saturates), else the run's own status at its last sample."""
    if run.status == "failed":
        return "failed", float(run.t[-1]) if len(run) else 0.0
    beyond = np.flatnonzero(np.max(np.abs(run.tau_cmd), axis=1) > diverged_torque)
    if beyond.size:
        return "diverged", float(run.t[beyond[0]])
    return run.status, float(run.t[-1]) if len(run) else 0.0


def _row(spec: RunSpec, run: RunData | None, error: str, study_torque: float) -> dict[str, Any]:
    row: dict[str, Any] = {"run": spec.index, "scenario": spec.scenario, "inertia": spec.inertia,
                           "repeat": spec.repeat}
    for k, v in spec.point:
        row[k] = json.dumps(v) if isinstance(v, list) and len(set(map(repr, v))) > 1 else (
            v[0] if isinstance(v, list) else v)
    if run is None:
        row.update(outcome="failed", outcome_time_s=0.0, status="failed", message=error, samples=0,
                   afc_residual=math.nan, **{m: math.nan for m in METRIC_COLUMNS})
        return row
    outcome, t_out = classify(run, study_torque)
    m = asdict(run_metrics(run)) if len(run) else {c: math.nan for c in METRIC_COLUMNS}
    row.update(outcome=outcome, outcome_time_s=t_out, status=run.status, message=run.message, samples=len(run),
               afc_residual=afc_residual(run), **{c: m[c] for c in METRIC_COLUMNS})
    return row


def afc_residual(run: RunData) -> float:
    """RMS of the disturbance left after the AFC estimate, tau_d + Q*, over the RMS of tau_d: 0 is perfect
    rejection, 1 none (NaN without a disturbance). Under PID Q* = 0, so it is 1."""
    d = np.sqrt(np.mean(np.square(run.disturbance))) if len(run) else 0.0
    if not d > 0:
        return math.nan
    return float(np.sqrt(np.mean(np.square(run.disturbance + run.q_star))) / d)


def run_chunk(study: Study, runs: Sequence[RunSpec]) -> list[dict[str, Any]]:
    """Rows of the given runs (what one Dask task computes): the batched loop where it applies, else the
    single-run loop; a run that fails is a row with outcome 'failed' and the error, not an exception."""
    from rrr3_bringup.batch import batchable, run_batch

    setups: dict[int, ScenarioSetup] = {}
    rows: dict[int, dict[str, Any]] = {}
    for spec in runs:
        try:
            setups[spec.index] = build_setup(spec, study.fixed)
        except (ValueError, OSError) as exc:
            rows[spec.index] = _row(spec, None, str(exc), study.diverged_torque)
    by_index = {s.index: s for s in runs}

    def n_of(su: ScenarioSetup) -> int:
        return su.n_samples if study.duration is None else round(study.duration / su.plant.config.control_period) + 1

    batch = [i for i, su in setups.items() if by_index[i].inertia == "constant" and batchable(su)]
    lengths = {n_of(setups[i]) for i in batch}
    for n in lengths:  # one batch per run length (run_batch takes one n)
        group = [i for i in batch if n_of(setups[i]) == n]
        for i, run in zip(group, run_batch([setups[i] for i in group], n), strict=True):
            rows[i] = _row(by_index[i], run, "", study.diverged_torque)
    for i, su in setups.items():
        if i in rows:
            continue
        try:
            run = run_offline(su, n_of(su), controller=_controller_factory(by_index[i].inertia, su))
        except (ValueError, ArithmeticError) as exc:
            rows[i] = _row(by_index[i], None, f"{type(exc).__name__}: {exc}", study.diverged_torque)
            continue
        rows[i] = _row(by_index[i], run, "", study.diverged_torque)
    return [rows[s.index] for s in runs]


def _controller_factory(law: str, setup: ScenarioSetup) -> Callable[[Any], Any] | None:
    """None for the paper's constant IN, else a builder of the estimated-IN controller (beyond the paper)."""
    if law == "constant":
        return None
    from rrr3_control.inertia_estimation import EstimatedInertiaController, ModelInertia, RLSInertia

    from rrr3_bringup.stability import mass_matrix_tracker

    def build(config: Any) -> EstimatedInertiaController:
        if law == "rls":
            estimator: Any = RLSInertia(initial=float(np.mean(config.inertia_estimate)))
        else:
            m = mass_matrix_tracker(setup.plant.robot, setup.plant.config.initial_pose)
            estimator = ModelInertia(m, full=law == "model_full")
        return EstimatedInertiaController(config, estimator)

    return build


# ---------------------------------------------------------------- the table on disk

def columns(study: Study) -> list[str]:
    return [*COLUMNS_BEFORE, *study.axes, *COLUMNS_AFTER]


def _csv_text(study: Study, rows: Iterable[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns(study), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def write_atomic(path: Path, text: str) -> None:
    """Write to a temporary name and rename: a reader (or a resumed study) sees the whole file or none."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _chunk_path(out: Path, i: int) -> Path:
    return out / "chunks" / f"chunk-{i:05d}.csv"


def _prepare(study: Study, out: Path) -> None:
    """The folder for `study`: new, or holding the same study (resume); another study's results are refused."""
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    meta_path = out / "study.json"
    meta = {"name": study.name, "fingerprint": study.fingerprint(), "chunk": study.chunk, "runs": len(study.runs()),
            "source": study.source}
    if meta_path.is_file():
        old = json.loads(meta_path.read_text())
        if (old.get("fingerprint"), old.get("chunk")) != (meta["fingerprint"], meta["chunk"]):
            raise StudyError(f"'{out}' holds the results of a different study ({old.get('source') or old.get('name')});"
                             " choose another --out or delete it")
    else:
        write_atomic(meta_path, json.dumps(meta, indent=2) + "\n")


class Progress:
    """A progress bar on stderr: redrawn in place on a terminal, one plain line per update otherwise (logs)."""

    def __init__(self, total: int, done: int = 0, stream: Any = None) -> None:
        self.total, self.done, self.t0 = total, done, time.perf_counter()
        self.start_done = done
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def update(self, n: int, note: str = "") -> None:
        self.done += n
        elapsed = time.perf_counter() - self.t0
        rate = (self.done - self.start_done) / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        width = 30
        filled = round(width * self.done / self.total) if self.total else width
        bar = f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} runs, {elapsed:.0f} s"
        bar += f", ETA {eta:.0f} s" if math.isfinite(eta) and self.done < self.total else ""
        if note:
            bar += f" ({note})"
        if self.tty:
            print(f"\r{bar:<90}", end="\n" if self.done >= self.total else "", file=self.stream, flush=True)
        else:
            print(bar, file=self.stream, flush=True)


def _client(scheduler: str | None, workers: int) -> Any:
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="20s")
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
    return Client(cluster)


def run_study(study: Study, out: Path, scheduler: str | None = None, workers: int | None = None,
              progress: bool = True) -> Path:
    """Every chunk not yet on disk, as Dask tasks (a local cluster, or the one at `scheduler`); then results.csv."""
    _prepare(study, out)
    chunks = study.chunks()
    todo = [i for i in range(len(chunks)) if not _chunk_path(out, i).is_file()]
    bar = Progress(len(study.runs()), sum(len(chunks[i]) for i in range(len(chunks)) if i not in todo)) \
        if progress else None
    if todo:
        client = _client(scheduler, workers or os.cpu_count() or 1)
        try:
            from distributed import as_completed

            # Largest chunk first is irrelevant (all equal); the key names the study, so two studies can share a
            # cluster, and pure=False because a killed worker's task must run again, not be deduplicated away.
            futures = {client.submit(run_chunk, study, chunks[i], key=f"rrr3-{study.fingerprint()}-{i}",
                                     pure=False, retries=2): i for i in todo}
            for fut in as_completed(futures):
                i = futures[fut]
                write_atomic(_chunk_path(out, i), _csv_text(study, fut.result()))
                if bar:
                    bar.update(len(chunks[i]), f"chunk {i}")
        finally:
            cluster = getattr(client, "cluster", None)
            client.close()
            if cluster is not None and scheduler is None:
                cluster.close()
    return combine(study, out)


def combine(study: Study, out: Path) -> Path:
    """results.csv from the chunk files (in run order), written atomically."""
    body = []
    for i in range(len(study.chunks())):
        lines = _chunk_path(out, i).read_text().splitlines()
        body.extend(lines[1:])
    header = ",".join(columns(study))
    path = out / "results.csv"
    write_atomic(path, "\n".join([header, *body]) + "\n")
    return path


def read_table(path: Path) -> Any:
    import pandas as pd

    return pd.read_csv(path)


def register(sub: Any) -> None:
    """Add the `study` subcommand to rrr3's argparse subparsers."""
    ap = sub.add_parser("study", help="run a study file: many offline runs over parameter axes, on Dask, into one "
                        "table (results.csv) and its plots; a rerun resumes")
    ap.add_argument("study", help="the study YAML file (see src/rrr3_bringup/config/studies/)")
    ap.add_argument("--out", help="results folder (default results/studies/<name>); a rerun resumes it")
    ap.add_argument("--scheduler", help="address of a running Dask scheduler, e.g. tcp://10.0.0.5:8786 "
                    "(default: a local cluster on this machine's cores)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="processes of the local cluster (default: cores)")
    ap.add_argument("--no-plots", action="store_true", help="the table only")
    ap.set_defaults(func=study_command)


def study_command(args: Any) -> int:
    study = load_study(args.study)
    out = Path(args.out or f"results/studies/{study.name}")
    table = run_study(study, out, args.scheduler, args.workers)
    if not args.no_plots and study.plots:
        from rrr3_bringup.study_plots import plot_study

        for p in plot_study(study, table, out):
            print(f"rrr3 study: figure {p}", file=sys.stderr)
    print(table)
    return 0
