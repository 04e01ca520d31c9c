"""Realtime runs: the plant keeps the clock, every tick is accounted for, degradation is reported.

No wall-time thresholds: a loaded CI machine may make a realtime run miss its deadlines, so the tests
check what must hold whatever the load: every closed period is either fresh (the command answering its
sample came in time) or stale (the previous command held), the recording shows exactly that, a run that
says 'completed' did hold its rate, an overloaded plant says so on /diagnostics, a stopped controller
leads to SAFE_STOP and the loop resumes when it comes back.
"""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from loop_helpers import paper_files
from rrr3_bag.mcap_bag import open_recording
from rrr3_bringup.analysis import load_run
from rrr3_bringup.experiment import REALTIME_MIN_FRESH, run_scenario
from rrr3_bringup.matrix import scenario
from rrr3_bringup.offline import load_scenario, run_offline
from rrr3_ros.messages import joint_point, joint_state
from rrr3_ros.qos import data_qos
from rrr3_trajectory.trajectory_node import AHEAD
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

NAMES = ["joint1", "joint2", "joint3"]


def _accounting(res) -> None:
    """Every period is fresh or stale, and the recording's applied torques say which."""
    plant = res.nodes["plant_node"]
    assert plant["state"] == "DONE"
    fresh, stale = plant["fresh_commands"], plant["stale_ticks"]
    assert fresh + stale == res.n_samples  # each of the n periods closed once
    assert plant["commands"] >= fresh
    run = load_run(res.mcap, res.name)
    assert len(run) == res.n_samples
    assert np.allclose(run.t, np.arange(res.n_samples) * 1e-3, rtol=0.0, atol=1e-12)  # s_k - s_0 = k T
    # A fresh period applied exactly the command that answered its sample.
    answered = ~np.isnan(run.tau_cmd).any(axis=1)
    same = answered & np.all(run.tau_applied == run.tau_cmd, axis=1)
    assert int(same.sum()) == fresh, (int(same.sum()), fresh, stale)
    if res.status == "completed":
        assert fresh >= REALTIME_MIN_FRESH * res.n_samples and plant["safe_stops"] == 0
    # The path starts with the plant: a sample's setpoint is the path's at t = k T (as offline), or, when the
    # trajectory skipped that sample (newest-only in realtime), one it sent for an earlier sample.
    offline = run_offline(load_scenario(scenario(*res.name.split("-"))), n_samples=res.n_samples)
    exact = np.all(run.q_des == offline.q_des, axis=1)
    assert not np.isnan(run.q_des).any(), "every sample has a setpoint in force"
    for k in np.flatnonzero(~exact):
        assert any(np.array_equal(run.q_des[k], offline.q_des[j]) for j in range(k)), k
    assert exact.mean() > 0.5, exact.mean()


@pytest.mark.parametrize("layout", ["composed", "separate"])
def test_realtime_run_accounts_for_every_tick(ros_env, tmp_path, layout: str) -> None:
    sc = scenario("triangle", "harmonic", "pid_afc")
    res = run_scenario(sc, tmp_path, mode="realtime", duration=1.0, layout=layout)
    assert res.status in ("completed", "degraded"), res.message
    _accounting(res)
    # Diagnostics at their rates while the loop runs (composed: in the slack of a period, at most 50 ms late).
    with open_recording(res.mcap) as rec:
        sampled = [log for log, _pub, _msg in rec.messages("/joint_states")]
    span = (sampled[-1] - sampled[0]) * 1e-9
    ctrl = [v for _level, _m, v in _plant_diagnostics(res.mcap, "controller_node") if int(v["answers"])]
    assert len(ctrl) >= 6 * span - 1, (len(ctrl), span)  # 10 Hz, the first and last windows cut
    print(f"realtime {layout}: {res.status}: {res.message}")


def _plant_diagnostics(path, node: str = "plant_node") -> list[tuple[int, str, dict[str, str]]]:
    out = []
    with open_recording(path) as rec:
        for _log, _pub, msg in rec.messages("/diagnostics"):
            for st in msg.status:
                if st.name.startswith(node):
                    out.append((st.level[0] if isinstance(st.level, bytes) else st.level, st.message,
                                {kv.key: kv.value for kv in st.values}))
    return out


def test_an_overloaded_realtime_plant_says_so(ros_env, tmp_path) -> None:
    """A plant that cannot hold 1 kHz (here: 200 RK4 substeps per period) reports the achieved rate as a
    WARN on /diagnostics and the run is not 'completed'."""
    sc = scenario("rectangle", "none", "pid")
    extra = tmp_path / "slow.yaml"
    extra.write_text("plant_node:\n  ros__parameters:\n    physics_dt: 5.0e-6\n")
    from rrr3_bringup.offline import Scenario

    slow = Scenario("rectangle-none-pid-slow", (*sc.param_files, extra))
    res = run_scenario(slow, tmp_path, mode="realtime", duration=1.0)
    assert res.status == "degraded", res.message
    assert "missed deadlines" in res.message
    diags = _plant_diagnostics(res.mcap)
    warned = [(m, v) for level, m, v in diags if level == int.from_bytes(DiagnosticStatus.WARN, "little")]
    assert warned, diags[:3]
    assert any("tick rate" in m or "missed deadlines" in m for m, _ in warned), warned[:3]
    assert all("window_rate_hz" in v for _, v in warned)
    # The controller answers samples that come late: it says so too.
    ctrl = _plant_diagnostics(res.mcap, "controller_node")
    assert any(level == int.from_bytes(DiagnosticStatus.WARN, "little") and "latency p99" in m
               for level, m, _ in ctrl), ctrl[:3]


def test_stopped_controller_gives_safe_stop_and_the_loop_resumes(nodes, probe) -> None:
    """Realtime, separate processes: SIGSTOP of the controller for 0.5 s (command_timeout 0.1 s) brakes
    the plant (SAFE_STOP); after SIGCONT fresh commands come back and the plant runs to its end."""
    files = paper_files("path_triangle", "dist_none", "ctrl_pid")
    rt = {"timing_mode": "realtime"}
    js = probe.record(JointState, "joint_states")
    ctrl = nodes.start("controller_node", files, rt)
    traj = nodes.start("trajectory_node", files, rt)
    plant = nodes.start("plant_node", files, {**rt, "duration": 3.0, "min_subscribers": 3})
    probe.wait_for(lambda: len(js.rows) > 300, 60.0, "0.3 s of the realtime run")
    ctrl.send_signal(signal.SIGSTOP)
    time.sleep(0.5)
    ctrl.send_signal(signal.SIGCONT)
    assert plant.wait(60.0) == 0, plant.log_tail()
    for proc in (ctrl, traj):
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10.0) == 0
    stats = nodes.stats("plant_node")
    assert stats["state"] == "DONE" and stats["safe_stops"] >= 1
    assert "SAFE_STOP" in plant.log_text() and "fresh commands again" in plant.log_text()
    assert stats["fresh_commands"] + stats["stale_ticks"] == 3001
    assert stats["stale_ticks"] >= 100  # at least the 0.1 s before the safe stop


def test_realtime_nodes_exit_within_a_second_of_sigint(nodes) -> None:
    files = paper_files("path_triangle", "dist_none", "ctrl_pid")
    rt = {"timing_mode": "realtime"}
    procs = [nodes.start("controller_node", files, rt), nodes.start("trajectory_node", files, rt),
             nodes.start("plant_node", files, {**rt, "min_subscribers": 2})]
    for proc in procs:
        proc.wait_for_log("ready: spinning", timeout=60.0)
    procs[2].wait_for_log("loop wired", timeout=60.0)
    time.sleep(0.3)
    for proc in procs:
        proc.send_signal(signal.SIGINT)
    t0 = time.monotonic()
    for proc in procs:
        assert proc.wait(5.0) == 0, proc.log_tail()
    assert time.monotonic() - t0 < 1.0


def _manual_realtime(nodes, probe, duration: float = 0.0, peers: dict | None = None):
    files = paper_files("path_triangle", "dist_none", "ctrl_pid")
    rt = {"timing_mode": "realtime"}
    cmd = probe.record(JointState, "joint_commands")
    procs = {"controller": nodes.start("controller_node", files, {**rt, **(peers or {})}),
             "trajectory": nodes.start("trajectory_node", files, {**rt, **(peers or {})}),
             "plant": nodes.start("plant_node", files, {**rt, "duration": duration, "min_subscribers": 2})}
    probe.wait_for(lambda: len(cmd.rows) > 200, 60.0, "0.2 s of commands")
    return procs, cmd


def _commands_in_a_second(probe, cmd) -> tuple[int, int]:
    """How many commands the probe had heard, before and after one more second."""
    with probe.lock:
        before = len(cmd.rows)
    time.sleep(1.0)
    with probe.lock:
        return before, len(cmd.rows)


def test_a_killed_trajectory_does_not_stop_the_controller(nodes, probe) -> None:
    """Realtime: SIGKILL of the trajectory: the controller goes on answering every sample with the setpoint
    in force (the plant is not left without commands)."""
    procs, cmd = _manual_realtime(nodes, probe)
    procs["trajectory"].send_signal(signal.SIGKILL)
    before, after = _commands_in_a_second(probe, cmd)
    # Not a rate (that is the machine's): the controller still answers, a tenth of the samples at least.
    assert after - before > 100, f"{after - before} commands in the second after the trajectory died"
    procs["controller"].send_signal(signal.SIGINT)
    assert procs["controller"].wait(10.0) == 0
    # ... each with the last setpoint it had, and it says so: all but the samples whose setpoints the trajectory
    # had sent ahead before it died (a CI run: 991 held of 992 commands).
    assert nodes.stats("controller_node")["held_setpoints"] >= after - before - AHEAD


def test_realtime_peers_on_sim_time_still_answer(nodes, probe) -> None:
    """use_sim_time:=true on the controller and the trajectory (no /clock in realtime): they are driven by the
    plant's stamps, which they compare with the wall clock, so the loop runs as without it."""
    procs, cmd = _manual_realtime(nodes, probe, peers={"use_sim_time": True})
    before, after = _commands_in_a_second(probe, cmd)
    assert after - before > 100, f"{after - before} commands in a second"
    for name in ("controller", "trajectory"):
        procs[name].send_signal(signal.SIGINT)
        assert procs[name].wait(10.0) == 0
    stats = nodes.stats("controller_node")
    assert stats["refused_input"] == 0 and stats["answers"] >= after, stats


def test_forged_far_future_stamps_are_refused_and_the_loop_goes_on(nodes, probe) -> None:
    """Realtime: a setpoint and a joint state stamped 1000 s ahead (from a second publisher): refused and
    counted; the controller keeps answering the plant's samples (nothing freezes on the forged stamps)."""
    procs, cmd = _manual_realtime(nodes, probe)
    now = time.time_ns() + 1000 * 10**9
    pub_sp = probe.node.create_publisher(JointTrajectory, "joint_setpoint", data_qos())
    pub_js = probe.node.create_publisher(JointState, "joint_states", data_qos())
    probe.wait_for(lambda: pub_sp.get_subscription_count() >= 1 and pub_js.get_subscription_count() >= 2, 10.0,
                   "the controller to match the forger")
    for _ in range(5):
        pub_sp.publish(joint_point(now, NAMES, np.zeros(3), np.zeros(3), np.zeros(3)))
        pub_js.publish(joint_state(now, NAMES, np.zeros(3), np.zeros(3), np.zeros(3)))
        time.sleep(0.02)
    probe.node.destroy_publisher(pub_sp)
    probe.node.destroy_publisher(pub_js)
    time.sleep(0.3)
    before, after = _commands_in_a_second(probe, cmd)
    assert after - before > 100, f"{after - before} commands in the second after the forgery"
    procs["controller"].send_signal(signal.SIGINT)
    assert procs["controller"].wait(10.0) == 0
    ledger = nodes.stats("controller_node")["ledger"]
    assert sum(v for k, v in ledger["refused"].items() if k.startswith(("/joint_setpoint", "/joint_states"))) >= 10
