"""Bad input and singular configurations raise clear errors (ValueError subclasses naming what was wrong)."""

import numpy as np
import pytest
from model_cases import centre, parallel_singular_phi, stretched_configuration, stretched_leg_pose
from rrr3_model.kinematics import KinematicsError, SingularityError, inverse_kinematics
from rrr3_model.params import paper_robot

from rrr3_model import dynamics, integrate, jacobians, kinematics

POSE = np.array([0.5, 0.3, 0.1])
VEC = np.array([0.2, -0.1, 0.3])
BACKEND = "numpy"  # the reference integrator; test_fast.py ties the compiled kernel's errors to it


def good_args(robot) -> dict[str, dict[str, object]]:
    """Valid keyword arguments of every public function taking state arrays."""
    theta = inverse_kinematics(robot, POSE)
    return {
        "kinematics.inverse_kinematics": {"pose": POSE},
        "kinematics.distal_angles": {"pose": POSE, "theta": theta},
        "kinematics.passive_angles": {"pose": POSE, "theta": theta},
        "kinematics.loop_closure": {"pose": POSE, "theta": theta},
        "kinematics.forward_kinematics": {"theta": theta, "guess": POSE},
        "kinematics.forward_kinematics_all": {"theta": theta},
        "jacobians.jacobians": {"pose": POSE, "theta": theta},
        "jacobians.task_velocity": {"pose": POSE, "theta": theta, "theta_dot": VEC},
        "jacobians.joint_velocity": {"pose": POSE, "theta": theta, "pose_dot": VEC},
        "jacobians.joint_acceleration": {"pose": POSE, "theta": theta, "pose_dot": VEC, "pose_ddot": VEC},
        "jacobians.task_acceleration": {"pose": POSE, "theta": theta, "theta_dot": VEC, "theta_ddot": VEC},
        "jacobians.singularity_measures": {"pose": POSE, "theta": theta},
        "jacobians.check_path": {"poses": POSE[None], "margin": 0.05},
        "dynamics.twist_shape": {"theta": theta, "pose": POSE},
        "dynamics.twist_shape_dot": {"theta": theta, "theta_dot": VEC, "pose": POSE},
        "dynamics.noc_dynamics": {"theta": theta, "theta_dot": VEC, "pose": POSE},
        "dynamics.forward_dynamics": {"theta": theta, "theta_dot": VEC, "tau": VEC, "pose": POSE},
        "dynamics.inverse_dynamics": {"theta": theta, "theta_dot": VEC, "theta_ddot": VEC, "pose": POSE},
        "dynamics.body_positions": {"theta": theta, "pose": POSE},
        "dynamics.kinetic_energy": {"theta": theta, "theta_dot": VEC, "pose": POSE},
        "dynamics.potential_energy": {"theta": theta, "pose": POSE},
        "integrate.make_state": {"t": 0.0, "theta": theta, "theta_dot": VEC, "pose": POSE},
    }


MODULES = {"kinematics": kinematics, "jacobians": jacobians, "dynamics": dynamics, "integrate": integrate}


def function(name: str):
    module, attr = name.split(".")
    return getattr(MODULES[module], attr)


def bad_versions(value: np.ndarray) -> dict[str, object]:
    nan, inf = value.astype(float).copy(), value.astype(float).copy()
    nan.flat[1], inf.flat[-1] = np.nan, -np.inf
    return {"nan": nan, "inf": inf, "short": value[..., :2], "long": np.append(value, 0.0), "scalar": 0.5}


def cases():
    for fname, kwargs in good_args(paper_robot()).items():
        for arg, value in kwargs.items():
            if isinstance(value, np.ndarray):
                for kind in bad_versions(value):
                    yield pytest.param(fname, arg, kind, id=f"{fname}-{arg}-{kind}")


def test_the_good_arguments_are_good(robot):
    for fname, kwargs in good_args(robot).items():
        function(fname)(robot, **kwargs)


@pytest.mark.parametrize(("fname", "arg", "kind"), list(cases()))
def test_bad_array_raises_value_error_naming_it(robot, fname, arg, kind):
    kwargs = good_args(robot)[fname]
    kwargs[arg] = bad_versions(kwargs[arg])[kind]
    with pytest.raises(ValueError, match=f"'{arg}'"):
        function(fname)(robot, **kwargs)


def state(robot):
    theta = inverse_kinematics(robot, POSE)
    return integrate.make_state(robot, 0.0, theta, VEC, POSE)


@pytest.mark.parametrize("tau", [[np.nan, 0.0, 0.0], [0.0, 0.0], lambda t: np.array([0.0, np.inf, 0.0])])
def test_rk4_bad_torque_named(robot, tau):
    with pytest.raises(ValueError, match="'tau'"):
        integrate.rk4_step(robot, state(robot), tau, 1e-3, backend=BACKEND)


@pytest.mark.parametrize("dt", [np.nan, np.inf, 0.0, -1e-3])
def test_rk4_bad_step_named(robot, dt):
    with pytest.raises(ValueError, match="'dt'"):
        integrate.rk4_step(robot, state(robot), np.zeros(3), dt, backend=BACKEND)


@pytest.mark.parametrize("margin", [np.nan, -0.1, 1.0])
def test_rk4_bad_margin_named(robot, margin):
    with pytest.raises(ValueError, match="'margin'"):
        integrate.rk4_step(robot, state(robot), np.zeros(3), 1e-3, margin=margin, backend=BACKEND)


@pytest.mark.parametrize("t", [np.nan, np.inf])
def test_make_state_bad_time_named(robot, t):
    theta = inverse_kinematics(robot, POSE)
    with pytest.raises(ValueError, match="'t'"):
        integrate.make_state(robot, t, theta, VEC, POSE)


def test_error_hierarchy():
    for err in (kinematics.UnreachablePoseError, SingularityError, jacobians.SingularPathError):
        assert issubclass(err, KinematicsError) and issubclass(err, ValueError)


# Functions that must solve with the parallel Jacobian A (or go through T = A^-1 B ...).
NEEDS_A = {
    "task_velocity": lambda r, p, th: jacobians.task_velocity(r, p, th, VEC),
    "task_acceleration": lambda r, p, th: jacobians.task_acceleration(r, p, th, VEC, VEC),
    "twist_shape": lambda r, p, th: dynamics.twist_shape(r, th, p),
    "twist_shape_dot": lambda r, p, th: dynamics.twist_shape_dot(r, th, VEC, p),
    "noc_dynamics": lambda r, p, th: dynamics.noc_dynamics(r, th, VEC, p),
    "forward_dynamics": lambda r, p, th: dynamics.forward_dynamics(r, th, VEC, VEC, p),
    "inverse_dynamics": lambda r, p, th: dynamics.inverse_dynamics(r, th, VEC, VEC, p),
    "kinetic_energy": lambda r, p, th: dynamics.kinetic_energy(r, th, VEC, p),
    "rk4_step": lambda r, p, th: integrate.rk4_step(
        r, integrate.State(0.0, th, VEC, p), np.zeros(3), 1e-3, backend=BACKEND
    ),
}


@pytest.fixture(scope="module")
def parallel_singular_phi_value(robot):
    return parallel_singular_phi(robot)


@pytest.mark.parametrize("name", list(NEEDS_A))
def test_parallel_singular_pose_raises(robot, parallel_singular_phi_value, name):
    # at the bisected parallel singularity and 1, 2 ulps either side A is singular to machine precision
    for ulps in (0, -1, 1, -2, 2):
        phi = parallel_singular_phi_value
        for _ in range(abs(ulps)):
            phi = np.nextafter(phi, np.sign(ulps) * np.inf)
        pose = np.array([*centre(robot), phi])
        theta = inverse_kinematics(robot, pose)
        assert jacobians.singularity_measures(robot, pose, theta).parallel < 1e-13
        with pytest.raises(SingularityError, match="singular"):
            NEEDS_A[name](robot, pose, theta)


@pytest.mark.parametrize(
    "call",
    [
        lambda r, p, th: jacobians.joint_velocity(r, p, th, VEC),
        lambda r, p, th: jacobians.joint_acceleration(r, p, th, VEC, VEC),
    ],
    ids=["joint_velocity", "joint_acceleration"],
)
def test_serial_singular_pose_raises(robot, call):
    pose, theta = stretched_configuration(robot)
    assert abs(float(kinematics.loop_closure(robot, pose, theta)[0])) < 1e-12  # it is assembled
    assert jacobians.singularity_measures(robot, pose, theta).serial < 1e-12
    with pytest.raises(SingularityError, match="serial singularity"):
        call(robot, pose, theta)


def test_stretched_leg_is_reachable_only_up_to_full_length(robot):
    inverse_kinematics(robot, stretched_leg_pose(robot, 1.0 - 1e-9))
    with pytest.raises(kinematics.UnreachablePoseError, match="leg 1"):
        inverse_kinematics(robot, stretched_leg_pose(robot, 1.0 + 1e-9))


@pytest.mark.parametrize("margin", [0.0, 0.001, 0.00499])
def test_rk4_margin_below_the_safe_minimum_is_refused_with_the_reason(robot, margin):
    with pytest.raises(ValueError, match=r"'margin' must lie in \[0.005, 1\).*where it stops then depends on the step"):
        integrate.rk4_step(robot, state(robot), np.zeros(3), 1e-3, margin=margin, backend=BACKEND)
