"""Start rrr3 nodes as processes without ros2cli/launch: environment, executable lookup, stop.

No rclpy import: the orchestrator and the tests use this from plain Python.

``NodeProcess`` starts the child in its own process group, so a Ctrl-C in the terminal reaches
only the orchestrator, which then stops its nodes in the order it chooses (e.g. the recorder
last); leaving the ``with`` block always stops the node (SIGINT, then SIGTERM, then SIGKILL).
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType

# ROS 2 documents domain ids 0..101 as safe on Linux (higher ones reach the ephemeral ports);
# 0 is everyone's default, so an isolated graph never uses it.
DOMAIN_ID_RANGE = (1, 101)
ParamValue = bool | int | float | str | Sequence[bool] | Sequence[int] | Sequence[float] | Sequence[str]


class LaunchError(ValueError):
    """A node could not be located or started as asked."""


class ExecutableNotFoundError(LaunchError):
    """No ``<prefix>/lib/<package>/<executable>`` on AMENT_PREFIX_PATH."""


def isolated_env(
    domain_id: int | None = None, base: Mapping[str, str] = os.environ
) -> dict[str, str]:
    """Copy of ``base`` for a private ROS graph: own domain id, localhost discovery, unbuffered."""
    if domain_id is None:
        domain_id = random.randint(*DOMAIN_ID_RANGE)
    low, high = DOMAIN_ID_RANGE
    if not isinstance(domain_id, int) or not low <= domain_id <= high:
        raise LaunchError(f"domain_id must be an int in {low}..{high}, got {domain_id!r}")
    env = dict(base)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _ament_prefixes(env: Mapping[str, str]) -> list[Path]:
    return [Path(p) for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]


def find_executable(
    package: str, executable: str, env: Mapping[str, str] = os.environ
) -> Path:
    """``<prefix>/lib/<package>/<executable>`` for the first ament prefix holding the package.

    Same lookup as ``ros2 run``: the package's prefix is the first one on AMENT_PREFIX_PATH with
    ``share/ament_index/resource_index/packages/<package>``.
    """
    prefixes = _ament_prefixes(env)
    if not prefixes:
        raise ExecutableNotFoundError(
            f"cannot find {package}/{executable}: AMENT_PREFIX_PATH is empty "
            "(source scripts/env.sh)"
        )
    marker = Path("share", "ament_index", "resource_index", "packages", package)
    owners = [p for p in prefixes if (p / marker).is_file()]
    if not owners:
        raise ExecutableNotFoundError(
            f"package {package!r} not found on AMENT_PREFIX_PATH "
            f"({os.pathsep.join(map(str, prefixes))})"
        )
    lib_dir = owners[0] / "lib" / package
    path = lib_dir / executable
    if path.is_file() and os.access(path, os.X_OK):
        return path
    present = sorted(p.name for p in lib_dir.iterdir() if p.is_file()) if lib_dir.is_dir() else []
    raise ExecutableNotFoundError(
        f"package {package!r} has no executable {executable!r} in {lib_dir} "
        f"(it has: {', '.join(present) or 'none'})"
    )


def _param_literal(name: str, value: ParamValue) -> str:
    """Value as the YAML literal rcl parses after ``-p name:=``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a double-quoted YAML string: '1.0' stays a string
    items = list(value)
    if not items:
        raise LaunchError(
            f"parameter {name!r}: an empty list has no type on the command line; "
            "leave it at its default or use a params file"
        )
    return "[" + ", ".join(_param_literal(name, v) for v in items) + "]"


def ros_arguments(
    name: str | None = None,
    params_files: Sequence[Path | str] = (),
    parameters: Mapping[str, ParamValue] | None = None,
    remappings: Mapping[str, str] | None = None,
) -> list[str]:
    """``--ros-args`` list: node name remap, params files, then single parameters, remaps."""
    args = ["--ros-args"]
    if name is not None:
        args += ["-r", f"__node:={name}"]
    for path in params_files:
        if not Path(path).is_file():
            raise LaunchError(f"params file not found: {path}")
        args += ["--params-file", str(path)]
    for key, value in (parameters or {}).items():
        args += ["-p", f"{key}:={_param_literal(key, value)}"]
    for src, dst in (remappings or {}).items():
        args += ["-r", f"{src}:={dst}"]
    return args


class NodeProcess:
    """One node running as a child process, output to a log file; ``with`` always stops it.

    ``command`` is the executable (from :func:`find_executable`) or a full argv such as
    ``[sys.executable, "script.py"]``; the ``--ros-args`` part is appended. stdin is closed.
    """

    def __init__(
        self,
        command: Path | str | Sequence[Path | str],
        log_path: Path | str,
        *,
        name: str | None = None,
        params_files: Sequence[Path | str] = (),
        parameters: Mapping[str, ParamValue] | None = None,
        remappings: Mapping[str, str] | None = None,
        env: Mapping[str, str] | None = None,
    ) -> None:
        argv = [command] if isinstance(command, Path | str) else list(command)
        if not argv:
            raise LaunchError("NodeProcess: empty command")
        self.argv = [str(a) for a in argv] + ros_arguments(
            name, params_files, parameters, remappings
        )
        self.name = name or Path(self.argv[0]).name
        self.log_path = Path(log_path)
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.log_path, "wb") as log:
            try:
                self._proc = subprocess.Popen(
                    self.argv,
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    env=dict(env) if env is not None else None,
                    process_group=0,
                )
            except OSError as exc:
                raise LaunchError(f"cannot start {self.name} ({self.argv[0]}): {exc}") from exc

    @classmethod
    def from_package(
        cls, package: str, executable: str, log_path: Path | str, **kwargs: object
    ) -> NodeProcess:
        """Start ``<package> <executable>`` found as ``ros2 run`` would."""
        env = kwargs.get("env")
        lookup_env = env if isinstance(env, Mapping) else os.environ
        return cls(find_executable(package, executable, lookup_env), log_path, **kwargs)

    @property
    def pid(self) -> int:
        return self._proc.pid

    @property
    def returncode(self) -> int | None:
        """Exit status once ended (negative = killed by that signal), else None."""
        return self._proc.returncode

    def poll(self) -> int | None:
        return self._proc.poll()

    def wait(self, timeout: float | None = None) -> int:
        """Exit status; raises subprocess.TimeoutExpired if still running after ``timeout``."""
        return self._proc.wait(timeout)

    def send_signal(self, sig: int) -> None:
        if self._proc.poll() is None:
            self._proc.send_signal(sig)

    def stop(self, timeout: float = 5.0) -> int:
        """SIGINT, then SIGTERM, then SIGKILL, waiting up to ``timeout`` s after each; status."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            if self._proc.poll() is not None:
                return self._proc.returncode
            self._proc.send_signal(sig)
            try:
                return self._proc.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        self._proc.kill()
        return self._proc.wait()

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace")

    def log_tail(self, n: int = 20) -> str:
        """Last ``n`` lines of the node's output."""
        return "\n".join(self.log_text().splitlines()[-n:])

    def wait_for_log(self, text: str, timeout: float = 10.0) -> None:
        """Block until ``text`` appears in the output; LaunchError (with the tail) if it does not."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log_text():
                return
            if self._proc.poll() is not None:
                raise LaunchError(
                    f"{self.name} exited with status {self._proc.returncode} before printing "
                    f"{text!r}; last output:\n{self.log_tail()}"
                )
            time.sleep(0.02)
        raise LaunchError(
            f"{self.name} did not print {text!r} within {timeout} s; last output:\n"
            f"{self.log_tail()}"
        )

    def __enter__(self) -> NodeProcess:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def __repr__(self) -> str:
        return f"NodeProcess({self.name!r}, pid={self.pid}, returncode={self.returncode})"
