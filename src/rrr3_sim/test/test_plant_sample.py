"""Plant.sample's accelerometer reading: the compiled dynamics when the backend is numba, numpy otherwise."""

from __future__ import annotations

import numpy as np
import pytest
from rrr3_model.dynamics import forward_dynamics
from rrr3_model.integrate import BackendError
from rrr3_model.params import paper_robot
from rrr3_sim.disturbances import ConstantDisturbance
from rrr3_sim.plant import Plant, PlantConfig

from rrr3_model import fast

TAU = np.array([0.4, -0.3, 0.2])


def _moving_plant(backend: str = "auto") -> Plant:
    """A plant a few periods into a motion, so velocity, torque and disturbance are all non-zero."""
    plant = Plant(paper_robot(), PlantConfig(initial_pose=(0.5, 0.2887, 0.05), backend=backend),
                  ConstantDisturbance(1.5))
    for _ in range(5):
        plant.step(TAU)
    assert np.all(plant.state.theta_dot != 0.0)
    return plant


def _reference(plant: Plant, sample_disturbance: np.ndarray) -> np.ndarray:
    s = plant.state
    return forward_dynamics(plant.robot, s.theta, s.theta_dot, plant.applied + sample_disturbance, s.pose)


def test_numba_reading_is_the_compiled_dynamics_and_agrees_with_numpy() -> None:
    plant = _moving_plant("numba")
    s = plant.sample()
    st = plant.state
    compiled = fast.forward_dynamics(plant.robot, st.theta, st.theta_dot, plant.applied + s.disturbance, st.pose)
    assert np.array_equal(s.true_acceleration, compiled)
    assert np.array_equal(s.acceleration, s.true_acceleration)  # ideal sensors
    ref = _reference(plant, s.disturbance)
    assert np.allclose(s.true_acceleration, ref, rtol=1e-11, atol=1e-12)


def test_numpy_backend_reading_is_the_reference_bit_for_bit() -> None:
    plant = _moving_plant("numpy")
    s = plant.sample()
    assert np.array_equal(s.true_acceleration, _reference(plant, s.disturbance))


def test_unknown_backend_is_refused_by_name(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RRR3_BACKEND", "numpy")  # hidden state no more: the environment chooses nothing
    assert _moving_plant().backend == "numba"
    with pytest.raises(BackendError, match="backend must be one of auto, numpy, numba, got 'fortran'"):
        _moving_plant("fortran")
