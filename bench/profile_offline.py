"""Where the single-run loop's time goes: a py-spy profile of `run_offline` over the paper matrix.

    python bench/profile_offline.py [--rate 500] [--top 25]

Samples the loop (not the imports, the set-up and the JIT cache load) with py-spy at --rate Hz and prints, for
the cores the loop calls (plant, sensors, disturbances, controller, PID, AFC, the model's wrappers, the plant's
kernels, run_offline), the share of the loop's samples spent in each function (inclusive) and at each line
(its own time and that of the numpy and builtin calls it makes), as a percentage and in microseconds per
control period. py-spy slows the loop down by its sampling, so the microseconds are those shares times the
per-sample time measured in the profiled process; compare shares. Compiled code shows as the line calling it.
"""

from __future__ import annotations

import argparse
import collections
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CORES = ("plant.py", "sensors.py", "disturbances.py", "controller.py", "pid.py", "afc.py", "fast.py", "offline.py",
         "plant_kernels.py")
LOOP = "_matrix_runs"  # the profiled frames: the function that runs the matrix, after set-up and warm-up


def _timed_loop(result: Path) -> None:
    from rrr3_bringup.matrix import paper_matrix
    from rrr3_bringup.offline import load_scenario, run_offline

    setups = [load_scenario(sc) for sc in paper_matrix(False)]
    run_offline(setups[0], 50)  # JIT cache load, first calls
    t0 = time.perf_counter()
    samples = _matrix_runs(setups, run_offline)
    result.write_text(f"{1e6 * (time.perf_counter() - t0) / samples:.3f}")


def _matrix_runs(setups: list, run_offline: object) -> int:
    return sum(len(run_offline(s)) for s in setups)  # type: ignore[operator]


def _frame_parts(frame: str) -> tuple[str, str]:
    """('function (file)', 'function (file:line)') of a py-spy raw frame 'function (path/file.py:line)'."""
    m = re.match(r"(.*) \((?:.*/)?([^/]+\.py):(\d+)\)$", frame)
    if not m:
        return frame, frame
    return f"{m[1]} ({m[2]})", f"{m[1]} ({m[2]}:{m[3]})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=int, default=500, help="py-spy samples per second")
    ap.add_argument("--top", type=int, default=25, help="rows per table")
    args = ap.parse_args()
    spy = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    with tempfile.TemporaryDirectory() as tmp:
        raw, result = Path(tmp) / "profile.txt", Path(tmp) / "us_per_sample.txt"
        done = subprocess.run([spy, "record", "-r", str(args.rate), "-f", "raw", "-o", str(raw), "--", sys.executable,
                               __file__, "--child", str(result)], capture_output=True, text=True, check=False)
        if done.returncode != 0 or not raw.exists() or not result.exists():
            sys.exit(f"py-spy failed (exit {done.returncode}): {done.stderr.strip().splitlines()[-1:]}")
        per_sample = float(result.read_text())
        functions, lines = collections.Counter(), collections.Counter()
        total = 0
        for row in raw.read_text().splitlines():
            stack, _, count = row.rpartition(" ")
            frames = stack.split(";")
            if not any(LOOP in f for f in frames):
                continue
            n = int(count)
            total += n
            seen = set()
            for frame in frames:
                function, _ = _frame_parts(frame)
                if any(f"({core}" in function for core in CORES) and function not in seen:
                    seen.add(function)
                    functions[function] += n
            ours = [_frame_parts(f) for f in frames if any(f"({core}" in _frame_parts(f)[0] for core in CORES)]
            lines[ours[-1][1] if ours else "(outside the cores)"] += n  # the deepest line of the cores
    print(f"run_offline over the paper matrix under py-spy: {per_sample:.1f} us per sample, {total} samples taken")
    for title, counter in (("inclusive, by function", functions), ("by line (with the library calls it makes)", lines)):
        print(f"\n{title}:")
        for name, n in counter.most_common(args.top):
            print(f"  {100 * n / total:5.1f} %  {per_sample * n / total:6.2f} us  {name}")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        _timed_loop(Path(sys.argv[2]))
    else:
        main()
