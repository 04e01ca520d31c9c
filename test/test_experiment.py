"""The experiment runner and `rrr3 paper` end to end: a whole paper scenario (8001 samples) recorded with
nothing lost, read by standard readers, equal to offline; the run folder and summary; `rrr3 paper` printing
the domain that a second process can watch, its exit status and table; a node dying mid-run.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from loop_helpers import Probe, assert_equals_offline
from rosbags.highlevel import AnyReader
from rrr3_bag.mcap_bag import MissingTopicError, RecordingError, open_recording
from rrr3_bringup.analysis import load_run, loop_diagnostics
from rrr3_bringup.cli import main as cli_main
from rrr3_bringup.experiment import RECORD_TOPICS, interrupt, run_scenario, run_scenarios
from rrr3_bringup.matrix import scenario
from rrr3_bringup.offline import load_scenario
from rrr3_bringup.run_data import REJECTED
from rrr3_ros.launch import isolated_env
from sensor_msgs.msg import JointState

SCENARIO = ("rectangle", "harmonic", "pid_afc")  # 8 s of simulated time: 8001 samples
N_PATH = 8001
EXPECTED_TYPES = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/joint_accelerations": "trajectory_msgs/msg/JointTrajectory",
    "/joint_setpoint": "trajectory_msgs/msg/JointTrajectory",
    "/joint_commands": "sensor_msgs/msg/JointState",
    "/joint_states_true": "sensor_msgs/msg/JointState",
    "/platform_pose": "geometry_msgs/msg/PoseStamped",
    "/desired_pose": "geometry_msgs/msg/PoseStamped",
    "/disturbance": "sensor_msgs/msg/JointState",
    "/afc_estimate": "sensor_msgs/msg/JointState",
    "/trajectory_done": "std_msgs/msg/Bool",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/mechanism_markers": "visualization_msgs/msg/MarkerArray",
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The whole path, composed, on a fresh domain the runner picks itself."""
    env = {k: v for k, v in isolated_env(1).items() if k != "ROS_DOMAIN_ID"}
    saved = dict(os.environ)
    os.environ.clear()
    os.environ.update(env)
    try:
        sc = scenario(*SCENARIO)
        return sc, run_scenario(sc, tmp_path_factory.mktemp("runs"))
    finally:
        os.environ.clear()
        os.environ.update(saved)


def test_run_folder_summary_and_status(run):
    sc, res = run
    folder = Path(res.folder)
    assert res.status == "completed", res.message
    assert res.exit_codes == {"loop_container": 0}
    assert res.n_samples == N_PATH == load_scenario(sc).n_samples and res.whole_path
    for name in ("run.mcap", "params.yaml", "summary.json", "loop_container.log"):
        assert (folder / name).is_file(), name
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["reasons"] == []
    assert summary["nodes"]["plant_node"]["samples"] == N_PATH
    assert summary["nodes"]["plant_node"]["safe_stops"] == 0
    assert summary["nodes"]["trajectory_node"]["done"] is True
    assert 1 <= summary["domain_id"] <= 101
    assert "disturbance.harmonic_amplitude" in (folder / "params.yaml").read_text()


def test_nothing_published_is_missing(run):
    _, res = run
    assert res.delivery() == {}
    for topic in RECORD_TOPICS:
        assert res.recorded.get(topic, 0) == res.published.get(topic, 0), topic
    for topic in ("/platform_pose", "/disturbance", "/joint_states_true", "/afc_estimate"):
        assert res.recorded[topic] == N_PATH, topic


def test_rosbags_and_mcap_ros2_read_it(run):
    _, res = run
    with AnyReader([res.mcap]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for topic, msgtype in EXPECTED_TYPES.items():
            assert types[topic] == msgtype
        conns = [c for c in reader.connections if c.topic == "/joint_states"]
        msgs = [reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages(connections=conns)]
    assert len(msgs) == res.recorded["/joint_states"]
    assert list(msgs[0].name) == ["joint1", "joint2", "joint3"]
    from mcap_ros2.reader import read_ros2_messages

    first = next(iter(read_ros2_messages(str(res.mcap), topics=["/joint_states"])))
    np.testing.assert_array_equal(np.asarray(first.ros_msg.position), np.asarray(msgs[0].position))


def test_recorded_run_equals_offline_run(run):
    sc, res = run
    assert_equals_offline(res, sc)


def test_loop_diagnostics_are_recorded(run):
    _, res = run
    diag = loop_diagnostics(res.mcap, "plant_node")
    assert diag["t"].size >= 1
    assert np.nanmax(diag["samples"]) > 0


def test_analyse_gives_the_runners_numbers(run, tmp_path):
    _, res = run
    assert cli_main(["analyse", str(res.mcap), "--offline", "--out", str(tmp_path)]) == 0
    table = (tmp_path / "ros_vs_offline.md").read_text()
    assert f"| {res.name} | {N_PATH} | 0 | 0 |" in table, table


def test_truncated_and_missing_recordings_get_clear_errors(run, tmp_path, capsys):
    _, res = run
    data = res.mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match=r"cut\.mcap"):
        load_run(cut)
    assert cli_main(["analyse", str(cut), "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert "recover" in err and "Traceback" not in err
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(RecordingError):
        load_run(garbage)
    with pytest.raises(RecordingError, match=r"not found|does not exist|no such"):
        load_run(tmp_path / "absent.mcap")


def test_missing_topic_is_named(run, tmp_path):
    """A recording without /joint_states: the analysis names the topic."""
    _, res = run
    from rrr3_bag.mcap_bag import Rosbag2McapWriter

    src = open_recording(res.mcap)
    out = tmp_path / "partial.mcap"
    keep = [t for t in src.topics() if t != "/joint_states"]
    with Rosbag2McapWriter(out) as w:
        for topic in keep:
            w.add_topic(topic, src.topics()[topic], src.offered_qos(topic))
        for m in src.raw_messages(keep):
            w.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
    src.close()
    with pytest.raises(MissingTopicError, match="/joint_states"):
        load_run(out)


def test_rrr3_paper_prints_the_domain_and_a_second_process_can_watch(ros_env, tmp_path):
    """`rrr3 paper` on one scenario prints the domain of the run; a listener there (another process's view:
    a probe on that domain) hears joint_states while the run goes, and is welcome: the run completes."""
    env = {k: v for k, v in ros_env.items() if k != "ROS_DOMAIN_ID"}
    proc = subprocess.Popen([sys.executable, "-m", "rrr3_bringup.cli", "paper", "triangle-none-pid_afc", "--duration",
                             "6.0", "--out", str(tmp_path)], env=env, stderr=subprocess.PIPE, text=True)
    heard = 0
    try:
        line = ""
        deadline = time.monotonic() + 60
        while "ROS_DOMAIN_ID=" not in line and time.monotonic() < deadline:
            line = proc.stderr.readline()
        domain = int(re.search(r"ROS_DOMAIN_ID=(\d+)", line).group(1))
        probe = Probe(domain)
        try:
            js = probe.record(JointState, "joint_states")
            probe.wait_for(lambda: len(js.rows) > 10, 60.0, "joint_states heard from the run's domain")
            heard = len(js.rows)
        finally:
            probe.close()
        rest = proc.communicate(timeout=120)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, rest
    assert heard > 10
    assert "completed" in (tmp_path / "ros_vs_offline.md").read_text()


def test_rrr3_paper_exit_status_tells_a_disturbed_run(ros_env, tmp_path, capsys):
    """A run that does not complete (here: a node killed) makes `rrr3 paper` exit 1 and say why; the signal
    handlers it installed for its runs are gone when it returns."""
    sc = scenario("triangle", "constant", "pid")
    folder = tmp_path / "runs" / sc.name
    killer = threading.Thread(target=_kill_when_running, args=(folder, "controller_node"))
    killer.start()
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        code = cli_main(["paper", sc.name, "--layout", "separate", "--duration", "30", "--out", str(tmp_path)])
    finally:
        killer.join()
    assert code == 1
    # Its Ctrl-C handler was the runs' only: the caller's own are back (a later SIGINT here stops no run).
    assert {s: signal.getsignal(s) for s in handlers} == handlers
    err = capsys.readouterr().err
    assert f"{sc.name} failed" in err and "controller_node exited with -9" in err, err
    assert "| failed |" in (tmp_path / "ros_vs_offline.md").read_text()
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["exit_codes"]["controller_node"] == -signal.SIGKILL
    with open_recording(folder / "run.mcap") as rec:  # the others were stopped; the partial file is readable
        assert rec.counts()["/joint_states"] > 0


def _kill_when_running(folder: Path, node: str) -> None:
    """SIGKILL `node` of the run in `folder` one second after the plant logs that the loop is wired."""
    log = folder / "plant_node.log"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and not (log.is_file() and "loop wired" in log.read_text()):
        time.sleep(0.05)
    time.sleep(1.0)  # into the loop
    out = subprocess.run(["pgrep", "-f", f"{node} --ros-args.*{folder}"], capture_output=True, text=True)
    for pid in out.stdout.split():
        os.kill(int(pid), signal.SIGKILL)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=lambda s: s.name)
@pytest.mark.parametrize("layout", ["composed", "separate"])
def test_a_signal_to_rrr3_paper_stops_every_node_and_names_the_run(ros_env, tmp_path, sig, layout):
    """Ctrl-C or SIGTERM to `rrr3 paper` mid-run: the nodes are stopped (none left running to block the
    domain), the run is `failed` with the reason, the scenarios not started are not run, exit 1, no traceback."""
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "rrr3_bringup.cli", "paper", "triangle-none-pid",
                             "rectangle-none-pid", "--duration", "30", "--jobs", "1", "--layout", layout,
                             "--out", str(out)], env=ros_env, stderr=subprocess.PIPE, text=True)
    try:
        log = out / "runs" / "triangle-none-pid" / ("plant_node.log" if layout == "separate" else
                                                    "loop_container.log")
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not (log.is_file() and "loop wired" in log.read_text()):
            time.sleep(0.05)
        time.sleep(0.5)
        proc.send_signal(sig)
        err = proc.communicate(timeout=30)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err
    assert "Traceback" not in err, err
    left = subprocess.run(["pgrep", "-f", str(out)], capture_output=True, text=True).stdout.split()
    assert not left, f"node processes left running: {left}"
    summary = json.loads((out / "runs" / "triangle-none-pid" / "summary.json").read_text())
    assert summary["status"] == "failed" and "interrupted" in summary["message"], summary["message"]
    assert not (out / "runs" / "rectangle-none-pid" / "summary.json").exists()  # never started


def test_rrr3_paper_uses_the_domain_it_is_given(ros_env, tmp_path):
    """--domain N: every run on N (and then one at a time); the summary says so."""
    domain = 101 if int(ros_env["ROS_DOMAIN_ID"]) != 101 else 100
    assert cli_main(["paper", "rectangle-none-pid", "--domain", str(domain), "--duration", "0.2",
                     "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "runs" / "rectangle-none-pid" / "summary.json").read_text())
    assert summary["domain_id"] == domain and summary["status"] == "completed"


def test_realtime_through_the_cli_reports_and_analyses(ros_env, tmp_path):
    """`rrr3 paper --mode realtime`: no crash, a table with the run's status, a recording analysis reads."""
    code = cli_main(["paper", "triangle-harmonic-pid_afc", "--mode", "realtime", "--duration", "1.0",
                     "--out", str(tmp_path)])
    table = (tmp_path / "ros_vs_offline.md").read_text()
    status = re.search(r"\| triangle-harmonic-pid_afc \| (\w+) \|", table).group(1)
    assert status in ("completed", "degraded")
    assert code == (0 if status == "completed" else 1)
    mcap = tmp_path / "runs" / "triangle-harmonic-pid_afc" / "run.mcap"
    run = load_run(mcap)
    assert len(run) == 1001
    # `rrr3 analyse` of the run's folder gives the runner's status and exit status...
    assert cli_main(["analyse", str(mcap), "--out", str(tmp_path / "a")]) == code
    assert f"| triangle-harmonic-pid_afc | {status} |" in (tmp_path / "a" / "metrics.md").read_text()
    # ... and of the recording alone, what the recording supports: commands lacking on more than 1% of the
    # samples make it 'degraded', named.
    alone = tmp_path / "alone.mcap"
    shutil.copyfile(mcap, alone)
    lacking = run.audit.get("/joint_commands", {}).get("missing", 0)
    expect = "completed" if lacking <= 0.01 * len(run) and not run.audit_summary(REJECTED) else "degraded"
    assert cli_main(["analyse", str(alone), "--out", str(tmp_path / "b")]) == (0 if expect == "completed" else 1)
    assert f"| triangle-harmonic-pid_afc | {expect} |" in (tmp_path / "b" / "metrics.md").read_text()


def test_an_interrupt_ends_with_the_runs_it_stopped(ros_env, tmp_path):
    """interrupt() (what SIGINT to `rrr3 paper` calls) stops every run under way, also runs started on their
    own in other threads, each named 'interrupted'; the queued ones are not started; once every call has
    returned, a later run in the same Python process runs normally. With nothing under way it does nothing."""
    scenarios = [scenario("triangle", "none", "pid"), scenario("rectangle", "none", "pid")]
    results: dict[str, object] = {}
    own = int(ros_env["ROS_DOMAIN_ID"])
    domains = [own, 101 if own != 101 else 100]  # a domain each
    threads = [threading.Thread(target=lambda sc=sc, d=d: results.update({sc.name: run_scenario(
        sc, tmp_path / "a", duration=60.0, domain_id=d)})) for sc, d in zip(scenarios, domains, strict=True)]
    for t in threads:
        t.start()
    for sc in scenarios:  # both loops running
        log = tmp_path / "a" / sc.name / "loop_container.log"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (log.is_file() and "loop wired" in log.read_text()):
            time.sleep(0.05)
    interrupt()
    for t in threads:
        t.join(60)
    assert {n: (r.status, r.message.split(";")[0][:41]) for n, r in results.items()} == {
        sc.name: ("failed", "interrupted: the runner was asked to stop") for sc in scenarios}
    interrupt()  # nothing under way
    again = run_scenarios(scenarios[:1], tmp_path / "b", duration=0.05)
    assert again[0].status == "completed", again[0].message
