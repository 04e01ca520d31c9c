import itertools

import numpy as np
import pytest
from rrr3_trajectory.paths import Polygon, rectangle, triangle
from rrr3_trajectory.timing import (
    DEFAULT_SPEED,
    TimingError,
    TimingLaw,
    edge_durations,
    platform_motion,
    time_scaling,
    total_duration,
    vertex_times,
)

PATH = triangle(phi=0.25)
LAWS = ("constant_speed", "smooth")


@pytest.mark.parametrize("kind", LAWS)
def test_waypoints_reached_at_vertex_times(kind):
    law = TimingLaw(kind, speed=0.1, repetitions=2, hold=1.5)
    times = vertex_times(PATH, law)
    assert times[0] == pytest.approx(1.5)
    assert times[-1] == pytest.approx(total_duration(PATH, law))
    np.testing.assert_allclose(np.diff(times), np.tile(PATH.edge_lengths / 0.1, 2), rtol=1e-12)
    pose, _, _ = platform_motion(PATH, law, times)
    expected = np.vstack((np.tile(PATH.vertices, (2, 1)), PATH.vertices[:1]))
    np.testing.assert_allclose(pose[:, :2], expected, atol=1e-12)


def test_constant_speed_on_edges():
    law = TimingLaw("constant_speed", speed=0.08)
    times = vertex_times(PATH, law)
    for k, (t0, t1) in enumerate(itertools.pairwise(times)):
        ts = np.linspace(t0, t1, 9)[1:-1]
        pose, vel, acc = platform_motion(PATH, law, ts)
        direction = PATH.edge_vectors[k] / PATH.edge_lengths[k]
        np.testing.assert_allclose(vel[:, :2], np.tile(0.08 * direction, (len(ts), 1)), atol=1e-15)
        np.testing.assert_array_equal(acc, 0.0)
        u = (ts - t0) / (t1 - t0)  # linear in time along the edge
        np.testing.assert_allclose(pose[:, :2], PATH.waypoints[k] + u[:, None] * PATH.edge_vectors[k], atol=1e-15)


def test_constant_speed_velocity_jumps_at_a_vertex():
    law = TimingLaw("constant_speed", speed=0.1)
    tv = vertex_times(PATH, law)[1]
    _, vel, _ = platform_motion(PATH, law, [tv - 1e-9, tv + 1e-9])
    assert np.linalg.norm(vel[1] - vel[0]) > 0.1  # 120 degree turn at full speed


@pytest.mark.parametrize("path", [PATH, rectangle()])
def test_smooth_law_is_continuous_in_position_velocity_acceleration(path):
    law = TimingLaw("smooth", speed=0.1, repetitions=2, hold=0.5)
    eps = 1e-7
    for tv in vertex_times(path, law):
        before = platform_motion(path, law, tv - eps)
        after = platform_motion(path, law, tv + eps)
        for b, a in zip(before, after, strict=True):
            np.testing.assert_allclose(a, b, atol=1e-5)
        np.testing.assert_allclose(platform_motion(path, law, tv)[1], 0.0, atol=1e-9)  # rest at vertices
        np.testing.assert_allclose(platform_motion(path, law, tv)[2], 0.0, atol=1e-6)


@pytest.mark.parametrize("kind", LAWS)
def test_velocity_and_acceleration_are_derivatives_of_position(kind):
    law = TimingLaw(kind, speed=0.1, hold=0.3)
    times = vertex_times(PATH, law)
    ts = np.concatenate([np.linspace(a, b, 7)[1:-1] for a, b in itertools.pairwise(times)])
    h = 1e-4
    p_m, v_m, _ = platform_motion(PATH, law, ts - h)
    _, v_0, a_0 = platform_motion(PATH, law, ts)
    p_p, v_p, _ = platform_motion(PATH, law, ts + h)
    np.testing.assert_allclose((p_p - p_m) / (2 * h), v_0, atol=1e-8)
    np.testing.assert_allclose((v_p - v_m) / (2 * h), a_0, atol=1e-6)


def test_smooth_peak_speed_is_15_over_8_of_the_mean():
    law = TimingLaw("smooth", duration=2.0)
    ts = np.linspace(0.0, 2.0, 2001)
    _, vel, _ = platform_motion(PATH, law, ts)
    peak = np.max(np.hypot(vel[:, 0], vel[:, 1]))
    assert peak == pytest.approx(15 / 8 * PATH.edge_lengths[0] / 2.0, rel=1e-6)


def test_time_scaling_boundary_values():
    u = np.array([0.0, 1.0])
    for kind in LAWS:
        s, _, _ = time_scaling(kind, u)
        np.testing.assert_array_equal(s, [0.0, 1.0])
    _, ds, dds = time_scaling("smooth", u)
    np.testing.assert_array_equal(ds, 0.0)
    np.testing.assert_array_equal(dds, 0.0)


def test_repetitions_repeat_the_lap():
    law = TimingLaw("smooth", speed=0.1, repetitions=3, hold=2.0)
    lap = float(np.sum(edge_durations(PATH, law)))
    assert total_duration(PATH, law) == pytest.approx(2.0 + 3 * lap)
    ts = 2.0 + np.linspace(0.0, lap, 50, endpoint=False)
    first = platform_motion(PATH, law, ts)
    for k in (1, 2):
        for a, b in zip(first, platform_motion(PATH, law, ts + k * lap), strict=True):
            np.testing.assert_allclose(b, a, atol=1e-12)


@pytest.mark.parametrize("kind", LAWS)
def test_hold_before_start_and_end_behaviour(kind):
    law = TimingLaw(kind, speed=0.1, repetitions=2, hold=1.0)
    end = total_duration(PATH, law)
    ts = np.array([-5.0, 0.0, 0.5, 0.999, end, end + 0.1, end + 100.0])
    pose, vel, acc = platform_motion(PATH, law, ts)
    np.testing.assert_allclose(pose, np.tile([*PATH.vertices[0], PATH.phi], (len(ts), 1)), atol=1e-12)
    np.testing.assert_array_equal(vel, 0.0)
    np.testing.assert_array_equal(acc, 0.0)


def test_open_path_ends_at_its_last_vertex():
    path = Polygon(np.array([[0.4, 0.2], [0.6, 0.2], [0.6, 0.35]]), closed=False)
    law = TimingLaw(speed=0.1)
    assert total_duration(path, law) == pytest.approx(3.5)
    pose, vel, _ = platform_motion(path, law, 10.0)
    np.testing.assert_allclose(pose[:2], (0.6, 0.35), atol=1e-15)
    np.testing.assert_array_equal(vel, 0.0)


def test_phi_constant_and_shapes_follow_t():
    law = TimingLaw("smooth", speed=0.1)
    ts = np.linspace(-1.0, total_duration(PATH, law) + 1.0, 12).reshape(3, 4)
    pose, vel, acc = platform_motion(PATH, law, ts)
    assert pose.shape == vel.shape == acc.shape == (3, 4, 3)
    np.testing.assert_array_equal(pose[..., 2], PATH.phi)
    np.testing.assert_array_equal(vel[..., 2], 0.0)
    np.testing.assert_array_equal(acc[..., 2], 0.0)
    single = platform_motion(PATH, law, ts[1, 2])
    assert single[0].shape == (3,)
    np.testing.assert_array_equal(single[0], pose[1, 2])


def test_durations_by_speed_scalar_or_per_edge():
    assert TimingLaw().speed == DEFAULT_SPEED
    np.testing.assert_allclose(edge_durations(PATH, TimingLaw(speed=0.2)), PATH.edge_lengths / 0.2)
    np.testing.assert_array_equal(edge_durations(PATH, TimingLaw(duration=1.5)), [1.5, 1.5, 1.5])
    np.testing.assert_array_equal(edge_durations(PATH, TimingLaw(duration=[1.0, 2.0, 3.0])), [1.0, 2.0, 3.0])
    times = vertex_times(PATH, TimingLaw("smooth", duration=(1.0, 2.0, 3.0), hold=0.5))
    np.testing.assert_allclose(times, [0.5, 1.5, 3.5, 6.5])


def test_law_keeps_its_normalised_fields():
    assert TimingLaw(duration=[1, 2, 3]).duration == (1.0, 2.0, 3.0)
    assert TimingLaw(duration=2).duration == 2.0 and TimingLaw(speed=1).speed == 1.0


def test_law_not_fitting_the_path_refused():
    with pytest.raises(TimingError, match="'duration' has 2 values but the path has 3 edges"):
        edge_durations(PATH, TimingLaw(duration=(1.0, 2.0)))
    open_path = Polygon(PATH.vertices, closed=False)
    with pytest.raises(TimingError, match="needs a closed path"):
        total_duration(open_path, TimingLaw(repetitions=2))
    with pytest.raises(TimingError, match="'t' must be finite"):
        platform_motion(PATH, TimingLaw(), [0.0, np.nan])
