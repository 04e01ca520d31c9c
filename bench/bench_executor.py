"""Compare run_node's executors: lockstep ping-pong rate and exit time after one signal.

Usage: ``python bench/bench_executor.py [--seconds 3] [--trials 5]``
(after ``. scripts/env.sh``). Two processes on an isolated graph: ``ping`` publishes a counter,
``pong`` echoes it, ``ping`` sends the next one on each echo (a sensor/command round trip).
Then each kind's ``ping`` is stopped mid-run with SIGINT and SIGTERM ``--trials`` times; the wall
time from signal to exit (and the exit status, -999 = still running after 5 s) is printed.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rrr3_ros.launch import NodeProcess, isolated_env
from rrr3_ros.node_main import EXECUTORS, READY_TEXT, RunnableNode, run_node

RATE_LINE = re.compile(r"round trips/s: ([0-9.]+)")


class Pong(RunnableNode):
    def __init__(self) -> None:
        from std_msgs.msg import UInt64

        super().__init__("pong")
        self._pub = self.create_publisher(UInt64, "pong", 10)
        self.create_subscription(UInt64, "ping", self._pub.publish, 10)


class Ping(RunnableNode):
    def __init__(self) -> None:
        from std_msgs.msg import UInt64

        super().__init__("ping")
        self._msg_type = UInt64
        self._seconds = float(self.declare_parameter("seconds", 3.0).value)
        self._pub = self.create_publisher(UInt64, "ping", 10)
        self.create_subscription(UInt64, "pong", self._on_pong, 10)
        self._start = 0.0
        self._count = 0
        self._timer = self.create_timer(0.05, self._kick)

    def _kick(self) -> None:
        # Start once both directions are matched, otherwise the first ping is lost.
        if self._pub.get_subscription_count() and self.count_publishers("pong"):
            self._timer.cancel()
            self._start = time.perf_counter()
            self._pub.publish(self._msg_type(data=0))

    def _on_pong(self, msg: object) -> None:
        self._count += 1
        elapsed = time.perf_counter() - self._start
        if elapsed >= self._seconds:
            self.get_logger().info(f"round trips/s: {self._count / elapsed:.1f}")
            self.request_exit(0)
            return
        self._pub.publish(self._msg_type(data=self._count))


def _node_argv(role: str) -> list[str]:
    return [sys.executable, os.path.abspath(__file__), "--node", role]


def measure_rate(kind: str, seconds: float, workdir: Path) -> float:
    env = isolated_env() | {"RRR3_EXECUTOR": kind}
    with (
        NodeProcess(_node_argv("pong"), workdir / f"pong_{kind}.log", env=env) as pong,
        NodeProcess(
            _node_argv("ping"), workdir / f"ping_{kind}.log", env=env,
            parameters={"seconds": seconds},
        ) as ping,
    ):
        pong.wait_for_log(READY_TEXT)
        ping.wait(timeout=seconds + 20.0)
        match = RATE_LINE.search(ping.log_text())
        if match is None:
            raise RuntimeError(f"ping printed no rate:\n{ping.log_tail()}")
        return float(match.group(1))


def measure_exit(kind: str, sig: int, trials: int, workdir: Path) -> list[tuple[float, int]]:
    """Signal-to-exit time of ``ping`` while it is busy round-tripping with ``pong``."""
    results = []
    for i in range(trials):
        env = isolated_env() | {"RRR3_EXECUTOR": kind}
        with (
            NodeProcess(_node_argv("pong"), workdir / f"xpong_{kind}_{i}.log", env=env),
            NodeProcess(
                _node_argv("ping"), workdir / f"xping_{kind}_{i}.log", env=env,
                parameters={"seconds": 60.0},
            ) as ping,
        ):
            ping.wait_for_log(READY_TEXT)
            time.sleep(1.0)
            t0 = time.perf_counter()
            ping.send_signal(sig)
            try:
                status = ping.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                status = -999  # still running after 5 s: leaving `with` escalates to SIGKILL
            results.append((time.perf_counter() - t0, status))
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--node", choices=("ping", "pong"))
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--trials", type=int, default=5)
    args, ros_args = parser.parse_known_args()
    if args.node:
        node_cls = Ping if args.node == "ping" else Pong
        sys.exit(run_node(node_cls, [sys.argv[0], *ros_args]))
    with tempfile.TemporaryDirectory(prefix="rrr3_bench_exec_") as tmp:
        workdir = Path(tmp)
        for kind in EXECUTORS:
            rate = measure_rate(kind, args.seconds, workdir)
            print(f"{kind:>6}: {rate:8.1f} round trips/s")
            for sig in (signal.SIGINT, signal.SIGTERM):
                res = measure_exit(kind, sig, args.trials, workdir)
                times = ", ".join(f"{t:.3f}" for t, _ in res)
                statuses = sorted({s for _, s in res})
                print(f"{kind:>6}: {signal.Signals(sig).name} exit times [s] {times}; "
                      f"statuses {statuses}")


if __name__ == "__main__":
    main()
