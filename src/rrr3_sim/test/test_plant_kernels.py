"""The plant's compiled step (plant_kernels, the numba backend) against the Python classes and the numpy backend."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from rrr3_model.dynamics import forward_dynamics
from rrr3_model.integrate import BackendError, State
from rrr3_model.kinematics import SingularityError
from rrr3_model.params import paper_robot
from rrr3_sim.disturbances import (
    CompositeDisturbance,
    ConstantDisturbance,
    HarmonicDisturbance,
    NoDisturbance,
    disturbance_table,
)
from rrr3_sim.plant import PayloadChange, Plant, PlantConfig
from rrr3_sim.sensors import SensorSpec, SensorSuite

from rrr3_sim import plant_kernels

POSE = (0.5, 0.2887, 0.05)
DISTURBANCES = [
    NoDisturbance(),
    ConstantDisturbance(5.0),
    HarmonicDisturbance(2.0, 5.0),
    HarmonicDisturbance(-1.5, 40.0, phase=0.3, joints=(2, 0), start=0.1, stop=0.25),
    ConstantDisturbance(-2.0, joints=(1,), start=0.05),
    CompositeDisturbance((ConstantDisturbance(1.0, joints=(0,)), NoDisturbance(),
                          CompositeDisturbance((HarmonicDisturbance(0.5, 7.0, joints=(0, 1), stop=0.2),
                                                ConstantDisturbance(3.0, start=0.1, stop=0.1000005))))),
]
# Window edges included: start belongs to the window, stop does not.
TIMES = [0.0, 0.05, 0.0999999, 0.1, 0.1000005, 0.1234, 0.2, 0.25, 0.3, 7.5]


@dataclass(frozen=True)
class Ramp:
    """A disturbance of another kind than the package's: the Protocol, without a table."""

    n: int = 3

    def __call__(self, t: float) -> np.ndarray:
        return np.full(self.n, t)

    def describe(self) -> str:
        return "ramp"


@pytest.mark.parametrize("d", DISTURBANCES, ids=lambda d: d.describe())
def test_the_table_evaluates_as_the_python_classes(d):
    table = disturbance_table(d)
    out = np.empty(3)
    for t in TIMES:
        plant_kernels.disturbance_into(t, table, out)
        np.testing.assert_array_equal(out, d(t), err_msg=f"{d.describe()} at t = {t}")


def test_a_disturbance_without_a_table_steps_with_numpy_or_is_refused_by_name():
    assert disturbance_table(Ramp()) is None
    assert disturbance_table(CompositeDisturbance((ConstantDisturbance(1.0), Ramp()))) is None
    assert Plant(paper_robot(), PlantConfig(initial_pose=POSE), Ramp()).backend == "numpy"
    with pytest.raises(BackendError, match=r"backend 'numba' takes the constant, harmonic and summed .*Ramp"):
        Plant(paper_robot(), PlantConfig(initial_pose=POSE, backend="numba"), Ramp())


def _plant(backend: str) -> Plant:
    """Everything the compiled step takes: two substeps, a payload put on between, a saturating command,
    a summed disturbance with windows and noisy, lagged, delayed sensors."""
    specs = {"position": SensorSpec(noise_std=1e-4, resolution=1e-4), "velocity": SensorSpec(lag_tau=0.002),
             "acceleration": SensorSpec(noise_std=0.5, delay_samples=2)}
    cfg = PlantConfig(initial_pose=POSE, physics_dt=5e-4, torque_limit=1.2, backend=backend,
                      payload_changes=(PayloadChange(0.1005, 0.5, 0.01),))
    return Plant(paper_robot(), cfg, DISTURBANCES[-1], SensorSuite(specs, 1e-3, seed=3))


def _command(k: int) -> np.ndarray:
    return np.array([1.5 * math.sin(0.02 * k), -0.8, 0.3 * math.cos(0.05 * k)])  # joint 0 saturates at times


def test_the_numba_plant_equals_the_numpy_plant():
    a, b = _plant("numba"), _plant("numpy")
    assert (a.backend, b.backend) == ("numba", "numpy")
    saturated = False
    for k in range(300):
        sa, sb = a.sample(), b.sample()
        for field in ("position", "velocity", "effort", "acceleration", "true_acceleration", "disturbance", "pose"):
            np.testing.assert_allclose(getattr(sa, field), getattr(sb, field), rtol=1e-10, atol=1e-11,
                                       err_msg=f"{field} at sample {k}")
        a.step(_command(k))
        b.step(_command(k))
        np.testing.assert_array_equal(a.applied, b.applied)
        saturated = saturated or a.applied[0] == 1.2
    assert a.robot.payload_mass == 0.5 and saturated
    np.testing.assert_allclose(a.state.theta, b.state.theta, rtol=0, atol=1e-12)


def _fresh_reading(plant: Plant) -> np.ndarray:
    s = plant.state
    return forward_dynamics(plant.robot, s.theta, s.theta_dot, plant.applied + plant.disturbance(s.t), s.pose)


def test_the_reading_the_step_leaves_is_dropped_when_the_state_or_torque_changes():
    plant = Plant(paper_robot(), PlantConfig(initial_pose=POSE), ConstantDisturbance(1.5))
    for _ in range(5):
        plant.step(np.array([0.4, -0.3, 0.2]))
    np.testing.assert_allclose(plant.sample().true_acceleration, _fresh_reading(plant), rtol=1e-11, atol=1e-12)
    plant.step(np.array([0.4, -0.3, 0.2]))
    plant.safe_stop()  # velocity and torque zero: the step's reading no longer holds
    np.testing.assert_allclose(plant.sample().true_acceleration, _fresh_reading(plant), rtol=1e-11, atol=1e-12)
    plant.step(np.array([0.4, -0.3, 0.2]))
    s = plant.state
    plant.state = State(s.t, s.theta, np.zeros(3), s.pose)  # a state set from outside
    np.testing.assert_allclose(plant.sample().true_acceleration, _fresh_reading(plant), rtol=1e-11, atol=1e-12)
    plant.step(np.array([0.4, -0.3, 0.2]))
    plant.hold()
    np.testing.assert_allclose(plant.sample().true_acceleration, _fresh_reading(plant), rtol=1e-11, atol=1e-12)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_the_saturated_command_is_held_when_the_step_stops_at_a_singularity(backend):
    plant = Plant(paper_robot(), PlantConfig(initial_pose=POSE, torque_limit=4.0, backend=backend))
    with pytest.raises(SingularityError, match="singularity reached"):
        for _ in range(20000):
            plant.step(np.array([5.0, 5.0, -7.0]))
    np.testing.assert_array_equal(plant.applied, [4.0, 4.0, -4.0])


def test_ideal_readings_are_fresh_copies_of_the_truth():
    plant = Plant(paper_robot(), PlantConfig(initial_pose=POSE), ConstantDisturbance(1.5))
    plant.step(np.array([0.4, -0.3, 0.2]))
    s = plant.sample()
    truth = (plant.state.theta, plant.state.theta_dot, plant.applied, s.true_acceleration)
    for reading, true in zip((s.position, s.velocity, s.effort, s.acceleration), truth, strict=True):
        np.testing.assert_array_equal(reading, true)
        reading += 1.0  # a reading is the caller's to keep: the plant's state does not move with it
    np.testing.assert_array_equal(plant.state.theta, s.true_position)
    np.testing.assert_array_equal(plant.applied, s.true_effort)
