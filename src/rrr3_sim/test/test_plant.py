"""The plant core: sample timing, zero-order hold, saturation, payload changes, singular stops, parameters."""

from __future__ import annotations

import numpy as np
import pytest
from rrr3_model.dynamics import forward_dynamics
from rrr3_model.kinematics import SingularityError, inverse_kinematics
from rrr3_model.params import paper_robot
from rrr3_ros.param_spec import ParamError
from rrr3_sim.disturbances import CompositeDisturbance, ConstantDisturbance
from rrr3_sim.plant import PayloadChange, Plant, PlantConfig
from rrr3_sim.plant_params import plant_setup

POSE = (0.5, 0.3, 0.0)


def make(**kw) -> Plant:
    return Plant(paper_robot(), PlantConfig(initial_pose=POSE, **kw), ConstantDisturbance(2.0, joints=(0,)))


def test_first_sample_is_at_rest_with_zero_actuator_torque():
    p = make()
    s = p.sample()
    assert s.t == 0.0
    np.testing.assert_allclose(s.position, inverse_kinematics(paper_robot(), POSE), atol=1e-15)
    np.testing.assert_array_equal(s.velocity, np.zeros(3))
    np.testing.assert_array_equal(s.effort, np.zeros(3))  # nothing commanded yet
    np.testing.assert_array_equal(s.disturbance, [2.0, 0.0, 0.0])
    # The accelerometer sees the disturbance acting, the force sensor does not.
    expected = forward_dynamics(paper_robot(), s.position, s.velocity, [2.0, 0.0, 0.0], s.pose)
    np.testing.assert_allclose(s.acceleration, expected, rtol=1e-9)


def test_effort_reads_the_held_command_after_saturation():
    p = make(torque_limit=1.5)
    p.step(np.array([1.0, -3.0, 0.5]))
    s = p.sample()
    assert s.t == pytest.approx(1e-3)
    np.testing.assert_array_equal(s.effort, [1.0, -1.5, 0.5])
    assert np.all(s.velocity != 0.0)


def test_time_is_counted_not_accumulated():
    p = make(physics_dt=5e-4)
    for _ in range(300):
        p.step(np.zeros(3))
    assert p.time == 300 * 1e-3  # exactly, as the ROS stamps are


def test_payload_change_makes_the_platform_heavier():
    light = make()
    heavy = make(payload_changes=(PayloadChange(0.0, 2.0, 0.05),))
    for p in (light, heavy):
        for _ in range(50):
            p.step(np.array([0.3, 0.0, 0.0]))
    # The same torque moves the loaded platform less.
    move = [np.abs(p.state.theta - inverse_kinematics(paper_robot(), POSE)).max() for p in (light, heavy)]
    assert move[1] < move[0]
    assert heavy.robot.payload_mass == 2.0 and light.robot.payload_mass == 0.0


def test_payload_put_on_later():
    p = make(payload_changes=(PayloadChange(0.01, 1.0, 0.0),))
    assert p.robot.payload_mass == 0.0
    for _ in range(10):
        p.step(np.zeros(3))
    assert p.robot.payload_mass == 1.0


def test_running_into_a_singularity_raises_with_the_time():
    p = make()
    with pytest.raises(SingularityError, match=r"singularity reached at t = "):
        for _ in range(20000):
            p.step(np.array([5.0, 5.0, 5.0]))


def test_bad_commands_and_configs_are_refused():
    """Commands are checked where they enter (plant_node's parsing: names, sizes, finiteness); a NaN that got
    past a caller still stops the integrator instead of propagating."""
    p = make()
    with pytest.raises(ValueError, match="'tau' contains NaN"):
        p.step(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="must divide"):
        PlantConfig(control_period=1e-3, physics_dt=3e-4)
    with pytest.raises(ParamError, match=r"'plant_node.torque_limit' = 0.0 is below its minimum"):
        plant_setup({"torque_limit": 0.0})


def test_parameters_map_onto_the_core():
    setup = plant_setup({"disturbance.constant": [5.0, 5.0, 0.0], "disturbance.harmonic_amplitude": [0.0, 0.0, 2.0],
                         "gravity": [0.0, -9.81], "payload.mass": 0.5})
    d = setup.disturbance
    np.testing.assert_allclose(d(0.1), [5.0, 5.0, 2.0 * np.sin(0.5)])
    assert setup.robot.gravity[1] == -9.81
    assert setup.config.payload_changes[0].mass == 0.5
    assert isinstance(d, CompositeDisturbance) and len(d.parts) == 2
    with pytest.raises(ParamError, match=r"plant_node\.disturbance\.constant"):
        plant_setup({"disturbance.constant": [5.0, 5.0]})
    with pytest.raises(ParamError, match=r"unknown parameter 'plant_node\.gravit'"):
        plant_setup({"gravit": [0.0, 0.0]})


def test_safe_stop_disables_the_drives_and_brakes():
    p = make()
    for _ in range(20):
        p.step(np.array([1.0, 0.5, -0.5]))
    theta = p.state.theta.copy()
    p.safe_stop()
    s = p.sample()
    np.testing.assert_array_equal(s.effort, np.zeros(3))
    np.testing.assert_array_equal(s.velocity, np.zeros(3))
    np.testing.assert_array_equal(s.position, theta)
