"""The full-robot AFC bound on IN: 2% below it the closed loop of each paper path stays stable, 2% above it diverges."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from rrr3_bringup.batch import run_batch
from rrr3_bringup.matrix import scenario
from rrr3_bringup.offline import load_scenario
from rrr3_bringup.stability import afc_bound
from rrr3_bringup.study import classify


def _with_inertia(setup, value):
    return replace(setup, controller=replace(setup.controller, inertia_estimate=np.full(3, value)))


@pytest.mark.parametrize("path", ["triangle", "rectangle"])
def test_two_percent_either_side_of_the_path_bound(path):
    setup = load_scenario(scenario(path, "none", "pid_afc"))
    bound = afc_bound(setup).worst
    below, above = run_batch([_with_inertia(setup, 0.98 * bound), _with_inertia(setup, 1.02 * bound)])
    assert below.status == "completed" and len(below) == setup.n_samples
    assert classify(below, 50.0)[0] == "completed"
    assert np.max(np.abs(below.tau_cmd)) < 5.0  # the paper runs' commands stay near 2 N m
    outcome, t = classify(above, 50.0)
    assert outcome == "diverged" and 0.0 < t < setup.trajectory.duration
    assert np.max(np.abs(above.tau_cmd)) == pytest.approx(setup.controller.torque_limit)  # grown into saturation


def test_rectangle_bound_agrees_with_the_independent_check():
    """Onset of divergence measured independently between IN = 0.3145 and 0.316, lambda_min(M) = 0.1585 at the
    rectangle's lower-left corner (its first vertex, t = 0)."""
    b = afc_bound(load_scenario(scenario("rectangle", "none", "pid_afc")))
    assert b.t_worst == 0.0
    assert float(np.min(b.lambda_min)) == pytest.approx(0.1585, abs=2e-4)
    assert 0.3140 < b.worst < 0.3160
    assert b.worst == pytest.approx(2 * float(np.min(b.lambda_min)) - 5.0 * 1e-3 / 2, abs=1e-12)
