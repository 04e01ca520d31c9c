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
