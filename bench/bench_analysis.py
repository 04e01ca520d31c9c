"""How long analysis takes on a recording, and where the time goes.

Usage (after ``. scripts/env.sh``)::

    python bench/bench_analysis.py RUN.mcap [RUN.mcap ...] [--repeat 3]

For each recording (e.g. ``results/paper/runs/<scenario>/run.mcap`` from ``rrr3 paper``), the best of
``--repeat`` runs of: opening it (index, schemas), reading and decoding every run topic in one pass
(rosbags), and the whole ``load_run`` (decoding plus the checks, pairing and audit); messages per second.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

from rrr3_bag.mcap_bag import open_recording
from rrr3_bringup.analysis import RUN_TOPICS, load_run


def best(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path, nargs="+")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"{'recording':40s} {'samples':>7} {'messages':>8} {'open s':>7} {'decode s':>8} {'load_run s':>10} "
          f"{'msg/s':>8}")
    for path in args.recording:
        with open_recording(path) as rec:
            topics = [t for t in RUN_TOPICS if t in rec.topics()]
            n_messages = sum(rec.count(t) for t in topics)

        def decode(topics: list[str] = topics, path: Path = path) -> None:
            with open_recording(path) as rec:
                for _ in rec.decoded(topics):
                    pass

        t_open = best(lambda path=path: open_recording(path).close(), args.repeat)
        t_decode = best(decode, args.repeat)
        t_load = best(lambda path=path: load_run(path), args.repeat)
        samples = len(load_run(path))
        name = str(path)[-40:]
        print(f"{name:40s} {samples:7d} {n_messages:8d} {t_open:7.3f} {t_decode:8.3f} {t_load:10.3f} "
              f"{n_messages / t_load:8.0f}", flush=True)


if __name__ == "__main__":
    main()
