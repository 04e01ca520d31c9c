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
from rrr3_bringup.offline import Scenario, load_scenario, run_offline
from rrr3_bringup.run_data import RunData
from rrr3_ros.timebase import seconds_to_ns

DURATION = 0.2  # s of sim time per run: 200 control periods
TOL = 1e-9  # rad (and rad/s, N m for the other channels)


def offline_reference(sc: Scenario, duration: float) -> tuple[RunData, list[int]]:
    """The offline run over the same samples k = 0..N and their stamps k * control_period in ns."""
    setup = load_scenario(sc)
    period = setup.plant.config.control_period
    n = round(duration / period)
    ref = run_offline(setup, n + 1)
    assert ref.status == "completed", ref.message
    return ref, [seconds_to_ns(k * period) for k in range(n + 1)]


def deviations(run, ref: RunData, stamps: list[int]) -> dict[str, float]:
    """Max |ROS - offline| per channel over every sample; the ROS run must hold each sample."""
    assert sorted(run.joint_states) == stamps, "joint_states must carry exactly the stamps k * period"
    assert sorted(run.platform_pose) == stamps
    # The last sample's command may be cut off by the plant exiting; every earlier one must be there.
    assert set(stamps[:-1]) <= set(run.joint_commands)
    js = [run.joint_states[s] for s in stamps]
    assert all(names == ["joint1", "joint2", "joint3"] for names, *_ in js)
    cmd = np.array([run.joint_commands[s][3] for s in stamps[:-1]])
    ros = {"q": np.array([r[1] for r in js]), "qd": np.array([r[2] for r in js]),
           "effort": np.array([r[3] for r in js]),
           "pose": np.array([run.platform_pose[s] for s in stamps])}
    out = {k: float(np.max(np.abs(v - getattr(ref, k)))) for k, v in ros.items()}
    out["tau_cmd"] = float(np.max(np.abs(cmd - ref.tau_cmd[:-1])))
    return out


@pytest.mark.parametrize("sc", paper_matrix(), ids=lambda s: s.name)
def test_lockstep_reproduces_offline(loop, sc: Scenario) -> None:
    """ROS lockstep run == offline run of the same scenario, sample by sample, to 1e-9."""
    ref, stamps = offline_reference(sc, DURATION)
    assert np.allclose(ref.t * 1e9, stamps, atol=1.0), "offline t_k must be k * control_period"
    run = loop.run(sc, DURATION)
    dev = deviations(run, ref, stamps)
    print(f"{sc.name}: max |dtheta| = {dev['q']:.3e} rad, all channels {dev}")
    assert max(dev.values()) <= TOL, dev
    # The run moved: a comparison of two resting robots would prove nothing.
    assert np.max(np.abs(ref.q[-1] - ref.q[0])) > 1e-4
    assert run.plant_stats["rejected_commands"] == 0
    assert run.plant_stats["commands"] == len(stamps) - 1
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
