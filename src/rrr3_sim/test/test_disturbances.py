import dataclasses
import math

import numpy as np
import pytest
from rrr3_sim.disturbances import (
    CompositeDisturbance,
    ConstantDisturbance,
    HarmonicDisturbance,
    NoDisturbance,
    disturbance_from_config,
)


def test_constant_on_a_subset_inside_its_window():
    d = ConstantDisturbance(5.0, joints=(0, 2), start=1.0, stop=3.0)
    assert np.all(d(0.999) == 0.0)
    np.testing.assert_array_equal(d(1.0), [5.0, 0.0, 5.0])  # start is inclusive
    np.testing.assert_array_equal(d(2.5), [5.0, 0.0, 5.0])
    assert np.all(d(3.0) == 0.0)  # stop is exclusive
    np.testing.assert_array_equal(ConstantDisturbance(-5.0)(1e6), [-5.0, -5.0, -5.0])


def test_harmonic_is_the_papers_sine_from_its_start():
    d = HarmonicDisturbance(amplitude=2.0, omega=5.0)
    for t in (0.0, 0.1, 0.7, 3.3):
        np.testing.assert_allclose(d(t), np.full(3, 2.0 * math.sin(5.0 * t)))
    late = HarmonicDisturbance(2.0, 5.0, phase=0.3, joints=[1], start=2.0, stop=4.0)
    assert np.all(late(1.9) == 0.0) and np.all(late(4.0) == 0.0)
    np.testing.assert_allclose(late(2.5), [0.0, 2.0 * math.sin(5.0 * 0.5 + 0.3), 0.0])


def test_no_disturbance_and_sum():
    assert np.all(NoDisturbance()(1.0) == 0.0)
    parts = (ConstantDisturbance(5.0, joints=(0,)), HarmonicDisturbance(2.0, 5.0, joints=(0, 1)))
    total = CompositeDisturbance(parts)
    for t in (0.0, 0.4, 1.3):
        np.testing.assert_allclose(total(t), parts[0](t) + parts[1](t))
    assert total.n == 3


def test_values_are_fresh_arrays_and_objects_are_frozen():
    d = ConstantDisturbance(5.0)
    d(0.0)[0] = 99.0
    assert d(0.0)[0] == 5.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.magnitude = 1.0


def test_other_joint_counts():
    d = ConstantDisturbance(1.0, joints=(4, 5), n=6)
    np.testing.assert_array_equal(d(0.0), [0, 0, 0, 0, 1, 1])
    assert CompositeDisturbance((d, NoDisturbance(n=6))).n == 6


def test_describe():
    assert ConstantDisturbance(5.0).describe() == "constant 5 Nm on joints [0, 1, 2]"
    assert HarmonicDisturbance(2.0, 5.0).describe() == "harmonic 2 sin(5 t) Nm on joints [0, 1, 2]"
    text = HarmonicDisturbance(2.0, 5.0, phase=0.5, joints=(1,), start=1.0, stop=2.0).describe()
    assert text == "harmonic 2 sin(5 (t - 1) + 0.5) Nm on joints [1] for 1 <= t < 2 s"
    both = CompositeDisturbance((NoDisturbance(), ConstantDisturbance(1.0, start=2.0)))
    assert both.describe() == "no disturbance + constant 1 Nm on joints [0, 1, 2] from t = 2 s"


def test_from_config_builds_each_type():
    c = disturbance_from_config({"type": "constant", "magnitude": 5.0, "joints": [0, 2]})
    assert isinstance(c, ConstantDisturbance) and c.joints == (0, 2) and c.magnitude == 5.0
    h = disturbance_from_config({"type": "harmonic", "amplitude": 2, "omega": 5, "stop": None})
    assert isinstance(h, HarmonicDisturbance) and math.isinf(h.stop)
    np.testing.assert_allclose(h(0.2), np.full(3, 2.0 * math.sin(1.0)))
    assert isinstance(disturbance_from_config({"type": "none"}), NoDisturbance)
    s = disturbance_from_config(
        {"type": "sum", "parts": [{"type": "constant", "magnitude": 1.0, "start": 1.0,
                                   "stop": 2.0}, {"type": "none"}]},
        n=4,
    )
    assert isinstance(s, CompositeDisturbance) and s.n == 4
    assert s.parts[0].start == 1.0 and s.parts[0].stop == 2.0


@pytest.mark.parametrize(
    ("cfg", "match"),
    [
        ({"type": "ramp"}, "'disturbance.type' must be one of"),
        ({"magnitude": 5.0}, "'disturbance.type' must be one of"),
        ({"type": "constant", "magnitude": 5.0, "omega": 1.0}, r"unknown key\(s\) \['omega'\]"),
        ({"type": "constant"}, r"missing key\(s\) \['magnitude'\]"),
        ({"type": "constant", "magnitude": "5"}, "'disturbance.magnitude' must be a number"),
        ({"type": "constant", "magnitude": True}, "'disturbance.magnitude' must be a number"),
        ({"type": "harmonic", "amplitude": 2.0, "omega": math.nan}, "'disturbance.omega' must be finite"),
        ({"type": "constant", "magnitude": 1.0, "joints": [3]}, r"'disturbance.joints\[0\]' = 3 is above its max"),
        ({"type": "constant", "magnitude": 1.0, "joints": [True]}, r"'disturbance.joints\[0\]' must be an integer"),
        ({"type": "constant", "magnitude": 1.0, "joints": [0, 0]}, "lists 0 twice"),
        ({"type": "constant", "magnitude": 1.0, "joints": []}, "'disturbance.joints' must be a non-empty list"),
        ({"type": "constant", "magnitude": 1.0, "joints": "012"}, "'disturbance.joints' must be a list"),
        ({"type": "constant", "magnitude": 1.0, "start": 2.0, "stop": 1.0}, "'disturbance.stop' = 1.0 must be above 2"),
        ({"type": "constant", "magnitude": 1.0, "start": 2.0, "stop": 2.0}, "'disturbance.stop' = 2.0 must be above"),
        ({"type": "constant", "magnitude": 1.0, "start": 1.0, "stop": 0.5}, "'disturbance.stop' = 0.5 must be above"),
        ({"type": "constant", "magnitude": 1.0, "start": "0"}, "'disturbance.start' must be a number"),
        ({"type": "sum", "parts": []}, "'disturbance.parts' must be a non-empty list"),
        ({"type": "sum", "parts": [{"type": "x"}]}, r"'disturbance.parts\[0\].type'"),
        ({"type": "sum", "parts": [5]}, r"'disturbance.parts\[0\]' must be a mapping"),
    ],
)
def test_bad_config_names_the_key(cfg, match):
    with pytest.raises(ValueError, match=match):
        disturbance_from_config(cfg)


def test_bad_joint_count_is_refused():
    with pytest.raises(ValueError, match=r"'n' \(number of joints\) = 0 is below its minimum 1"):
        disturbance_from_config({"type": "none"}, n=0)
