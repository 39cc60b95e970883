"""Many logs at once: `companion replay DIR --jobs <cores>` against the same logs replayed one by one.

Target (issue 13): the batch runs within 1.2x of (sum of the single replays) / cores, the single
replays measured in the same run, each as its own `companion replay` process (Python start-up
included, as a user would run them one after another). One simulated 200,000-message log is
copied --logs times (the same work each; the batch cannot tell).

    .venv/bin/python bench/bench_batch.py [--logs 100] [--samples 150000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))
from bench_replay import ENV, frames_in, simulate  # noqa: E402


def wall_s(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=REPO, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=100)
    ap.add_argument("--samples", type=int, default=150_000, help="IMU samples per log (~200k messages)")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp) / "logs"
        d.mkdir()
        one = Path(tmp) / "one.tlog"
        simulate(one, args.samples)
        cfg = str(one.with_suffix(".toml"))
        for k in range(args.logs):
            shutil.copy(one, d / f"log{k:03d}.tlog")
        replay = [sys.executable, "-m", "companion", "replay", "--config", cfg, "--no-progress"]
        wall_s([*replay, str(one)])  # warm the bytecode cache (untimed)
        single = [wall_s([*replay, str(one)]) for _ in range(args.repeats)]
        batch = [wall_s([*replay, str(d), "--jobs", str(cores)]) for _ in range(args.repeats)]
        messages = frames_in(one)
    one_s, batch_s = statistics.median(single), statistics.median(batch)
    ideal_s = args.logs * one_s / cores
    print(f"{args.logs} logs of {messages:,} messages, {cores} cores; medians of {args.repeats}")
    print(f"single replay (one process):        {one_s:8.2f} s")
    print(f"sum of single replays / cores:      {ideal_s:8.2f} s")
    print(f"batch (--jobs {cores}):                  {batch_s:8.2f} s")
    print(f"ratio batch / (sum / cores): {batch_s / ideal_s:.2f} (target <= 1.2)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
