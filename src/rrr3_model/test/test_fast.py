"""The numba kernels (rrr3_model.fast) against the numpy reference (dynamics.forward_dynamics, integrate.rk4_step)."""

import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from rrr3_model.integrate import BackendError, State, make_state, resolve_backend, rk4_step
from rrr3_model.jacobians import singularity_measures
from rrr3_model.kinematics import SingularityError, inverse_kinematics
from rrr3_model.params import Friction, RobotParams, paper_robot

from rrr3_model import dynamics, fast, integrate

TOL = 1e-12  # relative to max(1, |value|): the kernels do the same arithmetic in another order
DT = 1e-3
# Platform guess from which Newton's FK fails for the theta of pose (0.5, 0.29, 0.1) (found by sampling).
DIVERGING_GUESS = np.array([-0.15157862, 0.74267793, 0.32318729])

_BASE = paper_robot()
ROBOTS = {
    "plain": _BASE,
    "gravity": _BASE.with_gravity([0.7, -9.81]),
    "payload": _BASE.with_payload(0.8, 0.03),
    "friction": replace(_BASE, friction=Friction(0.05, 0.2, 0.02, 0.1, 0.05)),
    "all": replace(_BASE.with_gravity([0.0, -9.81]).with_payload(0.5, 0.02),
                   friction=Friction(0.1, 0.3, 0.04, 0.1, 0.01)),
}


def assert_close(actual: np.ndarray, expected: np.ndarray) -> None:
    err = np.max(np.abs(actual - expected) / np.maximum(1.0, np.abs(expected)))
    assert err <= TOL, f"max relative difference {err:.3g} > {TOL}"


def random_states(robot: RobotParams, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(theta, theta_dot, tau, pose), each (n, 3): poses near the workspace centre with both measures >= 0.1."""
    rng = np.random.default_rng(seed)
    centre = np.append(robot.base_joints.mean(axis=0), 0.0)
    pose = centre + rng.uniform([-0.15, -0.15, -0.3], [0.15, 0.15, 0.3], (4 * n, 3))
    theta = inverse_kinematics(robot, pose)
    keep = singularity_measures(robot, pose, theta).worst >= 0.1
    pose, theta = pose[keep][:n], theta[keep][:n]
    assert len(pose) == n
    return theta, rng.normal(0.0, 2.0, (n, 3)), rng.normal(0.0, 3.0, (n, 3)), pose


@pytest.mark.parametrize("name", ROBOTS)
def test_forward_dynamics_matches_numpy(name: str) -> None:
    robot = ROBOTS[name]
    theta, theta_dot, tau, pose = random_states(robot, 50, seed=len(name))
    expected = dynamics.forward_dynamics(robot, theta, theta_dot, tau, pose)
    assert_close(fast.forward_dynamics(robot, theta, theta_dot, tau, pose), expected)
    # One state, and broadcasting a single torque over the batch, as the numpy function does.
    assert_close(fast.forward_dynamics(robot, theta[3], theta_dot[3], tau[3], pose[3]), expected[3])
    assert_close(fast.forward_dynamics(robot, theta, theta_dot, tau[0], pose),
                 dynamics.forward_dynamics(robot, theta, theta_dot, tau[0], pose))


def test_forward_dynamics_keeps_batch_shape() -> None:
    theta, theta_dot, tau, pose = (v.reshape(2, 5, 3) for v in random_states(_BASE, 10, seed=3))
    out = fast.forward_dynamics(_BASE, theta, theta_dot, tau, pose)
    assert out.shape == (2, 5, 3)
    assert_close(out, dynamics.forward_dynamics(_BASE, theta, theta_dot, tau, pose))


def test_model_terms_are_not_trivial() -> None:
    """Gravity, payload and friction each change thetaddot, so the comparisons above exercise them."""
    theta, theta_dot, tau, pose = random_states(_BASE, 5, seed=9)
    base = fast.forward_dynamics(_BASE, theta, theta_dot, tau, pose)
    for name in ("gravity", "payload", "friction"):
        assert np.max(np.abs(fast.forward_dynamics(ROBOTS[name], theta, theta_dot, tau, pose) - base)) > 1e-3, name


@pytest.mark.parametrize("name", ROBOTS)
def test_rk4_step_matches_numpy(name: str) -> None:
    robot = ROBOTS[name]
    theta, theta_dot, tau, pose = random_states(robot, 8, seed=10 + len(name))
    for k in range(len(theta)):
        s = make_state(robot, 0.3 * k, theta[k], theta_dot[k], pose[k])
        a = rk4_step(robot, s, tau[k], DT, backend="numba")
        b = rk4_step(robot, s, tau[k], DT, backend="numpy")
        assert a.t == b.t
        for field in ("theta", "theta_dot", "pose"):
            assert_close(getattr(a, field), getattr(b, field))


def test_time_varying_torque_is_sampled_at_the_stage_times() -> None:
    """A harmonic disturbance 2 sin(5 t) on joint 1 (paper Sec. VI): 200 steps of both backends agree."""
    robot = ROBOTS["all"]
    theta, theta_dot, _, pose = random_states(robot, 1, seed=21)
    times: list[float] = []

    def tau(t: float) -> np.ndarray:
        times.append(t)
        return np.array([2.0 * np.sin(5.0 * t) + 0.3, -0.2, 0.1])

    a = b = make_state(robot, 0.01, theta[0], 0.2 * theta_dot[0], pose[0])
    rk4_step(robot, a, tau, DT, backend="numba")
    assert times == pytest.approx([0.01, 0.01 + DT / 2, 0.01 + DT])
    for _ in range(200):
        a = rk4_step(robot, a, tau, DT, backend="numba")
        b = rk4_step(robot, b, tau, DT, backend="numpy")
    assert a.t == pytest.approx(b.t)
    for field in ("theta", "theta_dot", "pose"):
        assert np.max(np.abs(getattr(a, field) - getattr(b, field))) < 1e-10
    assert np.max(np.abs(a.theta - theta[0])) > 1e-3  # it moved: the comparison is not of two resting states


def test_margin_error_is_the_same_in_both_backends() -> None:
    theta, theta_dot, tau, pose = random_states(_BASE, 1, seed=5)
    s = make_state(_BASE, 0.0, theta[0], theta_dot[0], pose[0])
    messages = []
    for backend in ("numba", "numpy"):
        with pytest.raises(SingularityError, match=r"singularity reached at t = 0\.001 s") as info:
            rk4_step(_BASE, s, tau[0], DT, margin=0.99, backend=backend)
        messages.append(str(info.value))
    assert messages[0] == messages[1]


def test_forward_kinematics_failure_raises_in_both_backends() -> None:
    pose = np.array([0.5, 0.29, 0.1])
    s = State(0.0, inverse_kinematics(_BASE, pose), np.zeros(3), DIVERGING_GUESS)
    for backend in ("numba", "numpy"):
        with pytest.raises(SingularityError, match="forward kinematics did not converge"):
            rk4_step(_BASE, s, np.zeros(3), DT, backend=backend)


def singular_state(ulps: int) -> tuple[RobotParams, np.ndarray, np.ndarray]:
    """(robot, theta, pose) with B_1 - A_1 = (ulps ulp, 0): row 1 of A is zero (ulps = 0) or nearly so."""
    robot = replace(_BASE, platform_joint_angles=np.array([0.0, 2.0 * np.pi / 3.0, -2.0 * np.pi / 3.0]))
    x = 0.7
    for _ in range(8):  # B_1 = (x - l3, 0) on A_1 = (l1, 0) at theta_1 = 0, phi = 0, a few ulps from 0.7
        if x - robot.l3 == robot.l1:
            break
        x = np.nextafter(x, 1.0)
    assert x - robot.l3 == robot.l1
    for _ in range(ulps):
        x = np.nextafter(x, 1.0)
    return robot, np.array([0.0, 2.5, -1.0]), np.array([x, 0.0, 0.0])


@pytest.mark.parametrize("ulps", [0, 1])
def test_parallel_singularity_to_round_off_raises_singularity_error(ulps: int) -> None:
    """Exactly singular A (an exact zero pivot) and A one ulp from it (measure ~1e-16, refused by the reference)."""
    robot, theta, pose = singular_state(ulps)
    for forward_dynamics in (dynamics.forward_dynamics, fast.forward_dynamics):
        with pytest.raises(SingularityError, match="parallel Jacobian A is singular"):
            forward_dynamics(robot, theta, np.ones(3), np.zeros(3), pose)
    good_theta, _, _, good_pose = random_states(robot, 1, seed=4)
    with pytest.raises(SingularityError, match="state 1 of the batch"):
        fast.forward_dynamics(robot, np.stack((good_theta[0], theta)), np.ones((2, 3)), np.zeros(3),
                              np.stack((good_pose[0], pose)))
    for backend in ("numba", "numpy"):
        with pytest.raises(SingularityError, match="parallel Jacobian A is singular"):
            rk4_step(robot, State(0.0, theta, np.ones(3), pose), np.zeros(3), DT, backend=backend)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_bad_torque_is_refused_naming_tau(backend: str) -> None:
    theta, theta_dot, _, pose = random_states(_BASE, 1, seed=6)
    s = make_state(_BASE, 0.0, theta[0], theta_dot[0], pose[0])
    with pytest.raises(ValueError, match="'tau' contains NaN"):
        rk4_step(_BASE, s, np.array([0.0, np.nan, 0.0]), DT, backend=backend)
    with pytest.raises(ValueError, match="'tau' contains NaN"):
        rk4_step(_BASE, s, lambda t: np.array([0.0, 0.0, np.inf if t > 0.0 else 0.0]), DT, backend=backend)
    with pytest.raises(ValueError, match="'tau' must"):
        rk4_step(_BASE, s, np.zeros(4), DT, backend=backend)
    with pytest.raises(ValueError, match="'tau' must"):
        rk4_step(_BASE, s, lambda t: np.zeros(2), DT, backend=backend)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_bad_state_and_step_are_refused(backend: str) -> None:
    theta, theta_dot, _, pose = random_states(_BASE, 1, seed=7)
    s = make_state(_BASE, 0.0, theta[0], theta_dot[0], pose[0])
    for dt in (0.0, -1e-3, float("nan")):
        with pytest.raises(ValueError, match="'dt' must be a finite time step > 0"):
            rk4_step(_BASE, s, np.zeros(3), dt, backend=backend)
    with pytest.raises(ValueError, match="'theta_dot'"):
        rk4_step(_BASE, replace(s, theta_dot=np.array([0.0, np.nan, 0.0])), np.zeros(3), DT, backend=backend)
    with pytest.raises(ValueError, match="'pose'"):
        rk4_step(_BASE, replace(s, pose=np.zeros(2)), np.zeros(3), DT, backend=backend)


def test_fast_forward_dynamics_refuses_bad_input() -> None:
    with pytest.raises(ValueError, match="'tau' must have shape"):
        fast.forward_dynamics(_BASE, np.zeros(3), np.zeros(3), np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="'pose' contains NaN"):
        fast.forward_dynamics(_BASE, np.zeros(3), np.zeros(3), np.zeros(3), np.full(3, np.nan))
    theta, theta_dot, tau, pose = random_states(_BASE, 3, seed=8)
    tau[2, 1] = np.inf
    with pytest.raises(ValueError, match=r"'tau' contains NaN or infinite values \(state 2 of the batch\)"):
        fast.forward_dynamics(_BASE, theta, theta_dot, tau, pose)


def test_robot_constants_are_packed_once_per_robot() -> None:
    heavy = _BASE.with_payload(1.0, 0.1)
    assert fast.robot_constants(_BASE) is fast.robot_constants(_BASE)
    assert fast.robot_constants(heavy) is not fast.robot_constants(_BASE)
    assert not np.array_equal(fast.robot_constants(heavy), fast.robot_constants(_BASE))


def test_backend_selection(monkeypatch: pytest.MonkeyPatch) -> None:
    assert resolve_backend("numpy") == "numpy"
    assert resolve_backend("numba") == "numba"
    monkeypatch.setenv("RRR3_BACKEND", "numpy")  # no hidden state: the environment chooses nothing
    assert resolve_backend() == "numba"  # numba is pinned in requirements.txt, so 'auto' finds it
    with pytest.raises(BackendError, match="backend must be one of auto, numpy, numba, got 'cuda'"):
        resolve_backend("cuda")
    monkeypatch.setattr(integrate, "_numba_available", lambda: False)
    assert resolve_backend("auto") == "numpy"
    with pytest.raises(BackendError, match="numba is not installed"):
        resolve_backend("numba")


_DEPENDENCY = "from numba import njit\n\n\n@njit(cache=True)\ndef value():\n    return {}\n"
_CALLER = """import dep
from numba import njit

from rrr3_model import fast


@njit(cache=True)
def call():
    return dep.value()


if {refresh}:
    fast.refresh_caches(__file__, [call], [dep])
print(call())
"""


def test_a_kernel_calling_another_files_kernel_is_recompiled_when_that_file_changes(tmp_path):
    """numba's cache sees only a function's own file; refresh_caches (plant_kernels, batch) sees the callees' too."""
    (tmp_path / "plain.py").write_text(_CALLER.format(refresh=False))
    (tmp_path / "refreshed.py").write_text(_CALLER.format(refresh=True))
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    env.pop("NUMBA_CACHE_DIR", None)  # the caches in tmp_path/__pycache__

    def run(module: str) -> str:
        done = subprocess.run([sys.executable, "-m", module], env=env, cwd=tmp_path, capture_output=True, text=True,
                              timeout=120, check=True)
        return done.stdout.strip()

    (tmp_path / "dep.py").write_text(_DEPENDENCY.format(1))
    assert (run("plain"), run("refreshed")) == ("1", "1")  # both compiled and cached
    (tmp_path / "dep.py").write_text(_DEPENDENCY.format(2))
    assert run("plain") == "1"  # the stale machine code of dep.value, from plain's cache
    assert run("refreshed") == "2"
    assert run("refreshed") == "2"  # and cached again
