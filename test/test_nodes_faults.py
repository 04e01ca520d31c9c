"""Attacks on the real node processes: malformed, oversized, forged or foreign input, a second commander,
a foreign /clock, a second run on the same domain, a stopped or killed recorder, signals at any moment,
bad parameters. Each ends refused and counted, with the physics unchanged or the run failing loudly, and
never with a run that says 'completed' while it was disturbed.
"""

from __future__ import annotations

import math
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from loop_helpers import NODES, Probe, joint_state_values, offline_for, paper_files, stop_together
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock
from rrr3_bag.mcap_bag import open_recording
from rrr3_bringup.analysis import compare, load_run
from rrr3_bringup.experiment import run_scenario
from rrr3_bringup.matrix import scenario
from rrr3_ros.launch import NodeProcess, find_executable
from rrr3_ros.messages import joint_point, joint_state, to_stamp
from rrr3_ros.qos import data_qos
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

NAMES = ["joint1", "joint2", "joint3"]
T_NS = 1_000_000
LAYERS = ("path_triangle", "dist_constant", "ctrl_pid_afc")


class Loop:
    """Controller, trajectory and plant started by hand in lockstep; the probe records every sample."""

    def __init__(self, nodes, probe: Probe, duration: float, layers: tuple[str, ...] = LAYERS, **plant: Any) -> None:
        self.files = paper_files(*layers)
        self.sc = scenario(*(name.split("_", 1)[1] for name in layers))
        self.duration = duration
        self.js = probe.record(JointState, "joint_states", joint_state_values)
        self.cmd = probe.record(JointState, "joint_commands", joint_state_values)
        # The controller waits for the probe's reader too, so that the probe sees the first commands.
        self.controller = nodes.start("controller_node", self.files, {"min_subscribers": 2})
        self.trajectory = nodes.start("trajectory_node", self.files)
        self.plant = nodes.start("plant_node", self.files, {"duration": duration, "min_subscribers": 3, **plant})
        self.nodes, self.probe = nodes, probe

    def wait_samples(self, n: int) -> None:
        self.probe.wait_for(lambda: len(self.js.rows) >= n, 60.0, f"{n} joint_states samples")

    def finish(self) -> dict[str, Any]:
        assert self.plant.wait(120.0) == 0, self.plant.log_tail()
        for proc in (self.controller, self.trajectory):
            proc.send_signal(signal.SIGINT)
            assert proc.wait(10.0) == 0, proc.log_tail()
        return self.nodes.stats("plant_node")

    def assert_equals_offline(self, commands: bool = True, min_heard: float = 0.9) -> None:
        """The sensed joint angles (and, unless an intruder commanded too, the commands) equal offline's, on
        every sample the probe heard: a Python listener beside a loaded loop may miss one (its queue is a
        listener's, not the loop's); it must hear nearly all, the last included."""
        n = round(self.duration / 0.001) + 1
        with self.probe.lock:
            js, cmd = self.js.by_stamp(), self.cmd.by_stamp()
        ref = offline_for(self.sc, n)
        ks = [k for k in range(n) if k * T_NS in js]
        assert len(ks) >= min_heard * n and ks[-1] == n - 1, (len(ks), n)
        q = np.array([js[k * T_NS][1] for k in ks])
        assert np.array_equal(q, ref.q[ks]), np.max(np.abs(q - ref.q[ks]))
        if commands:
            kc = [k for k in range(n) if k * T_NS in cmd]
            assert len(kc) >= min_heard * n, (len(kc), n)
            assert np.array_equal(np.array([cmd[k * T_NS][3] for k in kc]), ref.tau_cmd[kc])


def bad_commands(stamp: int) -> list[JointState]:
    """Commands the plant must refuse, each answering the current sample's stamp."""
    return [joint_state(stamp, NAMES, effort=np.array([0.0, math.nan, 0.0])),
            joint_state(stamp, NAMES, effort=np.array([math.inf, 0.0, 0.0])),
            joint_state(stamp, NAMES, effort=np.array([1.0, 2.0])),
            joint_state(stamp, ["joint1", "joint2", "elbow"], effort=np.ones(3)),
            joint_state(stamp, ["joint1", "joint1", "joint3"], effort=np.ones(3)),
            joint_state(stamp, [f"j{i}" for i in range(10**6)], effort=np.ones(10**6))]  # 10^6 elements


def bad_setpoints(stamp: int) -> list[JointTrajectory]:
    two_points = joint_point(stamp, NAMES, np.zeros(3), np.zeros(3), np.zeros(3))
    two_points.points.append(JointTrajectoryPoint(positions=[0.0] * 3, velocities=[0.0] * 3,
                                                  accelerations=[0.0] * 3))
    no_point = joint_point(stamp, NAMES, np.zeros(3), np.zeros(3), np.zeros(3))
    no_point.points = []
    return [joint_point(stamp, NAMES, np.array([math.nan, 0.0, 0.0]), np.zeros(3), np.zeros(3)),
            joint_point(stamp, NAMES, np.zeros(2), np.zeros(3), np.zeros(3)),
            joint_point(stamp, ["joint1", "joint2", "elbow"], np.zeros(3), np.zeros(3), np.zeros(3)),
            joint_point(stamp, NAMES, np.zeros(3), None, np.zeros(3)), two_points, no_point]


def test_malformed_input_is_refused_counted_and_changes_nothing(nodes, probe) -> None:
    """NaN/inf, wrong lengths, unknown or repeated joint names, a 10^6-element command, setpoints with no
    or two points, injected mid-run: each refused and counted as malformed by the node it reached; the
    injecting publisher is a foreign one, so lockstep pauses while it is there; the run equals offline."""
    loop = Loop(nodes, probe, 0.3)
    loop.wait_samples(1)
    pub_cmd = probe.node.create_publisher(JointState, "joint_commands", data_qos())
    pub_sp = probe.node.create_publisher(JointTrajectory, "joint_setpoint", data_qos())
    probe.wait_for(lambda: pub_cmd.get_subscription_count() >= 2 and pub_sp.get_subscription_count() >= 1,
                   10.0, "the plant and controller to match the probe's publishers")
    with probe.lock:
        now = max(s for s, _ in loop.js.rows)
    # The controller's answer to `now` first, so that the probe, which hears its own forgeries too, keeps
    # the controller's command for that stamp (a CI run had the NaN one first).
    probe.wait_for(lambda: now in loop.cmd.by_stamp(), 10.0, "the controller's answer to the newest sample")
    # The nodes' readers must have matched the probe's writers too, not only the other way round (a volatile
    # reader drops what comes before it knows the writer). The plant's graph check says so; the controller
    # once a well-formed foreign setpoint has reached it.
    probe.wait_for(lambda: "/joint_commands has 2 publishers" in loop.plant.log_text(), 10.0,
                   "the plant to see the probe's commander")
    cmds, sps = bad_commands(now), bad_setpoints(now + 5 * T_NS)
    well_formed = joint_point(now + 5 * T_NS, NAMES, np.zeros(3), np.zeros(3), np.zeros(3))
    sent = [0.0]

    def controller_sees_the_probe() -> bool:
        if time.monotonic() - sent[0] > 0.05:
            pub_sp.publish(well_formed)  # refused as a foreign publisher's (that count is not asserted)
            sent[0] = time.monotonic()
        return "/joint_setpoint has 2 publishers" in loop.controller.log_text()

    probe.wait_for(controller_sees_the_probe, 10.0, "the controller to see the probe's setpoint publisher")
    # The setpoints first, acknowledged by the controller, then the commands (the 10^6-element one last):
    # sent after that command, some setpoints never reached the controller (5 and 3 of the 6 counted in two
    # runs; that command is 20 MB of CDR).
    for msg in sps:
        pub_sp.publish(msg)
    assert pub_sp.wait_for_all_acked(Duration(seconds=10.0))
    for msg in cmds:
        pub_cmd.publish(msg)
    time.sleep(0.5)
    probe.node.destroy_publisher(pub_cmd)
    probe.node.destroy_publisher(pub_sp)
    stats = loop.finish()
    ctrl = nodes.stats("controller_node")
    assert stats["ledger"]["refused"].get("/joint_commands: malformed") == len(cmds), stats["ledger"]
    assert ctrl["ledger"]["refused"].get("/joint_setpoint: malformed") == len(sps), ctrl["ledger"]
    assert "/joint_commands" in stats["ledger"]["foreign_publishers"]
    assert "refused joint_commands #1" in loop.plant.log_text()  # said, then throttled to once a second
    loop.assert_equals_offline()


def test_second_controller_is_refused_and_the_run_is_marked(nodes, probe) -> None:
    """A second controller_node (other gains) joins mid-run: while two commanders are there the plant
    refuses every command (lockstep waits), says so, and resumes when it is gone: the physics are the
    offline run's, the foreign publisher is on record."""
    loop = Loop(nodes, probe, 20.0)  # long enough to be running when the intruder is up
    loop.wait_samples(50)
    intruder = nodes.start("controller_node", loop.files, {"kp": [300.0, 300.0, 300.0]}, tag="_intruder")
    probe.wait_for(lambda: "2 publishers" in loop.plant.log_text(), 30.0, "the plant to see two commanders")
    time.sleep(0.3)
    intruder.send_signal(signal.SIGINT)
    assert intruder.wait(10.0) == 0
    stats = loop.finish()
    assert len(stats["ledger"]["foreign_publishers"]["/joint_commands"]) == 2
    assert stats["ledger"]["refused"].get("/joint_commands: foreign publisher", 0) > 0
    loop.assert_equals_offline(commands=False)  # the probe also heard the intruder's (refused) commands


def test_forged_samples_far_ahead_or_off_the_grid_are_refused_by_every_reader(nodes, probe) -> None:
    """joint_states stamped 1000 s ahead, off the grid or negative, each from a publisher that comes and goes:
    the trajectory and the controller refuse each (as from a foreign publisher while they see it, else as
    implausible: SetpointSchedule's and SampleMatcher's windows, unit-tested), the path does not jump to its
    end, the run equals offline."""
    loop = Loop(nodes, probe, 1.5)  # still running after the three forgers
    loop.wait_samples(20)
    with probe.lock:
        now = max(s for s, _ in loop.js.rows)
    for stamp in (now + 1000 * 10**9, now + T_NS // 2, -5 * T_NS):
        pub = probe.node.create_publisher(JointState, "joint_states", data_qos())
        probe.wait_for(lambda p=pub: p.get_subscription_count() >= 3, 10.0, "the 3 readers to match the forger")
        pub.publish(joint_state(stamp, NAMES, np.zeros(3), np.zeros(3), np.zeros(3)))
        time.sleep(0.5)  # a reader that matched the forger later than the forger matched it still gets it
        probe.node.destroy_publisher(pub)
    loop.finish()
    traj, ctrl = nodes.stats("trajectory_node"), nodes.stats("controller_node")
    refused = sum(v for k, v in traj["ledger"]["refused"].items() if k.startswith("/joint_states"))
    # Each forged one refused: as implausible, or as from a foreign publisher while the forger is seen (the
    # plant's own samples are refused then too; lockstep resends them).
    assert refused >= 3, traj["ledger"]
    assert sum(v for k, v in ctrl["ledger"]["refused"].items() if k.startswith("/joint_states")) >= 3, ctrl["ledger"]
    assert traj["done"] is False  # the path (7.5 s) was not run to its end by a stamp 1000 s ahead
    loop.assert_equals_offline()


def test_foreign_clock_is_detected(ros_env, tmp_path, probe) -> None:
    """Someone else publishes /clock during a lockstep run: the plant (which owns /clock) records the
    foreign publisher and the run is 'degraded', not 'completed'."""
    pub = None
    stop = threading.Event()

    def intrude() -> None:
        nonlocal pub
        time.sleep(2.5)  # after start-up, while the run goes
        pub = probe.node.create_publisher(Clock, "/clock", data_qos())
        while not stop.is_set():
            pub.publish(Clock(clock=to_stamp(10**9)))
            time.sleep(0.01)

    thread = threading.Thread(target=intrude, daemon=True)
    thread.start()
    try:
        res = run_scenario(scenario("triangle", "none", "pid"), tmp_path, duration=5.0)
    finally:
        stop.set()
        thread.join()
    assert res.status in ("degraded", "failed"), res.message
    assert "/clock" in res.message, res.message


def test_two_runs_on_one_domain_never_both_complete(ros_env, tmp_path) -> None:
    """Two runs started together on the same domain: the second plant refuses to start beside the first,
    or both see each other's publishers; no run reports 'completed' with other physics than offline."""
    sc = scenario("triangle", "constant", "pid_afc")
    results: list[Any] = [None, None]

    def go(i: int) -> None:
        results[i] = run_scenario(sc, tmp_path / str(i), duration=1.0)

    threads = [threading.Thread(target=go, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    statuses = [r.status for r in results]
    assert statuses != ["completed", "completed"], [r.message for r in results]
    for r in results:
        if r.status == "completed":
            d = compare(load_run(r.mcap), offline_for(sc, r.n_samples))
            assert d["max_abs_diff_q"] == 0.0, d
    print(statuses, [r.message[:120] for r in results])


def _samples_late_in_a_stop(recorder: NodeProcess, probe: Probe, js: Any) -> int:
    """SIGSTOP the recorder for 3 s: the joint_states samples the probe heard in the stop's last 1.5 s. A
    publisher that waits for a stopped shared-memory reader starts waiting once the middleware has found the
    reader frozen (within about a second), so the early part of the stop tells nothing."""
    recorder.send_signal(signal.SIGSTOP)
    try:
        time.sleep(1.5)
        with probe.lock:
            before = len(js.rows)
        time.sleep(1.5)
        with probe.lock:
            return len(js.rows) - before
    finally:
        recorder.send_signal(signal.SIGCONT)


def _recorded_joint_states(recorder: NodeProcess, mcap: Path) -> int:
    assert recorder.stop() == 0, recorder.log_tail()
    with open_recording(mcap) as rec:
        return rec.counts().get("/joint_states", 0)


def test_stopped_recorder_leaves_the_physics_and_the_counts_right(nodes, probe) -> None:
    """Lockstep, separate processes, the recorder stopped (SIGSTOP) for 3 s mid-run: the loop goes on
    meanwhile (the recorder receives over UDP: a writer waits for a stopped shared-memory reader; on shared
    memory this run once had 2 samples in 2 s of stop), the run ends with the offline physics and no safe
    stop, and the recorder holds no more than was published."""
    mcap = nodes.folder / "run.mcap"
    recorder = nodes.start("recorder", parameters={"output": str(mcap), "topics": ["/joint_states", "/joint_commands"]})
    recorder.wait_for_log("ready: spinning", timeout=60.0)
    loop = Loop(nodes, probe, 10.0, min_subscribers=4)  # longer than the stop at any speed here
    loop.wait_samples(100)
    late = _samples_late_in_a_stop(recorder, probe, loop.js)
    stats = loop.finish()
    assert stats["state"] == "DONE" and stats["safe_stops"] == 0, stats
    recorded, published = _recorded_joint_states(recorder, mcap), stats["published"]["/joint_states"]
    print(f"{late} samples in the last 1.5 s of the 3 s stop; recorded {recorded} of {published}")
    assert late >= 200, late  # 1500-3000 here; a loop held by the stopped reader: none
    assert recorded <= published
    # The probe is a reader too: beside the stopped recorder it lost a third of the samples in one CI-like run
    # (2620 of 4001); what it heard is exact.
    loop.assert_equals_offline(min_heard=0.5)


def test_stopped_recorder_does_not_hold_a_realtime_loop(nodes, probe) -> None:
    """Realtime, separate processes, the recorder stopped for 3 s: the plant keeps publishing its 1 kHz
    samples through the stop (on shared memory the loop's nodes waited for the stopped reader: 2300-3000
    missed deadlines in a 4 s stop, and safe stops), and the run ends DONE."""
    files = paper_files("path_triangle", "dist_none", "ctrl_pid")
    rt = {"timing_mode": "realtime"}
    mcap = nodes.folder / "run.mcap"
    recorder = nodes.start("recorder", parameters={"output": str(mcap), "topics": ["/joint_states", "/joint_commands"]})
    recorder.wait_for_log("ready: spinning", timeout=60.0)
    js = probe.record(JointState, "joint_states")
    ctrl = nodes.start("controller_node", files, rt)
    traj = nodes.start("trajectory_node", files, rt)
    plant = nodes.start("plant_node", files, {**rt, "duration": 5.0, "min_subscribers": 3})
    probe.wait_for(lambda: len(js.rows) > 300, 60.0, "0.3 s of the realtime run")
    late = _samples_late_in_a_stop(recorder, probe, js)
    assert plant.wait(60.0) == 0, plant.log_tail()
    for proc in (ctrl, traj):
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10.0) == 0, proc.log_tail()
    stats = nodes.stats("plant_node")
    recorded = _recorded_joint_states(recorder, mcap)
    print(f"{late} samples in the last 1.5 s of the 3 s stop; recorded {recorded} of "
          f"{stats['published']['/joint_states']}; safe stops {stats['safe_stops']}, missed deadlines "
          f"{stats['realtime']['missed_deadlines']}, longest period {1e3 * stats['realtime']['period_max_s']:.1f} ms")
    assert late >= 500, late  # 1500 at 1 kHz, however late; a loop held by the stopped reader: none
    assert stats["state"] == "DONE"
    assert recorded < stats["published"]["/joint_states"]  # the stop's messages are missed, not waited for


def _interrupt_after(proc: NodeProcess, delay: float) -> tuple[int, float]:
    """SIGINT to `proc` `delay` s after its start: (exit status, seconds from the signal to the exit)."""
    try:
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        code = proc.wait(5.0)
        return code, time.monotonic() - t0
    finally:
        proc.stop()


@pytest.mark.parametrize("delay", [0.05, 0.3, 0.6])
@pytest.mark.parametrize("node", ["plant_node", "controller_node", "trajectory_node"])
def test_a_signal_at_start_up_exits_zero_within_a_second(ros_env, tmp_path, node: str, delay: float) -> None:
    """SIGINT while the node still imports (0.05 s) or builds (0.3, 0.6 s: a plant builds for about a second):
    exit 0, within 1 s, no traceback."""
    package, exe = NODES[node]
    proc = NodeProcess(find_executable(package, exe, ros_env), tmp_path / f"{node}.log", env=ros_env,
                       params_files=paper_files(*LAYERS))
    code, took = _interrupt_after(proc, delay)
    assert code == 0, proc.log_text()
    assert took < 1.0, took
    assert "Traceback" not in proc.log_text()


@pytest.mark.parametrize("delay", [0.6, 0.9, 1.0, 1.1, 1.2, 1.4])
def test_a_signal_while_the_composed_loop_is_built_leaves_every_file_readable(ros_env, tmp_path, delay: float) -> None:
    """SIGINT at moments of a recorded loop_container's start-up (its plant builds for about a second, then the
    controller, the trajectory and the recorder): exit 0 within 1 s, no traceback; the nodes built so far
    end as after a run (the plant writes its stats), and a recording, if the recorder had begun one, is
    complete and readable: a recorder is built to the end before the signal stops the process."""
    rec = tmp_path / "recorder.yaml"
    rec.write_text(f"recorder:\n  ros__parameters:\n    output: {tmp_path / 'run.mcap'}\n"
                   f"plant_node:\n  ros__parameters:\n    stats_file: {tmp_path / 'plant.json'}\n")
    exe = find_executable("rrr3_bringup", "loop_container", ros_env)
    proc = NodeProcess([exe, "--nodes", "plant_node,controller_node,trajectory_node,recorder"],
                       tmp_path / "container.log", env=ros_env, params_files=[*paper_files(*LAYERS), rec])
    code, took = _interrupt_after(proc, delay)
    assert code == 0 and "Traceback" not in proc.log_text(), proc.log_text()
    assert took < 1.0, took
    if (tmp_path / "run.mcap").exists():
        with open_recording(tmp_path / "run.mcap") as recording:
            assert "/joint_states" in recording.topics()
        assert (tmp_path / "plant.json").exists()  # the plant was built before the recorder: it ended too


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=lambda s: s.name)
def test_clean_shutdown_on_one_signal_while_running(nodes, probe, sig: signal.Signals) -> None:
    loop = Loop(nodes, probe, 0.0)
    loop.wait_samples(50)
    procs = [loop.controller, loop.trajectory, loop.plant]
    for proc in procs:
        proc.send_signal(sig)
    t0 = time.monotonic()
    for proc in procs:
        try:
            assert proc.wait(timeout=max(0.05, t0 + 1.0 - time.monotonic())) == 0, proc.log_tail()
        except subprocess.TimeoutExpired:
            pytest.fail(f"still running 1 s after one {sig.name}:\n{proc.log_tail()}")


# --- parameters ------------------------------------------------------------------------------

BAD_FILES: list[tuple[str, dict[str, Any], str]] = [  # node, its ros__parameters, what the message names
    ("controller_node", {"kq": [30.0, 30.0, 30.0]}, "controller_node.kq"),
    ("controller_node", {"kp": "thirty"}, "controller_node.kp"),
    ("controller_node", {"kp": [-1.0, 30.0, 30.0]}, "controller_node.kp"),
    ("controller_node", {"mode": "pd"}, "controller_node.mode"),
    ("plant_node", {"control_period": "fast"}, "plant_node.control_period"),
    ("plant_node", {"frictoin": 0.1}, "plant_node.frictoin"),
    ("trajectory_node", {"sped": 0.1}, "trajectory_node.sped"),
]


def test_bad_parameter_file_exits_2_naming_it(nodes, tmp_path: Path) -> None:
    """Unknown key, wrong type, out-of-range gain, bad choice in a params file: the node exits with
    status 2 and prints one line '<node>: error: ...' naming the parameter (no traceback)."""
    procs = []
    for i, (node, params, _) in enumerate(BAD_FILES):
        path = tmp_path / f"bad{i}.yaml"
        path.write_text(yaml.safe_dump({node: {"ros__parameters": params}}))
        procs.append(nodes.start(node, [path], tag=f"_bad{i}"))
    for proc, (node, _, named) in zip(procs, BAD_FILES, strict=True):
        assert proc.wait(30.0) == 2, proc.log_tail()
        lines = [ln for ln in proc.log_text().splitlines() if ln.strip()]
        assert len(lines) == 1, lines
        assert lines[0].startswith(f"{node}: error: ") and named in lines[0], lines[0]


def _set(probe, client, name: str, value: ParameterValue):
    future = client.call_async(SetParameters.Request(parameters=[ParameterMsg(name=name, value=value)]))
    probe.wait_for(future.done, 5.0, f"set_parameters({name})")
    return future.result().results[0]


def _get(probe, client, name: str) -> ParameterValue:
    future = client.call_async(GetParameters.Request(names=[name]))
    probe.wait_for(future.done, 5.0, f"get_parameters({name})")
    return future.result().values[0]


def test_runtime_parameters(nodes, probe) -> None:
    """At run time an out-of-range gain or an unknown mode is refused with a reason naming it (the old
    value stays), an in-range gain is accepted, and switching mode pid <-> pid_afc takes effect."""
    ctrl = nodes.start("controller_node")
    set_client = probe.node.create_client(SetParameters, "/controller_node/set_parameters")
    get_client = probe.node.create_client(GetParameters, "/controller_node/get_parameters")
    assert set_client.wait_for_service(timeout_sec=30.0) and get_client.wait_for_service(timeout_sec=10.0)
    bad_kp = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[-1.0, 30.0, 30.0])
    r = _set(probe, set_client, "kp", bad_kp)
    assert not r.successful and "kp" in r.reason and "minimum" in r.reason, r.reason
    assert list(_get(probe, get_client, "kp").double_array_value) == [30.0, 30.0, 30.0]
    good_kp = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[40.0, 30.0, 30.0])
    assert _set(probe, set_client, "kp", good_kp).successful
    assert list(_get(probe, get_client, "kp").double_array_value) == [40.0, 30.0, 30.0]
    r = _set(probe, set_client, "mode", ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="pd"))
    assert not r.successful and "mode" in r.reason, r.reason
    for mode in ("pid", "pid_afc", "pid"):
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=mode)
        assert _set(probe, set_client, "mode", value).successful
        assert _get(probe, get_client, "mode").string_value == mode
    assert ctrl.stop() == 0
    assert nodes.stats("controller_node")["mode"] == "pid"


def test_a_gain_changed_mid_run_marks_the_runners_run(ros_env, tmp_path) -> None:
    """`ros2 param set /controller_node kp ...` against a run of the runner: the run's physics are no longer
    its parameter files', so it is not 'completed'; the status names the change."""
    sc = scenario("triangle", "none", "pid")
    changed: list[bool] = []

    def change_kp(_name: str, domain: int) -> None:
        def work() -> None:
            probe = Probe(domain)
            try:
                client = probe.node.create_client(SetParameters, "/controller_node/set_parameters")
                if client.wait_for_service(timeout_sec=30.0):
                    kp = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[40.0] * 3)
                    changed.append(_set(probe, client, "kp", kp).successful)
            finally:
                probe.close()

        threading.Thread(target=work, daemon=True).start()

    res = run_scenario(sc, tmp_path, duration=20.0, on_start=change_kp)
    assert changed == [True], "the gain was not changed while the run went on"
    assert res.status == "degraded", res.message
    assert 'controller_node parameters changed while running: {"kp": [40.0, 40.0, 40.0]}' in res.message


def test_unreachable_or_near_singular_path_is_refused_at_start_up(nodes, tmp_path: Path) -> None:
    cases = [
        ({"path": "triangle", "vertices": [0.375, 0.2165, 0.625, 0.2165, 0.5, 1.2]}, "UnreachablePathError"),
        ({"path": "triangle", "margin": 0.6}, "SingularPathError"),  # the default triangle reaches 0.568
    ]
    procs = []
    for i, (params, _) in enumerate(cases):
        path = tmp_path / f"path{i}.yaml"
        path.write_text(yaml.safe_dump({"trajectory_node": {"ros__parameters": params}}))
        procs.append(nodes.start("trajectory_node", [path], tag=f"_path{i}"))
    for proc, (_, error) in zip(procs, cases, strict=True):
        assert proc.wait(30.0) == 2, proc.log_tail()
        lines = [ln for ln in proc.log_text().splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith(f"trajectory_node: error: {error}: "), lines


def test_stop_together_helper_stops_everything(nodes) -> None:
    """The fixtures' own promise: every process a test starts is stopped (here: by one SIGINT each)."""
    procs = [nodes.start("controller_node", tag=f"_{i}") for i in range(2)]
    for proc in procs:
        proc.wait_for_log("ready: spinning", timeout=60.0)
    assert stop_together(procs) == [0, 0]
