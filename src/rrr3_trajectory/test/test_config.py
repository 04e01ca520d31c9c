"""trajectory_node's one schema and the generator it builds: defaults, mapping, and every refusal of the
path and timing inputs, made once at this boundary (TimingLaw checks nothing itself)."""

import array
import math

import numpy as np
import pytest
from rrr3_model.params import paper_robot
from rrr3_ros.param_spec import ParamError
from rrr3_trajectory.config import trajectory_from_config
from rrr3_trajectory.paths import rectangle, triangle
from rrr3_trajectory.setpoints import TrajectoryGenerator, UnreachablePathError
from rrr3_trajectory.timing import TimingLaw
from rrr3_trajectory.trajectory_params import (
    PATH_KEYS,
    TRAJECTORY_PARAMS,
    TrajectoryParams,
    path_config,
    trajectory_setup,
)

ROBOT = paper_robot()


def test_path_keys_are_parameters_and_every_parameter_is_bounded():
    names = {s.name for s in TRAJECTORY_PARAMS}
    assert set(PATH_KEYS) <= names
    for s in TRAJECTORY_PARAMS:
        assert s.description and (s.choices or s.min is not None or s.kind in ("str", "str[]")), s.name


def test_empty_config_gives_the_default_trajectory():
    gen = trajectory_setup({}, ROBOT)
    ref = TrajectoryGenerator(ROBOT, triangle(), TimingLaw())
    np.testing.assert_array_equal(gen.path.vertices, ref.path.vertices)
    assert gen.timing == ref.timing and gen.mode == ref.mode and gen.margin == ref.margin
    ts = np.linspace(0.0, ref.duration, 7)
    np.testing.assert_array_equal(gen.sample_many(ts).q, ref.sample_many(ts).q)


def test_full_config_maps_onto_path_timing_and_generator():
    flat = [0.4, 0.2, 0.62, 0.2, 0.62, 0.35, 0.4, 0.35]
    cfg = {
        "path": "rectangle",
        "vertices": array.array("d", flat),  # what rclpy hands back for a double array
        "phi": 0.1,
        "timing": "smooth",
        "speed": 0.2,
        "edge_durations": [],
        "repetitions": 3,
        "hold": 1.5,
        "margin": 0.2,
        "working_mode": array.array("q", [1, 1, -1]),
    }
    gen = trajectory_setup(cfg, ROBOT)
    np.testing.assert_array_equal(gen.path.vertices, np.reshape(flat, (4, 2)))
    assert gen.path.phi == 0.1
    assert gen.timing == TimingLaw("smooth", speed=0.2, repetitions=3, hold=1.5)
    assert gen.mode == (1, 1, -1) and gen.margin == 0.2
    assert gen.duration == pytest.approx(1.5 + 3 * gen.path.perimeter / 0.2)
    # The node's route: its checked values, the path keys of them, then the builder.
    p = TrajectoryParams.from_values(cfg)
    again = trajectory_from_config(path_config(p), ROBOT)
    np.testing.assert_array_equal(again.sample_many(np.linspace(0, 5, 11)).q, gen.sample_many(np.linspace(0, 5, 11)).q)


def test_edge_durations_override_speed():
    gen = trajectory_setup({"path": "rectangle", "edge_durations": [1.0, 2.0, 1.0, 2.0], "speed": 0.3}, ROBOT)
    assert gen.timing.duration == (1.0, 2.0, 1.0, 2.0) and gen.timing.speed is None
    assert gen.duration == pytest.approx(6.0)
    np.testing.assert_allclose(gen.path.vertices, rectangle().vertices)


# The refusals of the second schema (config.DEFAULTS) and of TimingLaw, Polygon's phi: the same bad inputs,
# refused by the one schema (or, for what needs two parameters, by the builder), naming the parameter.
BAD = [
    ({"shape": "triangle"}, "shape", "unknown parameter"),
    ({"path": "circle"}, "path", r"must be one of \['triangle', 'rectangle'\]"),
    ({"path": 3}, "path", "must be a string"),
    ({"vertices": [0.4, 0.2, 0.6]}, "vertices", "a triangle needs 6 numbers"),
    ({"path": "rectangle", "vertices": [0.4, 0.2, 0.6, 0.2, 0.5, 0.4]}, "vertices", "a rectangle needs 8 numbers"),
    ({"vertices": "0.4 0.2"}, "vertices", "must be a list"),
    ({"vertices": [0.4, 0.2, 0.6, 0.2, 0.5, None]}, r"vertices\[5\]", "must be a number, got None"),
    ({"vertices": [0.4, 0.2, 0.6, 0.2, 0.5, math.inf]}, r"vertices\[5\]", "must be finite"),
    ({"vertices": [0.4, 0.2, 0.5, 0.3, 0.6, 0.4]}, "vertices", "collinear"),
    ({"vertices": [0.4, 0.2, 0.4, 0.2, 0.6, 0.4]}, "vertices", "repeated vertex"),
    ({"path": "rectangle", "vertices": [0.4, 0.2, 0.6, 0.2, 0.65, 0.4, 0.4, 0.4]}, "vertices", "not a rectangle"),
    ({"phi": 4.0}, "phi", r"= 4.0 is above its maximum 3.14159"),
    ({"phi": math.inf}, "phi", "must be finite"),
    ({"phi": "0"}, "phi", "must be a number"),
    ({"timing": "jerky"}, "timing", r"must be one of \['constant_speed', 'smooth'\]"),
    ({"speed": 0.0}, "speed", "= 0.0 is below its minimum"),
    ({"speed": 2.0}, "speed", "= 2.0 is above its maximum 1.0"),
    ({"speed": math.nan}, "speed", "must be finite"),
    ({"speed": "fast"}, "speed", "must be a number"),
    ({"edge_durations": [1.0, 2.0]}, "edge_durations", r"one value per edge \(3\), got 2"),
    ({"edge_durations": [1.0, -2.0, 1.0]}, r"edge_durations\[1\]", "= -2.0 is below its minimum"),
    ({"edge_durations": [1.0, 0.0, 1.0]}, r"edge_durations\[1\]", "= 0.0 is below its minimum"),
    ({"repetitions": 0}, "repetitions", r"= 0 is below its minimum 1"),
    ({"repetitions": 2.5}, "repetitions", "must be an integer"),
    ({"repetitions": 2.0}, "repetitions", "must be an integer"),
    ({"repetitions": True}, "repetitions", "must be an integer"),
    ({"repetitions": 1001}, "repetitions", "is above its maximum 1000"),
    ({"hold": -1.0}, "hold", "is below its minimum"),
    ({"hold": -0.1}, "hold", "is below its minimum"),
    ({"margin": 1.0}, "margin", "is above its maximum 0.99"),
    ({"working_mode": [1, 1]}, "working_mode", "must have 3 elements"),
    ({"working_mode": [1, 2, 1]}, r"working_mode\[1\]", r"must be one of \[-1, 1\]"),
    ({"working_mode": [1.0, 1.0, 1.0]}, r"working_mode\[0\]", "must be an integer"),
    ({"publish_period": 0.0}, "publish_period", "is below its minimum"),
    ({"robot_file": "/no/robot.yaml"}, "robot_file", "does not exist"),
]


@pytest.mark.parametrize(("cfg", "key", "message"), BAD)
def test_bad_config_refused_naming_the_parameter(cfg, key, message):
    with pytest.raises(ParamError, match=rf"(?=.*'trajectory_node\.{key}')(?=.*{message})") as info:
        trajectory_setup(cfg, ROBOT)
    assert "trajectory_node." in str(info.value)


def test_non_mapping_config_refused():
    with pytest.raises((ParamError, TypeError, ValueError)):
        trajectory_setup([("path", "triangle")], ROBOT)


def test_unreachable_configured_path_refused():
    with pytest.raises(UnreachablePathError, match="reachability"):
        trajectory_setup({"vertices": [0.4, 0.25, 1.3, 0.3, 0.5, 0.45]}, ROBOT)
