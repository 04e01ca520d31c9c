"""run_node in real background processes: one signal ends it cleanly, errors are one line; work that may
wait is queued once and run when it fits."""

from __future__ import annotations

import ctypes
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rrr3_ros.launch import NodeProcess, isolated_env
from rrr3_ros.node_main import READY_TEXT, RunnableNode, run_nodes, when_spare

from rrr3_ros import node_main

TINY = Path(__file__).with_name("tiny_node.py")
EXIT_BOUND_S = 1.0


@pytest.fixture(scope="module")
def env() -> dict[str, str]:
    return isolated_env()


def _start(tmp_path: Path, tag: str, env: dict[str, str], executor: str = "events", **params) -> NodeProcess:
    params.setdefault("marker", str(tmp_path / f"{tag}.marker"))
    return NodeProcess(
        [sys.executable, TINY, "--executor", executor], tmp_path / f"{tag}.log", parameters=params, env=env
    )


def _signal_and_time(nodes: list[NodeProcess], sig: int) -> list[tuple[float, int]]:
    """Signal each ready node once; (seconds to exit, status) per node."""
    for node in nodes:
        node.wait_for_log(READY_TEXT)
    out = []
    for node in nodes:
        t0 = time.monotonic()
        node.send_signal(sig)
        try:
            status = node.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            status = None
        out.append((time.monotonic() - t0, status))
    return out


@pytest.mark.parametrize("executor", ["single", "events"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_one_signal_exits_zero_within_bound(tmp_path, env, executor, sig):
    nodes = [
        _start(tmp_path, f"n{i}", env, executor) for i in range(3)
    ]
    try:
        results = _signal_and_time(nodes, sig)
    finally:
        for node in nodes:
            node.stop(timeout=1.0)
    for (elapsed, status), node in zip(results, nodes, strict=True):
        assert status == 0, node.log_tail()
        assert elapsed < EXIT_BOUND_S, f"{elapsed:.2f} s to exit after {sig!r}"
    # on_shutdown ran, after the timer had ticked.
    for i in range(3):
        marker = tmp_path / f"n{i}.marker"
        assert marker.read_text().startswith("ticks=")
        assert int(marker.read_text().split("=")[1]) > 0


def test_sigint_reaches_a_node_started_in_background_by_a_shell(tmp_path, env):
    # A non-interactive shell starts '&' jobs with SIGINT ignored; run_node must still react.
    pid_file = tmp_path / "pid"
    log = tmp_path / "bg.log"
    marker = tmp_path / "bg.marker"
    cmd = (
        f"'{sys.executable}' '{TINY}' --ros-args -p marker:='\"{marker}\"' "
        f"</dev/null >'{log}' 2>&1 & echo $! > '{pid_file}'; wait $!; echo $? > '{pid_file}.rc'"
    )
    shell = subprocess.Popen(["sh", "-c", cmd], env=env, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 10.0
        while READY_TEXT not in (log.read_text() if log.exists() else ""):
            assert time.monotonic() < deadline, log.read_text() if log.exists() else "no log"
            time.sleep(0.02)
        pid = int(pid_file.read_text())
        t0 = time.monotonic()
        os.kill(pid, signal.SIGINT)
        shell.wait(timeout=5.0)
        elapsed = time.monotonic() - t0
    finally:
        if shell.poll() is None:
            shell.kill()
            shell.wait()
    assert (tmp_path / "pid.rc").read_text().strip() == "0", log.read_text()
    assert elapsed < EXIT_BOUND_S
    assert marker.exists()


def test_request_exit_ends_the_process_with_its_code(tmp_path, env):
    with _start(tmp_path, "req", env, exit_after=5, exit_code=3) as node:
        status = node.wait(timeout=10.0)
    assert status == 3, node.log_tail()
    assert (tmp_path / "req.marker").read_text() == "ticks=5\n"


def test_bad_parameter_gives_one_line_and_status_2(tmp_path, env):
    with _start(tmp_path, "bad", env, period=-1.0) as node:
        status = node.wait(timeout=10.0)
    text = node.log_text()
    assert status == 2
    assert "Traceback" not in text
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert len(lines) == 1, text
    assert "error" in lines[0] and "'period'" in lines[0] and "-1.0" in lines[0]
    assert not (tmp_path / "bad.marker").exists()


def test_unknown_executor_is_refused_by_name(tmp_path, env):
    with _start(tmp_path, "exe", env, "turbo") as node:
        status = node.wait(timeout=10.0)
    assert status == 2
    assert "executor 'turbo' is not one of events, single" in node.log_text()
    assert "Traceback" not in node.log_text()


def test_exception_in_callback_runs_shutdown_hook_and_gives_status_1(tmp_path, env):
    with _start(tmp_path, "fail", env, fail_after=3) as node:
        status = node.wait(timeout=10.0)
    assert status == 1
    assert "failing on purpose at tick 3" in node.log_text()
    assert (tmp_path / "fail.marker").read_text() == "ticks=3\n"



class _Ticker(RunnableNode):
    """Deadlines every millisecond for 0.3 s; asks for work that may wait every 10 ms."""

    PERIOD = 0.001

    def __init__(self) -> None:
        super().__init__("ticker")
        self.start = time.monotonic()
        self.k = 0
        self.deadline: float | None = self.start + self.PERIOD
        self.work_done: list[tuple[float, float | None]] = []
        self.create_timer(0.01, lambda: when_spare(self.work, 0.0002))

    def next_deadline(self) -> float | None:
        return self.deadline

    def spare_time(self, now: float) -> float:
        return math.inf if self.deadline is None else max(0.0, self.deadline - now - 0.0001)

    def on_deadline(self, now: float) -> None:
        self.k += 1
        if self.k >= 300:
            self.deadline = None
            self.request_exit(0)
        else:
            self.deadline = self.start + (self.k + 1) * self.PERIOD

    def work(self) -> None:
        self.work_done.append((time.monotonic(), self.deadline))


def test_work_given_to_when_spare_runs_in_the_slack_of_a_deadline_loop(env, monkeypatch):
    """In process: the deferred work runs once per request, before the deadline with the room it asked for
    (all but a few: a request may wait DEFER_MAX_S at most, then runs whatever the room)."""
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        monkeypatch.setenv(key, env[key])
    made: list[_Ticker] = []
    assert run_nodes([lambda: made.append(_Ticker()) or made[0]], ["ticker"]) == 0
    ticker = made[0]
    assert ticker.k == 300
    assert 10 <= len(ticker.work_done) <= 31, len(ticker.work_done)
    fits = [d - t >= 0.0002 for t, d in ticker.work_done if d is not None]
    assert sum(fits) >= 0.8 * len(fits), ticker.work_done

def test_work_that_must_wait_is_queued_once_and_runs_when_it_fits(monkeypatch):
    class Busy:
        def spare_time(self, now: float) -> float:
            return 0.0

    monkeypatch.setattr(node_main, "_sparing", [Busy()])
    monkeypatch.setattr(node_main, "_deferred", [])
    runs: list[int] = []

    def work() -> None:
        runs.append(1)

    node_main.when_spare(work, 0.001)
    node_main.when_spare(work, 0.001)
    assert runs == [] and len(node_main._deferred) == 1  # no slack: queued, once
    node_main._run_deferred(time.monotonic() + 0.0005)  # not enough room yet
    assert runs == []
    node_main._run_deferred(math.inf)
    assert runs == [1] and node_main._deferred == []
    # Overdue (waited DEFER_MAX_S): still not while no time can be spared (a tick's answer is due), then in the
    # first slack, however short.
    node_main.when_spare(work, 0.001)
    cost, queued, job = node_main._deferred[0]
    node_main._deferred[0] = (cost, queued - 2 * node_main.DEFER_MAX_S, job)
    node_main._run_deferred(time.monotonic())
    assert runs == [1] and len(node_main._deferred) == 1
    node_main._run_deferred(time.monotonic() + 0.0001)
    assert runs == [1, 1] and node_main._deferred == []


_BUILD_LOG: list[str] = []


class _Built(RunnableNode):
    """Signals its own process half way through its constructor; records how far it got and its shutdown."""

    def __init__(self) -> None:
        super().__init__("second")
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):  # the handler runs between bytecodes: give it some
            pass
        _BUILD_LOG.append("second built")

    def on_shutdown(self) -> None:
        _BUILD_LOG.append("second shut down")


class _Whole(_Built):
    interruptible_build = False


@pytest.mark.parametrize(("second", "expect"), [
    (_Built, ["first shut down"]),  # the second's building is cut; the first ends as after a run
    (_Whole, ["second built", "first shut down", "second shut down"]),  # built to the end, then both end
])
def test_a_signal_while_building_interrupts_it_unless_the_node_forbids_it(env, monkeypatch, second, expect):
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        monkeypatch.setenv(key, env[key])
    saved = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    _BUILD_LOG.clear()

    class _First(RunnableNode):
        def __init__(self) -> None:
            super().__init__("first")

        def on_shutdown(self) -> None:
            _BUILD_LOG.append("first shut down")

    try:
        assert run_nodes([_First, second], ["building"]) == 0
    finally:
        signal.signal(signal.SIGINT, saved[0])
        signal.signal(signal.SIGTERM, saved[1])
    assert _BUILD_LOG == expect


class _SignalledInC(RunnableNode):
    """Signals its own process from inside a callback that C code calls (libc's qsort through ctypes), where
    the handler's exception cannot propagate, as it happens inside numba's JIT cache callbacks."""

    def __init__(self) -> None:
        super().__init__("swallowing")

        @ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int))
        def compare(a, b) -> int:
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):  # the handler runs between bytecodes: here, inside the callback
                pass
            return a[0] - b[0]

        values = (ctypes.c_int * 2)(2, 1)
        ctypes.CDLL(None).qsort(values, 2, ctypes.sizeof(ctypes.c_int), compare)
        _BUILD_LOG.append("swallowing built")

    def on_shutdown(self) -> None:
        _BUILD_LOG.append("swallowing shut down")


class _Never(RunnableNode):
    def __init__(self) -> None:
        _BUILD_LOG.append("built after the signal")
        super().__init__("never")


def test_a_signal_swallowed_by_a_callback_from_c_stops_the_building_at_the_next_node(env, monkeypatch):
    """The built node ends as after a run, the next one is not built, exit 0, and the swallowed exception is
    not reported as unraisable (Python prints those as "Exception ignored ..." with a traceback)."""
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        monkeypatch.setenv(key, env[key])
    unraisable: list[BaseException | None] = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: unraisable.append(u.exc_value))
    saved = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    _BUILD_LOG.clear()
    try:
        assert run_nodes([_SignalledInC, _Never], ["building"]) == 0
    finally:
        signal.signal(signal.SIGINT, saved[0])
        signal.signal(signal.SIGTERM, saved[1])
    assert _BUILD_LOG == ["swallowing built", "swallowing shut down"]
    assert unraisable == []
