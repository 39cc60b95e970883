"""What a lossy link costs, in numbers for the README.

1. Replay: a simulated navigation-grade log at 200 Hz with engine vibration (one rest of --rest-s)
   degraded as real links degrade it (sitl_replay.degrade); per scenario, against the intact log:
   rests found, rest span difference, samples used of those that arrived, and the fix's
   latitude, longitude and heading differences in units of the intact fix's own 1-sigma.
2. Live: the bundled sample streamed at --speed through a lossy UDP relay (0, 3 and 10 % of the
   datagrams lost each way, 1 % repeated, 1 % delayed) to `companion run`: the IMU time from the
   start of the rest to the confirmed EKF origin, median of --repeats runs.

    .venv/bin/python bench/bench_lossy.py [--rest-s 1800] [--repeats 3]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from pathlib import Path

import numpy as np

from companion.config import load_config, parse_config
from companion.replay import replay_log
from companion.service.inject import InjectEvent
from companion.service.run import run_service
from companion.wire.reader import scan_tlog
from sitl_replay import degrade as dg
from sitl_replay.cli import main as sitl_main
from sitl_replay.relay import LossyRelay

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sitl_replay" / "data" / "sample_nav.tlog"
SCENARIOS = {
    "random loss 1 %": [("drop_random", {"fraction": 0.01})],
    "random loss 5 %": [("drop_random", {"fraction": 0.05})],
    "random loss 20 %": [("drop_random", {"fraction": 0.20})],
    "bursty loss 5 %, bursts of 20": [("drop_bursty", {"mean_loss": 0.05, "mean_burst": 20})],
    "one 10 s outage mid-rest": [("drop_outage", {"duration_s": 10.0})],
    "1 % repeats + 1 % swaps": [("repeat_frames", {"fraction": 0.01}), ("swap_adjacent", {"fraction": 0.01})],
    "0.05 % of bytes flipped": [("flip_bytes", {"fraction": 0.0005})],
    "one wild stamp": [("restamp_wild", {"count_or_fraction": 1})],
    "1 % wild stamps": [("restamp_wild", {"count_or_fraction": 0.01})],
}


def replay_table(work: Path, rest_s: float) -> None:
    log = work / "nav.tlog"
    assert sitl_main(["simulate", "--out", str(log), "--config-out", str(work / "nav.toml"), "--grade",
                      "navigation", "--duration", str(rest_s), "--rate", "200", "--vibration", "37",
                      "--taxi", "5", "--drive-off", "5", "--seed", "3"]) == 0  # fmt: skip
    cfg = load_config(work / "nav.toml")
    truth = json.loads((work / "nav.truth.json").read_text())
    (rest,) = [s for s in truth["stationary_segments"] if s["t_end_s"] - s["t_start_s"] > 60]
    data = log.read_bytes()
    mid_s = ((rest["tlog_start_usec"] + rest["tlog_end_usec"]) / 2 - int.from_bytes(data[:8], "big")) * 1e-6
    (ref,) = replay_log(log, cfg).fixes
    print(f"replay: {rest_s:.0f} s rest at 200 Hz, engine vibration at 37 Hz; intact fix "
          f"{ref.samples} samples, 1-sigma lat {ref.sigma_lat_deg:.4f} deg, heading "
          f"{ref.sigma_heading_deg:.4f} deg")
    print(f"{'scenario':32} {'rests':>5} {'span s':>7} {'used %':>7} {'dlat/s':>7} {'dlon/s':>7} "
          f"{'dhdg/s':>7} {'valid':>5} {'s':>5}")
    for name, spec in SCENARIOS.items():
        if spec[0][0] == "drop_outage":
            spec = [("drop_outage", {**spec[0][1], "start_s": mid_s - 5.0})]
        bad = work / "degraded.tlog"
        bad.write_bytes(dg.degrade(data, spec, seed=11)[0])
        t0 = time.perf_counter()
        fixes = replay_log(bad, cfg).fixes
        took = time.perf_counter() - t0
        if len(fixes) != 1:
            print(f"{name:32} {len(fixes):>5}")
            continue
        (fix,) = fixes
        arrays, _ = scan_tlog(bad, ["HIGHRES_IMU"])
        t = np.unique(arrays["HIGHRES_IMU"]["time_usec"].astype(np.int64)) * 1e-6
        arrived = np.count_nonzero((t >= fix.t_start_s) & (t <= fix.t_end_s))
        span = max(abs(fix.t_start_s - ref.t_start_s), abs(fix.t_end_s - ref.t_end_s))
        keys = (("lat_deg", "sigma_lat_deg"), ("lon_deg", "sigma_lon_deg"),
                ("heading_deg", "sigma_heading_deg"))
        d = [(getattr(fix, k) - getattr(ref, k)) / getattr(ref, s) for k, s in keys]
        print(f"{name:32} {1:>5} {span:>7.2f} {100 * fix.samples / arrived:>7.2f} {d[0]:>7.3f} {d[1]:>7.3f} "
              f"{d[2]:>7.3f} {fix.valid == ref.valid!s:>5} {took:>5.2f}")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def origin_after_rest_s(drop: float, speed: float, seed: int) -> float:
    """IMU seconds from the sample's rest onset (its truth) to the confirmed origin, live through
    the relay."""
    port = free_udp_port()
    doc = tomllib.loads((REPO / "configs" / "sample.toml").read_text())
    doc["mavlink"] = {"url": f"udpin:127.0.0.1:{port}", "imu_rate_hz": 50.0}
    doc["zenoh"] = {"enabled": False}
    cfg = parse_config(doc)
    events: list = []
    stop = threading.Event()
    service = threading.Thread(target=run_service, args=(cfg,), kwargs={"stop": stop,
                               "observer": events.append})  # fmt: skip
    service.start()
    try:
        time.sleep(1.0)
        with LossyRelay(("127.0.0.1", 0), ("127.0.0.1", port), drop=drop, repeat=0.01, delay=0.01,
                        seed=seed) as relay:  # fmt: skip
            host, to = relay.listen_address
            subprocess.run([sys.executable, "-m", "sitl_replay", "stream", str(SAMPLE), "--url",
                            f"udpout:{host}:{to}", "--speed", str(speed)], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=600)  # fmt: skip
    finally:
        stop.set()
        service.join(10.0)
    truth = json.loads(SAMPLE.with_name("sample_nav.truth.json").read_text())
    rest_s = next(p["t_start_s"] for p in truth["phases"] if p["kind"] == "stationary")
    confirmed = [e.time_s for e in events if isinstance(e, InjectEvent)
                 and (e.action, e.outcome) == ("origin", "confirmed")]  # fmt: skip
    return confirmed[0] - rest_s if confirmed else math.inf


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rest-s", type=float, default=1800.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--speed", type=float, default=20.0)
    ap.add_argument("--no-live", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        replay_table(Path(tmp), args.rest_s)
    if args.no_live:
        return 0
    print(f"\nlive, bundled sample at {args.speed:g}x through the relay: IMU s from rest to origin confirmed")
    for drop in (0.0, 0.03, 0.10):
        with contextlib.redirect_stderr(None):
            runs = [origin_after_rest_s(drop, args.speed, seed) for seed in range(args.repeats)]
        print(f"loss {drop:4.0%} each way: median {statistics.median(runs):6.1f} s "
              f"(runs: {', '.join(f'{r:.1f}' for r in runs)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
