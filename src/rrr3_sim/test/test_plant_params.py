"""plant_node's schema: typed groups, the parts it builds (disturbance, sensors, config), and every refusal
of the plant core's inputs, made once at this boundary (sensors and disturbances check nothing themselves)."""

import math

import numpy as np
import pytest
from rrr3_ros.param_spec import ParamError
from rrr3_sim.disturbances import CompositeDisturbance, ConstantDisturbance, HarmonicDisturbance, NoDisturbance
from rrr3_sim.plant_params import PLANT_PARAMS, PlantParams, plant_setup
from rrr3_sim.sensors import CHANNELS, SensorSpec


def test_dotted_names_are_nested_groups():
    p = PlantParams.from_values({"disturbance.constant": [5, 5, 5], "sensors.position.noise_std": 1e-3,
                                 "sensors.seed": 7})
    assert p.disturbance.constant == (5.0, 5.0, 5.0) and p.sensors.position.noise_std == 1e-3
    assert p["sensors.seed"] == 7 == p.sensors.seed and p["disturbance"] is p.disturbance
    assert list(p) == [s.name for s in PLANT_PARAMS if not s.builtin]
    assert p.flat()["disturbance.constant"] == [5.0, 5.0, 5.0]
    with pytest.raises(KeyError):
        p["disturbance.nothing"]


def test_the_new_loop_parameters_have_their_defaults_and_ranges():
    specs = {s.name: s for s in PLANT_PARAMS}
    assert (specs["resend_period"].default, specs["resend_period"].min, specs["resend_period"].max) == (0.05, 1e-3, 10)
    assert (specs["peer_timeout"].default, specs["peer_timeout"].min, specs["peer_timeout"].max) == (10.0, 0.1, 3600)
    assert (specs["realtime_priority"].default, specs["realtime_priority"].max) == (0, 99)
    assert specs["backend"].choices == ("numba", "numpy") and specs["backend"].default == "numba"
    assert plant_setup({"backend": "numpy"}).config.backend == "numpy"


def test_disturbance_is_built_directly_one_part_per_magnitude():
    same = plant_setup({"disturbance.constant": [5.0, 5.0, 5.0]}).disturbance
    assert same == ConstantDisturbance(5.0, joints=(0, 1, 2), start=0.0, stop=math.inf)
    mixed = plant_setup({"disturbance.constant": [5.0, 5.0, 0.0], "disturbance.harmonic_amplitude": [0.0, 0.0, 2.0],
                         "disturbance.start": 1.0, "disturbance.stop": 3.0}).disturbance
    assert isinstance(mixed, CompositeDisturbance)
    assert mixed.parts == (ConstantDisturbance(5.0, joints=(0, 1), start=1.0, stop=3.0),
                           HarmonicDisturbance(2.0, 5.0, 0.0, joints=(2,), start=1.0, stop=3.0))
    assert plant_setup({}).disturbance == NoDisturbance()


def test_sensor_specs_per_channel():
    specs = plant_setup({"sensors.position.resolution": 1e-4, "sensors.effort.noise_std": 0.01,
                         "sensors.delay_samples": [0, 0, 2, 0]}).sensor_specs
    assert list(specs) == list(CHANNELS)
    assert specs["position"] == SensorSpec(resolution=1e-4)
    assert specs["effort"] == SensorSpec(noise_std=0.01, delay_samples=2)
    assert specs["velocity"].ideal and specs["acceleration"].ideal


def test_payload_and_gravity_reach_the_robot_and_config():
    setup = plant_setup({"gravity": [0, -9.81], "payload.mass": 0.5, "payload.time": 1.0})
    np.testing.assert_array_equal(setup.robot.gravity, [0.0, -9.81])
    assert setup.config.payload_changes[0].mass == 0.5 and setup.config.payload_changes[0].time == 1.0
    assert plant_setup({}).config.payload_changes == ()


# The refusals SensorSpec, sensor_specs_from_config, SensorSuite, the disturbance classes, PlantConfig and
# RobotParams.with_payload / with_gravity made themselves before: the same bad inputs, now refused here.
BAD = [
    ({"sensors.torque.noise_std": 0.1}, r"unknown parameter 'plant_node.sensors.torque.noise_std'"),
    ({"sensors.effort.noise": 0.1}, r"unknown parameter 'plant_node.sensors.effort.noise'"),
    ({"sensors.position": 0.1}, r"unknown parameter 'plant_node.sensors.position'"),
    ({"sensors.effort.noise_std": -0.1}, r"'plant_node.sensors.effort.noise_std' = -0.1 is below its minimum"),
    ({"sensors.delay_samples": [1.5, 0, 0, 0]}, r"'plant_node.sensors.delay_samples\[0\]' must be an integer"),
    ({"sensors.delay_samples": [True, 0, 0, 0]}, r"'plant_node.sensors.delay_samples\[0\]' must be an integer"),
    ({"sensors.delay_samples": [0, 0, 0]}, r"'plant_node.sensors.delay_samples' must have 4 elements"),
    ({"sensors.position.bias": "0.1"}, r"'plant_node.sensors.position.bias' must be a number"),
    ({"sensors.position.lag_tau": math.inf}, r"'plant_node.sensors.position.lag_tau' must be finite"),
    ({"sensors.seed": -1}, r"'plant_node.sensors.seed' = -1 is below its minimum 0"),
    ({"disturbance.constant": [5.0, 5.0]}, r"'plant_node.disturbance.constant' must have 3 elements"),
    ({"disturbance.harmonic_omega": math.nan}, r"'plant_node.disturbance.harmonic_omega' must be finite"),
    ({"disturbance.start": 1.0, "disturbance.stop": 0.5},
     r"'plant_node.disturbance.stop' = 0.5 must be -1 \(never\) or above 'plant_node.disturbance.start' = 1.0"),
    ({"disturbance.stop": 0.0}, r"'plant_node.disturbance.stop' = 0.0 must be -1 \(never\)"),
    ({"disturbance.stop": -0.5}, r"'plant_node.disturbance.stop' = -0.5 must be -1 \(never\)"),
    ({"physics_dt": 3e-4}, r"'plant_node.physics_dt': 'physics_dt' = 0.0003 must divide 'control_period' = 0.001"),
    ({"control_period": 0.0}, r"'plant_node.control_period' = 0.0 is below its minimum"),
    ({"torque_limit": 0.0}, r"'plant_node.torque_limit' = 0.0 is below its minimum"),
    ({"payload.mass": -1.0}, r"'plant_node.payload.mass' = -1.0 is below its minimum"),
    ({"payload.inertia": math.nan}, r"'plant_node.payload.inertia' must be finite"),
    ({"gravity": [0.0]}, r"'plant_node.gravity' must have 2 elements"),
    ({"gravity": [0.0, math.inf]}, r"'plant_node.gravity\[1\]' must be finite"),
    ({"gravity": "down"}, r"'plant_node.gravity' must be a list"),
    ({"working_mode": [1, 0, 1]}, r"'plant_node.working_mode\[1\]' must be one of \[-1, 1\], got 0"),
    ({"working_mode": [1.0, 1, 1]}, r"'plant_node.working_mode\[0\]' must be an integer"),
    ({"backend": "cuda"}, r"'plant_node.backend' must be one of \['numba', 'numpy'\]"),
    ({"realtime_priority": 100}, r"'plant_node.realtime_priority' = 100 is above its maximum 99"),
    ({"use_sim_time": True}, r"'plant_node.use_sim_time' must be false, got true: plant_node owns the clock"),
    ({"robot_file": "/no/such/robot.yaml"}, r"'plant_node.robot_file': file '/no/such/robot.yaml' does not exist"),
    ({"joint_names": ["j1", "j1", "j3"]}, r"'plant_node.joint_names' lists 'j1' twice"),
    ({"joint_names": []}, r"'plant_node.joint_names' must have 3 elements, got 0"),
]


@pytest.mark.parametrize(("values", "match"), BAD)
def test_bad_values_are_refused_naming_the_parameter(values, match):
    with pytest.raises(ParamError, match=match):
        plant_setup(values)
