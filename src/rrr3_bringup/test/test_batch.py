"""The batched closed loop equals the single-run loop, run by run, over every feature the schemas offer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rrr3_bringup.batch import batchable, run_batch
from rrr3_bringup.matrix import scenario
from rrr3_bringup.offline import Scenario, load_scenario, run_offline

N = 1200  # 1.2 s: every sensor stage, the payload at 0.7 s, the gravity PID run's fall into the singularity at 1.03 s

EVERYTHING = """plant_node:
  ros__parameters:
    sensors.seed: 7
    sensors.position.noise_std: 1.0e-4
    sensors.position.resolution: 1.0e-4
    sensors.velocity.lag_tau: 0.002
    sensors.velocity.bias: 0.01
    sensors.effort.noise_std: 0.01
    sensors.acceleration.bias: 0.3
    sensors.acceleration.noise_std: 0.5
    sensors.delay_samples: [1, 0, 2, 3]
    payload.mass: 0.5
    payload.inertia: 0.01
    payload.time: 0.7
    physics_dt: 0.0005
    torque_limit: 8.0
    disturbance.constant: [1.0, 0.0, -2.0]
    disturbance.harmonic_amplitude: [0.5, 2.0, 0.0]
    disturbance.harmonic_omega: 40.0
    disturbance.harmonic_phase: 0.3
    disturbance.start: 0.2
    disturbance.stop: 0.9
controller_node:
  ros__parameters:
    ki: [5.0, 4.0, 3.0]
    integral_limit: 0.01
    derivative: measurement
    derivative_filter_tau: 0.003
    afc_filter_tau: 0.002
    inertia_estimate: [0.05, 0.1, 0.02]
    torque_limit: 6.0
"""


def _with(tmp_path: Path, base: Scenario, text: str, name: str) -> Scenario:
    extra = tmp_path / f"{name}.yaml"
    extra.write_text(text)
    return Scenario(name, (*base.param_files, extra))


@pytest.fixture(scope="module")
def setups(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("batch")
    scs = [
        scenario("triangle", "harmonic", "pid_afc"),
        scenario("rectangle", "constant", "pid"),
        _with(tmp, scenario("rectangle", "constant", "pid_afc"), EVERYTHING, "everything-afc"),
        _with(tmp, scenario("triangle", "none", "pid"), EVERYTHING, "everything-pid"),
        scenario("triangle", "none", "pid", gravity=True),  # falls into a singularity: stopped, named
    ]
    return [load_scenario(s) for s in scs]


def test_every_run_equals_the_single_run_loop(setups):
    batch = run_batch(setups, N)
    assert [r.name for r in batch] == [s.scenario.name for s in setups]
    for setup, b in zip(setups, batch, strict=True):
        a = run_offline(setup, N)
        assert (b.status, b.message, len(b)) == (a.status, a.message, len(a)), setup.scenario.name
        for key, value in a.arrays().items():
            np.testing.assert_allclose(getattr(b, key), value, rtol=0, atol=1e-12, err_msg=f"{a.name}: {key}")
    assert batch[-1].status == "singular" and len(batch[-1]) < N
    noisy = batch[2]
    assert np.any(noisy.q != noisy.q_true)  # the sensor pipeline is really in play


def test_runs_of_different_lengths_share_a_batch(setups):
    long, short = run_batch(setups[:1], 300)[0], run_batch(setups[1:2], 100)[0]
    mixed = run_batch(setups[:2], None)
    assert len(mixed[0]) == setups[0].n_samples and len(mixed[1]) == setups[1].n_samples
    np.testing.assert_array_equal(mixed[0].q[:300], long.q)
    np.testing.assert_array_equal(mixed[1].tau_cmd[:100], short.tau_cmd)


def test_setups_it_cannot_reproduce_are_refused_by_name(setups):
    from dataclasses import replace

    from rrr3_sim.plant import PayloadChange

    s = setups[0]
    cfg = replace(s.plant.config, payload_changes=(PayloadChange(0.1, 1.0, 0.0), PayloadChange(0.2, 2.0, 0.0)))
    two = replace(s, plant=replace(s.plant, config=cfg))
    assert batchable(s) and not batchable(two)
    with pytest.raises(ValueError, match="more than one payload change"):
        run_batch([two], 10)
    assert run_batch([], 10) == []
