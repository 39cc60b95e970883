"""Lost, repeated, reordered, corrupted and wildly stamped frames change nothing that matters.

A simulated navigation-grade log at 200 Hz with engine vibration (a taxi, one 300 s rest, a drive-off)
is degraded the way real links degrade telemetry (sitl_replay.degrade), replayed, and judged against
the replay of the intact log: one rest per true rest, its span within 2 s, at least 97 % of the
samples that arrived used, and the fix within 0.5 of its own 1-sigma, with the same validity.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from companion.config import load_config
from companion.replay import replay_log
from companion.wire.frames import Stream, encode_tlog
from companion.wire.reader import scan_tlog
from sitl_replay import degrade as dg
from sitl_replay.cli import main as sitl_main

REST_S = 300.0
TAXI_S = 5.0

SCENARIOS = {
    "random loss 1 %": [("drop_random", {"fraction": 0.01})],
    "random loss 5 %": [("drop_random", {"fraction": 0.05})],
    "random loss 20 %": [("drop_random", {"fraction": 0.20})],
    "bursty loss 5 %, bursts of 20": [("drop_bursty", {"mean_loss": 0.05, "mean_burst": 20})],
    "one 10 s outage mid-rest": [("drop_outage", {"duration_s": 10.0})],  # start: mid-rest, below
    "1 % repeats and 1 % swaps": [("repeat_frames", {"fraction": 0.01}),
                                  ("swap_adjacent", {"fraction": 0.01})],
    "0.05 % of bytes flipped": [("flip_bytes", {"fraction": 0.0005})],
    "one wild stamp": [("restamp_wild", {"count_or_fraction": 1})],
    "1 % wild stamps": [("restamp_wild", {"count_or_fraction": 0.01})],
}


@pytest.fixture(scope="module")
def intact(tmp_path_factory):
    d = tmp_path_factory.mktemp("lossy")
    log = d / "nav.tlog"
    assert sitl_main(["simulate", "--out", str(log), "--config-out", str(d / "nav.toml"), "--grade",
                      "navigation", "--duration", str(REST_S), "--rate", "200", "--vibration", "37",
                      "--taxi", str(TAXI_S), "--drive-off", "5", "--seed", "3"]) == 0  # fmt: skip
    cfg = load_config(d / "nav.toml")
    truth = json.loads((d / "nav.truth.json").read_text())
    return log, cfg, replay_log(log, cfg), truth


def arrived_times_s(path: Path) -> np.ndarray:
    """Distinct IMU times (s) of the CRC-valid HIGHRES_IMU frames in a log."""
    arrays, _ = scan_tlog(path, ["HIGHRES_IMU"])
    return np.unique(arrays["HIGHRES_IMU"]["time_usec"].astype(np.int64)) * 1e-6


def test_the_intact_log_has_one_rest_matching_the_truth(intact):
    _, _, result, truth = intact
    (fix,) = result.fixes
    (rest,) = [s for s in truth["stationary_segments"] if s["t_end_s"] - s["t_start_s"] > 60]
    assert abs(fix.t_start_s - rest["t_start_s"]) < 2.0 and abs(fix.t_end_s - rest["t_end_s"]) < 2.0


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_a_degraded_link_gives_the_intact_fix(intact, tmp_path, name):
    log, cfg, clean, truth = intact
    spec = SCENARIOS[name]
    if name.startswith("one 10 s outage"):
        (rest,) = [s for s in truth["stationary_segments"] if s["t_end_s"] - s["t_start_s"] > 60]
        first_usec = int.from_bytes(log.read_bytes()[:8], "big")  # the first record's stamp
        mid_usec = (rest["tlog_start_usec"] + rest["tlog_end_usec"]) / 2
        spec = [("drop_outage", {**spec[0][1], "start_s": (mid_usec - first_usec) * 1e-6 - 5.0})]
    data, report = dg.degrade(log.read_bytes(), spec, seed=11)
    bad = tmp_path / "degraded.tlog"
    bad.write_bytes(data)
    result = replay_log(bad, cfg)
    (ref,) = clean.fixes
    assert len(result.fixes) == 1, f"{name}: {len(result.fixes)} rests, {report}"
    (fix,) = result.fixes
    assert abs(fix.t_start_s - ref.t_start_s) <= 2.0 and abs(fix.t_end_s - ref.t_end_s) <= 2.0
    t = arrived_times_s(bad)
    arrived = int(np.count_nonzero((t >= fix.t_start_s) & (t <= fix.t_end_s)))
    assert fix.samples >= 0.97 * arrived, f"{name}: used {fix.samples} of {arrived}"
    for key, sigma in (("lat_deg", "sigma_lat_deg"), ("lon_deg", "sigma_lon_deg"),
                       ("heading_deg", "sigma_heading_deg")):  # fmt: skip
        d = getattr(fix, key) - getattr(ref, key)
        d = (d + 180.0) % 360.0 - 180.0 if key == "heading_deg" else d
        assert math.isfinite(getattr(ref, sigma)) and abs(d) <= 0.5 * getattr(ref, sigma), (name, key, d)
    assert fix.valid == ref.valid
    # and the summary says what the link did
    clock = result.summary["imu_streams"][result.summary["imu_stream"]]
    pipe = result.summary["pipeline"]
    if name.startswith("one 10 s outage"):
        assert pipe["outages_bridged"] == 1 and pipe["outages_ended_rest"] == 0
    if "wild" in name:
        assert clock["outliers"] == report["restamped"] and clock["reboots"] == 0
    if "repeats" in name:
        # (a pair of a frame and its own repeat swaps into the same order)
        assert clock["duplicates"] == report["repeated"]
        assert clock["reordered"] >= 0.9 * report["swapped_pairs"]
    if "loss" in name:
        assert pipe["samples_filled"] > 0


def test_an_outage_with_arming_reported_in_it_ends_the_rest(intact, tmp_path):
    """The same 10 s outage, but the autopilot's heartbeats in it say armed: the vehicle may
    have moved, the rest ends at the outage and a new one begins after it."""
    log, cfg, _, truth = intact
    (rest,) = [s for s in truth["stationary_segments"] if s["t_end_s"] - s["t_start_s"] > 60]
    records = dg.split_records(log.read_bytes())
    mid_usec = (rest["tlog_start_usec"] + rest["tlog_end_usec"]) // 2
    lo, hi = mid_usec - 5_000_000, mid_usec + 5_000_000
    kept = [r for r in records if not (lo <= r[0] < hi and dg.frame_name(r[1]) == "HIGHRES_IMU")]
    usec = np.arange(lo + 500_000, hi, 1_000_000, dtype=np.int64)
    armed = Stream("HEARTBEAT", usec, {"type": 2, "autopilot": 3, "base_mode": 128 | 1, "system_status": 4,
                                        "mavlink_version": 3})  # fmt: skip
    extra = dg.split_records(encode_tlog([armed]))
    bad = tmp_path / "armed.tlog"
    bad.write_bytes(dg.join_records(sorted(kept + extra, key=lambda r: r[0])))
    result = replay_log(bad, cfg)
    assert result.summary["pipeline"]["outages_ended_rest"] == 1
    first, second = result.fixes
    to_imu_s = rest["t_start_s"] - rest["tlog_start_usec"] * 1e-6  # IMU time - tlog time
    assert first.t_end_s <= lo * 1e-6 + to_imu_s + 0.01  # the samples before the outage only
    assert second.t_start_s >= hi * 1e-6 + to_imu_s  # and a new rest after it
    # without the arming, the same outage is bridged (test_a_degraded_link_gives_the_intact_fix)


# The samples a 3 % lossy relay lost in a live run (tests/test_sighting.py, PX4 personality) from a
# 50 Hz log whose taxi ends in a turn: the fills around the end of the turn followed the level the
# model was fitted on, the rest began on them 0.24 s early, and the latitude came out 0.41 deg off
# with a 48 km 1-sigma (intact: 2.1 km). Kept as it was found.
RELAY_LOSSES_S = (5.22, 6.54, 7.18, 8.98, 9.0, 9.16, 9.5, 9.84, 11.1, 11.48, 11.74, 11.76, 13.06, 13.6, 13.88,
                  14.84, 14.86, 15.18, 15.54, 16.02, 17.6, 17.88, 18.2, 18.26, 18.32, 19.22, 20.42, 22.46,
                  23.56, 24.76, 26.34, 26.48, 26.84, 27.24, 27.84, 29.32, 29.58, 29.68, 31.4, 31.54, 31.66,
                  32.52, 32.66)


def test_samples_lost_as_a_turn_ends_in_a_rest_leave_the_fix_alone(tmp_path):
    from helpers_live import simulate_rest

    from companion.config import parse_config

    _, base = simulate_rest(tmp_path / "rest.tlog")
    base.pop("landmark")
    base["estimate"] = {"min_rest_s": 10.0}
    cfg = parse_config(base)
    lost = {round(t * 1e6) for t in RELAY_LOSSES_S}
    records = dg.split_records((tmp_path / "rest.tlog").read_bytes())
    arrays = [r for r in records
              if not (dg.frame_name(r[1]) == "HIGHRES_IMU" and int.from_bytes(r[1][10:18], "little") in lost)]
    assert len(records) - len(arrays) == len(lost)
    bad = tmp_path / "relay.tlog"
    bad.write_bytes(dg.join_records(arrays))
    (ref,) = replay_log(tmp_path / "rest.tlog", cfg).fixes[-1:]
    (fix,) = replay_log(bad, cfg).fixes[-1:]
    assert abs(fix.lat_deg - ref.lat_deg) <= 0.5 * ref.sigma_lat_deg, (fix.lat_deg, ref.lat_deg)
    assert fix.sigma_north_m <= 1.2 * ref.sigma_north_m
    assert abs(fix.t_start_s - ref.t_start_s) <= 0.5
