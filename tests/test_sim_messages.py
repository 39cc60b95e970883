"""Message columns as ArduPilot sends them: int16 truncation and saturation, units, clocks, gyro cal."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.nav.constants import earth_rate_ned_rad_s
from companion.nav.rotation import dcm_body_to_ned
from sitl_replay.grades import grade
from sitl_replay.imu import simulate
from sitl_replay.messages import (
    MessageOptions,
    log_time_usec,
    scaled_accel_mg,
    scaled_gyro_mrad_s,
    scaled_temperature_cdeg,
    to_int16_trunc,
    to_messages,
)
from sitl_replay.scenario import Scenario

DEG = math.pi / 180.0


def _c_int16(x: float) -> int:
    """C float -> int16 truncates toward zero (Python int() does the same), saturated here."""
    return max(-32768, min(32767, int(x)))


@pytest.mark.parametrize(
    ("value", "expected"),
    [(0.99, 0), (-0.99, 0), (1.7, 1), (-1.7, -1), (32767.9, 32767), (-32768.9, -32768), (4e4, 32767),
     (-4e4, -32768), (0.0, 0)],
)  # fmt: skip
def test_int16_truncates_toward_zero_and_saturates(value, expected):
    assert int(to_int16_trunc(np.array([value]))[0]) == expected


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_int16_matches_c_conversion(x):
    assert int(to_int16_trunc(np.array([x]))[0]) == _c_int16(x)


def test_scaled_units_mrad_s_and_mg():
    # 0.99 mrad/s -> 0, -1.7 mrad/s -> -1 (truncation, not rounding); 40 rad/s saturates
    gyro = scaled_gyro_mrad_s(np.array([0.00099, -0.0017, 0.0025, 40.0, -40.0]))
    assert gyro.tolist() == [0, -1, 2, 32767, -32768]
    assert gyro.dtype == np.int16
    # mG = accel * 1000 / 9.80665 in float32, like ArduPilot's GRAVITY_MSS arithmetic
    accel = np.array([-9.80665, 4.903325, -0.0098, 1000.0])
    expected = [_c_int16(float(np.float32(a) * np.float32(1000.0) / np.float32(9.80665))) for a in accel]
    assert scaled_accel_mg(accel).tolist() == expected
    assert abs(expected[0] + 1000) <= 1 and expected[2] == 0 and expected[3] == 32767
    assert scaled_temperature_cdeg(np.array([35.126, -5.5])).tolist() == [3512, -550]


@pytest.fixture(scope="module")
def small_sim():
    scn = Scenario(48.45, 30.52, 150.0, 37.0, 1.5, -2.0, stationary_s=20.0, taxi_s=4.0, drive_off_s=3.0)
    return simulate(scn, grade("tactical"), 50.0, 3)


@pytest.mark.parametrize("message", ["SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "RAW_IMU"])
def test_int16_messages_carry_truncated_scaled_readings(small_sim, message):
    streams = {s.name: s for s in to_messages(small_sim, MessageOptions(message=message))}
    imu = streams[message]
    f = small_sim.f_b_m_s2
    w = small_sim.omega_b_rad_s
    for k in (0, 137, len(f) - 1):
        for axis, name in enumerate("xyz"):
            acc = float(np.float32(f[k, axis]) * np.float32(1000.0) / np.float32(9.80665))
            assert int(imu.fields[f"{name}acc"][k]) == _c_int16(acc)
            assert int(imu.fields[f"{name}gyro"][k]) == _c_int16(
                float(np.float32(w[k, axis]) * np.float32(1000))
            )
    # level-ish vehicle at rest: z specific force ~ -1000 mG (points up)
    assert -1001 <= int(np.median(imu.fields["zacc"])) <= -995
    if message == "RAW_IMU":
        np.testing.assert_array_equal(imu.fields["time_usec"], small_sim.time_usec)
    else:
        np.testing.assert_array_equal(imu.fields["time_boot_ms"], small_sim.time_usec // 1000)
    assert int(imu.fields["temperature"][0]) == 3500


def test_highres_imu_fields(small_sim):
    streams = {s.name: s for s in to_messages(small_sim, MessageOptions())}
    hr = streams["HIGHRES_IMU"].fields
    np.testing.assert_array_equal(hr["xgyro"], small_sim.omega_b_rad_s[:, 0].astype(np.float32))
    np.testing.assert_array_equal(hr["zacc"], small_sim.f_b_m_s2[:, 2].astype(np.float32))
    assert hr["time_usec"][0] == 10_000_000  # the log starts boot_s = 10 s after boot
    np.testing.assert_array_equal(np.diff(hr["time_usec"].astype(np.int64)), 20_000)
    # ISA pressure at 150 m ~ 995.3 hPa, temperature degC, ArduPilot's bits: accel, gyro, baro
    assert float(hr["abs_pressure"][0]) == pytest.approx(995.33, abs=0.05)
    assert float(hr["temperature"][0]) == pytest.approx(35.0)
    assert int(hr["fields_updated"][0]) == 0x1E3F


def test_clocks_tlog_is_epoch_imu_is_boot(small_sim):
    opts = MessageOptions(start_epoch_usec=1_700_000_000_000_000)
    streams = {s.name: s for s in to_messages(small_sim, opts)}
    imu = streams["HIGHRES_IMU"]
    assert imu.log_time_usec[0] == 1_700_000_000_000_000
    np.testing.assert_array_equal(imu.log_time_usec - imu.log_time_usec[0], small_sim.time_usec - 10_000_000)
    assert log_time_usec(small_sim, opts, np.array([12_000_000]))[0] == 1_700_000_002_000_000
    # side messages at their nominal rates over the 27 s log
    span_s = (small_sim.time_usec[-1] - small_sim.time_usec[0]) / 1e6
    assert len(streams["HEARTBEAT"].log_time_usec) == math.floor(span_s) + 1
    assert len(streams["ATTITUDE"].log_time_usec) == math.ceil(len(small_sim.t_s) / 5)
    assert len(streams["GPS_RAW_INT"].log_time_usec) == math.ceil(len(small_sim.t_s) / 10)


def test_attitude_and_gps_are_the_truth(small_sim):
    streams = {s.name: s for s in to_messages(small_sim, MessageOptions(vehicle="rover"))}
    att = streams["ATTITUDE"].fields
    gps = streams["GPS_RAW_INT"].fields
    rest = small_sim.segment(small_sim.stationary_phases()[0])
    k_att = np.flatnonzero(np.arange(len(small_sim.t_s)) % 5 == 0)
    in_rest = (k_att >= rest.start) & (k_att < rest.stop)
    np.testing.assert_allclose(att["yaw"][in_rest], np.float32(37.0 * DEG), rtol=1e-6)
    np.testing.assert_allclose(att["roll"][in_rest], np.float32(1.5 * DEG), rtol=1e-6)
    assert np.all(att["yawspeed"][in_rest] == 0)
    k_gps = np.arange(0, len(small_sim.t_s), 10)
    at_rest = (k_gps >= rest.start) & (k_gps < rest.stop)
    assert np.all(gps["lat"][at_rest] == 484500000) and np.all(gps["lon"][at_rest] == 305200000)
    assert (
        np.all(gps["alt"] == 150000)
        and np.all(gps["fix_type"] == 3)
        and np.all(gps["satellites_visible"] == 12)
    )
    assert np.all(gps["vel"][at_rest] == 0) and gps["vel"].max() == 300  # 3 m/s taxi
    assert np.all(gps["cog"][at_rest] == 3700)
    assert int(streams["HEARTBEAT"].fields["type"][0]) == 10  # MAV_TYPE_GROUND_ROVER
    assert int(streams["HEARTBEAT"].fields["autopilot"][0]) == 3  # ARDUPILOTMEGA


def test_gyro_cal_emulation_removes_offsets_and_earth_rate():
    """ArduPilot's boot calibration: offsets = boot mean (Earth rate + bias), subtracted later."""
    lat, roll, pitch, heading = 48.45, 1.5, -2.0, 37.0
    scn = Scenario(lat, 30.52, 150.0, heading, roll, pitch, stationary_s=60.0)
    imu = grade("navigation", gyro_bias_instability_deg_h=0.0, gyro_scale_ppm=0.0, gyro_misalign_mrad=0.0)
    sim = simulate(scn, imu, 100.0, 21)
    w_true = dcm_body_to_ned(roll * DEG, pitch * DEG, heading * DEG).T @ earth_rate_ned_rad_s(lat * DEG)
    expected = w_true + sim.errors.gyro_bias_rad_s
    # 1 s of navigation-grade white noise at 100 Hz: sigma of the mean = ARW / sqrt(1 s)
    sigma = 0.002 * DEG / 60.0
    np.testing.assert_allclose(sim.gyro_cal_offsets_rad_s, expected, atol=4 * sigma)
    on = {s.name: s for s in to_messages(sim, MessageOptions(gyro_cal=True))}
    off = {s.name: s for s in to_messages(sim, MessageOptions(gyro_cal=False))}
    gyro_on = np.stack([on["HIGHRES_IMU"].fields[f"{a}gyro"] for a in "xyz"], axis=1).astype(float)
    gyro_off = np.stack([off["HIGHRES_IMU"].fields[f"{a}gyro"] for a in "xyz"], axis=1).astype(float)
    # with the calibration the Earth rate (7e-5 rad/s) is gone from the mean; without it stays
    assert np.all(np.abs(gyro_on.mean(axis=0)) < 4 * sigma + 1e-9)
    np.testing.assert_allclose(
        gyro_off.mean(axis=0), expected, atol=4 * 0.002 * DEG / 60 / math.sqrt(60) + 1e-9
    )

    def params(streams, column):
        fields = streams["PARAM_VALUE"].fields
        return dict(zip(fields["param_id"].tolist(), fields[column], strict=True))

    params_on = params(on, "param_value")
    params_off = params(off, "param_value")
    assert params_on[b"INS_GYR_CAL"] == 1.0 and params_off[b"INS_GYR_CAL"] == 0.0
    for i, axis in enumerate("XYZ"):
        assert params_on[f"INS_GYROFFS_{axis}".encode()] == np.float32(sim.gyro_cal_offsets_rad_s[i])
        assert params_off[f"INS_GYROFFS_{axis}".encode()] == 0.0
    types = params(on, "param_type")
    assert types[b"INS_GYROFFS_X"] == 9  # MAV_PARAM_TYPE_REAL32


def test_int16_gyro_cannot_carry_earth_rate():
    """docs/autopilots.md: 1 mrad/s is 14x the Earth rate, so SCALED_IMU gyros read 0 at rest."""
    sim = simulate(Scenario(45.0, 0.0, 0.0, 90.0, stationary_s=10.0), grade("navigation"), 50.0, 1)
    imu = {s.name: s for s in to_messages(sim, MessageOptions(message="SCALED_IMU2"))}["SCALED_IMU2"]
    for axis in "xyz":
        assert np.all(imu.fields[f"{axis}gyro"] == 0)


@pytest.mark.parametrize(
    "kwargs",
    [{"message": "ATTITUDE"}, {"vehicle": "plane"}, {"start_epoch_usec": -1}, {"mavlink_version": 3}],
)
def test_bad_message_options_raise(kwargs):
    with pytest.raises(ValueError):
        MessageOptions(**kwargs)


def test_gyro_cal_without_boot_rest_is_refused():
    sim = simulate(Scenario(45.0, 0.0, 0.0, 0.0, stationary_s=2.0, boot_s=0.0), grade("ideal"), 50.0, 0)
    assert sim.t_s[0] == 0.0
    with pytest.raises(ValueError, match="boot rest"):
        to_messages(sim, MessageOptions(gyro_cal=True))
