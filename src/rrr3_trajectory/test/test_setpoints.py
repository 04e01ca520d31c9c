import itertools

import numpy as np
import pytest
from rrr3_model.jacobians import singularity_measures
from rrr3_model.kinematics import (
    SingularityError,
    UnreachablePoseError,
    forward_kinematics,
    inverse_kinematics,
    loop_closure,
)
from rrr3_model.params import paper_robot
from rrr3_trajectory.paths import rectangle, triangle
from rrr3_trajectory.setpoints import (
    CHECK_STEP,
    PathRejectedError,
    SingularPathError,
    TrajectoryGenerator,
    UnreachablePathError,
)
from rrr3_trajectory.timing import TimingLaw, vertex_times

ROBOT = paper_robot()
# A reachable triangle reaching down towards (0.35, 0) where the parallel measure drops to ~0.04.
NEAR_PARALLEL = [(0.5, 0.29), (0.35, 0.0), (0.45, 0.1)]
# A reachable triangle reaching (0.8, 0.1), where leg 3 is nearly stretched (serial measure ~0.05).
NEAR_SERIAL = [(0.6, 0.25), (0.8, 0.1), (0.7, 0.25)]


def generator(path=None, kind="smooth", **kwargs):
    law = TimingLaw(kind, speed=0.1, repetitions=2, hold=0.5)
    return TrajectoryGenerator(ROBOT, triangle() if path is None else path, law, **kwargs)


def edge_times(gen, per_edge=6):
    times = vertex_times(gen.path, gen.timing)
    return np.concatenate([np.linspace(a, b, per_edge + 2)[1:-1] for a, b in itertools.pairwise(times)])


@pytest.mark.parametrize("path", [triangle(phi=0.1), rectangle()])
@pytest.mark.parametrize("mode", [(1, 1, 1), (1, 1, -1)])
def test_joint_setpoints_close_the_loop_and_map_back_to_the_pose(path, mode):
    gen = generator(path, mode=mode, margin=0.0)
    sp = gen.sample_many(np.linspace(0.0, gen.duration + 1.0, 40))
    assert np.max(np.abs(loop_closure(ROBOT, sp.pose, sp.q))) < 1e-12
    pose = forward_kinematics(ROBOT, sp.q, sp.pose + np.array([1e-3, -1e-3, 1e-3]))
    np.testing.assert_allclose(pose, sp.pose, atol=1e-10)
    np.testing.assert_allclose(sp.q, inverse_kinematics(ROBOT, sp.pose, mode), atol=1e-15)


@pytest.mark.parametrize("kind", ["constant_speed", "smooth"])
def test_qd_qdd_match_finite_differences_of_q_on_edges(kind):
    gen = generator(rectangle(phi=-0.2), kind)
    ts = edge_times(gen)
    h = 1e-3
    q_m, q_0, q_p = (gen.sample_many(ts + d).q for d in (-h, 0.0, h))
    sp = gen.sample_many(ts)
    np.testing.assert_allclose((q_p - q_m) / (2 * h), sp.qd, atol=1e-6)
    np.testing.assert_allclose((q_p - 2 * q_0 + q_m) / h**2, sp.qdd, atol=1e-5)
    assert np.max(np.abs(sp.qd)) > 0.05  # the check is not vacuous


def test_sample_matches_sample_many_and_is_deterministic():
    a, b = generator(), generator()
    ts = np.array([0.0, 0.7, 3.3, 9.1, a.duration + 5.0])
    many = a.sample_many(ts)
    for k, t in enumerate(ts):
        one = b.sample(float(t))
        for field in ("q", "qd", "qdd", "pose", "pose_dot"):
            assert getattr(one, field).shape == (3,)
            np.testing.assert_array_equal(getattr(one, field), getattr(many, field)[k])
    assert many.q.shape == (5, 3) and many.t.shape == (5,)


def test_done_and_rest_after_the_end():
    gen = generator(kind="constant_speed")
    assert not gen.done(0.0) and not gen.done(gen.duration - 1e-6)
    assert gen.done(gen.duration) and gen.done(gen.duration + 10.0)
    sp = gen.sample(gen.duration + 3.0)
    np.testing.assert_array_equal(sp.qd, 0.0)
    np.testing.assert_array_equal(sp.qdd, 0.0)
    np.testing.assert_allclose(sp.q, inverse_kinematics(ROBOT, [*gen.path.vertices[0], gen.path.phi]), atol=1e-15)


def test_measures_of_the_default_paths_respect_the_margin():
    for path in (triangle(), rectangle()):
        gen = TrajectoryGenerator(ROBOT, path, TimingLaw())
        poses, _ = path.sample(CHECK_STEP)
        assert len(gen.measures.parallel) == len(poses)
        assert np.min(gen.measures.worst) >= gen.margin


def test_margin_just_above_the_path_minimum_is_refused():
    gen = generator(margin=0.0)
    worst = float(np.min(gen.measures.worst))
    generator(margin=worst - 1e-9)
    with pytest.raises(SingularPathError):
        generator(margin=worst + 1e-9)


def test_unreachable_path_refused_naming_the_first_bad_sample():
    path = triangle([(0.4, 0.25), (1.2, 0.3), (0.5, 0.45)])
    with pytest.raises(UnreachablePathError, match=r"reachability.*sample \d+ .*on edge 1") as info:
        generator(path)
    err = info.value
    assert isinstance(err, PathRejectedError) and isinstance(err, UnreachablePoseError) and isinstance(err, ValueError)
    assert err.check == "reachability"
    poses, arcs = path.sample(CHECK_STEP)
    np.testing.assert_array_equal(err.pose, poses[err.sample])
    assert err.arc == arcs[err.sample]
    with pytest.raises(UnreachablePoseError):
        inverse_kinematics(ROBOT, err.pose)
    inverse_kinematics(ROBOT, poses[: err.sample])  # every earlier sample is reachable


@pytest.mark.parametrize(("vertices", "kind"), [(NEAR_PARALLEL, "parallel"), (NEAR_SERIAL, "serial")])
def test_too_close_to_singular_path_refused(vertices, kind):
    path = triangle(vertices)
    with pytest.raises(SingularPathError, match=f"{kind} singularity measure") as info:
        generator(path, margin=0.1)
    err = info.value
    assert isinstance(err, SingularityError) and isinstance(err, ValueError)
    assert err.check == f"{kind} singularity margin"
    poses, _ = path.sample(CHECK_STEP)
    np.testing.assert_array_equal(err.pose, poses[err.sample])
    theta = inverse_kinematics(ROBOT, poses[: err.sample + 1])
    values = getattr(singularity_measures(ROBOT, poses[: err.sample + 1], theta), kind)
    assert values[-1] < 0.1 and np.all(values[:-1] >= 0.1)  # the first offending sample is named
    generator(path, margin=0.01)  # reachable: only the margin refuses it


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"margin": 1.0}, ValueError, r"'margin' must lie in \[0, 1\)"),
        ({"margin": "0.1"}, ValueError, "'margin' must be a number"),
        ({"mode": (1, 0, 1)}, ValueError, "working mode"),
        ({"path": "triangle"}, TypeError, "'path' must be a Polygon"),
        ({"timing": 0.1}, TypeError, "'timing' must be a TimingLaw"),
    ],
)
def test_bad_constructor_arguments_refused(kwargs, error, message):
    args = {"path": triangle(), "timing": TimingLaw(), **kwargs}
    with pytest.raises(error, match=message):
        TrajectoryGenerator(ROBOT, **args)


def test_bad_sample_times_refused():
    gen = generator()
    with pytest.raises(ValueError, match="'t' must be a scalar"):
        gen.sample(np.array([0.0, 1.0]))
    with pytest.raises(ValueError, match="'ts' must be a 1-D array"):
        gen.sample_many(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="'t' must be finite"):
        gen.sample_many([0.0, np.inf])
