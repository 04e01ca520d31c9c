"""load_run on recordings written message by message as the loop publishes them: exact, tampered, realtime,
empty; the analysed window; `rrr3 analyse` against the runner's path; the AFC/PID column; loop diagnostics."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from rrr3_bag.mcap_bag import MissingTopicError
from rrr3_bringup.analysis import RecordingContentError, compare, load_run, loop_diagnostics
from rrr3_bringup.cli import main as cli_main
from rrr3_bringup.metrics import markdown_table, run_metrics, window_ratios
from rrr3_bringup.report import write_report
from rrr3_bringup.run_data import RUN_FIELDS, RunData

N = 300
LOCKSTEP = {"rrr3.mode": "lockstep", "rrr3.control_period": "0.001", "rrr3.n_samples": str(N),
            "rrr3.joint_names": "joint1,joint2,joint3", "rrr3.scenario": "triangle-harmonic-pid_afc"}
EXACT = [f for f in RUN_FIELDS if f not in ("t", "pose")]


def assert_same_run(got: RunData, ref: RunData, skip: dict[str, set[int]] | None = None) -> None:
    """Every channel equal to the offline run's, bit for bit (the pose through its quaternion to 1e-15),
    except the rows listed per field in `skip`; t is the stamp's time, the offline run's to rounding."""
    assert len(got) == len(ref)
    np.testing.assert_allclose(got.t, ref.t, rtol=0, atol=1e-15)
    for f in (*EXACT, "pose"):
        rows = [i for i in range(len(ref)) if i not in (skip or {}).get(f, set())]
        a, b = getattr(got, f)[rows], getattr(ref, f)[rows]
        if f == "pose":
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)
        else:
            np.testing.assert_array_equal(a, b, err_msg=f)


def test_a_recording_of_the_run_reads_back_as_the_offline_run(tmp_path, run_recording, offline_runs):
    ref = offline_runs["pid_afc"]
    path = run_recording(ref).write(tmp_path / "run.mcap", LOCKSTEP)
    got = load_run(path)
    assert got.name == "triangle-harmonic-pid_afc" and got.status == "completed"
    assert_same_run(got, ref)
    assert got.audit_summary() == "" and got.meta["mode"] == "lockstep"
    d = compare(got, ref)
    assert d["samples"] == N and d["max_abs_diff_q"] == 0.0 and d["max_abs_diff_tau_cmd"] == 0.0
    assert np.max(np.abs(ref.q[-1] - ref.q[0])) > 1e-4  # the robot moved: the comparison means something


def test_the_window_is_the_metadata_s_samples_and_analyse_and_paper_agree(tmp_path, run_recording, msgs,
                                                                       offline_runs, capsys):
    """A recording that goes on 40 samples past the path: with rrr3.n_samples the analysed window is the path
    (the extra samples are counted as outside it), without it every sample; `rrr3 analyse` reports exactly the
    metrics the runner's path (load_run, then the report) gives."""
    ref = offline_runs["pid"]
    longer = run_recording(ref)
    for k in range(N, N + 40):  # the plant's samples after the path, as a run that overran would hold
        s = longer.stamp(k)
        longer.add(k, "/joint_states", msgs.joint_state(s, position=ref.q[-1], velocity=ref.qd[-1],
                                                        effort=ref.effort[-1]))
        longer.add(k, "/platform_pose", msgs.pose(s, ref.pose[-1]))
        longer.add(k, "/joint_commands", msgs.joint_state(s, effort=ref.tau_cmd[-1]))
    path = longer.write(tmp_path / "long.mcap", {**LOCKSTEP, "rrr3.scenario": "triangle-harmonic-pid"})
    windowed = load_run(path)
    assert len(windowed) == N and windowed.audit["/joint_states"] == {"outside_window": 40}
    assert_same_run(windowed, ref)
    unbounded = load_run(run_recording(ref).write(tmp_path / "plain.mcap", {}), "x")
    assert len(unbounded) == N  # no metadata: every sample recorded
    path_all = longer.write(tmp_path / "nometa.mcap", {"rrr3.mode": "lockstep"})
    assert len(load_run(path_all)) == N + 40
    # The runner's path (cli `paper`: load_run, then the report) and `rrr3 analyse` of the same file.
    paper = run_metrics(load_run(path))
    assert cli_main(["analyse", str(path), "--out", str(tmp_path / "a")]) == 0
    analysed = json.loads((tmp_path / "a" / "metrics.json").read_text())["runs"][0]
    assert analysed == json.loads(json.dumps(paper.__dict__))
    assert "| triangle-harmonic-pid | completed |" in capsys.readouterr().out


def test_forged_resent_and_lost_messages_are_set_aside_and_counted(tmp_path, run_recording, msgs, offline_runs):
    ref = offline_runs["pid_afc"]
    rec = run_recording(ref)
    s = rec.stamp
    # Refused as the loop would refuse them: none may change a value.
    rec.add(10, "/joint_states", msgs.joint_state(s(10), ("a", "b", "c"), [9, 9, 9], [9, 9, 9], [9, 9, 9]))
    rec.add(11, "/joint_commands", msgs.joint_state(s(11), effort=[1.0, 2.0]))
    rec.add(12, "/joint_accelerations", msgs.trajectory(s(12), accelerations=[0.0, math.nan, 0.0]))
    rec.add(13, "/joint_setpoint", msgs.trajectory(s(13), points=0))
    rec.add(14, "/platform_pose", msgs.pose(s(14) + 500_000, [1.0, 1.0, 1.0]))  # half a period off the grid
    rec.add(20, "/joint_commands", msgs.joint_state(s(20), effort=[5.0, 5.0, 5.0]))  # after the real one
    # Before the real one (the plant refused it): the command kept is the one the plant applied.
    rec.add(29, "/joint_commands", msgs.joint_state(s(30), effort=[7.0, 7.0, 7.0]))
    rec.add(21, "/joint_states", msgs.joint_state(-s(21) - 10**9, position=[0, 0, 0], velocity=[0, 0, 0],
                                                  effort=[0, 0, 0]))  # before the first sample
    # A resend of sample 70, its joints listed in another order: the same sample, collapsed.
    perm = [2, 0, 1]
    names = [("joint1", "joint2", "joint3")[i] for i in perm]
    rec.add(70, "/joint_states", msgs.joint_state(s(70), names, ref.q[70][perm], ref.qd[70][perm],
                                                  ref.effort[70][perm]))
    rec.drop("/joint_commands", 50)  # a command that never came
    rec.drop("/joint_setpoint", 60)  # a late setpoint: the one of sample 59 stays in force
    got = load_run(rec.write(tmp_path / "forged.mcap", LOCKSTEP))
    assert np.all(np.isnan(got.tau_cmd[50])) and np.array_equal(got.q_des[60], ref.q_des[59])
    assert_same_run(got, ref, skip={"tau_cmd": {50}, "q_des": {60}, "qd_des": {60}})
    assert got.audit == {
        "/joint_states": {"wrong_names": 1, "before_start": 1, "resent": 1},
        "/joint_states_true": {}, "/disturbance": {}, "/afc_estimate": {}, "/desired_pose": {},
        "/joint_commands": {"wrong_size": 1, "conflicting": 2, "missing": 1},
        "/joint_accelerations": {"non_finite": 1},
        "/joint_setpoint": {"no_point": 1, "held": 1},
        "/platform_pose": {"off_grid": 1},
    }
    write_report([got], tmp_path / "report")
    md = (tmp_path / "report" / "metrics.md").read_text()
    assert "/joint_commands: wrong_size 1, conflicting 2, missing 1" in md and "wrong_names 1" in md
    # Two commands for sample 40, neither the torque the plant applied: no command is credited to it.
    rec.drop("/joint_commands", 40)
    rec.add(39, "/joint_commands", msgs.joint_state(s(40), effort=[6.0, 6.0, 6.0]))
    rec.add(40, "/joint_commands", msgs.joint_state(s(40), effort=[8.0, 8.0, 8.0]))
    got = load_run(rec.write(tmp_path / "forged2.mcap", LOCKSTEP))
    assert np.all(np.isnan(got.tau_cmd[40])) and got.audit["/joint_commands"]["conflicting_unresolved"] == 1


def test_a_realtime_recording_pairs_by_time_and_analyse_reports_it(tmp_path, run_recording, msgs, offline_runs):
    """Stamps on a wall-clock grid s_0 + k*T: t is relative to s_0; a setpoint stamped late is held from the
    sample before; a joint_states stamped 1000 s ahead is outside the path's window, not a sample."""
    ref = offline_runs["pid"]
    s0 = 1_765_000_000_123_456_000
    rec = run_recording(ref, s0=s0)
    rec.drop("/joint_setpoint", 100)
    rec.add(101, "/joint_states", msgs.joint_state(rec.stamp(101) + 1000 * 10**9, position=[0, 0, 0],
                                                   velocity=[0, 0, 0], effort=[0, 0, 0]))
    path = rec.write(tmp_path / "run.mcap", {**LOCKSTEP, "rrr3.mode": "realtime",
                                             "rrr3.scenario": "triangle-harmonic-pid"})
    got = load_run(path)
    assert got.meta["s0_ns"] == str(s0) and got.t[0] == 0.0
    assert_same_run(got, ref, skip={"q_des": {100}, "qd_des": {100}})
    assert got.audit["/joint_states"] == {"outside_window": 1} and got.audit["/joint_setpoint"] == {"held": 1}
    assert cli_main(["analyse", str(path), "--out", str(tmp_path / "a")]) == 0


def test_a_recording_without_a_plant_sample_is_an_na_row(tmp_path, run_recording, msgs, offline_runs, capsys):
    rec = run_recording(offline_runs["pid"].head(3))
    rec.messages = [m for m in rec.messages if m[1] != "/joint_states"]
    rec.add(0, "/joint_states", msgs.joint_state(0, ("x",), [1.0], [1.0], [1.0]))
    path = rec.write(tmp_path / "empty.mcap", {"rrr3.mode": "lockstep", "rrr3.joint_names": "joint1,joint2,joint3"})
    got = load_run(path)
    assert len(got) == 0 and got.status == "failed" and "no plant samples" in got.message
    assert got.audit["/joint_states"] == {"wrong_names": 1}
    assert cli_main(["analyse", str(path), "--out", str(tmp_path / "a")]) == 1
    captured = capsys.readouterr()
    assert "| empty | failed | n/a |" in captured.out and "no plant samples" in captured.err


def test_bad_metadata_and_missing_topics_are_named(tmp_path, run_recording, offline_runs):
    rec = run_recording(offline_runs["pid"].head(5))
    with pytest.raises(RecordingContentError, match=r"rrr3\.n_samples='-3' must be > 0"):
        load_run(rec.write(tmp_path / "a.mcap", {"rrr3.n_samples": "-3"}))
    with pytest.raises(RecordingContentError, match=r"rrr3\.joint_names=.j1,j1,j2. is not"):
        load_run(rec.write(tmp_path / "b.mcap", {"rrr3.joint_names": "j1,j1,j2"}))
    without = [m for m in rec.messages if m[1] != "/afc_estimate"]
    rec.messages, kept = without, rec.messages
    with pytest.raises(MissingTopicError, match="/afc_estimate"):
        load_run(rec.write(tmp_path / "c.mcap", {}, skip={"/afc_estimate"}))
    # The analysis-only true state is optional: a recording without it loads, those columns NaN and noted.
    rec.messages = [m for m in kept if m[1] != "/joint_states_true"]
    got = load_run(rec.write(tmp_path / "d.mcap", {}, skip={"/joint_states_true"}))
    assert len(got) == 5 and np.all(np.isnan(got.q_true)) and got.audit["/joint_states_true"] == {"absent": 1}


def test_afc_over_pid_compares_the_same_window(offline_runs):
    """Gravity table: PID stopped early (singular) against a whole PID+AFC run: the ratio is taken over the
    time both cover and says so; a pair with no common sample is n/a."""
    pid, afc = offline_runs["pid"], offline_runs["pid_afc"]
    short = pid.head(120)
    w = window_ratios([short, afc])["triangle-harmonic"]
    err = np.hypot(*(afc.pose[:120, :2] - afc.pose_des[:120, :2]).T)
    err_pid = np.hypot(*(short.pose[:, :2] - short.pose_des[:, :2]).T)
    assert w.ratio == pytest.approx(np.sqrt(np.mean(err**2)) / np.sqrt(np.mean(err_pid**2)), rel=1e-12)
    assert not w.whole and w.cell().endswith("(first 0.12 s)")
    assert window_ratios([pid, afc])["triangle-harmonic"].whole
    metrics = [run_metrics(short), run_metrics(afc)]
    assert "| n/a |" in markdown_table(metrics)  # from the metrics alone the windows differ: no ratio
    late = RunData(**{**afc.__dict__, "t": afc.t + 10.0})
    assert window_ratios([pid, late])["triangle-harmonic"].cell() == "n/a"


def test_loop_diagnostics_reads_any_numeric_keys_of_one_node(tmp_path, run_recording, msgs, offline_runs):
    rec = run_recording(offline_runs["pid"].head(4))
    rec.add(0, "/diagnostics", msgs.diagnostics(0, "controller_node: loop", {"ticks": "10", "mode": "lockstep"}))
    rec.add(1, "/diagnostics", msgs.diagnostics(1, "plant_node: loop", {"period_p99_s": "0.0011"}))
    rec.add(2, "/diagnostics", msgs.diagnostics(2, "controller_node: loop", {"ticks": "20", "latency_p99_s": "2e-4"}))
    path = rec.write(tmp_path / "d.mcap", {})
    ctrl = loop_diagnostics(path)
    assert set(ctrl) == {"t", "ticks", "latency_p99_s"}
    np.testing.assert_array_equal(ctrl["ticks"], [10.0, 20.0])
    assert math.isnan(ctrl["latency_p99_s"][0]) and ctrl["latency_p99_s"][1] == 2e-4
    assert ctrl["t"][0] == 0.0 and ctrl["t"][1] > 0
    plant = loop_diagnostics(path, "plant_node")
    assert set(plant) == {"t", "period_p99_s"}
    with pytest.raises(MissingTopicError, match="/diagnostics"):
        loop_diagnostics(run_recording(offline_runs["pid"].head(2)).write(tmp_path / "n.mcap", {}))
