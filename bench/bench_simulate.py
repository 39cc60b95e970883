"""Benchmark: simulate and write 1e6 HIGHRES_IMU samples, against pymavlink's per-message encoder.

Prints the median of 3 runs, samples/s, and the ratio to pymavlink highres_imu_encode().pack() of
20,000 messages measured in the same run and scaled to 1e6. Run: .venv/bin/python bench/bench_simulate.py
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_replay.grades import grade
from sitl_replay.imu import simulate
from sitl_replay.messages import MessageOptions
from sitl_replay.scenario import Scenario
from sitl_replay.tlog import write_tlog

RATE_HZ = 100.0


def run_ours(samples: int, out_dir: Path) -> tuple[float, dict[str, float]]:
    """Wall time of simulate + messages + tlog write for `samples` logged IMU samples."""
    boot_s = 10.0
    scn = Scenario(48.45, 30.52, 150.0, 37.0, 1.5, -2.0, stationary_s=samples / RATE_HZ, boot_s=boot_s)
    t0 = time.perf_counter()
    sim = simulate(scn, grade("navigation"), RATE_HZ, 3)
    t1 = time.perf_counter()
    write_tlog(out_dir / "bench.tlog", sim, MessageOptions(message="HIGHRES_IMU"))
    t2 = time.perf_counter()
    assert sim.t_s.shape[0] == samples
    return t2 - t0, {"simulate_s": t1 - t0, "messages_and_write_s": t2 - t1}


def run_pymavlink(messages: int) -> float:
    """pymavlink: encode and pack `messages` HIGHRES_IMU frames one by one (the usual way)."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    t0 = time.perf_counter()
    for k in range(messages):
        mav.highres_imu_encode(
            10_000_000 + 10_000 * k, 0.1, -0.2, -9.8, 1e-5, 2e-5, -5e-5, 0.0, 0.0, 0.0,
            995.3, 0.0, 150.0, 35.0, 0x1E3F, 0,
        ).pack(mav)  # fmt: skip
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--baseline-messages", type=int, default=20_000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ours, parts = [], []
        for _ in range(args.repeats):
            total, split = run_ours(args.samples, Path(tmp))
            ours.append(total)
            parts.append(split)
        size = (Path(tmp) / "bench.tlog").stat().st_size
    base = [run_pymavlink(args.baseline_messages) for _ in range(args.repeats)]
    ours_s = statistics.median(ours)
    base_scaled_s = statistics.median(base) * args.samples / args.baseline_messages
    sim_s = statistics.median(p["simulate_s"] for p in parts)
    write_s = statistics.median(p["messages_and_write_s"] for p in parts)
    print(
        f"sitl_replay: {args.samples} HIGHRES_IMU samples simulated + written in {ours_s:.2f} s "
        f"(median of {args.repeats}; simulate {sim_s:.2f} s, messages + tlog {write_s:.2f} s), "
        f"{args.samples / ours_s:,.0f} samples/s, tlog {size / 1e6:.1f} MB"
    )
    print(
        f"pymavlink:   highres_imu_encode().pack() x {args.baseline_messages} = "
        f"{statistics.median(base):.2f} s, scaled to {args.samples}: {base_scaled_s:.2f} s "
        f"({args.samples / base_scaled_s:,.0f} messages/s, encoding only, no physics)"
    )
    print(f"ratio: sitl_replay (physics + encode + write) is {base_scaled_s / ours_s:.1f}x faster "
          f"than pymavlink encoding alone")  # fmt: skip


if __name__ == "__main__":
    main()
