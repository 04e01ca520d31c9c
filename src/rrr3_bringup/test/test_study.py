"""Studies: the file checked before anything runs, the table, resume, failed runs, Dask clusters (one reached
through --scheduler, one that loses a worker mid-study), the progress bar."""

from __future__ import annotations

import io
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from rrr3_bringup.cli import main
from rrr3_bringup.study import (
    Progress,
    StudyError,
    load_study,
    parse_study,
    run_chunk,
    run_study,
)

IN = "controller_node.inertia_estimate"
BASE = {"scenarios": ["rectangle-none-pid_afc"], "duration": 0.3, "chunk": 2,
        "axes": {IN: [0.05, 0.1, 0.2]}}


def _write(tmp_path: Path, data: dict, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(("change", "message"), [
    ({"axis": [1]}, "study key 'axis': unknown"),
    ({"scenarios": ["triangle-wind-pid"]}, "study key 'scenarios\\[0\\]': unknown disturbance 'wind'"),
    ({"axes": {"controller_node.kp": [30.0, -1.0]}}, "study key 'axes.controller_node.kp': parameter "
                                                     "'controller_node.kp\\[0\\]' = -1.0 is below its minimum"),
    ({"axes": {"controller_node.kq": [1.0]}}, "study key 'axes.controller_node.kq': 'kq' is not a parameter"),
    ({"axes": {"robot.kp": [1.0]}}, "study key 'axes.robot.kp': must be <node>.<parameter>"),
    ({"axes": {IN: {"linspace": [0.1, 0.2]}}}, "study key 'axes.controller_node.inertia_estimate.linspace'"),
    ({"set": {"plant_node.physics_dt": "fast"}}, "study key 'set.plant_node.physics_dt'"),
    ({"repeats": 0}, "study key 'repeats': must be an integer >= 1"),
    ({"inertia": ["guess"]}, "study key 'inertia'"),
    ({"sample": {"method": "sobol", "n": 4}}, "study key 'sample.method'"),
    ({"sample": {"n": 4}}, "study key 'axes.controller_node.inertia_estimate': with 'sample' must be"),
    ({"plots": [{"kind": "curve", "x": IN, "y": "pos_rmss_mm"}]}, "study key 'plots\\[0\\].y'"),
    ({"axes": {"plant_node.sensors.seed": [1, 2]}}, "is set by 'repeats'"),
    ({"axes": {}}, "study key 'axes': is empty"),
    ({"set": {"plant_node.sensors.seed": 5}}, "study key 'set.plant_node.sensors.seed': is set by 'repeats'"),
    ({"axes": {"plant_node.timing_mode": ["lockstep", "realtime"]}}, "ROS loop only"),
    ({"set": {"plant_node.command_timeout": 1.0}}, "study key 'set.plant_node.command_timeout': is a parameter"),
    ({"axes": {IN: [0.1, 0.1]}}, "lists a value twice"),
    ({"axes": {IN: {"linspace": [0.01, 0.34, 1]}}}, "linspace\\[2\\]': must be an integer >= 2"),
    ({"sample": {"n": 4}, "axes": {IN: {"low": 0.1, "high": 0.2, "log": "false"}}}, "log': must be true or false"),
    ({"name": ".."}, "study key 'name': must be a folder name"),
    ({"scenarios": ["triangle-none-pid", "triangle-none-pid"]}, "is listed twice"),
    ({"axes": None}, "study key 'axes': must map"),
])
def test_bad_study_is_refused_in_one_line_naming_the_key(change, message):
    with pytest.raises(StudyError, match=message) as info:
        parse_study({**BASE, **change})
    assert "\n" not in str(info.value)


def test_bad_file_through_the_cli_is_one_line_and_status_2(tmp_path, capsys):
    assert main(["study", str(_write(tmp_path, {**BASE, "repeats": "three"})), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "rrr3 study: error: study key 'repeats': must be an integer >= 1, got 'three'"
    assert not (tmp_path / "o").exists()  # refused before anything ran


def test_study_files_read_numbers_as_parameter_files_do_and_bad_files_get_one_line(tmp_path):
    """`1e9` is a number in a study file, as in a parameter file (so it gets the range message); a binary or
    broken file gets one line naming the file."""
    text = ("scenarios: [rectangle-none-pid_afc]\nduration: 0.3\n"
            "axes: {controller_node.kp: [[30, 30, 1e9]]}\n")
    (tmp_path / "big.yaml").write_text(text)
    with pytest.raises(StudyError, match=r"'controller_node.kp\[2\]' = 1000000000.0 is above its maximum"):
        load_study(tmp_path / "big.yaml")
    (tmp_path / "bin.yaml").write_bytes(bytes(range(256)))
    (tmp_path / "broken.yaml").write_text("axes: [1, 2\nscenarios: {")
    (tmp_path / "twice.yaml").write_text(text + "duration: 0.5\n")  # YAML would keep the last silently
    for name, message in (("bin.yaml", "is not text"), ("broken.yaml", "is not valid YAML"),
                          ("twice.yaml", "is not valid YAML: .*key 'duration' appears twice")):
        with pytest.raises(StudyError, match=f"study file '.*{name}' {message}") as info:
            load_study(tmp_path / name)
        assert "\n" not in str(info.value)


def test_grid_samples_and_repeats_enumerate_the_runs():
    grid = parse_study({**BASE, "axes": {IN: {"linspace": [0.05, 0.2, 4]}, "trajectory_node.speed": [0.05, 0.1]},
                        "repeats": 3})
    runs = grid.runs()
    assert len(runs) == 4 * 2 * 3 and [r.index for r in runs] == list(range(24))
    assert runs[0].overrides({})["controller_node"] == {"inertia_estimate": [0.05, 0.05, 0.05]}
    assert {r.repeat for r in runs} == {0, 1, 2}
    lhs = parse_study({**BASE, "axes": {IN: {"low": 0.01, "high": 0.3}, "plant_node.disturbance.harmonic_omega":
                                        {"low": 1.0, "high": 100.0, "log": True}},
                       "sample": {"method": "lhs", "n": 10, "seed": 3}})
    x = np.array([[p[0][0], p[1]] for p in lhs.points])
    # Latin hypercube: exactly one point in each tenth of every axis (log-spaced for omega).
    assert sorted(np.floor((x[:, 0] - 0.01) / 0.029).astype(int)) == list(range(10))
    assert sorted(np.floor(np.log(x[:, 1]) / np.log(100.0) * 10).astype(int)) == list(range(10))
    again = parse_study({**BASE, "axes": lhs_axes(), "sample": {"method": "lhs", "n": 10, "seed": 3}})
    assert again.points == lhs.points


def lhs_axes():
    return {IN: {"low": 0.01, "high": 0.3}, "plant_node.disturbance.harmonic_omega":
            {"low": 1.0, "high": 100.0, "log": True}}


def test_a_run_that_cannot_start_is_a_failed_row_not_an_error():
    study = parse_study({**BASE, "axes": {"plant_node.physics_dt": [0.001, 0.0003]}})  # 0.3 ms does not divide 1 ms
    rows = run_chunk(study, study.runs())
    assert [r["outcome"] for r in rows] == ["completed", "failed"]
    assert "must divide" in rows[1]["message"] and np.isnan(rows[1]["pos_rms_mm"])


def test_progress_bar_has_no_carriage_return_off_a_terminal():
    buf = io.StringIO()
    bar = Progress(4, stream=buf)
    bar.update(2)
    bar.update(2)
    text = buf.getvalue()
    assert "\r" not in text and text.count("\n") == 2 and "4/4 runs" in text


@pytest.fixture(scope="module")
def cluster():
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc:
        with Client(lc) as client:
            yield lc, client


def test_study_on_a_cluster_reached_through_scheduler_and_resumed(cluster, tmp_path, capsys):
    lc, _ = cluster
    path = _write(tmp_path, {**BASE, "axes": {IN: [0.05, 0.1, 0.2, 0.4]}, "name": "remote"})
    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out), "--scheduler", lc.scheduler_address, "--no-plots"]) == 0
    df = pd.read_csv(out / "results.csv")
    assert list(df["run"]) == [0, 1, 2, 3] and list(df[IN]) == [0.05, 0.1, 0.2, 0.4]
    assert set(df["outcome"]) == {"completed", "diverged"}  # 0.4 lies beyond the rectangle's bound 0.3145
    assert df.loc[df[IN] == 0.4, "outcome_time_s"].item() < 0.3
    assert (df["samples"] == 301).all() and (df.loc[df["outcome"] == "completed", "pos_rms_mm"] < 3.0).all()
    first = (out / "chunks" / "chunk-00000.csv").stat().st_mtime_ns
    (out / "chunks" / "chunk-00001.csv").unlink()  # as if killed before its last chunk was written
    before = (out / "results.csv").read_text()
    run_study(load_study(path), out, scheduler=lc.scheduler_address, progress=False)
    assert (out / "chunks" / "chunk-00000.csv").stat().st_mtime_ns == first  # not redone
    assert (out / "results.csv").read_text() == before
    other = _write(tmp_path, {**BASE, "name": "remote"}, "other.yaml")
    with pytest.raises(StudyError, match="holds the results of a different study"):
        run_study(load_study(other), out, scheduler=lc.scheduler_address)


def test_a_worker_killed_mid_study_loses_nothing(cluster, tmp_path):
    lc, client = cluster
    data = {"scenarios": ["triangle-harmonic-pid_afc"], "duration": 2.0, "chunk": 4, "name": "kill",
            "axes": {IN: {"linspace": [0.02, 0.3, 24]}}}
    study = parse_study(data)
    quiet = tmp_path / "quiet"
    run_study(study, quiet, scheduler=lc.scheduler_address, progress=False)
    out = tmp_path / "killed"
    thread = threading.Thread(target=run_study, args=(study, out), kwargs={"scheduler": lc.scheduler_address,
                                                                          "progress": False})
    thread.start()
    killed = False
    deadline = time.monotonic() + 30.0
    while not killed and time.monotonic() < deadline:
        busy = [w for w, keys in client.processing().items() if keys]
        if busy:
            pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
            os.kill(pid, signal.SIGKILL)
            killed = True
        time.sleep(0.01)
    thread.join(60.0)
    assert killed and not thread.is_alive()
    assert (out / "results.csv").read_text() == (quiet / "results.csv").read_text()
    assert len(pd.read_csv(out / "results.csv")) == 24
