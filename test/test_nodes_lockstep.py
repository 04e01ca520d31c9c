"""Lockstep ROS runs against the offline runner (no ROS): bit for bit, whatever the load.

Every paper scenario through the runner (composed: one process; separate: one per node), recorded and
read back, must equal the offline run sample by sample (max |dq| = 0). The README's manual example
(the three node executables started by hand) must do the same beside two CPU hogs and with its
controller paused for 0.5 s, with no safe stop; a lost command is recovered; a dead controller fails
the run loudly instead of deadlocking it.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest
from loop_helpers import PROBE_DEPTH, CpuHogs, assert_equals_offline, joint_state_values, offline_for, paper_files
from rrr3_bringup.analysis import load_run
from rrr3_bringup.experiment import run_scenario
from rrr3_bringup.matrix import paper_matrix, scenario
from rrr3_bringup.offline import Scenario
from rrr3_ros.loop_protocol import EXIT_FAILED
from rrr3_ros.messages import joint_state
from rrr3_ros.qos import data_qos
from sensor_msgs.msg import JointState

DURATION = 0.3  # s of sim time per run: 301 samples


@pytest.mark.parametrize("sc", paper_matrix(), ids=lambda s: s.name)
def test_composed_run_reproduces_offline(ros_env, tmp_path, sc: Scenario) -> None:
    """Composed lockstep run (loop_container with the recorder) == offline run, recorded, completed."""
    res = run_scenario(sc, tmp_path, duration=DURATION)
    assert res.status == "completed", res.message
    assert res.domain_id == int(ros_env["ROS_DOMAIN_ID"])  # the runner honours ROS_DOMAIN_ID
    assert_equals_offline(res, sc)
    assert res.nodes["plant_node"]["commands"] == res.n_samples == 301
    assert not res.delivery()


def test_separate_run_reproduces_offline(ros_env, tmp_path) -> None:
    """One process per node, as ros2 run starts them, recorded by the separate recorder: == offline."""
    sc = scenario("rectangle", "harmonic", "pid_afc")
    res = run_scenario(sc, tmp_path, duration=DURATION, layout="separate")
    assert res.status == "completed", res.message
    assert set(res.exit_codes) == {"plant_node", "controller_node", "trajectory_node", "recorder"}
    assert all(c == 0 for c in res.exit_codes.values()), res.exit_codes
    assert_equals_offline(res, sc)


def test_two_runs_are_identical(ros_env, tmp_path) -> None:
    sc = scenario("triangle", "harmonic", "pid_afc")
    a = load_run(run_scenario(sc, tmp_path / "a", duration=DURATION).mcap)
    b = load_run(run_scenario(sc, tmp_path / "b", duration=DURATION).mcap)
    for key, values in a.arrays().items():
        assert np.array_equal(values, getattr(b, key)), key


class ManualRun:
    """The README's manual example: controller, trajectory and plant started by hand (the plant waits
    for the probe too, so that the probe sees every sample)."""

    def __init__(self, nodes, probe, layers: tuple[str, ...], duration: float, **plant: object) -> None:
        self.files = paper_files(*layers)
        self.js = probe.record(JointState, "joint_states", joint_state_values)
        self.cmd = probe.record(JointState, "joint_commands", joint_state_values)
        # The controller waits for the probe's reader too, so that the probe sees the first commands.
        self.controller = nodes.start("controller_node", self.files, {"min_subscribers": 2})
        self.trajectory = nodes.start("trajectory_node", self.files)
        self.plant = nodes.start("plant_node", self.files,
                                 {"duration": duration, "min_subscribers": 3, **plant})
        self.nodes = nodes
        self.probe = probe

    def first_sample(self) -> None:
        self.probe.wait_for(lambda: bool(self.js.rows), 60.0, "the first joint_states sample")

    def finish(self, timeout: float = 120.0) -> int:
        code = self.plant.wait(timeout)
        for proc in (self.controller, self.trajectory):
            proc.send_signal(signal.SIGINT)
            assert proc.wait(10.0) == 0, proc.log_tail()
        return code

    def assert_equals_offline(self, sc: Scenario, n: int, probe_may_miss: bool = False) -> None:
        """Every sample the probe heard equals offline's, bit for bit. The probe must hear every one, unless
        `probe_may_miss`: a Python listener starved by CPU hogs falls behind the publishers' history and loses
        samples, by design (the loop never waits for a listener); then at least half, the last tenth included."""
        stamps = [k * 1_000_000 for k in range(n)]
        if probe_may_miss:  # under the hogs the probe's copy lags the plant by seconds: let it catch up first
            last_tenth = stamps[9 * n // 10]
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline:
                with self.probe.lock:
                    if max(set(self.js.by_stamp()) & set(self.cmd.by_stamp()), default=-1) >= last_tenth:
                        break
                time.sleep(0.05)
        with self.probe.lock:
            js, cmd = self.js.by_stamp(), self.cmd.by_stamp()
        heard = sorted(set(js) & set(cmd))
        if probe_may_miss:
            assert set(js) <= set(stamps), "joint_states must carry only the stamps k T"
            assert len(heard) >= n // 2 and heard[-1] >= stamps[9 * n // 10], (len(heard), heard[-1:])
        else:
            assert sorted(js) == stamps, "joint_states must carry exactly the stamps k T, each once or resent"
            heard = stamps
        ref = offline_for(sc, n)
        rows = [s // 1_000_000 for s in heard]
        q = np.array([js[s][1] for s in heard])
        tau = np.array([cmd[s][3] for s in heard])
        assert np.array_equal(q, ref.q[rows]) and np.array_equal(tau, ref.tau_cmd[rows]), (
            np.max(np.abs(q - ref.q[rows])), np.max(np.abs(tau - ref.tau_cmd[rows])))
        assert np.max(np.abs(q[-1] - q[0])) > 1e-4


def test_manual_example_beside_cpu_hogs_with_a_paused_controller(nodes, probe) -> None:
    """Two CPU hogs run beside the three nodes, and the controller is stopped (SIGSTOP) for 0.5 s
    mid-run: lockstep only waits (the plant resends the unanswered sample), so the run equals the
    offline run bit for bit and has no safe stop."""
    sc = scenario("triangle", "constant", "pid_afc")
    duration = 4.0  # long enough to be running when the controller is stopped
    with CpuHogs(2):
        run = ManualRun(nodes, probe, ("path_triangle", "dist_constant", "ctrl_pid_afc"), duration)
        # Soon after the start: under the hogs the probe's copy of the samples lags the plant by seconds.
        probe.wait_for(lambda: len(run.js.rows) > 20, 120.0, "20 samples")
        run.controller.send_signal(signal.SIGSTOP)
        assert run.plant.poll() is None, "the run ended before the controller could be paused"
        time.sleep(0.5)
        run.controller.send_signal(signal.SIGCONT)
        assert run.finish() == 0, run.plant.log_tail()
    stats = nodes.stats("plant_node")
    assert stats["state"] == "DONE" and stats["safe_stops"] == 0
    assert stats["resends"] >= 1  # the pause was felt: the plant resent its sample while it waited
    run.assert_equals_offline(sc, round(duration / 0.001) + 1, probe_may_miss=True)


def test_a_flood_from_a_second_commander_pauses_lockstep_and_is_recovered(nodes, probe) -> None:
    """A second publisher floods joint_commands with wrong stamps (filling the plant's queue, pushing real
    commands out): while it is there the plant refuses every command, so lockstep pauses; once it is gone
    the plant resends the unanswered sample and the controller answers the resend. The run neither
    deadlocks nor changes, and the refused input and the foreign publisher are on record."""
    sc = scenario("rectangle", "none", "pid")
    duration = 0.5
    run = ManualRun(nodes, probe, ("path_rectangle", "dist_none", "ctrl_pid"), duration, resend_period=0.01)
    run.first_sample()  # a commander already there would make the plant refuse to start
    pub = probe.node.create_publisher(JointState, "joint_commands", data_qos())
    flood = joint_state(10**15, ["joint1", "joint2", "joint3"], effort=np.ones(3))
    sent = 0
    # At most half the probe's queue: the probe hears its own flood too, and a fuller queue pushed the real
    # controller's commands out of it (a clean clone lost the command for 1 ms). 100x the plant's queue.
    while run.plant.poll() is None and sent < PROBE_DEPTH // 2:
        for _ in range(500):
            pub.publish(flood)
        sent += 500
    probe.node.destroy_publisher(pub)
    assert run.finish() == 0, run.plant.log_tail()
    stats = nodes.stats("plant_node")
    assert stats["state"] == "DONE"
    refused = stats["ledger"]["refused"]
    assert sum(refused.values()) > 0, stats["ledger"]
    assert set(refused) <= {"/joint_commands: implausible", "/joint_commands: foreign publisher"}, refused
    assert "/joint_commands" in stats["ledger"]["foreign_publishers"]
    run.assert_equals_offline(sc, round(duration / 0.001) + 1)


def test_commands_in_another_layout_drive_the_plant_as_the_suites_own(nodes, probe) -> None:
    """A commander of the user's own that sends its JointState in another joint order and with a frame id
    (not the byte layout the suite's controller sends, which the plant reads without decoding): the plant
    decodes it, maps the joints by name, and the run equals offline. The probe relays the real controller's
    commands (remapped away from the plant) in that layout."""
    sc = scenario("triangle", "constant", "pid_afc")
    duration = 0.3
    files = paper_files("path_triangle", "dist_constant", "ctrl_pid_afc")
    js = probe.record(JointState, "joint_states", joint_state_values)
    relay = probe.node.create_publisher(JointState, "joint_commands", data_qos())
    order = [2, 0, 1]

    def forward(msg: JointState) -> None:
        msg.name = [msg.name[i] for i in order]
        msg.effort = [msg.effort[i] for i in order]
        msg.header.frame_id = "base"
        relay.publish(msg)

    probe.node.create_subscription(JointState, "commands_of_my_own", forward, data_qos())
    controller = nodes.start("controller_node", files, {"min_subscribers": 1},
                             remappings={"joint_commands": "commands_of_my_own"})
    trajectory = nodes.start("trajectory_node", files)
    plant = nodes.start("plant_node", files, {"duration": duration, "min_subscribers": 3})
    assert plant.wait(120.0) == 0, plant.log_tail()
    for proc in (controller, trajectory):
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10.0) == 0, proc.log_tail()
    stats = nodes.stats("plant_node")
    assert stats["state"] == "DONE" and not stats["ledger"]["refused"], stats["ledger"]
    n = round(duration / 0.001) + 1
    with probe.lock:
        heard = js.by_stamp()
    assert sorted(heard) == [k * 1_000_000 for k in range(n)]
    q = np.array([heard[k * 1_000_000][1] for k in range(n)])
    assert np.array_equal(q, offline_for(sc, n).q) and np.max(np.abs(q[-1] - q[0])) > 1e-4


def test_dead_controller_fails_the_run_loudly(nodes, probe) -> None:
    """SIGKILL of the controller: no deadlock and no silent safe stop; after peer_timeout the plant ends
    the run with exit status 4 and a message that names the unanswered sample. (3 s: the timeout also runs
    while the controller still discovers its readers, which took over 1 s once on a loaded CI machine.)"""
    run = ManualRun(nodes, probe, ("path_triangle", "dist_none", "ctrl_pid"), 0.0, peer_timeout=3.0)
    probe.wait_for(lambda: len(run.js.rows) > 50, 60.0, "a running loop")
    run.controller.send_signal(signal.SIGKILL)
    assert run.plant.wait(30.0) == EXIT_FAILED, run.plant.log_tail()
    stats = nodes.stats("plant_node")
    assert stats["state"] == "FAILED" and stats["safe_stops"] == 0
    assert "no command answered sample" in stats["message"] and "for 3.0 s" in stats["message"], stats["message"]


def test_a_second_plant_on_the_domain_disturbs_both_runs_loudly(nodes, probe, tmp_path: Path) -> None:
    """A second plant on a domain where a loop already runs: it refuses to start when it sees the first
    (exit 4, naming the topic); if the first was not yet discovered when it started, the two loops refuse each
    other's input and it fails on its peer timeout. Either way the first run records the foreign publisher."""
    files = paper_files("path_triangle", "dist_none", "ctrl_pid")
    run = ManualRun(nodes, probe, ("path_triangle", "dist_none", "ctrl_pid"), 0.0)
    run.first_sample()
    second = nodes.start("plant_node", files, {"min_subscribers": 1, "peer_timeout": 2.0}, tag="_second")
    assert second.wait(60.0) == EXIT_FAILED, second.log_tail()
    stats = nodes.stats("plant_node_second")
    assert stats["state"] == "FAILED", stats
    assert "another publisher" in stats["message"] or "no command answered sample 0" in stats["message"]
    time.sleep(0.3)  # the first plant's graph check (10 Hz) sees the second
    run.plant.send_signal(signal.SIGINT)
    assert run.plant.wait(10.0) == 0
    first = nodes.stats("plant_node")
    assert "/joint_states" in first["ledger"]["foreign_publishers"], first["ledger"]
