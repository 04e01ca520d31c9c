"""Bad start-up parameters: the same refusals from the nodes' start-up path and from the offline runner.

A table of ~110 bad command lines (layered parameter files as the runner gives them, plus -p rules) goes
through what each node does at start-up without ROS: its command line validated as rcl merges it
(`validate_command_line`), then the core built from it (plant_setup, controller_config, trajectory_setup).
Every case must be refused with a one-line ParamError (or the path check's own error) that names the
parameter; each case made of files only is also refused by `load_scenario`, naming the same parameter:
ROS and offline accept exactly the same files. A few good layerings are accepted by both.
test/ starts some of these against the real node processes (rrr3_bringup/test/test_param_nodes.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import pytest
from rrr3_bringup.matrix import scenario
from rrr3_bringup.offline import Scenario, load_scenario
from rrr3_control.controller_params import CONTROLLER_PARAMS, controller_config
from rrr3_ros.param_spec import ParamError, validate_command_line
from rrr3_sim.plant_params import PLANT_PARAMS, plant_setup
from rrr3_trajectory.trajectory_params import TRAJECTORY_PARAMS, trajectory_setup

BASE = scenario("triangle", "constant", "pid_afc").param_files  # common, path, disturbance, controller files
SPECS = {"plant_node": PLANT_PARAMS, "controller_node": CONTROLLER_PARAMS, "trajectory_node": TRAJECTORY_PARAMS}


@dataclass(frozen=True)
class File:
    """A parameter file: raw YAML lines under one section's ros__parameters (as a user writes them)."""

    section: str
    lines: str

    def text(self) -> str:
        body = "".join(f"    {line}\n" for line in self.lines.split("\n"))
        return f"{self.section}:\n  ros__parameters:\n{body}"


@dataclass(frozen=True)
class Raw:
    """A parameter file given whole, for malformed files."""

    text: str | bytes


@dataclass(frozen=True)
class Rule:
    rule: str  # -p name:=value


def startup(node: str, argv: list[str]) -> object:
    """What the node does at start-up without ROS: its command line checked, its core built."""
    values = validate_command_line(argv, node, SPECS[node])
    if node == "plant_node":
        return plant_setup(values)
    if node == "controller_node":
        return controller_config(values)
    return trajectory_setup(values)


def P(lines: str) -> File:
    return File("plant_node", lines)


def C(lines: str) -> File:
    return File("controller_node", lines)


def T(lines: str) -> File:
    return File("trajectory_node", lines)


# (node started, layers after the scenario's files, what the one-line error must say)
BAD: list[tuple[str, list[File | Raw | Rule], str]] = [
    # unknown names, wherever they come from
    ("plant_node", [P("frictoin: 0.1")], r"unknown parameter 'plant_node.frictoin'"),
    ("plant_node", [P("sensors.posiiton.noise_std: 0.1")], r"unknown parameter 'plant_node.sensors.posiiton.noise"),
    ("plant_node", [P("sensors:\n  position:\n    noize: 0.1")], r"unknown parameter 'plant_node.sensors.position.noi"),
    ("plant_node", [Rule("gravit:=[0.0, 0.0]")], r"unknown parameter 'plant_node.gravit'"),
    ("plant_node", [File("/**", "kp: [30.0, 30.0, 30.0]")], r"unknown parameter 'plant_node.kp'"),
    ("plant_node", [File("/**/plant_node", "kd: 5.0")], r"unknown parameter 'plant_node.kd'"),
    ("plant_node", [Rule("plant_node:outptu:=run.mcap")], r"unknown parameter 'plant_node.outptu'"),
    ("plant_node", [P("qos_overrides./joint_states.publisher.depth: 10")], r"unknown parameter 'plant_node.qos_over"),
    ("controller_node", [C("kq: [30.0, 30.0, 30.0]")], r"unknown parameter 'controller_node.kq'"),
    ("controller_node", [Rule("gains.p:=30.0")], r"unknown parameter 'controller_node.gains.p'"),
    ("trajectory_node", [T("sped: 0.1")], r"unknown parameter 'trajectory_node.sped'"),
    ("trajectory_node", [T("shape: triangle")], r"unknown parameter 'trajectory_node.shape'"),
    # wrong types in one layer (typed as rcl types them)
    ("plant_node", [Raw("plant_node:\n  ros__parameters:\n    physics_dt: fast\n")], r"'plant_node.physics_dt'"),
    ("plant_node", [P('stats_file: 12')], r"'plant_node.stats_file' must be a string, got 12"),
    ("plant_node", [P("timing_mode: yes")], r"'plant_node.timing_mode' must be a string, got True"),
    ("plant_node", [P("timing_mode: fast")], r"'plant_node.timing_mode' must be one of \['lockstep', 'realtime'\]"),
    ("plant_node", [P("min_subscribers: 4e12")], r"'plant_node.min_subscribers' must be an integer, got 4000000000000"),
    ("plant_node", [P("min_subscribers: 2.0")], r"'plant_node.min_subscribers' must be an integer, got 2.0"),
    ("plant_node", [P("gravity: down")], r"'plant_node.gravity' must be a list, got 'down'"),
    ("plant_node", [P("gravity: [0, -9.81]")], r"'plant_node.gravity' mixes doubles and integers"),
    ("plant_node", [P("initial_pose: [0.5, 0.3, 0]")], r"'plant_node.initial_pose' mixes doubles and integers"),
    ("plant_node", [P("working_mode: [1, 1, 1.0]")], r"'plant_node.working_mode' mixes doubles and integers"),
    ("plant_node", [P("working_mode: [1.0, 1.0, 1.0]")], r"'plant_node.working_mode\[0\]' must be an integer"),
    ("plant_node", [P("joint_names: [j1, 2, j3]")], r"'plant_node.joint_names' mixes integers and strings"),
    ("plant_node", [P("disturbance.constant: [[5.0], [5.0], [5.0]]")], r"'plant_node.disturbance.constant' holds a"),
    ("plant_node", [P("duration:")], r"'plant_node.duration' has no value"),
    ("plant_node", [P("use_sim_time: 1")], r"'plant_node.use_sim_time' must be true or false, got 1"),
    ("controller_node", [C("kp: thirty")], r"'controller_node.kp' must be a list, got 'thirty'"),
    ("controller_node", [C("kp: [30, 30.5, 30]")], r"'controller_node.kp' mixes doubles and integers"),
    ("controller_node", [C("kp: 30.0")], r"'controller_node.kp' must be a list, got 30.0"),
    ("controller_node", [C("mode: 1")], r"'controller_node.mode' must be a string, got 1"),
    ("controller_node", [C('derivative_filter_tau: "0.1"')], r"'controller_node.derivative_filter_tau' must be a "),
    ("controller_node", [C("stale_timeout: ~")], r"'controller_node.stale_timeout' must be a number, got '~'"),
    ("trajectory_node", [T("repetitions: 1.5")], r"'trajectory_node.repetitions'"),
    ("trajectory_node", [T("path: [triangle]")], r"'trajectory_node.path': .*\(string there, string array here\)"),
    ("trajectory_node", [T("vertices: [0.4, 0.2, 1, 0.2, 0.5, 0.45]")], r"'trajectory_node.vertices' mixes doubles"),
    ("trajectory_node", [T("vertices: 0.4")], r"'trajectory_node.vertices' must be a list, got 0.4"),
    # layers that change a value's type, or empty it: rcl would silently keep the earlier value
    ("plant_node", [P('control_period: "fast"')], r"'plant_node.control_period': .* sets 'fast', but rcl would "
                                                  r"silently keep 0.001"),
    ("plant_node", [P("control_period: 0.001"), P("control_period: 1")], r"different periods"),
    ("plant_node", [P("gravity: []")], r"'plant_node.gravity': .* sets \[\], .*an empty list does not replace"),
    ("plant_node", [P("sensors.seed: 1"), P("sensors.seed: 1.5")], r"'plant_node.sensors.seed': .*keep 1 .*integer "
                                                                   r"there, double here"),
    ("plant_node", [P("start_delay: 2"), P("start_delay: 1.5")], r"'plant_node.start_delay': .*keep 2 "),
    ("controller_node", [C("kp: []")], r"'controller_node.kp': .*sets \[\], .*empty list does not replace"),
    ("controller_node", [C("kp: [30, 30, 30]"), C("kp: [40.0, 40.0, 40.0]")], r"'controller_node.kp': .*sets "
                                                                            r"\[40.0, 40.0, 40.0\], but rcl would"),
    ("controller_node", [C("mode: pid"), C("mode: true")], r"'controller_node.mode' must be a string, got True"),
    ("trajectory_node", [T("repetitions: 2"), T("repetitions: 1.5")], r"'trajectory_node.repetitions': .*keep 2 "),
    ("trajectory_node", [T("vertices: []")], r"'trajectory_node.vertices': .*empty list does not replace"),
    ("trajectory_node", [T("speed: 0.1"), T("speed: fast")], r"'trajectory_node.speed': .*keep 0.1 "),
    # sections applied in the order their names first appear: 'plant_node' in common.yaml, '/**' after it
    ("plant_node", [File("/**", "duration: 1.0"), P("duration: 2.0")],
     r"'plant_node.duration': .*sets 2.0, but rcl would silently keep 1.0 .*so '/\*\*' overrides 'plant_node'"),
    ("controller_node", [File("/**", "stale_timeout: 1.0"), C("stale_timeout: 2.0")],
     r"'controller_node.stale_timeout': .*sets 2.0, but rcl would silently keep 1.0"),
    ("plant_node", [Rule("duration:=1.0"), P("duration: 2.0")], r"'plant_node.duration': .*keep 1.0 from -p"),
    # out of range or not one of the choices
    ("plant_node", [P("torque_limit: -1.0")], r"'plant_node.torque_limit' = -1.0 is below its minimum"),
    ("plant_node", [P("torque_limit: 1e9")], r"'plant_node.torque_limit' = 1000000000.0 is above its maximum"),
    ("plant_node", [P("torque_limit: .inf")], r"'plant_node.torque_limit' must be finite"),
    ("plant_node", [P("torque_limit: nan")], r"'plant_node.torque_limit' must be finite"),
    ("plant_node", [P("physics_dt: 0.0")], r"'plant_node.physics_dt' = 0.0 is below its minimum"),
    ("plant_node", [P("initial_pose: [0.5, 0.3]")], r"'plant_node.initial_pose' must have 3 elements, got 2"),
    ("plant_node", [P("working_mode: [1, 0, 1]")], r"'plant_node.working_mode\[1\]' must be one of \[-1, 1\]"),
    ("plant_node", [P("singularity_margin: 1.5")], r"'plant_node.singularity_margin' = 1.5 is above its maximum"),
    ("plant_node", [P("command_timeout: 0.0")], r"'plant_node.command_timeout' = 0.0 is below its minimum"),
    ("plant_node", [P("min_subscribers: 4000000000000")], r"'plant_node.min_subscribers' = 4000000000000 is above"),
    ("plant_node", [P("min_subscribers: -1")], r"'plant_node.min_subscribers' = -1 is below its minimum 0"),
    ("plant_node", [P("start_delay: 61.0")], r"'plant_node.start_delay' = 61.0 is above its maximum 60.0"),
    ("plant_node", [P("duration: -1.0")], r"'plant_node.duration' = -1.0 is below its minimum"),
    ("plant_node", [P("gravity: [0.0, -9.81, 0.0]")], r"'plant_node.gravity' must have 2 elements, got 3"),
    ("plant_node", [P("gravity: [0.0, -1e3]")], r"'plant_node.gravity\[1\]' = -1000.0 is below its minimum"),
    ("plant_node", [P("disturbance.constant: [5.0, 5.0]")], r"'plant_node.disturbance.constant' must have 3"),
    ("plant_node", [P("disturbance.constant: [5.0, .nan, 5.0]")], r"'plant_node.disturbance.constant\[1\]' must be "
                                                                  r"finite"),
    ("plant_node", [P("disturbance.harmonic_omega: -1.0")], r"'plant_node.disturbance.harmonic_omega' = -1.0 is below"),
    ("plant_node", [P("disturbance.start: 1.0\ndisturbance.stop: 0.5")], r"'plant_node.disturbance.stop' = 0.5 must "
                                                                        r"be -1 \(never\) or above"),
    ("plant_node", [P("payload.mass: -1.0")], r"'plant_node.payload.mass' = -1.0 is below its minimum"),
    ("plant_node", [P("sensors.delay_samples: [0, 0, 0, 1001]")], r"'plant_node.sensors.delay_samples\[3\]' = 1001"),
    ("plant_node", [P("sensors.delay_samples: [0, 0, 0]")], r"'plant_node.sensors.delay_samples' must have 4"),
    ("plant_node", [P("sensors.seed: -1")], r"'plant_node.sensors.seed' = -1 is below its minimum 0"),
    ("plant_node", [P("sensors.effort.noise_std: -0.1")], r"'plant_node.sensors.effort.noise_std' = -0.1 is below"),
    ("plant_node", [P("backend: cuda")], r"'plant_node.backend' must be one of \['numba', 'numpy'\], got 'cuda'"),
    ("plant_node", [P("realtime_priority: 100")], r"'plant_node.realtime_priority' = 100 is above its maximum 99"),
    ("plant_node", [P("resend_period: 0.0")], r"'plant_node.resend_period' = 0.0 is below its minimum"),
    ("plant_node", [P("peer_timeout: 0.01")], r"'plant_node.peer_timeout' = 0.01 is below its minimum"),
    ("plant_node", [P("joint_names: [j1, j1, j3]")], r"'plant_node.joint_names' lists 'j1' twice"),
    ("plant_node", [P("joint_names: [j1, '', j3]")], r"'plant_node.joint_names\[1\]' must not be empty"),
    ("plant_node", [P("joint_names: [j1, j2]")], r"'plant_node.joint_names' must have 3 elements, got 2"),
    ("controller_node", [C("kp: [-1.0, 30.0, 30.0]")], r"'controller_node.kp\[0\]' = -1.0 is below its minimum"),
    ("controller_node", [C("kp: [1e9, 0.0, 0.0]")], r"'controller_node.kp\[0\]' = 1000000000.0 is above its max"),
    ("controller_node", [Rule("kp:=[1e9, 0.0, 0.0]")], r"'controller_node.kp\[0\]' = 1000000000.0 is above its max"),
    ("controller_node", [Rule("controller_node:ki:=[0.0, -1.0, 0.0]")], r"'controller_node.ki\[1\]' = -1.0 is"),
    ("controller_node", [C("mode: pd")], r"'controller_node.mode' must be one of \['pid', 'pid_afc'\], got 'pd'"),
    ("controller_node", [Rule("mode:=PID")], r"'controller_node.mode' must be one of \['pid', 'pid_afc'\]"),
    ("controller_node", [C("derivative: velocity")], r"'controller_node.derivative' must be one of"),
    ("controller_node", [C("inertia_estimate: [0.0, 0.05, 0.05]")], r"'controller_node.inertia_estimate\[0\]' = 0.0"),
    ("controller_node", [C("inertia_estimate: [0.05, 0.05]")], r"'controller_node.inertia_estimate' must have 3"),
    ("controller_node", [C("afc_filter_tau: -1.0")], r"'controller_node.afc_filter_tau' = -1.0 is below"),
    ("controller_node", [C("integral_limit: -0.1")], r"'controller_node.integral_limit' = -0.1 is below"),
    ("controller_node", [C("stale_timeout: 0.0")], r"'controller_node.stale_timeout' = 0.0 is below"),
    ("controller_node", [C("torque_limit: 0.0")], r"'controller_node.torque_limit' = 0.0 is below"),
    ("controller_node", [C("joint_names: [a, b, a]")], r"'controller_node.joint_names' lists 'a' twice"),
    ("trajectory_node", [T("path: circle")], r"'trajectory_node.path' must be one of \['triangle', 'rectangle'\]"),
    ("trajectory_node", [T("phi: 4.0")], r"'trajectory_node.phi' = 4.0 is above its maximum 3.14159"),
    ("trajectory_node", [T("timing: jerky")], r"'trajectory_node.timing' must be one of"),
    ("trajectory_node", [T("speed: 0.0")], r"'trajectory_node.speed' = 0.0 is below its minimum"),
    ("trajectory_node", [T("speed: 7.0")], r"'trajectory_node.speed' = 7.0 is above its maximum 1.0"),
    ("trajectory_node", [T("edge_durations: [1.0, -2.0, 1.0]")], r"'trajectory_node.edge_durations\[1\]' = -2.0"),
    ("trajectory_node", [T("repetitions: 0")], r"'trajectory_node.repetitions' = 0 is below its minimum 1"),
    ("trajectory_node", [T("hold: -1.0")], r"'trajectory_node.hold' = -1.0 is below its minimum"),
    ("trajectory_node", [T("margin: 1.0")], r"'trajectory_node.margin' = 1.0 is above its maximum"),
    ("trajectory_node", [T("working_mode: [1, 2, 1]")], r"'trajectory_node.working_mode\[1\]' must be one of"),
    ("trajectory_node", [T("min_subscribers: 4e12")], r"'trajectory_node.min_subscribers' must be an integer"),
    # what needs two parameters, or the path itself
    ("plant_node", [P("physics_dt: 0.0003")], r"'plant_node.physics_dt': .*must divide 'control_period'"),
    ("plant_node", [P("realtime_priority: 20\nrealtime_poll: 0.002")], r"'plant_node.realtime_priority' and "
                                                                      r"'plant_node.realtime_poll' are both > 0"),
    ("trajectory_node", [T("vertices: [0.4, 0.2, 0.6]")], r"'trajectory_node.vertices': a triangle needs 6 numbers"),
    ("trajectory_node", [T("path: rectangle")], r"'trajectory_node.vertices': a rectangle needs 8 numbers .*, got 6"),
    ("trajectory_node", [T("edge_durations: [1.0, 2.0]")], r"'trajectory_node.edge_durations' needs one value per "
                                                           r"edge \(3\), got 2"),
    ("trajectory_node", [T("vertices: [0.4, 0.2, 0.5, 0.3, 0.6, 0.4]")], r"'trajectory_node.vertices': .*collinear"),
    ("trajectory_node", [T("vertices: [0.375, 0.2165, 0.625, 0.2165, 0.5, 1.2]")], r"reachability"),
    ("trajectory_node", [T("margin: 0.6")], r"singularity"),
    # the loop's period, across the nodes' sections of the same files
    ("plant_node", [T("publish_period: 0.002")], r"different periods: .*'trajectory_node.publish_period' = 0.002"),
    ("controller_node", [P("control_period: 0.002")], r"different periods: 'plant_node.control_period' = 0.002"),
    ("trajectory_node", [C("control_period: 0.0005")], r"'controller_node.control_period' = 0.0005"),
    # files that do not exist, cannot be read or are no parameter files, and their paths
    ("plant_node", [P("stats_file: /no/such/folder/plant.json")], r"'plant_node.stats_file': folder '/no/such/folder'"),
    ("controller_node", [C("stats_file: /no/such/folder/c.json")], r"'controller_node.stats_file': folder"),
    ("trajectory_node", [T("stats_file: /no/such/folder/t.json")], r"'trajectory_node.stats_file': folder"),
    ("plant_node", [P("robot_file: /no/such/robot.yaml")], r"'plant_node.robot_file': file '/no/such/robot.yaml' does"),
    ("trajectory_node", [T("robot_file: /no/such/robot.yaml")], r"'trajectory_node.robot_file': file"),
    ("plant_node", [Raw("plant_node: [\n")], r"parameter file .* is not valid YAML"),
    ("plant_node", [Raw("plant_node:\n  parameters: {}\n")], r"node 'plant_node/parameters' must contain exactly one"),
    ("plant_node", [Raw("- 1\n")], r"must map node names to 'ros__parameters'"),
    ("plant_node", [Raw(bytes(range(256)))], r"parameter file .* is not a text file"),
    ("plant_node", [Raw("plant_node:\n  ros__parameters:\n    a: &x [1.0, 0.0]\n    gravity: *x\n")],
     r"'plant_node.gravity' reuses an anchor"),
    # builtins: plant_node owns the clock
    ("plant_node", [P("use_sim_time: true")], r"'plant_node.use_sim_time' must be false, got true: plant_node owns"),
    ("plant_node", [Rule("use_sim_time:=true")], r"'plant_node.use_sim_time' must be false, got true"),
    ("plant_node", [File("/**", "use_sim_time: true")], r"'plant_node.use_sim_time' must be false"),
]

GOOD: list[tuple[str, list[File | Raw | Rule]]] = [
    ("controller_node", [C("kp: [40, 40, 40]")]),  # integers for doubles, over the doubles of common.yaml
    ("controller_node", [Rule("kp:=[31.5, 30.0, 30.0]")]),
    ("plant_node", [P("torque_limit: 1e2\nsensors:\n  seed: 0x10")]),  # 1e2 is a number, 0x10 an integer
    ("plant_node", [File("/**", "min_subscribers: 1"), P("min_subscribers: 2"), File("/**", "min_subscribers: 3")]),
    ("controller_node", [File("/**", "stale_timeout: 1.0"), Rule("stale_timeout:=2.0")]),  # one section, in order
    ("plant_node", [P("duration: 1.0"), Rule("duration:=2.0")]),  # -p ('/**') after the node's own section
    ("controller_node", [C("use_sim_time: true")]),
    ("trajectory_node", [Rule("use_sim_time:=true")]),
    ("trajectory_node", [T("vertices: [0.375, 0.21650635094610965, 0.625, 0.21650635094610965, 0.5, "
                           "0.4330127018922193]\nrepetitions: 2")]),
]


def argv_for(tmp_path: Path, layers: list[File | Raw | Rule]) -> tuple[list[str], list[Path]]:
    argv = ["node", "--ros-args", *[a for f in BASE for a in ("--params-file", str(f))]]
    files = []
    for i, layer in enumerate(layers):
        if isinstance(layer, Rule):
            argv += ["-p", layer.rule]
            continue
        path = tmp_path / f"layer{i}.yaml"
        text = layer.text if isinstance(layer, Raw) else layer.text()
        path.write_bytes(text) if isinstance(text, bytes) else path.write_text(text)
        files.append(path)
        argv += ["--params-file", str(path)]
    return argv, files


def test_the_table_is_large_and_names_one_parameter_per_case():
    assert len(BAD) >= 100
    assert len({(n, tuple(map(str, layers))) for n, layers, _ in BAD}) == len(BAD)  # no case twice


@pytest.mark.parametrize(("node", "layers", "match"), BAD, ids=[f"{i}-{c[0]}" for i, c in enumerate(BAD)])
def test_bad_start_up_is_refused_naming_the_parameter_by_node_and_offline(tmp_path, node, layers, match):
    argv, files = argv_for(tmp_path, layers)
    with pytest.raises(ValueError, match=match) as at_node:
        startup(node, argv)
    message = str(at_node.value)
    assert "\n" not in message and not math.isnan(len(message))
    if not any(isinstance(layer, Rule) for layer in layers):  # the offline runner reads the same files
        with pytest.raises(ValueError, match=match):
            load_scenario(Scenario("bad", (*BASE, *files)))


@pytest.mark.parametrize(("node", "layers"), GOOD)
def test_good_layerings_are_accepted_by_node_and_offline(tmp_path, node, layers):
    argv, files = argv_for(tmp_path, layers)
    startup(node, argv)
    if not any(isinstance(layer, Rule) for layer in layers):
        load_scenario(Scenario("good", (*BASE, *files)))


def test_integers_for_doubles_become_doubles(tmp_path):
    argv, _ = argv_for(tmp_path, [C("kp: [40, 40, 40]")])
    p, config = startup("controller_node", argv)  # type: ignore[misc]
    assert p.kp == (40.0, 40.0, 40.0) and all(type(v) is float for v in p.kp)
    assert config.gains.kp.dtype == float


def test_unknown_parameters_are_refused_with_the_known_ones(tmp_path):
    argv, _ = argv_for(tmp_path, [P("frictoin: 0.1")])
    with pytest.raises(ParamError, match=r"known: backend, command_timeout, control_period"):
        startup("plant_node", argv)
