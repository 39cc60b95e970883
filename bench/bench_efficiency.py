"""Efficiency and calibration of the fix: Monte Carlo of latitude and heading errors through the
real pipeline (detector, segment statistics, estimator) against the Cramer-Rao bounds, and of
how often the truth lies within the reported 1 and 2 sigma.

Bounds (docs/physics.md, "Lower bounds"; white gyro noise of angle random walk N, rad/sqrt(s),
averaged over T seconds): sigma_lat >= N / (Omega sqrt(T)), sigma_heading >= N / (Omega cos(lat)
sqrt(T)). T is each fix's own span (t_end - t_start: the rest less the detector's edge trims).

Three cases, each over --rests independent rests of --duration s at --rate Hz, at a random
heading and a small random tilt (seeded):
  white           white gyro and accelerometer noise only, no bias ([imu] biases configured 0):
                  the RMS error over the bound must be within 1.1 (the estimator is efficient);
  biased          plus a constant gyro (0.003 deg/h) and accelerometer (0.025 mg) bias per rest,
                  drawn with the configured 1-sigma (gyro_bias_deg_h, accel_bias_mg);
  bias-dominated  the gyro bias 0.02 deg/h, three times the noise term N / sqrt(T).
In every case the errors must fall within the reported 1 and 2 sigma about 68 % and 95 % of the
time (the sigma is honest, neither over- nor under-confident).

    .venv/bin/python bench/bench_efficiency.py [--rests 200] [--duration 300] [--rate 100]
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from companion.nav.constants import (
    DEG_PER_H_TO_RAD_S,
    EARTH_RATE_RAD_S,
    earth_rate_ned_rad_s,
    normal_gravity_m_s2,
)
from companion.nav.rotation import dcm_body_to_ned
from companion.pipeline import FixUpdate, ImuBatch, Pipeline
from companion.settings import EstimateSettings, PipelineSettings

LAT_DEG = 45.0
ARW_DEG_RTH = 0.002  # gyro angle random walk, deg/sqrt(h): a navigation-grade gyro
VRW_M_S_RTH = 0.003  # accelerometer velocity random walk, (m/s)/sqrt(h)
# (name, 1-sigma constant gyro bias deg/h, accelerometer bias mg): drawn per rest and configured.
CASES = (("white", 0.0, 0.0), ("biased", 0.003, 0.025), ("bias-dominated", 0.02, 0.025))
RMS_LIMIT = 1.1  # efficiency target: RMS error / bound
# 68.3 % and 95.4 % of a normal within 1 and 2 sigma; with 200 rests the binomial spread of the
# fractions is 3.3 % and 1.5 %: the target is the expectation within 3 spreads.
WITHIN = ((1.0, 0.683), (2.0, 0.954))


def rest_samples(rng, n: int, rate_hz: float, gyro_bias_rad_s: np.ndarray, accel_bias_m_s2: np.ndarray):
    """(t, omega_b, f_b, true heading) of one rest: the exact vectors of a tilted body at LAT_DEG
    plus white noise and the given constant biases."""
    lat = math.radians(LAT_DEG)
    heading = rng.uniform(-math.pi, math.pi)
    roll, pitch = rng.normal(0.0, math.radians(2.0), 2)
    c_nb = dcm_body_to_ned(roll, pitch, heading).T  # NED -> body
    w = c_nb @ earth_rate_ned_rad_s(lat) + gyro_bias_rad_s
    f = c_nb @ np.array([0.0, 0.0, -normal_gravity_m_s2(lat)]) + accel_bias_m_s2
    sd_w = math.radians(ARW_DEG_RTH) / 60.0 * math.sqrt(rate_hz)  # per sample, rad/s
    sd_f = VRW_M_S_RTH / 60.0 * math.sqrt(rate_hz)
    t = 1000.0 + np.arange(n) / rate_hz
    return (t, w + sd_w * rng.standard_normal((n, 3)), f + sd_f * rng.standard_normal((n, 3)),
            math.degrees(heading))


def one_case(rests: int, duration_s: float, rate_hz: float, gyro_bias_deg_h: float, accel_bias_mg: float,
             seed: int) -> dict:
    rng = np.random.default_rng(seed)
    b_g = gyro_bias_deg_h * DEG_PER_H_TO_RAD_S
    b_a = accel_bias_mg * 1e-3 * 9.80665
    settings = PipelineSettings(
        gyro_bias_deg_h=gyro_bias_deg_h, accel_bias_mg=accel_bias_mg,
        estimate=EstimateSettings(min_rest_s=min(60.0, duration_s / 2), update_interval_s=math.inf),
    )
    n = int(duration_s * rate_hz)
    rows = []
    for _ in range(rests):
        bias_w, bias_f = rng.normal(0.0, 1.0, 3) * b_g, rng.normal(0.0, 1.0, 3) * b_a
        t, w, f, heading = rest_samples(rng, n, rate_hz, bias_w, bias_f)
        p = Pipeline(settings)
        events = p.feed(ImuBatch(t, w, f)) + p.finish()
        fixes = [e.fix for e in events if isinstance(e, FixUpdate) and e.final]
        if not fixes:
            raise SystemExit("bench_efficiency: a rest gave no fix (detector?)")
        fix = max(fixes, key=lambda x: x.samples)
        rows.append((fix.lat_deg - LAT_DEG, (fix.heading_deg - heading + 180.0) % 360.0 - 180.0,
                     fix.sigma_lat_deg, fix.sigma_heading_deg, fix.t_end_s - fix.t_start_s))
    e_lat, e_hdg, s_lat, s_hdg, span = (np.array(c) for c in zip(*rows, strict=True))
    n_rad = math.radians(ARW_DEG_RTH) / 60.0
    bound_lat = np.degrees(n_rad / (EARTH_RATE_RAD_S * np.sqrt(span)))
    bound_hdg = bound_lat / math.cos(math.radians(LAT_DEG))
    return {
        "rms_over_bound": (float(np.sqrt(np.mean((e_lat / bound_lat) ** 2))),
                           float(np.sqrt(np.mean((e_hdg / bound_hdg) ** 2)))),
        "within": {k: (float(np.mean(np.abs(e_lat) <= k * s_lat)), float(np.mean(np.abs(e_hdg) <= k * s_hdg)))
                   for k, _ in WITHIN},
        "span_s": float(np.median(span)),
        "sigma_lat_deg": float(np.median(s_lat)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rests", type=int, default=200)
    ap.add_argument("--duration", type=float, default=300.0, help="rest length, s")
    ap.add_argument("--rate", type=float, default=100.0, help="IMU rate, Hz")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    ok = True
    print(f"{a.rests} rests of {a.duration:g} s at {a.rate:g} Hz, latitude {LAT_DEG:g} deg, "
          f"ARW {ARW_DEG_RTH:g} deg/sqrt(h)")
    print("| case | used span (median) | lat RMS / bound | heading RMS / bound | lat within 1 / 2 sigma "
          "| heading within 1 / 2 sigma |")
    print("|---|---|---|---|---|---|")
    for k, (name, gyro_bias_deg_h, accel_bias_mg) in enumerate(CASES):
        r = one_case(a.rests, a.duration, a.rate, gyro_bias_deg_h, accel_bias_mg, a.seed + k)
        (rl, rh), w1, w2 = r["rms_over_bound"], r["within"][1.0], r["within"][2.0]
        print(f"| {name} | {r['span_s']:.0f} s | {rl:.3f} | {rh:.3f} | {w1[0]:.0%} / {w2[0]:.0%} "
              f"| {w1[1]:.0%} / {w2[1]:.0%} |")
        spread = [3 * math.sqrt(p * (1 - p) / a.rests) for _, p in WITHIN]
        calibrated = all(abs(r["within"][k][i] - p) <= s for (k, p), s in zip(WITHIN, spread, strict=True)
                         for i in (0, 1))
        if gyro_bias_deg_h == 0.0:
            ok &= rl <= RMS_LIMIT and rh <= RMS_LIMIT
        ok &= calibrated
    print("targets: white RMS / bound <= 1.1; within 1 / 2 sigma = 68 % / 95 % (3 binomial spreads):",
          "met" if ok else "NOT met")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
