"""The experiment runner end to end: real node processes and the recorder, one short lockstep run.

Checks the run folder, that nothing published is missing from the MCAP file, that standard readers
(rosbags' AnyReader, mcap_ros2) open it with the right types and counts, that the recorded run equals
the offline runner's, and that a node dying mid-run stops the run with a message naming it while the
partial recording stays readable.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rrr3_bag.mcap_bag import MissingTopicError, RecordingError, open_recording
from rrr3_bringup.analysis import compare, load_run, loop_diagnostics
from rrr3_bringup.cli import main as cli_main
from rrr3_bringup.experiment import ExperimentError, run_scenario
from rrr3_bringup.matrix import scenario
from rrr3_bringup.offline import load_scenario, run_offline

# A full paper scenario (the rectangle at 0.1 m/s: 8 s of simulated time, 8001 control samples), so
# "nothing lost" is shown on a whole run, as the main job records it.
SCENARIO = ("rectangle", "harmonic", "pid_afc")
N_PATH = 8001

EXPECTED_TYPES = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/joint_accelerations": "trajectory_msgs/msg/JointTrajectory",
    "/joint_setpoint": "trajectory_msgs/msg/JointTrajectory",
    "/joint_commands": "sensor_msgs/msg/JointState",
    "/platform_pose": "geometry_msgs/msg/PoseStamped",
    "/desired_pose": "geometry_msgs/msg/PoseStamped",
    "/disturbance": "sensor_msgs/msg/JointState",
    "/afc_estimate": "sensor_msgs/msg/JointState",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/mechanism_markers": "visualization_msgs/msg/MarkerArray",
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    sc = scenario(*SCENARIO)
    return sc, run_scenario(sc, tmp_path_factory.mktemp("runs"))


def test_run_folder_and_exit_statuses(run):
    _, res = run
    folder = Path(res.folder)
    assert res.status == "completed"
    assert res.exit_codes == {"plant_node": 0, "controller_node": 0, "trajectory_node": 0, "recorder": 0}
    for name in ("run.mcap", "params.yaml", "summary.json", "plant_node.log", "controller_node.log",
                 "trajectory_node.log", "recorder.log"):
        assert (folder / name).is_file(), name
    # The exact parameters used rebuild the same scenario offline.
    assert "disturbance.harmonic_amplitude" in (folder / "params.yaml").read_text()


def test_nothing_published_is_missing(run):
    _, res = run
    published: dict[str, int] = {}
    for counts in res.published.values():
        for topic, n in counts.items():
            key = topic if topic.startswith("/") else f"/{topic}"
            published[key] = published.get(key, 0) + n
    assert published["/joint_states"] >= N_PATH  # the path, and the few periods until the runner stops
    for topic, n in published.items():
        assert res.recorded.get(topic, 0) == n, f"{topic}: published {n}, recorded {res.recorded.get(topic)}"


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
    with open_recording(res.mcap) as rec:
        first = next(m for _l, _p, m in rec.messages("/joint_states"))
    np.testing.assert_array_equal(np.asarray(first.position), np.asarray(msgs[0].position))


def test_recorded_run_equals_offline_run(run):
    sc, res = run
    setup = load_scenario(sc)
    assert setup.n_samples == N_PATH
    ros = load_run(res.mcap, sc.name).head(N_PATH)
    off = run_offline(setup)
    d = compare(ros, off)
    assert d["samples"] == N_PATH
    assert d["max_abs_diff_q"] <= 1e-9
    assert d["max_abs_diff_tau_cmd"] <= 1e-9


def test_loop_diagnostics_are_recorded(run):
    _, res = run
    diag = loop_diagnostics(res.mcap)
    assert diag["t"].size >= 1
    assert np.nansum(diag["ticks"]) > 0


def test_analyse_command_writes_report_and_comparison(run, tmp_path, capsys):
    _, res = run
    assert cli_main(["analyse", str(res.mcap), "--offline", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "metrics.md").is_file() and (tmp_path / "ros_vs_offline.md").is_file()
    assert any(p.name.startswith("loop_") for p in tmp_path.iterdir())


def test_truncated_and_missing_recordings_get_clear_errors(run, tmp_path, capsys):
    _, res = run
    data = res.mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match="truncated"):
        load_run(cut)
    assert cli_main(["analyse", str(cut), "--out", str(tmp_path / "a")]) == 2
    assert "recover" in capsys.readouterr().err
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(RecordingError):
        load_run(garbage)
    with pytest.raises(RecordingError, match=r"not found|does not exist"):
        load_run(tmp_path / "absent.mcap")


def test_missing_topic_is_named(run, tmp_path):
    """A recording without /afc_estimate: the analysis names the topic."""
    _, res = run
    from rrr3_bag.mcap_bag import Rosbag2McapWriter

    src = open_recording(res.mcap)
    out = tmp_path / "partial.mcap"
    with Rosbag2McapWriter(out) as w:
        for topic, msgtype in src.topics().items():
            if topic != "/afc_estimate":
                w.add_topic(topic, msgtype, src.offered_qos(topic))
        for m in src.raw_messages([t for t in src.topics() if t != "/afc_estimate"]):
            w.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
    src.close()
    with pytest.raises(MissingTopicError, match="/afc_estimate"):
        load_run(out)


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


def test_a_node_dying_stops_the_run_and_names_it(tmp_path):
    sc = scenario("triangle", "constant", "pid")
    folder = tmp_path / sc.name
    killer = threading.Thread(target=_kill_when_running, args=(folder, "controller_node"))
    killer.start()
    try:
        with pytest.raises(ExperimentError, match="controller_node") as err:
            run_scenario(sc, tmp_path, duration=30.0)
    finally:
        killer.join()
    assert "last lines of controller_node" in str(err.value)
    # The others were stopped, the partial recording is complete and readable.
    with open_recording(folder / "run.mcap") as rec:
        assert rec.count("/joint_states") > 0
