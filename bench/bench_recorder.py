"""Recorder throughput: the highest sustained message rate it records with zero loss.

Usage (after ``. scripts/env.sh``): ``python bench/bench_recorder.py [--seconds 3]
[--rates 2000 4000 ...]``. For each rate a publisher process sends sensor_msgs/JointState
(three joints, as the plant does) on ``/bench`` with the project's data QoS for ``--seconds``,
waits until every message is acknowledged, and exits; then the recorder (a real
``recorder_node`` process, isolated graph) is stopped with SIGINT and its file counted.
Prints published, achieved rate, recorded, lost per rate, and the best zero-loss rate.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

from rrr3_bag.mcap_bag import open_recording
from rrr3_ros.launch import NodeProcess, find_executable, isolated_env
from rrr3_ros.node_main import READY_TEXT, RunnableNode, run_node

DONE = re.compile(r"published (\d+) in ([0-9.]+) s")


class BenchPublisher(RunnableNode):
    """Publishes ``rate_hz`` JointState messages per second, in 1 ms batches."""

    def __init__(self) -> None:
        from rclpy.duration import Duration
        from rrr3_ros.qos import data_qos
        from sensor_msgs.msg import JointState

        super().__init__("bench_publisher")
        self._rate = float(self.declare_parameter("rate_hz", 1000.0).value)
        self._seconds = float(self.declare_parameter("seconds", 3.0).value)
        self._pub = self.create_publisher(JointState, "/bench", data_qos())
        self._msg = JointState(name=["j1", "j2", "j3"], position=[0.0] * 3,
                               velocity=[0.0] * 3, effort=[0.0] * 3)
        self._duration = Duration
        self._sent = 0
        self._start: float | None = None
        self._timer = self.create_timer(0.001, self._tick)

    def _tick(self) -> None:
        if self._start is None:
            if not self._pub.get_subscription_count():
                return
            self._start = time.perf_counter()
        elapsed = time.perf_counter() - self._start
        due = int(min(elapsed, self._seconds) * self._rate)
        while self._sent < due:
            self._msg.position[0] = float(self._sent)
            self._msg.header.stamp = self.get_clock().now().to_msg()
            self._pub.publish(self._msg)
            self._sent += 1
        if elapsed >= self._seconds:
            self._timer.cancel()
            took = time.perf_counter() - self._start
            self._pub.wait_for_all_acked(self._duration(seconds=10))
            self.get_logger().info(f"published {self._sent} in {took:.3f} s")
            self.request_exit(0)


def run_rate(rate: float, seconds: float, workdir: Path) -> tuple[int, float, int]:
    env = isolated_env()
    out = workdir / f"bench_{int(rate)}.mcap"
    recorder = find_executable("rrr3_bag", "recorder_node", env)
    with NodeProcess(recorder, workdir / f"rec_{int(rate)}.log", env=env,
                     parameters={"output": str(out), "topics": ["/bench"],
                                 "discovery_period_s": 0.1}) as rec:
        rec.wait_for_log(READY_TEXT)
        with NodeProcess([sys.executable, os.path.abspath(__file__), "--node"],
                         workdir / f"pub_{int(rate)}.log", env=env,
                         parameters={"rate_hz": rate, "seconds": seconds}) as pub:
            pub.wait(timeout=seconds + 60.0)
            match = DONE.search(pub.log_text())
            if match is None:
                raise RuntimeError(f"publisher failed:\n{pub.log_tail()}")
        rec.stop()
    with open_recording(out) as bag:
        recorded = bag.count("/bench")
        print(bag.custom_data(), flush=True)
    return int(match.group(1)), float(match.group(2)), recorded


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--node", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--rates", type=float, nargs="+", default=[2000, 4000, 8000, 12000, 16000])
    args, ros_args = parser.parse_known_args()
    if args.node:
        sys.exit(run_node(BenchPublisher, [sys.argv[0], *ros_args]))
    best = 0.0
    with tempfile.TemporaryDirectory(prefix="rrr3_bench_rec_") as tmp:
        print(f"{'target/s':>9} {'published':>10} {'achieved/s':>11} {'recorded':>9} {'lost':>6}")
        for rate in args.rates:
            published, took, recorded = run_rate(rate, args.seconds, Path(tmp))
            achieved = published / took if took > 0 else 0.0
            lost = published - recorded
            print(f"{rate:9.0f} {published:10d} {achieved:11.0f} {recorded:9d} {lost:6d}",
                  flush=True)
            if lost == 0:
                best = max(best, achieved)
    print(f"highest sustained rate recorded with zero loss: {best:.0f} messages/s")


if __name__ == "__main__":
    main()
