"""The offline closed-loop runner: the paper's qualitative result, reproducibility, early stops, bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rrr3_bringup.matrix import config_dir, paper_matrix, parse_scenario_name, scenario
from rrr3_bringup.metrics import afc_ratios, run_metrics
from rrr3_bringup.offline import Scenario, load_scenario, run_offline
from rrr3_ros.param_spec import ParamError

N = 3000  # 3 s of the 7.5-8 s paths: two edges of the triangle, most of two of the rectangle


@pytest.fixture(scope="module")
def disturbed_runs():
    runs = {}
    for path in ("triangle", "rectangle"):
        for dist in ("constant", "harmonic"):
            for ctrl in ("pid", "pid_afc"):
                sc = scenario(path, dist, ctrl)
                runs[sc.name] = run_offline(load_scenario(sc), n_samples=N)
    return runs


def test_afc_beats_pid_under_disturbances(disturbed_runs):
    """Paper Figs. 5-8: PID+AFC's RMS centre error is far below PID's (measured ratio 0.01-0.06)."""
    metrics = [run_metrics(r) for r in disturbed_runs.values()]
    ratios = afc_ratios(metrics)
    assert set(ratios) == {f"{p}-{d}" for p in ("triangle", "rectangle") for d in ("constant", "harmonic")}
    for base, ratio in ratios.items():
        assert ratio < 0.2, f"{base}: AFC/PID position RMS {ratio:.3f} is not well below 1"
    by = {m.name: m for m in metrics}
    for path in ("triangle", "rectangle"):
        # A torque on every joint mostly turns the platform: PID's orientation error is large, AFC's small.
        assert by[f"{path}-constant-pid"].orient_rms_mrad > 100.0
        assert by[f"{path}-constant-pid_afc"].orient_rms_mrad < 2.0
        assert by[f"{path}-constant-pid_afc"].pos_rms_mm < 1.0


def test_without_disturbance_afc_also_tracks_better():
    """No disturbance: AFC still helps (it rejects the unmodelled inertia coupling), by less than under load."""
    pid = run_metrics(run_offline(load_scenario(scenario("triangle", "none", "pid")), n_samples=N))
    afc = run_metrics(run_offline(load_scenario(scenario("triangle", "none", "pid_afc")), n_samples=N))
    assert afc.pos_rms_mm < pid.pos_rms_mm
    assert pid.pos_rms_mm < 5.0  # PID alone is satisfactory without disturbances, as the paper says


def test_same_scenario_gives_identical_logs():
    setup = load_scenario(scenario("rectangle", "harmonic", "pid_afc"))
    a, b = run_offline(setup, n_samples=500), run_offline(setup, n_samples=500)
    for key, value in a.arrays().items():
        np.testing.assert_array_equal(value, getattr(b, key), err_msg=key)


def test_disturbance_is_true_and_estimate_follows_it(disturbed_runs):
    run = disturbed_runs["triangle-constant-pid_afc"]
    np.testing.assert_array_equal(run.disturbance, np.full_like(run.disturbance, 5.0))
    # After the start transient the AFC estimate -Q* sits near the 5 N m disturbance on every joint.
    tail = -run.q_star[1000:2000]
    assert np.all(np.abs(np.median(tail, axis=0) - 5.0) < 0.5)


def test_singular_run_is_stopped_and_reported():
    """With gravity, PID alone lets the platform fall into a singularity: the run stops there, named."""
    run = run_offline(load_scenario(scenario("triangle", "none", "pid", gravity=True)))
    assert run.status == "singular"
    assert "singularity reached at t =" in run.message
    assert 0.0 < run.t[-1] < 7.5
    assert np.all(np.isfinite(run.q))


def test_matrix_has_the_papers_twelve_scenarios():
    names = [s.name for s in paper_matrix()]
    assert len(names) == 12 and len(set(names)) == 12
    assert all(f.is_file() for s in paper_matrix(True) for f in s.param_files)
    assert parse_scenario_name("rectangle-harmonic-pid-gravity").name == "rectangle-harmonic-pid-gravity"
    with pytest.raises(ValueError, match="unknown disturbance 'wind'"):
        scenario("triangle", "wind", "pid")


def _bad(tmp_path: Path, text: str) -> Scenario:
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    base = scenario("triangle", "constant", "pid")
    return Scenario("bad", (*base.param_files, bad))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("plant_node:\n  ros__parameters:\n    disturbanc.constant: [1.0, 1.0, 1.0]\n",
         "unknown parameter 'plant_node.disturbanc.constant'"),
        ("controller_node:\n  ros__parameters:\n    kp: [30.0, -1.0, 30.0]\n",
         r"'controller_node.kp\[1\]' = -1.0 is below its minimum"),
        ("controller_node:\n  ros__parameters:\n    mode: pd\n", "'controller_node.mode' must be one of"),
        # a later file changing the type: rcl would silently keep the earlier 0.001, so it is refused
        ("plant_node:\n  ros__parameters:\n    physics_dt: fast\n",
         "'plant_node.physics_dt': parameter file .*bad.yaml' sets 'fast', but rcl would silently keep 0.001"),
        ("plant_node:\n  ros__parameters:\n    initial_pose: [0.5, 0.3]\n",
         "'plant_node.initial_pose' must have 3 elements"),
        ("trajectory_node:\n  ros__parameters:\n    speed: 7.0\n", "'trajectory_node.speed' = 7.0 is above its max"),
        ("plant_node:\n  ros__parameters:\n    physics_dt: 0.0003\n", "must divide 'control_period'"),
        ("plant_node:\n  ros__parameters:\n    singularity_margin: 0.0\n",
         "'plant_node.singularity_margin' = 0.0 is below its minimum 0.005"),
        ("plant_node:\n  parameters: {}\n", "exactly one key 'ros__parameters'"),
        ("plant_node: [\n", "not valid YAML"),
        ("trajectory_node:\n  ros__parameters:\n    publish_period: 0.002\n",
         "parameter files give the loop different periods: 'plant_node.control_period' = 0.001, "
         "'controller_node.control_period' = 0.001, 'trajectory_node.publish_period' = 0.002"),
    ],
)
def test_bad_scenario_file_is_refused_naming_the_key(tmp_path, text, message):
    with pytest.raises(ValueError, match=message):
        load_scenario(_bad(tmp_path, text))


def test_missing_parameter_file_is_named(tmp_path):
    with pytest.raises(ParamError, match="does not exist"):
        load_scenario(Scenario("x", (tmp_path / "nope.yaml",)))


def test_config_dir_holds_the_scenario_files():
    assert (config_dir() / "common.yaml").is_file()
