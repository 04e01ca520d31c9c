"""Run one rclpy node as a process: clean exit on one SIGINT/SIGTERM, clear start-up errors.

Every rrr3 node's ``main()`` is ``sys.exit(run_node(MyNode))``. The contract:

* One SIGINT or SIGTERM ends the process with status 0, in 0.16-0.22 s measured plus the
  node's ``on_shutdown()``: the executor is driven by ``spin_once`` with a short timeout, so the
  Python-level handler runs even when no ROS work arrives (rclpy's own handlers are disabled;
  with them a background process often stayed blocked in the wait).
* An exception while constructing the node (bad parameter, missing file) prints one line
  ``<program>: error: <message>`` on stderr, no traceback, and gives exit status 2.
* A node ends its own run by calling ``request_exit(code)`` (see :class:`RunnableNode`, or any
  node with a ``requested_exit_code`` attribute): the loop stops before the next spin and the
  process exits with that code (0 = done, e.g. path complete; non-zero = fatal).
* An optional ``on_shutdown()`` method is called once after spinning stops, whatever the reason
  (signal, request, exception in a callback): nodes close files or zero torque there.
* An exception escaping a callback prints its traceback, still runs ``on_shutdown()`` and gives
  exit status 1.

Executor: ``RRR3_EXECUTOR=single`` (default) or ``events`` (rclpy.experimental.EventsExecutor),
or ``run_node(..., executor=...)`` to pin one. Measured with bench/bench_executor.py
(2 cores): lockstep ping-pong 1.8-3.0 k round trips/s single, 4.2-5.4 k events; both exited in
0.16-0.22 s after one SIGINT or SIGTERM, busy or idle, in every trial. The default stays
``single`` because this EventsExecutor raises ``SystemError: null argument to internal routine``
for any subscription whose callback takes the message info (the recorder needs it), and it is
experimental; nodes without such callbacks may run with ``events`` for speed.
"""

from __future__ import annotations

import os
import signal
import sys
import traceback
from collections.abc import Callable
from types import FrameType

import rclpy
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

# Longest time the loop blocks in the executor wait before it looks at the stop flag again.
SPIN_PERIOD_S = 0.05
EXECUTOR_ENV = "RRR3_EXECUTOR"
EXECUTORS = ("single", "events")
EXIT_OK = 0
EXIT_CALLBACK_ERROR = 1
EXIT_STARTUP_ERROR = 2
# Logged by every node once it spins; launchers wait for it before they signal the node.
READY_TEXT = "ready: spinning"


_process_args: list[str] | None = None


def process_args() -> list[str]:
    """The command line rclpy was initialised with by run_node (its ``args``, else sys.argv)."""
    return list(_process_args) if _process_args is not None else list(sys.argv)


class RunnableNode(Node):
    """A Node that can end its own run under :func:`run_node` and has a shutdown hook."""

    def __init__(self, node_name: str, **kwargs: object) -> None:
        super().__init__(node_name, **kwargs)
        self.requested_exit_code: int | None = None

    def request_exit(self, code: int = EXIT_OK) -> None:
        """Ask run_node to stop spinning and exit the process with ``code``."""
        if self.requested_exit_code is None:
            self.requested_exit_code = int(code)

    def on_shutdown(self) -> None:
        """Called once by run_node after spinning stops; override to release resources."""


class _StopRequest:
    """Set from the signal handler; read by the spin loop in the main thread."""

    def __init__(self) -> None:
        self.signal_name: str | None = None

    def handle(self, signum: int, _frame: FrameType | None) -> None:
        if self.signal_name is None:
            self.signal_name = signal.Signals(signum).name


def _program_name() -> str:
    return os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "node"


def _one_line(exc: BaseException) -> str:
    """``Type: message`` on one line; the type name tells a KeyError from a ValueError."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def executor_kind(pinned: str | None = None) -> str:
    """``pinned``, else $RRR3_EXECUTOR, else 'single'; ValueError if not a known kind."""
    kind = pinned if pinned is not None else os.environ.get(EXECUTOR_ENV, "single").strip()
    kind = kind or "single"
    if kind not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV}={kind!r} is not one of {', '.join(EXECUTORS)}")
    return kind


def make_executor(kind: str) -> Executor:
    """A new executor of ``kind`` ('single' or 'events')."""
    if kind == "single":
        return SingleThreadedExecutor()
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    raise ValueError(f"{EXECUTOR_ENV}={kind!r} is not one of {', '.join(EXECUTORS)}")


def _spin_until_stopped(executor: Executor, node: Node, stop: _StopRequest) -> None:
    while stop.signal_name is None and getattr(node, "requested_exit_code", None) is None:
        if not rclpy.ok(context=node.context):
            return
        executor.spin_once(timeout_sec=SPIN_PERIOD_S)


def _call_on_shutdown(node: Node, prog: str) -> bool:
    hook = getattr(node, "on_shutdown", None)
    if hook is None:
        return True
    try:
        hook()
    except Exception as exc:  # a failing hook must not keep the process alive
        print(f"{prog}: error in on_shutdown: {_one_line(exc)}", file=sys.stderr, flush=True)
        return False
    return True


def run_node(
    make_node: Callable[[], Node], args: list[str] | None = None, *, executor: str | None = None
) -> int:
    """Initialise rclpy, build the node with ``make_node()``, spin it until stopped, clean up.

    Returns the process exit status (see the module docstring). ``args`` are the command-line
    arguments for rclpy (``--ros-args ...``); None means ``sys.argv``. ``executor`` pins the
    executor kind, overriding $RRR3_EXECUTOR.
    """
    global _process_args
    _process_args = list(args) if args is not None else None
    prog = _program_name()
    stop = _StopRequest()
    # Handlers first, so a signal during start-up also ends in a clean exit.
    signal.signal(signal.SIGINT, stop.handle)
    signal.signal(signal.SIGTERM, stop.handle)
    try:
        kind = executor_kind(executor)
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        spinner = make_executor(kind)
        node = make_node()
    except Exception as exc:
        print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return EXIT_STARTUP_ERROR
    code = EXIT_OK
    spinner.add_node(node)
    node.get_logger().info(f"{READY_TEXT} ({kind} executor)")
    try:
        _spin_until_stopped(spinner, node, stop)
    except Exception:
        traceback.print_exc()
        code = EXIT_CALLBACK_ERROR
    # Stopping now: a second signal must not kill the clean-up half way (rclpy's shutdown restores the
    # default handlers, under which a SIGINT 0.1 s later ended the process with status -2).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if not _call_on_shutdown(node, prog):
        code = code or EXIT_CALLBACK_ERROR
    requested = getattr(node, "requested_exit_code", None)
    if code == EXIT_OK and stop.signal_name is None and requested is not None:
        code = int(requested)
    spinner.remove_node(node)
    node.destroy_node()
    rclpy.try_shutdown()
    return code
