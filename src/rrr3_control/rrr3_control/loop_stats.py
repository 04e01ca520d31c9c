"""Control-loop timing statistics: achieved period, compute time, latency, missed deadlines (no rclpy)."""

from __future__ import annotations

import numpy as np

MISS_FACTOR = 1.5  # a period longer than 1.5 nominal periods is a missed deadline


class LoopStats:
    """Accumulates per-tick timings; `window()` summarises since the last call, `total()` the whole run."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.last_tick: float | None = None
        self.periods: list[float] = []
        self.compute: list[float] = []
        self.latency: list[float] = []
        self.skipped = 0
        self._mark = 0

    def tick(self, t_wall: float) -> None:
        """A loop iteration at `t_wall` (realtime: each timer tick; lockstep: each command)."""
        if self.last_tick is not None:
            self.periods.append(t_wall - self.last_tick)
        self.last_tick = t_wall

    def skip(self) -> None:
        """A realtime tick with no new sensor sample: counted; no command (the plant holds the last one)."""
        self.skipped += 1

    def record(self, compute_s: float, latency_s: float) -> None:
        """A command was computed in `compute_s`, `latency_s` after its sensor sample."""
        self.compute.append(compute_s)
        self.latency.append(latency_s)

    @staticmethod
    def _summary(periods: list[float], compute: list[float], latency: list[float], period: float) -> dict:
        p = np.asarray(periods)
        c = np.asarray(compute)
        lat = np.asarray(latency)

        def pct(a: np.ndarray, q: float) -> float:
            return float(np.percentile(a, q)) if a.size else float("nan")

        return {
            "ticks": int(c.size),
            "period_mean_s": float(p.mean()) if p.size else float("nan"),
            "period_p50_s": pct(p, 50), "period_p99_s": pct(p, 99),
            "period_max_s": float(p.max()) if p.size else float("nan"),
            "missed_deadlines": int(np.sum(p > MISS_FACTOR * period)),
            "compute_mean_s": float(c.mean()) if c.size else float("nan"),
            "compute_max_s": float(c.max()) if c.size else float("nan"),
            "latency_p50_s": pct(lat, 50), "latency_p99_s": pct(lat, 99),
            "latency_max_s": float(lat.max()) if lat.size else float("nan"),
        }

    def window(self) -> dict:
        m = self._mark
        out = self._summary(self.periods[max(m - 1, 0):], self.compute[m:], self.latency[m:], self.period)
        self._mark = len(self.compute)
        return out

    def total(self) -> dict:
        return {**self._summary(self.periods, self.compute, self.latency, self.period), "skipped_ticks": self.skipped}
