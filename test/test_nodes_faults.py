"""Faults on the real node processes: bad input on the topics, a killed controller or plant,
bad parameters (from a file and at run time), and clean shutdown on one SIGINT or SIGTERM.
"""

from __future__ import annotations

import math
import re
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rrr3_bringup.matrix import scenario
from rrr3_ros.messages import joint_point, joint_state
from rrr3_ros.qos import data_qos
from rrr3_ros.timebase import seconds_to_ns
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

NAMES = ["joint1", "joint2", "joint3"]
PERIOD_NS = 1_000_000
COMMAND_TIMEOUT = 0.1  # plant_node default, s
INJECTED_FRAME = "rrr3_test_injected"  # skipped by the probe's recorders (conftest.py)
SLACK = 0.15  # s: watchdog tick (20 ms), delivery and scheduling on a loaded 2-core machine


def diagnostics(probe, node: str):
    """Record /diagnostics statuses of `node` as (arrival monotonic time, level, message)."""
    name = f"{node}: "

    def decode(msg: DiagnosticArray) -> list[tuple[float, bytes, str]]:
        now = time.monotonic()
        return [(now, s.level, s.message) for s in msg.status if s.name.startswith(name)]

    return probe.record(DiagnosticArray, "/diagnostics", decode)


def statuses(topic) -> list[tuple[float, bytes, str]]:
    return [s for _, row in topic.rows for s in row]


# --- bad input through the topics -----------------------------------------------------------

def bad_commands(stamp: int) -> list[JointState]:
    """Commands the plant must refuse, each answering the current sample's stamp."""
    nan = joint_state(stamp, NAMES, effort=np.array([0.0, math.nan, 0.0]))
    inf = joint_state(stamp, NAMES, effort=np.array([math.inf, 0.0, 0.0]))
    short = joint_state(stamp, NAMES, effort=np.array([1.0, 2.0]))
    unknown = joint_state(stamp, ["joint1", "joint2", "elbow"], effort=np.ones(3))
    twice = joint_state(stamp, ["joint1", "joint1", "joint3"], effort=np.ones(3))
    out = [nan, inf, short, unknown, twice]
    for msg in out:
        msg.header.frame_id = INJECTED_FRAME
    return out


def bad_setpoints(stamp: int) -> list[JointTrajectory]:
    """Setpoints the controller must refuse, stamped for a sample still to come."""
    nan = joint_point(stamp, NAMES, np.array([math.nan, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    short = joint_point(stamp, NAMES, np.zeros(2), np.zeros(3), np.zeros(3))
    unknown = joint_point(stamp, ["joint1", "joint2", "elbow"], np.zeros(3), np.zeros(3), np.zeros(3))
    no_velocity = joint_point(stamp, NAMES, np.zeros(3), None, np.zeros(3))
    two_points = joint_point(stamp, NAMES, np.zeros(3), np.zeros(3), np.zeros(3))
    two_points.points.append(JointTrajectoryPoint(positions=[0.0] * 3, velocities=[0.0] * 3,
                                                  accelerations=[0.0] * 3))
    out = [nan, short, unknown, no_velocity, two_points]
    for msg in out:
        msg.header.frame_id = INJECTED_FRAME
    return out


def test_bad_input_is_rejected_and_the_loop_is_unchanged(loop, probe, reference) -> None:
    """NaN/inf, wrong-length, unknown or repeated joint names on joint_commands and garbage on
    joint_setpoint, injected while a lockstep loop runs: every one is counted as rejected (plant
    stats_file, controller stats_file, warning lines) and the run still equals the offline run."""
    sc = scenario("triangle", "constant", "pid_afc")
    duration = 0.3
    pub_cmd = probe.node.create_publisher(JointState, "joint_commands", data_qos())
    pub_sp = probe.node.create_publisher(JointTrajectory, "joint_setpoint", data_qos())
    sent = {"commands": 0, "setpoints": 0}

    def inject(js) -> None:
        # Both publishers must reach their reader before anything is sent (probe's own reader + plant).
        probe.wait_for(lambda: pub_cmd.get_subscription_count() >= 2 and pub_sp.get_subscription_count() >= 1,
                       10.0, "the plant and controller to match the probe's publishers")
        for burst in range(3):
            with probe.lock:
                now = max(s for s, _ in js.rows)
            for msg in bad_commands(now):
                pub_cmd.publish(msg)
                sent["commands"] += 1
            for msg in bad_setpoints(now + (5 + burst) * PERIOD_NS):
                pub_sp.publish(msg)
                sent["setpoints"] += 1
            time.sleep(0.05)

    ref = reference(sc, duration)
    run = loop.run(sc, duration, during=inject)
    dev = ref.deviations(run)
    assert max(dev.values()) <= 1e-9, (dev, run.plant_stats)
    assert run.plant_stats["rejected_commands"] == sent["commands"] == 15
    assert run.plant_stats["commands"] == len(ref.stamps) - 1
    assert run.controller_stats["rejected"] == sent["setpoints"] == 15
    plant_log = loop.nodes.folder.joinpath("plant_node.log").read_text()
    ctrl_log = loop.nodes.folder.joinpath("controller_node.log").read_text()
    assert "rejected command #1: command effort is not finite" in plant_log
    assert "rejected setpoint #1" in ctrl_log


# --- killed nodes ----------------------------------------------------------------------------

def test_controller_killed_plant_goes_to_safe_stop(loop, probe) -> None:
    """SIGKILL of the controller mid-run: the plant says SAFE_STOP on /diagnostics within
    command_timeout (+ slack), and its joint_states then carry zero effort, zero velocity and a
    position that no longer moves."""
    js = probe.record(JointState, "joint_states")
    diag = diagnostics(probe, "plant_node")
    procs = loop.start(scenario("triangle", "harmonic", "pid"), duration=0.0)
    probe.wait_for(lambda: any(s >= seconds_to_ns(0.1) for s, _ in js.rows), 30.0, "0.1 s of sim time")
    procs["controller_node"].send_signal(signal.SIGKILL)
    killed = time.monotonic()
    assert procs["controller_node"].wait(5.0) == -signal.SIGKILL
    probe.wait_for(lambda: any("SAFE_STOP" in m for _, _, m in statuses(diag)), 2.0, "SAFE_STOP diagnostics")
    when, level, message = next(s for s in statuses(diag) if "SAFE_STOP" in s[2])
    assert when - killed <= COMMAND_TIMEOUT + SLACK, f"SAFE_STOP after {when - killed:.3f} s"
    assert level == DiagnosticStatus.WARN, message
    with probe.lock:
        n_before = len(js.rows)
    # The frozen sample is republished at 10 Hz while nobody commands.
    probe.wait_for(lambda: len(js.rows) >= n_before + 3, 2.0, "joint_states republished in SAFE_STOP")
    with probe.lock:
        frozen = js.rows[n_before:]
    for _, (_, q, qd, effort) in frozen:
        assert np.array_equal(qd, np.zeros(3)) and np.array_equal(effort, np.zeros(3)), (qd, effort)
        assert np.array_equal(q, frozen[0][1][1])
    plant = procs["plant_node"]
    plant.send_signal(signal.SIGINT)
    assert plant.wait(5.0) == 0
    assert loop.nodes.stats("plant_node")["state"] == "SAFE_STOP"
    print(f"SAFE_STOP {when - killed:.3f} s after SIGKILL of the controller")


def test_plant_killed_controller_reports_stale_sensors(loop, probe) -> None:
    """SIGKILL of the plant mid-run: the controller logs "sensor data stale" and its /diagnostics
    go to level ERROR; it noticed within stale_timeout 0.05 s + its 0.1 s watchdog (+ slack)."""
    js = probe.record(JointState, "joint_states")
    diag = diagnostics(probe, "controller_node")
    procs = loop.start(scenario("rectangle", "none", "pid_afc"), duration=0.0)
    probe.wait_for(lambda: any(s >= seconds_to_ns(0.05) for s, _ in js.rows), 30.0, "0.05 s of sim time")
    assert all(level == DiagnosticStatus.OK for _, level, _ in statuses(diag))
    procs["plant_node"].send_signal(signal.SIGKILL)
    killed = time.monotonic()
    probe.wait_for(lambda: any(lv == DiagnosticStatus.ERROR for _, lv, _ in statuses(diag)), 2.0,
                   "controller diagnostics at level ERROR")
    _, _, message = next(s for s in statuses(diag) if s[1] == DiagnosticStatus.ERROR)
    assert "STALE" in message
    ctrl = procs["controller_node"]
    ctrl.wait_for_log("sensor data stale", timeout=1.0)
    # The node's own measure at detection: its watchdog noticed within stale_timeout + one 0.1 s tick.
    silent = float(re.search(r"nothing on joint_states for ([0-9.]+) s", ctrl.log_text()).group(1))
    assert silent <= 0.05 + 0.1 + SLACK, silent
    print(f"stale after {silent:.3f} s of silence (ERROR seen by the probe {time.monotonic() - killed:.3f} s "
          "after SIGKILL)")


# --- parameters ------------------------------------------------------------------------------

BAD_FILES: list[tuple[str, dict[str, Any], str]] = [  # node, its ros__parameters, what the message names
    ("controller_node", {"kq": [30.0, 30.0, 30.0]}, "unknown parameter 'controller_node.kq'"),
    ("controller_node", {"kp": "thirty"}, "parameter 'controller_node.kp' must be a list"),
    ("controller_node", {"kp": [-1.0, 30.0, 30.0]}, "parameter 'controller_node.kp[0]' = -1.0 is below its minimum"),
    ("controller_node", {"mode": "pd"}, "parameter 'controller_node.mode' must be one of"),
    ("plant_node", {"control_period": "fast"}, "parameter 'plant_node.control_period' must be a number"),
    ("plant_node", {"frictoin": 0.1}, "unknown parameter 'plant_node.frictoin'"),
    ("trajectory_node", {"sped": 0.1}, "unknown parameter 'trajectory_node.sped'"),
]


def test_bad_parameter_file_exits_2_naming_it(nodes, tmp_path: Path) -> None:
    """Unknown key, wrong type, out-of-range gain, bad choice in a params file: the node exits with
    status 2 and prints one line '<node>: error: ...' naming the parameter (no traceback)."""
    procs = []
    for i, (node, params, _) in enumerate(BAD_FILES):
        path = tmp_path / f"bad{i}.yaml"
        path.write_text(yaml.safe_dump({node: {"ros__parameters": params}}))
        procs.append(nodes.start(node, [path], tag=f"_bad{i}", ready=False))
    for proc, (node, _, named) in zip(procs, BAD_FILES, strict=True):
        assert proc.wait(30.0) == 2, proc.log_tail()
        lines = [ln for ln in proc.log_text().splitlines() if ln.strip()]
        assert len(lines) == 1, lines
        assert lines[0].startswith(f"{node}: error: ParamError: {named}"), lines[0]


def _set(probe, client, name: str, value: ParameterValue):
    req = SetParameters.Request(parameters=[ParameterMsg(name=name, value=value)])
    future = client.call_async(req)
    probe.wait_for(future.done, 5.0, f"set_parameters({name})")
    return future.result().results[0]


def _get(probe, client, name: str) -> ParameterValue:
    future = client.call_async(GetParameters.Request(names=[name]))
    probe.wait_for(future.done, 5.0, f"get_parameters({name})")
    return future.result().values[0]


def test_runtime_parameters(nodes, probe) -> None:
    """At run time an out-of-range gain or an unknown mode is refused with a reason naming it (the
    old value stays), an in-range gain is accepted, and switching mode pid <-> pid_afc is accepted
    and takes effect (diagnostics and the exit summary report the mode)."""
    diag = diagnostics(probe, "controller_node")
    ctrl = nodes.start("controller_node")
    set_client = probe.node.create_client(SetParameters, "/controller_node/set_parameters")
    get_client = probe.node.create_client(GetParameters, "/controller_node/get_parameters")
    assert set_client.wait_for_service(timeout_sec=10.0) and get_client.wait_for_service(timeout_sec=10.0)
    bad_kp = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[-1.0, 30.0, 30.0])
    r = _set(probe, set_client, "kp", bad_kp)
    assert not r.successful and "kp[0]" in r.reason and "minimum" in r.reason, r.reason
    assert list(_get(probe, get_client, "kp").double_array_value) == [30.0, 30.0, 30.0]
    good_kp = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[40.0, 30.0, 30.0])
    r = _set(probe, set_client, "kp", good_kp)
    assert r.successful, r.reason
    assert list(_get(probe, get_client, "kp").double_array_value) == [40.0, 30.0, 30.0]
    r = _set(probe, set_client, "mode", ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="pd"))
    assert not r.successful and "mode" in r.reason, r.reason
    for mode in ("pid", "pid_afc", "pid"):
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=mode)
        r = _set(probe, set_client, "mode", value)
        assert r.successful, r.reason
        assert _get(probe, get_client, "mode").string_value == mode
        since = time.monotonic()
        probe.wait_for(lambda m=mode, t=since: any(w > t and msg.endswith(f", {m}") for w, _, msg in statuses(diag)),
                       2.0, f"diagnostics reporting mode {mode}")
    assert ctrl.stop() == 0
    assert nodes.stats("controller_node")["mode"] == "pid"


# --- clean shutdown --------------------------------------------------------------------------

@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=lambda s: s.name)
@pytest.mark.parametrize("busy", [True, False], ids=["running", "idle"])
def test_clean_shutdown_on_one_signal(loop, probe, sig: signal.Signals, busy: bool) -> None:
    """Each node, started in the background, exits 0 within 1 s of one SIGINT / SIGTERM, both
    while a lockstep loop runs and idle (the plant still waiting for its readers)."""
    js = probe.record(JointState, "joint_states")
    procs = loop.start(scenario("triangle", "none", "pid"), duration=0.0, min_subscribers=2 if busy else 9)
    if busy:
        probe.wait_for(lambda: any(s >= seconds_to_ns(0.05) for s, _ in js.rows), 30.0, "a running loop")
    for proc in procs.values():
        proc.send_signal(sig)
    sent = time.monotonic()
    took = {}
    for name, proc in procs.items():
        try:
            code = proc.wait(timeout=max(0.0, sent + 1.0 - time.monotonic()))
        except subprocess.TimeoutExpired:
            pytest.fail(f"{name} still running 1 s after one {sig.name}:\n{proc.log_tail()}")
        took[name] = time.monotonic() - sent
        assert code == 0, proc.log_tail()
    print(f"{sig.name} {'running' if busy else 'idle'}: exit after {took}")


def test_unreachable_or_near_singular_path_is_refused_at_start_up(nodes, tmp_path: Path) -> None:
    """trajectory_node checks the whole path at start-up: an unreachable triangle and one whose top
    vertex comes too close to a singularity make it exit 2 with one line saying which check failed."""
    cases = [
        ({"path": "triangle", "vertices": [0.375, 0.2165, 0.625, 0.2165, 0.5, 1.2]}, "UnreachablePathError"),
        ({"path": "triangle", "margin": 0.6}, "SingularPathError"),  # the default triangle reaches 0.568
    ]
    procs = []
    for i, (params, _) in enumerate(cases):
        path = tmp_path / f"path{i}.yaml"
        path.write_text(yaml.safe_dump({"trajectory_node": {"ros__parameters": params}}))
        procs.append(nodes.start("trajectory_node", [path], tag=f"_path{i}", ready=False))
    for proc, (_, error) in zip(procs, cases, strict=True):
        assert proc.wait(30.0) == 2, proc.log_tail()
        lines = [ln for ln in proc.log_text().splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith(f"trajectory_node: error: {error}: "), lines
