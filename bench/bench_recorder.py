"""Recorder throughput (own process, and in-process under the EventsExecutor) and what a stopped or slow
recorder does to its publishers.

Usage (after ``. scripts/env.sh``)::

    python bench/bench_recorder.py [--seconds 3] [--rates 10000 20000 30000 40000]
                                   [--parts process inprocess stall] [--stall-trials 2]

Every part runs on its own isolated ROS graph (fresh ROS_DOMAIN_ID, localhost discovery) with the
project's data QoS on the publishers (reliable, volatile, keep-last 100) and the loop's message mix:
per tick three JointState (3 joints), two one-point JointTrajectory, two PoseStamped and two more
JointState, i.e. nine messages, plus a MarkerArray of the mechanism at 30 Hz.

process    a publisher process sends ``rate`` messages/s for ``--seconds``, waits until all are
           acknowledged and exits; then the ``recorder_node`` process is stopped with SIGINT and
           its file counted. Loss = published - recorded; 'missed' is the recorder's own count
           (gaps in the sequence numbers and what came before the first one, stored in the file).
inprocess  the same publisher node and a RecorderNode in one process under rclpy's EventsExecutor,
           as the composed loop runs them; the publisher shares the thread with the recorder.
stall      five JointState topics at 3 kHz (the loop's QoS) while the recorder process is stopped
           with SIGSTOP for 2 s (then SIGCONT), is slow (drains 100 messages per topic every 0.2 s
           into a 100-sample history), or runs normally; also a plain reliable keep-all reader and
           a best-effort reader in its place. Prints the publisher's worst and p99.9 publish()
           time inside and outside the stop window, its achieved tick rate and the longest gap
           between ticks, and published / recorded / missed.

Prints one table per part and the highest rate recorded with zero loss.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import signal
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from rclpy.duration import Duration
from rrr3_bag.mcap_bag import open_recording
from rrr3_bag.session import read_loss
from rrr3_ros.launch import NodeProcess, find_executable, isolated_env
from rrr3_ros.node_main import READY_TEXT, RunnableNode, run_node

LOOP_TOPICS = {  # topic -> message kind, nine per tick as the loop publishes them
    "/joint_states": "js", "/joint_states_true": "js", "/joint_commands": "js", "/disturbance": "js",
    "/afc_estimate": "js", "/joint_setpoint": "jt", "/joint_accelerations": "jt",
    "/platform_pose": "pose", "/desired_pose": "pose",
}
MARKERS = "/mechanism_markers"
STALL_TOPICS = [f"/stall{i}" for i in range(5)]
STALL_HZ = 3000.0
STALL_STOP_S = 2.0


def loop_messages() -> dict[str, object]:
    """One message per loop topic (small, as the loop's) and the mechanism's MarkerArray."""
    from geometry_msgs.msg import Point, PoseStamped
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from visualization_msgs.msg import Marker, MarkerArray

    names = ["joint1", "joint2", "joint3"]
    kinds = {
        "js": JointState(name=names, position=[0.1] * 3, velocity=[0.2] * 3, effort=[0.3] * 3),
        "jt": JointTrajectory(joint_names=names, points=[JointTrajectoryPoint(
            positions=[0.1] * 3, velocities=[0.2] * 3, accelerations=[0.3] * 3)]),
        "pose": PoseStamped(),
    }
    out: dict[str, object] = {t: kinds[k] for t, k in LOOP_TOPICS.items()}
    links = Marker(type=Marker.LINE_LIST, points=[Point(x=0.1 * i, y=0.2) for i in range(18)])
    out[MARKERS] = MarkerArray(markers=[links, Marker(type=Marker.SPHERE_LIST, points=links.points[:9])])
    return out


class LoopPublisher(RunnableNode):
    """Publishes ``rate_hz`` messages/s of the loop's mix in 1 ms batches for ``seconds``, then exits 0."""

    def __init__(self, **kwargs: object) -> None:
        from rclpy.serialization import serialize_message
        from rrr3_ros.qos import data_qos

        super().__init__("bench_publisher", **kwargs)
        self._rate = float(self.declare_parameter("rate_hz", 9000.0).value)
        self._seconds = float(self.declare_parameter("seconds", 3.0).value)
        msgs = loop_messages()
        self._pubs = {t: self.create_publisher(type(m), t, data_qos()) for t, m in msgs.items()}
        # Sent pre-serialized: the bench measures the recorder, not rclpy's Python-to-C message conversion.
        self._msgs = {t: serialize_message(m) for t, m in msgs.items()}
        self._ticks = list(LOOP_TOPICS)
        self.sent = 0
        self._markers = 0
        self._start: float | None = None
        self.took = 0.0
        self.done = False
        self._timer = self.create_timer(0.001, self._tick)

    def _tick(self) -> None:
        if self._start is None:
            if not all(p.get_subscription_count() for p in self._pubs.values()):
                return
            self._start = time.perf_counter()
        elapsed = min(time.perf_counter() - self._start, self._seconds)
        due = int(elapsed * self._rate)
        while self.sent < due:
            topic = self._ticks[self.sent % len(self._ticks)]
            self._pubs[topic].publish(self._msgs[topic])
            self.sent += 1
        while self._markers < int(elapsed * 30.0):
            self._pubs[MARKERS].publish(self._msgs[MARKERS])
            self._markers += 1
        if elapsed >= self._seconds:
            self._timer.cancel()
            self.sent += self._markers
            self.took = time.perf_counter() - self._start
            for p in self._pubs.values():
                p.wait_for_all_acked(Duration(seconds=10.0))
            self.get_logger().info(f"published {self.sent} in {self.took:.3f} s")
            self.done = True
            self.request_exit(0)


@dataclass
class Result:
    rate: float
    published: int
    seconds: float
    recorded: int
    missed: int

    def row(self) -> str:
        achieved = self.published / self.seconds if self.seconds > 0 else 0.0
        return (f"{self.rate:9.0f} {self.published:10d} {achieved:11.0f} {self.recorded:9d} "
                f"{self.published - self.recorded:6d} {self.missed:7d}")


HEAD = f"{'target/s':>9} {'published':>10} {'achieved/s':>11} {'recorded':>9} {'lost':>6} {'missed':>7}"


def counted(path: Path) -> tuple[int, int]:
    """Messages recorded and the recorder's own count of missed ones."""
    with open_recording(path) as bag:
        missed = sum(v["missed"] + v["before_first"] for v in read_loss(bag.custom_data()).values())
        return bag.message_count, missed


def recorder(workdir: Path, tag: str, env: dict[str, str], out: Path, topics: list[str],
             **params: object) -> NodeProcess:
    return NodeProcess(find_executable("rrr3_bag", "recorder_node", env), workdir / f"rec_{tag}.log", env=env,
                       parameters={"output": str(out), "topics": topics, "discovery_period_s": 0.1, **params})


def run_process(rate: float, seconds: float, workdir: Path) -> Result:
    env = isolated_env()
    out = workdir / f"process_{int(rate)}.mcap"
    with recorder(workdir, f"p{int(rate)}", env, out, [*LOOP_TOPICS, MARKERS]) as rec:
        rec.wait_for_log(READY_TEXT)
        with NodeProcess([sys.executable, os.path.abspath(__file__), "--node", "loop"],
                         workdir / f"pub_{int(rate)}.log", env=env,
                         parameters={"rate_hz": float(rate), "seconds": float(seconds)}) as pub:
            pub.wait(timeout=seconds + 60.0)
            line = next((ln for ln in pub.log_text().splitlines() if "published " in ln), "")
            if not line:
                raise RuntimeError(f"publisher failed:\n{pub.log_tail()}")
        rec.stop()
    words = line.split("published ", 1)[1].split()
    return Result(rate, int(words[0]), float(words[2]), *counted(out))


def run_inprocess(rate: float, seconds: float, workdir: Path) -> Result:
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter
    from rrr3_bag.recorder_node import RecorderNode

    out = workdir / f"inprocess_{int(rate)}.mcap"
    context = Context()
    rclpy.init(context=context, domain_id=int(isolated_env()["ROS_DOMAIN_ID"]))
    try:
        rec = RecorderNode(context=context, parameter_overrides=[
            Parameter("output", value=str(out)), Parameter("topics", value=[*LOOP_TOPICS, MARKERS]),
            Parameter("discovery_period_s", value=0.05)])
        pub = LoopPublisher(context=context, parameter_overrides=[
            Parameter("rate_hz", value=float(rate)), Parameter("seconds", value=float(seconds))])
        executor = EventsExecutor(context=context)
        executor.add_node(rec)
        executor.add_node(pub)
        deadline = time.perf_counter() + seconds + 60.0
        while not pub.done and time.perf_counter() < deadline:
            executor.spin_once(timeout_sec=0.05)
        rec.on_shutdown()
        executor.shutdown(timeout_sec=1.0)
    finally:
        rclpy.try_shutdown(context=context)
    return Result(rate, pub.sent, pub.took, *counted(out))


# --- stall: the publishers' side of a stopped or slow recorder -------------------------------------


class StallPublisher(RunnableNode):
    """Five JointState topics at 3 kHz on absolute deadlines; writes (time_ns, publish() s) of every call."""

    def __init__(self) -> None:
        from rrr3_ros.qos import data_qos
        from sensor_msgs.msg import JointState

        super().__init__("stall_publisher")
        self._seconds = float(self.declare_parameter("seconds", 6.0).value)
        self._out = Path(str(self.declare_parameter("calls_file", "calls.json").value))
        self._pubs = [self.create_publisher(JointState, t, data_qos()) for t in STALL_TOPICS]
        self._msg = JointState(name=["j1", "j2", "j3"], position=[0.0] * 3)
        self.create_timer(0.05, self._start)

    def _start(self) -> None:
        if self.requested_exit_code is not None or not all(p.get_subscription_count() for p in self._pubs):
            return
        self.get_logger().info("publishing")
        calls: list[tuple[int, float]] = []
        ticks: list[int] = []
        period, n = 1.0 / STALL_HZ, int(self._seconds * STALL_HZ)
        t0 = time.perf_counter()
        for k in range(n):  # the loop's pace: one tick of five messages every 1/3000 s, absolute deadlines
            delay = t0 + k * period - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            ticks.append(time.time_ns())
            self._msg.position[0] = float(k)
            for p in self._pubs:
                a = time.perf_counter()
                p.publish(self._msg)
                calls.append((time.time_ns(), time.perf_counter() - a))
        self._out.write_text(json.dumps({"calls": calls, "ticks": ticks, "published": n}))
        self.request_exit(0)


class PlainReader(RunnableNode):
    """A subscriber on the stall topics with the QoS of ``qos`` (keep_all | best_effort), counting."""

    def __init__(self) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        super().__init__("plain_reader")
        kind = str(self.declare_parameter("qos", "keep_all").value)
        self._out = Path(str(self.declare_parameter("counts_file", "counts.json").value))
        qos = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
        if kind == "best_effort":
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.counts = dict.fromkeys(STALL_TOPICS, 0)
        for t in STALL_TOPICS:
            self.create_subscription(JointState, t, lambda _m, t=t: self._count(t), qos, raw=True)

    def _count(self, topic: str) -> None:
        self.counts[topic] += 1

    def on_shutdown(self) -> None:
        self._out.write_text(json.dumps(self.counts))


def stall_trial(case: str, workdir: Path, tag: str) -> str:
    env = isolated_env()
    calls_file = workdir / f"calls_{tag}.json"
    out = workdir / f"stall_{tag}.mcap"
    counts_file = workdir / f"counts_{tag}.json"
    if case.startswith("reader"):
        reader = NodeProcess([sys.executable, os.path.abspath(__file__), "--node", "reader"],
                             workdir / f"reader_{tag}.log", env=env,
                             parameters={"qos": case.split(":")[1], "counts_file": str(counts_file)})
    else:
        slow = {"drain_period_s": 0.2, "queue_depth": 100} if case == "slow" else {}
        reader = recorder(workdir, tag, env, out, STALL_TOPICS, **slow)
    with reader:
        reader.wait_for_log(READY_TEXT)
        with NodeProcess([sys.executable, os.path.abspath(__file__), "--node", "stall"],
                         workdir / f"stallpub_{tag}.log", env=env,
                         parameters={"seconds": 6.0, "calls_file": str(calls_file)}) as pub:
            pub.wait_for_log("publishing", timeout=60.0)
            time.sleep(1.5)
            t_stop = time.time_ns()
            if case != "normal" and case != "slow":
                reader.send_signal(signal.SIGSTOP)
                time.sleep(STALL_STOP_S)
                reader.send_signal(signal.SIGCONT)
            t_cont = t_stop + int(STALL_STOP_S * 1e9)
            pub.wait(timeout=120.0)
        time.sleep(0.5)
        reader.stop()
    data = json.loads(calls_file.read_text())
    inside = sorted(d for t, d in data["calls"] if t_stop <= t < t_cont)
    outside = sorted(d for t, d in data["calls"] if not t_stop <= t < t_cont)
    ticks = data["ticks"]
    rate = (len(ticks) - 1) / ((ticks[-1] - ticks[0]) * 1e-9)
    gap_ms = max(b - a for a, b in itertools.pairwise(ticks)) * 1e-6
    published = data["published"] * len(STALL_TOPICS)
    if case.startswith("reader"):
        recorded, missed = sum(json.loads(counts_file.read_text()).values()), -1
    else:
        recorded, missed = counted(out)

    def worst(xs: list[float]) -> str:
        return f"{1e3 * xs[-1]:6.2f} {1e3 * xs[int(0.999 * (len(xs) - 1))]:6.3f}"

    return (f"{case:18s} {worst(inside)}   {worst(outside)}   {rate:7.0f} {gap_ms:7.1f} "
            f"{published:9d} {recorded:9d} {missed if missed >= 0 else 'n/a':>7}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--node", choices=("loop", "stall", "reader"), help=argparse.SUPPRESS)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--rates", type=float, nargs="+", default=[10000, 20000, 30000, 40000])
    parser.add_argument("--parts", nargs="+", choices=("process", "inprocess", "stall"),
                        default=["process", "inprocess", "stall"])
    parser.add_argument("--stall-trials", type=int, default=2)
    args, ros_args = parser.parse_known_args()
    if args.node:
        node = {"loop": LoopPublisher, "stall": StallPublisher, "reader": PlainReader}[args.node]
        sys.exit(run_node(node, [sys.argv[0], *ros_args]))
    with tempfile.TemporaryDirectory(prefix="rrr3_bench_rec_") as tmp:
        for part, run in (("process", run_process), ("inprocess", run_inprocess)):
            if part not in args.parts:
                continue
            print(f"\n{part}: recorder {'as its own process' if part == 'process' else 'in-process, EventsExecutor'}")
            print(HEAD)
            best = 0.0
            for rate in args.rates:
                result = run(rate, args.seconds, Path(tmp))
                print(result.row(), flush=True)
                if result.published == result.recorded:
                    best = max(best, result.published / result.seconds)
            print(f"{part}: highest rate recorded with zero loss: {best:.0f} messages/s")
        if "stall" in args.parts:
            print(f"\nstall: 5 topics x {STALL_HZ:.0f} Hz, reliable keep-last 100 publishers; stop = SIGSTOP "
                  f"{STALL_STOP_S} s; publish() max / p99.9 in ms inside the stop window and outside it")
            print(f"{'reader':18s} {'in max':>6} {'p99.9':>6}   {'out max':>6} {'p99.9':>6}   {'ticks/s':>7} "
                  f"{'gap ms':>7} {'published':>9} {'recorded':>9} {'missed':>7}")
            cases = ("normal", "stopped", "slow", "reader:keep_all", "reader:best_effort")
            for trial in range(args.stall_trials):
                for case in cases:
                    print(stall_trial(case, Path(tmp), f"{case.replace(':', '_')}_{trial}"), flush=True)


if __name__ == "__main__":
    main()
