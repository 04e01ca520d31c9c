"""Loop timing statistics against hand-computed values."""

from __future__ import annotations

import pytest
from rrr3_control.loop_stats import LoopStats


def test_periods_misses_and_windows():
    s = LoopStats(0.001)
    for t in (0.0, 0.001, 0.002, 0.0040, 0.005):  # one 2 ms gap: a missed deadline (> 1.5 periods)
        s.tick(t)
        s.record(1e-4, 2e-4)
    s.skip()
    w = s.window()
    assert w["ticks"] == 5
    assert w["period_max_s"] == pytest.approx(0.002)
    assert w["period_p50_s"] == pytest.approx(0.001)
    assert w["missed_deadlines"] == 1
    assert w["compute_mean_s"] == pytest.approx(1e-4) and w["latency_p99_s"] == pytest.approx(2e-4)
    s.tick(0.006)
    s.record(3e-4, 1e-3)
    w2 = s.window()  # only what came since the last window (plus the period that joins them)
    assert w2["ticks"] == 1 and w2["compute_max_s"] == pytest.approx(3e-4)
    total = s.total()
    assert total["ticks"] == 6 and total["skipped_ticks"] == 1 and total["missed_deadlines"] == 1


def test_empty_window_is_nan_not_an_error():
    w = LoopStats(0.001).window()
    assert w["ticks"] == 0 and w["missed_deadlines"] == 0
    assert w["period_p50_s"] != w["period_p50_s"]  # NaN
