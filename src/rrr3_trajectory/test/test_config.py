import array

import numpy as np
import pytest
from rrr3_model.params import paper_robot
from rrr3_trajectory.config import DEFAULTS, DESCRIPTIONS, ConfigError, trajectory_from_config
from rrr3_trajectory.paths import rectangle, triangle
from rrr3_trajectory.setpoints import TrajectoryGenerator, UnreachablePathError
from rrr3_trajectory.timing import TimingLaw

ROBOT = paper_robot()


def test_every_key_is_described():
    assert set(DESCRIPTIONS) == set(DEFAULTS)


def test_empty_config_gives_the_default_trajectory():
    gen = trajectory_from_config({}, ROBOT)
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
    gen = trajectory_from_config(cfg, ROBOT)
    np.testing.assert_array_equal(gen.path.vertices, np.reshape(flat, (4, 2)))
    assert gen.path.phi == 0.1
    assert gen.timing == TimingLaw("smooth", speed=0.2, repetitions=3, hold=1.5)
    assert gen.mode == (1, 1, -1) and gen.margin == 0.2
    assert gen.duration == pytest.approx(1.5 + 3 * gen.path.perimeter / 0.2)


def test_edge_durations_override_speed():
    gen = trajectory_from_config({"path": "rectangle", "edge_durations": [1.0, 2.0, 1.0, 2.0], "speed": 0.3}, ROBOT)
    assert gen.timing.duration == (1.0, 2.0, 1.0, 2.0) and gen.timing.speed is None
    assert gen.duration == pytest.approx(6.0)
    np.testing.assert_allclose(gen.path.vertices, rectangle().vertices)


@pytest.mark.parametrize(
    ("cfg", "key", "message"),
    [
        ({"shape": "triangle"}, "shape", "unknown key"),
        ({"path": "circle"}, "path", "must be one of"),
        ({"path": 3}, "path", "must be one of"),
        ({"vertices": [0.4, 0.2, 0.6]}, "vertices", "needs 6 numbers"),
        ({"path": "rectangle", "vertices": [0.4, 0.2, 0.6, 0.2, 0.5, 0.4]}, "vertices", "needs 8 numbers"),
        ({"vertices": "0.4 0.2"}, "vertices", "must be a list"),
        ({"vertices": [0.4, 0.2, 0.6, 0.2, 0.5, None]}, "vertices", "element 5 must be a finite number"),
        ({"vertices": [0.4, 0.2, 0.5, 0.3, 0.6, 0.4]}, "vertices", "collinear"),
        ({"path": "rectangle", "vertices": [0.4, 0.2, 0.6, 0.2, 0.65, 0.4, 0.4, 0.4]}, "vertices", "not a rectangle"),
        ({"phi": 4.0}, "phi", r"must lie in \[-3.14159, 3.14159\]"),
        ({"phi": "0"}, "phi", "must be a number"),
        ({"timing": "jerky"}, "timing", "must be one of"),
        ({"speed": 0.0}, "speed", r"must lie in \(0, 1\]"),
        ({"speed": 2.0}, "speed", r"must lie in \(0, 1\]"),
        ({"speed": float("nan")}, "speed", "must lie in"),
        ({"edge_durations": [1.0, 2.0]}, "edge_durations", r"one value per edge \(3\), got 2"),
        ({"edge_durations": [1.0, -2.0, 1.0]}, "edge_durations", "element 1 must be > 0"),
        ({"repetitions": 0}, "repetitions", r"must lie in \[1, 1000\]"),
        ({"repetitions": 2.5}, "repetitions", "must be an integer"),
        ({"hold": -1.0}, "hold", "must lie in"),
        ({"margin": 1.0}, "margin", r"must lie in \[0, 1\)"),
        ({"working_mode": [1, 1]}, "working_mode", "must hold 3 signs"),
        ({"working_mode": [1, 2, 1]}, "working_mode", r"\+1 or -1"),
        ({"working_mode": [1.0, 1.0, 1.0]}, "working_mode", "must be an integer"),
    ],
)
def test_bad_config_refused_naming_the_key(cfg, key, message):
    with pytest.raises(ConfigError, match=message) as info:
        trajectory_from_config(cfg, ROBOT)
    assert info.value.key == key
    assert f"'{key}'" in str(info.value)


def test_non_mapping_config_refused():
    with pytest.raises(ConfigError, match="must be a mapping"):
        trajectory_from_config([("path", "triangle")], ROBOT)


def test_unreachable_configured_path_refused():
    with pytest.raises(UnreachablePathError, match="reachability"):
        trajectory_from_config({"vertices": [0.4, 0.25, 1.3, 0.3, 0.5, 0.45]}, ROBOT)
