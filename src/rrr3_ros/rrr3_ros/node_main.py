"""Run rclpy nodes as a process: one node (``run_node``) or several composed under one executor
(``run_nodes``, as a ROS 2 component container does); clean exit on one SIGINT/SIGTERM, clear start-up
errors, and absolute deadlines for a node that keeps a hardware clock.

The contract:

* One SIGINT or SIGTERM ends the process with status 0 well within a second plus the nodes'
  ``on_shutdown()``: the executor is driven by ``spin_once`` with a short timeout, so the Python-level
  handler runs even when no ROS work arrives (rclpy's own handlers are disabled; with them a background
  process often stayed blocked in the wait). Before the nodes exist, the installed executables
  (``src/<package>/bin``) end the process at once; while they are being built (a plant takes about a
  second), the signal interrupts the building (a node with ``interruptible_build = False``, a recorder, is
  built to the end first): the nodes built so far get their ``on_shutdown()``, and the process exits 0.
* An exception while constructing a node (bad parameter, missing file) prints one line
  ``<program>: error: <message>`` on stderr, no traceback, and gives exit status 2.
* A node ends the run by calling ``request_exit(code)`` (:class:`RunnableNode`): the loop stops before
  the next spin and the process exits with that code (0 = done; non-zero = what went wrong). With
  several nodes, the first request ends the run for all of them.
* ``on_shutdown()`` is called once per node after spinning stops, whatever the reason, in the order the
  nodes were given (put a recorder last: it drains what the others published).
* An exception escaping a callback prints its traceback, still runs every ``on_shutdown()`` and gives exit
  status 1.
* Deadlines: a node whose ``next_deadline()`` returns a monotonic time gets ``on_deadline(now)`` called
  at that time by the spin loop itself (not by an executor timer, whose wake-up jitter is larger). Within
  the node's ``poll_window()`` of its deadline the loop polls the executor instead of sleeping in its wait:
  a thread woken from a sleep woke about 0.1 ms late here and ran the period's callbacks 2-3x slower
  (caches and a vCPU gone cold). A window of a whole period keeps one core busy, as a realtime thread on
  its own core does; worth it where the loop's nodes share the process, harmful where they need that core.
* Work that may wait (a recorder's drain in the same process) asks :func:`spare_time` how long it may
  take now: each node's ``spare_time(now)`` says what it can spare before its next deadline (a node
  without deadlines: any), so such work never pushes a tick late nor runs ahead of the answer a tick waits for.
  While a node keeps deadlines, the loop calls ``on_idle(until)`` of every node once per deadline, as soon
  as some time can be spared (in a realtime loop: right after the period's answer), and sleeps with the
  least timer slack (the kernel's default 50 us would make every wake-up that much later).
* Periodic work that may wait a little (diagnostics, graph checks) goes through :func:`when_spare`: at
  once in a process without deadlines, else in the first slack long enough for it, before ``on_idle``
  (after ``DEFER_MAX_S``: in the first slack at all), so that a timer firing just before a tick does not
  make it late, nor its answer.

Executor: ``events`` (rclpy.experimental.EventsExecutor, the default: 6x the round trips of the
single-threaded executor in one process) or ``single``. This EventsExecutor cannot hand a callback the
message info (``SystemError: null argument to internal routine``): a node that needs it (the recorder's
publish times and sequence numbers) takes its messages itself, from subscriptions no executor spins.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import json
import math
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import rclpy
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from rrr3_ros.rcl_params import parse_ros_args

# Longest time the loop blocks in the executor wait before it looks at the stop flag again.
SPIN_PERIOD_S = 0.05
# on_idle is called only when at least this much time can be spared (less is not worth a call).
IDLE_MIN_S = 0.0001
# Longest wait of work given to when_spare for a slack long enough for it (a 10 Hz report stays near 10 Hz).
DEFER_MAX_S = 0.05
EXECUTORS = ("events", "single")
EXIT_OK = 0
EXIT_CALLBACK_ERROR = 1
EXIT_STARTUP_ERROR = 2
# Logged by every process once its nodes spin; launchers may wait for it.
READY_TEXT = "ready: spinning"

_process_args: list[str] | None = None


def process_args() -> list[str]:
    """The command line rclpy was initialised with by run_node (its ``args``, else sys.argv)."""
    return list(_process_args) if _process_args is not None else list(sys.argv)


class RunnableNode(Node):
    """A Node that can end its run under :func:`run_nodes`, with a shutdown hook and optional deadlines."""

    # A stop signal while this node is being built interrupts the building (False: the node is built to
    # the end, then stops as after a run: a recorder half built would leave a file it cannot close).
    interruptible_build = True

    def __init__(self, node_name: str, **kwargs: object) -> None:
        super().__init__(node_name, **kwargs)
        self.requested_exit_code: int | None = None

    def request_exit(self, code: int = EXIT_OK) -> None:
        """Ask run_nodes to stop spinning and exit the process with ``code``."""
        if self.requested_exit_code is None:
            self.requested_exit_code = int(code)

    def on_shutdown(self) -> None:
        """Called once after spinning stops; override to release resources."""

    def report_exit(self, summary: dict[str, object], stats_file: str = "") -> None:
        """Log the node's end-of-run summary as one JSON line, and write it to `stats_file` if one is given."""
        self.get_logger().info(f"exit: {json.dumps(summary)}")
        if stats_file:
            try:
                Path(stats_file).write_text(json.dumps(summary, indent=2))
            except OSError as exc:  # a full disk: name the file (the summary is in the log line above)
                raise OSError(f"cannot write stats_file '{stats_file}': {exc.strerror or exc}") from None

    def next_deadline(self) -> float | None:
        """Monotonic time (s) at which ``on_deadline`` is due, or None (no deadline)."""
        return None

    def on_deadline(self, now: float) -> None:
        """Called by the spin loop at (just after) ``next_deadline()``."""

    def poll_window(self) -> float:
        """Seconds before ``next_deadline()`` from which the loop polls instead of sleeping (0: it sleeps)."""
        return 0.0

    def spare_time(self, now: float) -> float:
        """Seconds other work in this process may take from ``now`` without delaying this node (inf: any)."""
        return math.inf

    def on_idle(self, until: float) -> None:
        """Work that may wait, to be done by monotonic time ``until`` (see the module docstring)."""


_sparing: list[RunnableNode] = []  # the spinning nodes that can spare only some time (their own spare_time)


def spare_time() -> float:
    """Seconds that work which may wait can take now without delaying a node spinning in this process
    (inf when none keeps deadlines)."""
    if not _sparing:
        return math.inf
    now = time.monotonic()
    return min(node.spare_time(now) for node in _sparing)


_deferred: list[tuple[float, float, Callable[[], object]]] = []  # (cost s, queued at, work) for when_spare


def when_spare(work: Callable[[], object], cost_s: float) -> None:
    """Run `work` (about `cost_s` long) now if this process can spare that, else in the spin loop's first
    slack of `cost_s`, and at the latest DEFER_MAX_S from now; queued once however often it is asked for."""
    if spare_time() >= cost_s:
        work()
    elif all(w != work for _, _, w in _deferred):
        _deferred.append((cost_s, time.monotonic(), work))


def _run_deferred(until: float) -> None:
    """The queued work that fits before monotonic time `until`, or that has waited DEFER_MAX_S and some time
    can be spared now (until: inf = all). Never while a deadline's work is still due (no time to spare): run
    right after a tick, the overdue work made the tick's answer late."""
    for item in list(_deferred):
        now = time.monotonic()
        slack = until - now
        if slack >= item[0] or (slack > 0.0 and now - item[1] >= DEFER_MAX_S):
            _deferred.remove(item)
            item[2]()


class _Interrupted(BaseException):
    """A stop signal while the nodes are still being built: nothing runs yet, so building stops at once."""


@contextlib.contextmanager
def _swallowed_interrupts_unprinted() -> Iterator[None]:
    """While the nodes are built: an _Interrupted raised inside a callback from C code (numba's JIT cache
    notifies through a ctypes callback) is swallowed there and printed as "Exception ignored" with a
    traceback. Not printed: the signal is on record, and the building stops at the next node."""
    previous = sys.unraisablehook

    def hook(unraisable: Any) -> None:
        if not isinstance(unraisable.exc_value, _Interrupted):
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous


class _StopRequest:
    """Set from the signal handler; read by the spin loop in the main thread. While the nodes are built
    (`starting`), the handler interrupts the building instead: a plant builds for about a second."""

    def __init__(self) -> None:
        self.signal_name: str | None = None
        self.starting = True

    def handle(self, signum: int, _frame: FrameType | None) -> None:
        if self.signal_name is None:
            self.signal_name = signal.Signals(signum).name
        if self.starting:
            self.starting = False
            raise _Interrupted


def _program_name() -> str:
    return os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "node"


def _one_line(exc: BaseException) -> str:
    """``Type: message`` on one line; the type name tells a KeyError from a ValueError."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def make_executor(kind: str) -> Executor:
    """A new executor of ``kind`` ('events' or 'single')."""
    if kind == "single":
        return SingleThreadedExecutor()
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    raise ValueError(f"executor {kind!r} is not one of {', '.join(EXECUTORS)}")


def _requested(nodes: Sequence[Node]) -> int | None:
    for node in nodes:
        code = getattr(node, "requested_exit_code", None)
        if code is not None:
            return int(code)
    return None


def _overrides(nodes: Sequence[Node], hook: str) -> list[RunnableNode]:
    return [n for n in nodes if isinstance(n, RunnableNode)
            and getattr(type(n), hook) is not getattr(RunnableNode, hook)]


def _tight_timer_slack() -> None:
    """Let this thread's timed waits end on time (Linux PR_SET_TIMERSLACK; SCHED_FIFO threads have none)."""
    try:
        ctypes.CDLL(None).prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK, 1 ns
    except (OSError, AttributeError):  # not Linux: the default slack stays
        pass


def _spin_until_stopped(executor: Executor, nodes: Sequence[Node], stop: _StopRequest) -> None:
    timed = _overrides(nodes, "next_deadline")
    idle = _overrides(nodes, "on_idle")
    context = nodes[0].context
    _sparing[:] = _overrides(nodes, "spare_time")
    if timed:
        _tight_timer_slack()
    idled_for: float | None = None  # the deadline whose slack on_idle has had
    spins = 0
    while stop.signal_name is None and _requested(nodes) is None:
        spins += 1
        if spins % 256 == 0 and not context.ok():  # someone shut rclpy down (rare: checked now and then)
            return
        timeout = SPIN_PERIOD_S
        nearest = math.inf
        for node in timed:
            deadline = node.next_deadline()
            if deadline is None:
                continue
            now = time.monotonic()
            if now >= deadline:
                node.on_deadline(now)
                deadline = node.next_deadline()
                if deadline is None:
                    continue
            nearest = min(nearest, deadline)
            remaining = deadline - time.monotonic()
            timeout = min(timeout, max(0.0, remaining - node.poll_window()))
        if nearest != idled_for and nearest != math.inf:
            spare = spare_time()
            if spare >= IDLE_MIN_S:
                idled_for = nearest
                until = time.monotonic() + spare
                if _deferred:  # the small periodic work first: on_idle (a recorder's drain) takes what is left
                    _run_deferred(until)
                for node in idle:
                    node.on_idle(until)
                continue  # the deadline may be nearer now than the timeout computed before
        if _deferred:  # what fits in the slack now, and what has waited DEFER_MAX_S (a loop with no slack)
            _run_deferred(time.monotonic() + spare_time())
        executor.spin_once(timeout_sec=timeout)


def _call_on_shutdown(node: Node, prog: str) -> bool:
    hook = getattr(node, "on_shutdown", None)
    if hook is None:
        return True
    try:
        hook()
    except Exception as exc:  # a failing hook must not keep the process alive
        print(f"{prog}: error in on_shutdown of {node.get_name()}: {_one_line(exc)}", file=sys.stderr, flush=True)
        return False
    return True


def _shut_down(nodes: Sequence[Node], prog: str) -> bool:
    """Every node's on_shutdown, signals ignored from now on; False when a hook failed. A second signal must
    not kill the clean-up half way (rclpy's shutdown restores the default handlers, under which a SIGINT
    0.1 s later ended the process with status -2)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return all([_call_on_shutdown(node, prog) for node in nodes])  # a list: every hook runs


def run_nodes(make_nodes: Sequence[Callable[[], Node]], args: list[str] | None = None, *,
              executor: str = "events") -> int:
    """Initialise rclpy, build the nodes in order, spin them under one executor until stopped, clean up.

    Returns the process exit status (see the module docstring). ``args`` are the command-line arguments
    for rclpy (``--ros-args ...``); None means ``sys.argv``.
    """
    global _process_args
    _process_args = list(args) if args is not None else None
    prog = _program_name()
    stop = _StopRequest()
    # Handlers first, so a signal during start-up also ends in a clean exit.
    signal.signal(signal.SIGINT, stop.handle)
    signal.signal(signal.SIGTERM, stop.handle)
    nodes: list[Node] = []
    try:
        # rcl's own parse error names a file and a line only; this one names the parameter, first.
        parse_ros_args(args if args is not None else sys.argv)
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        spinner = make_executor(executor)
        with _swallowed_interrupts_unprinted():
            for make in make_nodes:
                stop.starting = bool(getattr(make, "interruptible_build", True))
                if stop.signal_name is not None:  # signalled while an uninterruptible node was built, or the
                    raise _Interrupted  # interruption was swallowed by a callback from C code
                nodes.append(make())
        stop.starting = False
    except (Exception, _Interrupted) as exc:
        stop.starting = False
        interrupted = isinstance(exc, _Interrupted)
        if not interrupted:
            print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr, flush=True)
        else:  # the nodes built so far end as after a run: their on_shutdown (a recorder closes its file)
            _shut_down(nodes, prog)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        return EXIT_OK if interrupted else EXIT_STARTUP_ERROR
    code = EXIT_OK
    for node in nodes:
        spinner.add_node(node)
    # Everything built so far lives to the end: no collector pass needs to walk it during the loop.
    gc.freeze()
    nodes[0].get_logger().info(f"{READY_TEXT} ({executor} executor, {len(nodes)} node(s))")
    try:
        _spin_until_stopped(spinner, nodes, stop)
    except Exception:
        traceback.print_exc()
        code = EXIT_CALLBACK_ERROR
    _sparing.clear()  # the deadlines are over: the shutdown hooks take what they need
    _deferred.clear()
    if not _shut_down(nodes, prog):
        code = code or EXIT_CALLBACK_ERROR
    requested = _requested(nodes)
    if code == EXIT_OK and stop.signal_name is None and requested is not None:
        code = requested
    for node in nodes:
        spinner.remove_node(node)
        node.destroy_node()
    rclpy.try_shutdown()
    return code


def run_node(make_node: Callable[[], Node], args: list[str] | None = None, *, executor: str = "events") -> int:
    """One node in its own process: ``run_nodes([make_node], ...)``."""
    return run_nodes([make_node], args, executor=executor)
