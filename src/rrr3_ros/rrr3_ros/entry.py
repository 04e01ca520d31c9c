"""Console-script entry points that react to a signal from the process's first moment.

A node's module imports rclpy, numpy and numba, which takes about a second. ``run`` installs handlers
first that end the process at once with status 0 on SIGINT/SIGTERM (nothing exists yet that needs a
clean shutdown), then imports the target and hands over; ``run_nodes`` replaces the handlers with its own
clean shutdown before it creates anything. This module imports nothing heavy.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
from types import FrameType


def _exit_now(_signum: int, _frame: FrameType | None) -> None:
    os._exit(0)


def run(target: str) -> None:
    """Run ``"package.module:function"`` (a node's ``main``) with early signal handling."""
    signal.signal(signal.SIGINT, _exit_now)
    signal.signal(signal.SIGTERM, _exit_now)
    module, _, function = target.partition(":")
    main = getattr(importlib.import_module(module), function)
    sys.exit(main())
