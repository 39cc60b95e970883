"""Speed of Pipeline.feed: replay-size batches and the live path (1 sample per call) vs a baseline.

Prints samples/s and microseconds per sample against a naive per-sample Python loop computing the
same SHOE-style statistic, measured in the same run (medians of a few repeats). The live budget:
5 % of one core at 1 kHz is 50 us per sample for everything.

    .venv/bin/python bench/bench_pipeline.py [--samples 1000000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections import deque

import numpy as np

from companion.nav.constants import DEG_PER_H_TO_RAD_S, earth_rate_ned_rad_s
from companion.nav.rotation import dcm_body_to_ned
from companion.pipeline import ImuBatch, Pipeline, PipelineSettings
from companion.stationarity import chi2_isf, trapezoid_weights

RATE_HZ = 1000.0


def stream(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A navigation-grade IMU at rest with an engine running, 1 kHz (closed-form physics)."""
    rng = np.random.default_rng(seed)
    c_nb = dcm_body_to_ned(math.radians(1.5), math.radians(-2.0), math.radians(37.0)).T
    t = 100.0 + np.arange(n) / RATE_HZ
    w = c_nb @ earth_rate_ned_rad_s(math.radians(45.0)) + rng.standard_normal((n, 3)) * 1.8e-5
    w += 0.003 * DEG_PER_H_TO_RAD_S
    f = c_nb @ np.array([0.0, 0.0, -9.806]) + rng.standard_normal((n, 3)) * 2.6e-3
    ph = rng.uniform(0, 2 * np.pi, 6)
    w += 0.05 * np.sin(2 * np.pi * 37.3 * t[:, None] + ph[:3])
    f += 2.0 * np.sin(2 * np.pi * 50.0 * t[:, None] + ph[3:])
    return t, w, f


SETTINGS = PipelineSettings(gyro_bias_deg_h=0.003, accel_bias_mg=0.025, min_rest_s=30.0,
                            update_interval_s=5.0)


def time_batches(t, w, f, size: int) -> tuple[float, int]:
    """Seconds spent inside Pipeline.feed for the whole stream in batches of ``size``, and the
    number of fixes it emitted."""
    p = Pipeline(SETTINGS)
    spent = 0.0
    chunk = max(size, 50_000 // size * size)  # build batches ahead, in chunks (memory)
    for c0 in range(0, t.shape[0], chunk):
        batches = [ImuBatch(t[i:i + size], w[i:i + size], f[i:i + size])
                   for i in range(c0, min(c0 + chunk, t.shape[0]), size)]
        start = time.perf_counter()
        for b in batches:
            p.feed(b)
        spent += time.perf_counter() - start
    return spent, p.counters.fixes


def naive_shoe(t, w, f, half_window: int) -> float:
    """Per-sample Python loop: trapezoid-weighted window means by dot products, the same
    6-channel statistic against a rest mean and noise, compared with the same threshold."""
    taps = trapezoid_weights(half_window) / half_window**2
    win = deque(maxlen=taps.shape[0])
    r = np.concatenate([w[:1000].mean(axis=0), f[:1000].mean(axis=0)])
    s2 = np.concatenate([w[:1000].var(axis=0), f[:1000].var(axis=0)]) * float((taps**2).sum())
    gamma = chi2_isf(1e-9, 6)
    x = np.concatenate([w, f], axis=1)
    moving = 0
    start = time.perf_counter()
    for row in x:
        win.append(row)
        if len(win) == taps.shape[0]:
            y = taps @ np.asarray(win)
            stat = float(((y - r) ** 2 / s2).sum())
            moving += stat > gamma
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--naive-samples", type=int, default=100_000)
    args = ap.parse_args()
    n = args.samples
    t, w, f = stream(n)
    print(f"{n} samples at {RATE_HZ:g} Hz, navigation grade at rest, engine vibration on; "
          f"median of {args.repeats}")

    results = {}
    for size in (10_000, 10, 1):
        runs = [time_batches(t, w, f, size) for _ in range(args.repeats)]
        spent = statistics.median(r[0] for r in runs)
        results[size] = spent / n * 1e6
        print(f"  Pipeline.feed, batches of {size:>6}: {n / spent:12,.0f} samples/s  "
              f"{results[size]:7.2f} us/sample  ({runs[0][1]} fixes)")

    m = round(0.5 * SETTINGS.detector_window_s * RATE_HZ)
    k = min(args.naive_samples, n)
    naive = statistics.median(naive_shoe(t[:k], w[:k], f[:k], m) for _ in range(args.repeats))
    naive_us = naive / k * 1e6
    print(f"  baseline: naive per-sample loop, SHOE statistic only: {k / naive:12,.0f} samples/s  "
          f"{naive_us:7.2f} us/sample")

    batch = statistics.median(
        _time(lambda: [ImuBatch(t[i:i + 1], w[i:i + 1], f[i:i + 1]) for i in range(20_000)])
        for _ in range(args.repeats)) / 20_000 * 1e6
    print(f"  (ImuBatch construction, done by the ingestion, 1 sample: {batch:.2f} us)")
    print("ratios (naive loop / pipeline, per sample; the pipeline also keeps the segment "
          "statistics and emits fixes):")
    for size, us in results.items():
        print(f"  batches of {size:>6}: {naive_us / us:6.1f}x faster than the naive statistic "
              "alone")
    live = results[1]
    print(f"live budget 50 us/sample at 1 kHz (5 % of a core): batch-1 path uses {live:.1f} us "
          f"({100 * live / 50:.0f} % of it); aim < 15 us: {'met' if live < 15 else 'NOT met'}")


def _time(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


if __name__ == "__main__":
    main()
