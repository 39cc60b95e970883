"""Written tlogs read back with pymavlink (independent decoder) give the same messages, values, stamps.

Also: determinism (same seed, same bytes) and the bundled sample (regenerates byte for byte).
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from geographiclib.geodesic import Geodesic
from helpers_sim import pymavlink_read

from sitl_replay import cli
from sitl_replay.grades import GRADES, grade
from sitl_replay.imu import simulate
from sitl_replay.messages import MessageOptions, to_messages
from sitl_replay.scenario import Scenario
from sitl_replay.tlog import tlog_bytes, write_tlog

DATA = Path(cli.__file__).parent / "data"
REPO = Path(cli.__file__).parent.parent
DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def scenario():
    return Scenario(
        48.45, 30.52, 150.0, 37.0, 1.5, -2.0, stationary_s=12.0, turns_deg=(180.0,), turn_duration_s=4.0,
        taxi_s=4.0, drive_off_s=2.0, boot_s=3.0,
    )  # fmt: skip


@pytest.mark.parametrize("message", ["HIGHRES_IMU", "SCALED_IMU2", "RAW_IMU"])
@pytest.mark.parametrize("mavlink_version", [2, 1])
def test_pymavlink_reads_back_every_message(tmp_path, scenario, message, mavlink_version):
    sim = simulate(scenario, grade("tactical"), 25.0, 4)
    opts = MessageOptions(message=message, gyro_cal=True, mavlink_version=mavlink_version)
    path = tmp_path / "x.tlog"
    truth = write_tlog(path, sim, opts)
    msgs, bad = pymavlink_read(path)
    assert bad == 0
    streams = {s.name: s for s in to_messages(sim, opts)}
    by_type: dict[str, list] = {}
    for m in msgs:
        by_type.setdefault(m.get_type(), []).append(m)
    assert {k: len(v) for k, v in by_type.items()} == {k: len(s.log_time_usec) for k, s in streams.items()}
    # log order, stamps and sender
    stamps = np.array([m._timestamp for m in msgs])
    assert np.all(np.diff(stamps) >= 0)
    for name, s in streams.items():
        got = np.array([m._timestamp for m in by_type[name]])
        np.testing.assert_allclose(got, s.log_time_usec / 1e6, rtol=0, atol=1e-6)
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in msgs} == {(1, 1)}
    # IMU values: pymavlink's float32 / int16 decoding equals the columns written
    imu = by_type[message]
    for field, col in streams[message].fields.items():
        if mavlink_version == 1 and field in ("id", "temperature") and message != "HIGHRES_IMU":
            continue  # MAVLink 1 frames carry no extension fields
        got = np.array([getattr(m, field) for m in imu])
        np.testing.assert_array_equal(got, np.asarray(col).astype(got.dtype), err_msg=field)
    if message == "HIGHRES_IMU":
        gyro_x = np.array([m.xgyro for m in imu], dtype=np.float64)
        expected = (sim.omega_b_rad_s[:, 0] - sim.gyro_cal_offsets_rad_s[0]).astype(np.float32)
        np.testing.assert_array_equal(gyro_x, expected.astype(np.float64))
    # parameters, heartbeat, GNSS truth
    params = {m.param_id: m for m in by_type["PARAM_VALUE"]}
    assert params["INS_GYR_CAL"].param_value == 1.0
    assert params["INS_GYROFFS_Y"].param_value == pytest.approx(sim.gyro_cal_offsets_rad_s[1], rel=1e-6)
    assert params["INS_GYROFFS_Y"].param_type == 9
    hb = by_type["HEARTBEAT"][0]
    assert (hb.type, hb.autopilot) == (2, 3)
    seg = truth["stationary_segments"][1]
    mid_usec = (seg["tlog_start_usec"] + seg["tlog_end_usec"]) / 2
    gps = min(by_type["GPS_RAW_INT"], key=lambda m: abs(m._timestamp * 1e6 - mid_usec))
    assert gps.lat == round(seg["lat_deg"] * 1e7) and gps.lon == round(seg["lon_deg"] * 1e7)
    att = min(by_type["ATTITUDE"], key=lambda m: abs(m._timestamp * 1e6 - mid_usec))
    assert (att.yaw / DEG) % 360 == pytest.approx(217.0, abs=1e-4)  # 37 + 180 after the turn


def test_truth_times_map_between_clocks(tmp_path, scenario):
    sim = simulate(scenario, GRADES["navigation"], 25.0, 4)
    opts = MessageOptions(start_epoch_usec=1_600_000_000_000_000)
    truth = write_tlog(tmp_path / "y.tlog", sim, opts)
    saved = json.loads((tmp_path / "y.truth.json").read_text())
    assert saved == truth
    kinds = [p["kind"] for p in truth["phases"]]
    assert kinds == ["boot", "taxi", "stationary", "turn", "stationary", "drive_off"]
    for p in truth["phases"]:
        assert p["tlog_start_usec"] == 1_600_000_000_000_000 + round((p["t_start_s"] - 3.0) * 1e6)
    msgs, _ = pymavlink_read(tmp_path / "y.tlog")
    imu = [m for m in msgs if m.get_type() == "HIGHRES_IMU"]
    seg = truth["stationary_segments"][0]
    inside = [m for m in imu if seg["tlog_start_usec"] <= round(m._timestamp * 1e6) < seg["tlog_end_usec"]]
    assert len(inside) == seg["samples"]
    assert inside[0].time_usec == round(seg["t_start_s"] * 1e6)
    assert truth["errors"]["gyro_bias_rad_s"] == sim.errors.gyro_bias_rad_s.tolist()
    assert truth["grade"]["gyro_bias_deg_h"] == 0.003 and truth["message"] == "HIGHRES_IMU"


def test_same_seed_same_bytes_different_seed_different_bias(scenario):
    imu = GRADES["navigation"]
    a = tlog_bytes(simulate(scenario, imu, 25.0, 8), MessageOptions())
    b = tlog_bytes(simulate(scenario, imu, 25.0, 8), MessageOptions())
    s9 = simulate(scenario, imu, 25.0, 9)
    c = tlog_bytes(s9, MessageOptions())
    assert a == b
    assert a != c and len(a) == len(c)
    assert np.all(s9.errors.gyro_bias_rad_s != simulate(scenario, imu, 25.0, 8).errors.gyro_bias_rad_s)


def test_bundled_sample_regenerates_byte_for_byte(tmp_path, monkeypatch):
    args = list(cli.SAMPLE_ARGS)
    args[args.index("--out") + 1] = str(tmp_path / "sample_nav.tlog")
    args[args.index("--config-out") + 1] = str(tmp_path / "sample.toml")
    assert cli.main(args) == 0
    assert (tmp_path / "sample_nav.tlog").read_bytes() == (DATA / "sample_nav.tlog").read_bytes()
    assert (tmp_path / "sample_nav.truth.json").read_bytes() == (DATA / "sample_nav.truth.json").read_bytes()
    assert (tmp_path / "sample.toml").read_bytes() == (REPO / "configs" / "sample.toml").read_bytes()


def test_bundled_sample_matches_its_specification():
    truth = json.loads((DATA / "sample_nav.truth.json").read_text())
    assert (DATA / "sample_nav.tlog").stat().st_size <= 3 * 1024 * 1024
    scn = truth["scenario"]
    assert (scn["lat_deg"], scn["lon_deg"], scn["alt_m"], scn["heading_deg"]) == (48.45, 30.52, 150.0, 37.0)
    assert (scn["roll_deg"], scn["pitch_deg"], scn["taxi_s"], scn["drive_off_s"]) == (1.5, -2.0, 20.0, 10.0)
    assert (
        truth["message"] == "HIGHRES_IMU"
        and truth["rate_hz"] == 50.0
        and truth["grade"]["name"] == "navigation"
    )
    (seg,) = truth["stationary_segments"]
    assert seg["t_end_s"] - seg["t_start_s"] == 600.0
    assert truth["command"] == cli.SAMPLE_COMMAND.replace("sitl_replay/data/", "").replace("configs/", "")

    config = tomllib.loads((REPO / "configs" / "sample.toml").read_text())
    nav = GRADES["navigation"]
    assert config["imu"]["gyro_bias_deg_h"] == nav.gyro_bias_deg_h
    assert config["imu"]["accel_bias_mg"] == nav.accel_bias_mg
    (mark,) = config["landmark"]
    inv = Geodesic.WGS84.Inverse(48.45, 30.52, mark["lat_deg"], mark["lon_deg"])
    assert inv["s12"] == pytest.approx(8000.0, abs=1e-3)
    assert mark["bearing_deg"] == pytest.approx((inv["azi1"] - 37.0) % 360.0, abs=1e-9)
    assert 0.0 <= mark["bearing_deg"] < 360.0 and mark["sigma_bearing_deg"] == 0.01


def test_sample_config_loads_with_the_companion_schema():
    config_mod = pytest.importorskip("companion.config")
    cfg = config_mod.load_config(REPO / "configs" / "sample.toml")
    assert cfg.imu.message == "HIGHRES_IMU" and cfg.imu.gyro_bias_deg_h == 0.003
    assert len(cfg.landmark) == 1 and cfg.vehicle.alt_m == 150.0
