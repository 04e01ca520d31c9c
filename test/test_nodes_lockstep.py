"""Lockstep ROS runs of the three node processes against the offline runner (no ROS).

For each of the 12 paper scenarios, a short lockstep run (plant `duration`) recorded by an in-test
subscriber must reproduce the offline runner's sample k (stamp t_k = k * control_period) to 1e-9:
joint angles, velocities and sensed torques, the controller's commands and the platform pose.
Two lockstep runs of one scenario must give identical decoded data.
"""

from __future__ import annotations

import numpy as np
import pytest
from rrr3_bringup.matrix import paper_matrix, scenario
from rrr3_bringup.offline import Scenario

DURATION = 0.2  # s of sim time per run: 200 control periods
TOL = 1e-9  # rad (and rad/s, N m for the other channels)


@pytest.mark.parametrize("sc", paper_matrix(), ids=lambda s: s.name)
def test_lockstep_reproduces_offline(loop, reference, sc: Scenario) -> None:
    """ROS lockstep run == offline run of the same scenario, sample by sample, to 1e-9."""
    ref = reference(sc, DURATION)
    assert np.allclose(ref.run.t * 1e9, ref.stamps, atol=1.0), "offline t_k must be k * control_period"
    run = loop.run(sc, DURATION)
    dev = ref.deviations(run)
    print(f"{sc.name}: max |dtheta| = {dev['q']:.3e} rad, all channels {dev}")
    assert max(dev.values()) <= TOL, dev
    # The run moved: a comparison of two resting robots would prove nothing.
    assert np.max(np.abs(ref.run.q[-1] - ref.run.q[0])) > 1e-4
    assert run.plant_stats["rejected_commands"] == 0
    assert run.plant_stats["commands"] == len(ref.stamps) - 1
    assert run.controller_stats["rejected"] == 0


def test_two_lockstep_runs_identical(loop) -> None:
    """Two lockstep runs of one scenario give bit-identical decoded samples and commands."""
    sc = scenario("rectangle", "harmonic", "pid_afc")
    a = loop.run(sc, DURATION, tag="_a")
    b = loop.run(sc, DURATION, tag="_b")
    assert sorted(a.joint_states) == sorted(b.joint_states)
    assert len(a.joint_states) == round(DURATION / 0.001) + 1
    for s, (names, q, qd, eff) in a.joint_states.items():
        nb, qb, qdb, effb = b.joint_states[s]
        assert names == nb
        assert np.array_equal(q, qb) and np.array_equal(qd, qdb) and np.array_equal(eff, effb), s
    common = set(a.joint_commands) & set(b.joint_commands)
    assert len(common) >= len(a.joint_states) - 1
    for s in common:
        assert np.array_equal(a.joint_commands[s][3], b.joint_commands[s][3]), s
    for s, pose in a.platform_pose.items():
        assert np.array_equal(pose, b.platform_pose[s]), s
