"""The `rrr3` command line (offline parts): a report from named scenarios, clear errors otherwise."""

from __future__ import annotations

import json

from rrr3_bringup.cli import main


def test_offline_writes_the_report_for_named_scenarios(tmp_path, capsys):
    out = tmp_path / "res"
    assert main(["offline", "triangle-constant-pid", "triangle-constant-pid_afc", "--jobs", "2",
                 "--out", str(out)]) == 0
    table = capsys.readouterr().out
    assert "| triangle-constant-pid_afc | completed |" in table
    data = json.loads((out / "metrics.json").read_text())
    assert data["afc_over_pid_pos_rms"]["triangle-constant"] < 0.05
    assert (out / "path_triangle-constant.png").is_file()


def test_bad_scenario_name_is_a_one_line_error(tmp_path, capsys):
    assert main(["offline", "triangle-wind-pid", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown disturbance 'wind'" in err and len(err.strip().splitlines()) == 1


def test_a_lockstep_run_that_differs_from_offline_is_not_completed(tmp_path):
    """The runner's last check: lockstep equals offline, or the run is degraded (here and in summary.json)."""
    from rrr3_bringup.cli import check_lockstep
    from rrr3_bringup.experiment import RunResult

    same = {"max_abs_diff_q": 0.0, "max_abs_diff_tau_cmd": 0.0}
    ok = RunResult("a", str(tmp_path), "completed", n_samples=10)
    check_lockstep(ok, same, 10)
    assert ok.status == "completed" and not (tmp_path / "summary.json").exists()
    for d, n in (({"max_abs_diff_q": 1e-9, "max_abs_diff_tau_cmd": 0.0}, 10), (same, 9)):
        res = RunResult("a", str(tmp_path), "completed", n_samples=10)
        check_lockstep(res, d, n)
        assert res.status == "degraded" and "differs from the offline run" in res.message
        assert json.loads((tmp_path / "summary.json").read_text())["status"] == "degraded"
