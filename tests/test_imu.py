"""IMU ingestion: units, stream separation, clock wraps, duplicates, reboots and gyro offsets."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.stream.imu import (
    IMU_NAMES,
    ImuIngest,
    _gyro_acc_columns,
    _gyro_acc_columns_numpy,
    best_stream,
    distinct_ints,
    offset_param_names,
)
from companion.stream.kernel import KERNEL
from companion.wire.reader import decoded_dtype


def rows(name, n, *, t0=0, dt=10, sysid=1, compid=1, pos0=0, **fields):
    a = np.zeros(n, dtype=decoded_dtype(name))
    a["_pos"] = pos0 + 100 * np.arange(n)  # byte positions in the log
    clock = "time_boot_ms" if "time_boot_ms" in a.dtype.names else "time_usec"
    a[clock] = t0 + dt * np.arange(n)
    a["_sysid"], a["_compid"] = sysid, compid
    a["_log_usec"] = 1_700_000_000_000_000 + 10_000 * np.arange(n)
    for k, v in fields.items():
        a[k] = v
    return a


def params(sysid=1, pos=0, **values):
    a = np.zeros(len(values), dtype=decoded_dtype("PARAM_VALUE"))
    a["_sysid"] = sysid
    a["_pos"] = pos
    a["param_id"] = [k.encode() for k in values]
    a["param_value"] = list(values.values())
    return a


def collect(out):
    return {key.label(): batch for key, _, batch in out}


def test_int16_units_and_float_units():
    ing = ImuIngest()
    out = ing.feed(
        {
            "PARAM_VALUE": params(INS_GYR_CAL=0.0),
            "SCALED_IMU2": rows("SCALED_IMU2", 5, xgyro=3, zacc=-1000),
            "HIGHRES_IMU": rows("HIGHRES_IMU", 5, dt=10_000, xgyro=1e-4, zacc=-9.8),
        }
    )
    got = collect(out + ing.finish())  # finish: the reorder window's last samples
    s2 = got["SCALED_IMU2 from system 1/1"]
    assert s2.omega_b_rad_s[0, 0] == pytest.approx(3e-3) and s2.f_b_m_s2[0, 2] == pytest.approx(-9.80665)
    assert s2.gyro_lsb_rad_s == 1e-3 and s2.t_s[1] - s2.t_s[0] == pytest.approx(0.01)
    hr = got["HIGHRES_IMU from system 1/1"]
    assert hr.omega_b_rad_s[0, 0] == pytest.approx(1e-4, rel=1e-6) and hr.gyro_lsb_rad_s == 0.0
    assert best_stream(ing.streams).message == "HIGHRES_IMU"
    assert best_stream(ing.streams, "SCALED_IMU2").message == "SCALED_IMU2"


def test_streams_are_never_mixed_and_other_systems_ignored():
    ing = ImuIngest()
    a = np.concatenate(
        [
            rows("HIGHRES_IMU", 4, dt=10_000, id=0),
            rows("HIGHRES_IMU", 4, dt=10_000, id=1),
            rows("HIGHRES_IMU", 4, dt=10_000, sysid=7),
        ]
    )
    out = ing.feed({"PARAM_VALUE": params(INS_GYR_CAL=0.0), "HIGHRES_IMU": a}) + ing.finish()
    labels = sorted(collect(out))
    assert labels == ["HIGHRES_IMU from system 1/1", "HIGHRES_IMU id 1 from system 1/1"]
    assert all(len(b) == 4 for _, _, b in out)


def test_clock_duplicates_reordering_wrap_and_reboot():
    ing = ImuIngest()
    ing.feed({"PARAM_VALUE": params(INS_GYR_CAL=0.0)})
    t = np.array([100, 110, 110, 105, 120, 130, 2**32 - 20, 2**32 - 10, 0, 10, 20], dtype=np.int64)
    a = rows("SCALED_IMU", t.size)
    a["time_boot_ms"] = t % 2**32
    out = ing.feed({"SCALED_IMU": a}) + ing.finish()
    t_s = np.concatenate([b.t_s for _, _, b in out])
    c = next(iter(ing.streams.values())).counters
    # the repeat is dropped, the late 105 ms is put back in order
    assert c.duplicates == 1 and c.reordered == 1 and c.backward == 0
    # the jump 130 ms -> 49.7 days is sustained by 5 samples: a gap; the uint32 wrap inside it
    # is unwrapped
    assert c.jumps == 1 and c.wraps == 1 and c.outliers == 0
    assert np.all(np.diff(t_s) > 0) and t_s.shape[0] == 10
    assert t_s[:5] == pytest.approx([0.1, 0.105, 0.11, 0.12, 0.13])
    assert t_s[-1] == pytest.approx((2**32 + 20) / 1e3)
    # a sustained clock far behind is a reboot: a new epoch starts
    ing = ImuIngest()
    ing.feed({"PARAM_VALUE": params(INS_GYR_CAL=0.0), "SCALED_IMU": rows("SCALED_IMU", 10, t0=60_000)})
    later = rows("SCALED_IMU", 6, t0=500)
    out = ing.feed({"SCALED_IMU": later}) + ing.finish()
    # the old boot's reorder window first, then the whole new boot
    assert [epoch for _, epoch, _ in out] == sorted(epoch for _, epoch, _ in out)
    assert {e: sum(len(b) for _, ep, b in out if ep == e) for e in (0, 1)} == {0: 4, 1: 6}
    assert next(iter(ing.streams.values())).counters.reboots == 1


def test_a_lone_wild_stamp_is_an_outlier_not_a_reboot():
    ing = ImuIngest()
    ing.feed({"PARAM_VALUE": params(INS_GYR_CAL=0.0)})
    a = rows("HIGHRES_IMU", 400, t0=50_000_000, dt=5_000)
    good = a["time_usec"].copy()
    a["time_usec"][[100, 200, 300]] = [good[100] + 10_000_000, 0, 2**64 - 1]
    out = ing.feed({"HIGHRES_IMU": a}) + ing.finish()
    assert {epoch for _, epoch, _ in out} == {0}
    t_s = np.concatenate([b.t_s for _, _, b in out])
    keep = np.ones(400, bool)
    keep[[100, 200, 300]] = False
    np.testing.assert_allclose(t_s, good[keep] * 1e-6, rtol=0, atol=1e-9)
    c = next(iter(ing.streams.values())).counters
    assert c.outliers == 3 and c.reboots == 0 and c.jumps == 0


def test_boot_gyro_offsets_are_added_back_once_known():
    ing = ImuIngest()
    held = ing.feed({"HIGHRES_IMU": rows("HIGHRES_IMU", 10, dt=10_000, xgyro=0.0)})
    assert held == []  # waiting for INS_GYR_CAL / INS_GYROFFS_*
    names = offset_param_names(0)
    out = ing.feed(
        {"PARAM_VALUE": params(INS_GYR_CAL=1.0, **{names[0]: 5e-5, names[1]: -2e-5, names[2]: 1e-5})}
    )
    (batch,) = [b for _, _, b in out]
    np.testing.assert_allclose(batch.omega_b_rad_s[0], [5e-5, -2e-5, 1e-5], rtol=1e-6)
    assert "added back" in next(iter(ing.streams.values())).note


def test_unknown_offsets_are_reported_after_the_wait():
    ing = ImuIngest()
    ing.feed({"PARAM_VALUE": params(INS_GYR_CAL=1.0)})
    out = ing.feed({"HIGHRES_IMU": rows("HIGHRES_IMU", 4000, dt=10_000)})  # 40 s > the 30 s wait
    assert out and "cannot be undone" in out[0][2].calibration_note
    assert offset_param_names(1) == ("INS_GYR2OFFS_X", "INS_GYR2OFFS_Y", "INS_GYR2OFFS_Z")


def test_after_a_reboot_only_that_boots_offsets_are_added_back():
    names = offset_param_names(0)
    first = {names[0]: 5e-5, names[1]: -2e-5, names[2]: 1e-5}
    ing = ImuIngest()
    ing.feed({"PARAM_VALUE": params(pos=0, INS_GYR_CAL=1.0, **first)})
    out = ing.feed({"HIGHRES_IMU": rows("HIGHRES_IMU", 100, t0=60_000_000, dt=10_000, pos0=1_000)})
    np.testing.assert_allclose(out[0][2].omega_b_rad_s[0], [5e-5, -2e-5, 1e-5], rtol=1e-6)
    # The autopilot reboots (its clock restarts) and calibrates again: the old offsets are stale.
    out = ing.feed({"HIGHRES_IMU": rows("HIGHRES_IMU", 1000, t0=1_000_000, dt=10_000, pos0=50_000)})
    # only the old boot's last samples (its reorder window) come out: this boot's offsets are
    # not known yet
    assert [(epoch, len(b)) for _, epoch, b in out] == [(0, 4)]
    second = {names[0]: -3e-5, names[1]: 4e-5, names[2]: 2e-5}
    out = ing.feed({"PARAM_VALUE": params(pos=200_000, **second)})
    ((_, epoch, batch),) = out
    assert epoch == 1
    np.testing.assert_allclose(batch.omega_b_rad_s[0], [-3e-5, 4e-5, 2e-5], rtol=1e-6)
    # Without new offsets the new boot's Earth rate is reported as removed, never the old ones.
    ing = ImuIngest()
    ing.feed({"PARAM_VALUE": params(pos=0, INS_GYR_CAL=1.0, **first)})
    ing.feed({"HIGHRES_IMU": rows("HIGHRES_IMU", 100, t0=60_000_000, dt=10_000, pos0=1_000)})
    out = ing.feed({"HIGHRES_IMU": rows("HIGHRES_IMU", 4000, t0=1_000_000, dt=10_000, pos0=50_000)})
    new_boot = [b for _, epoch, b in out if epoch == 1]
    assert new_boot and all(b.omega_b_rad_s[0, 0] == 0.0 for b in new_boot)
    assert "cannot be undone" in new_boot[0].calibration_note


@pytest.mark.parametrize("old_boot_params", [False, True])
def test_a_reboot_inside_one_chunk_keeps_each_boots_offsets(old_boot_params):
    # One chunk holds the end of a boot whose samples wait for offsets, the reboot, and the new
    # boot's calibration: the old samples must never get the new boot's offsets.
    names = offset_param_names(0)
    old = {names[0]: 5e-5, names[1]: -2e-5, names[2]: 1e-5}
    new = {names[0]: -3e-5, names[1]: 4e-5, names[2]: 2e-5}
    ing = ImuIngest()
    ing.feed({"PARAM_VALUE": params(pos=0, INS_GYR_CAL=1.0)})
    before = rows("HIGHRES_IMU", 100, t0=60_000_000, dt=10_000, pos0=1_000)
    after = rows("HIGHRES_IMU", 100, t0=1_000_000, dt=10_000, pos0=50_000)
    pv = [params(pos=200_000, **new)]
    if old_boot_params:
        pv.insert(0, params(pos=20_000, **old))
    out = ing.feed({"HIGHRES_IMU": np.concatenate([before, after]), "PARAM_VALUE": np.concatenate(pv)})
    by_epoch = {epoch: b for _, epoch, b in out}
    np.testing.assert_allclose(by_epoch[1].omega_b_rad_s[0], list(new.values()), rtol=1e-6)
    if old_boot_params:
        np.testing.assert_allclose(by_epoch[0].omega_b_rad_s[0], list(old.values()), rtol=1e-6)
    else:
        assert by_epoch[0].omega_b_rad_s[0].tolist() == [0.0, 0.0, 0.0]
        assert "cannot be undone" in by_epoch[0].calibration_note


@pytest.mark.parametrize("message", sorted(IMU_NAMES))
def test_gyro_acc_columns_equal_field_by_field_with_the_kernel_and_without(message):
    rng = np.random.default_rng(3)
    rows = np.zeros(7, dtype=decoded_dtype(message))
    names = ("xgyro", "ygyro", "zgyro", "xacc", "yacc", "zacc")
    for name in names:
        kind = rows.dtype.fields[name][0]
        rows[name] = rng.normal(size=7) * 100 if kind.kind == "f" else rng.integers(-32768, 32768, 7)
    for view in (rows, rows[::2], rows[:0]):  # contiguous (one strided pass), strided, empty
        want = np.stack([view[n].astype(np.float64) for n in names], axis=1).reshape(-1, 6)
        got = _gyro_acc_columns(view)
        assert got.shape == (len(view), 6) and got.tobytes() == want.tobytes()
        ref = np.full((len(view), 6), np.nan)
        _gyro_acc_columns_numpy(view, ref)
        assert ref.tobytes() == want.tobytes()
        if KERNEL.available:
            out = np.full((len(view) + 2, 6), np.nan)
            prev = KERNEL.use(True)
            try:
                _gyro_acc_columns(view, out[2:])  # into place, behind held rows
            finally:
                KERNEL.use(prev)
            assert out[2:].tobytes() == want.tobytes() and np.isnan(out[:2]).all()


@pytest.mark.skipif(not KERNEL.available, reason="the compiled kernel is not built")
def test_the_columns_kernel_refuses_what_it_cannot_read():
    rows = np.zeros(4, dtype=decoded_dtype("HIGHRES_IMU"))
    offs = tuple(rows.dtype.fields[n][1] for n in ("xgyro", "ygyro", "zgyro", "xacc", "yacc", "zacc"))
    out = np.zeros((4, 6))
    for args in [(rows, offs, "d", out), (rows, offs, "f", np.zeros((4, 5))),
                 (rows, offs, "f", np.zeros((4, 6), np.float32)), (rows, (0, 0, 0, 0, 0, 10_000), "f", out),
                 (rows, (-1, 0, 0, 0, 0, 0), "f", out), (rows[:3], offs, "f", out)]:
        with pytest.raises(ValueError):
            KERNEL.module.columns(*args)
    with pytest.raises((ValueError, BufferError)):
        KERNEL.module.columns(rows, offs, "f", np.zeros((6, 4)).T)  # not C-contiguous
    with pytest.raises((ValueError, BufferError)):
        KERNEL.module.columns(rows, offs, "f", np.frombuffer(bytes(192), np.float64).reshape(4, 6))


def px4_int_param(name, value, sysid=1, pos=0):
    """A PARAM_VALUE as PX4 sends an int32: its bytes in the float field (docs/autopilots.md)."""
    import struct

    a = params(sysid, pos, **{name: struct.unpack("<f", struct.pack("<i", value))[0]})
    a["param_type"] = 6  # MAV_PARAM_TYPE_INT32
    return a


def heartbeat(autopilot, sysid=1):
    a = np.zeros(1, dtype=decoded_dtype("HEARTBEAT"))
    a["_sysid"], a["autopilot"], a["type"] = sysid, autopilot, 2  # a quadrotor
    return a


@pytest.mark.parametrize("ctrl, removed", [(7, True), (6, False), (1, True), (0, False)])
def test_px4_ekf2_bias_subtraction_is_read_from_ekf2_imu_ctrl(ctrl, removed):
    ing = ImuIngest()
    out = ing.feed({"HEARTBEAT": heartbeat(12), "PARAM_VALUE": px4_int_param("EKF2_IMU_CTRL", ctrl),
                    "HIGHRES_IMU": rows("HIGHRES_IMU", 8, dt=20_000)}) + ing.finish()
    assert ing.params[(1, "EKF2_IMU_CTRL")][-1][0] == ctrl  # bytewise, not 9.8e-45
    batch = collect(out)["HIGHRES_IMU from system 1/1"]
    assert batch.autopilot == "px4" and sum(len(b) for _, _, b in out) == 8
    stream = next(iter(ing.streams.values()))
    assert f"EKF2_IMU_CTRL={ctrl}" in stream.note and "INS_GYR_CAL" not in stream.note
    if removed:
        assert "clear bit 0 of EKF2_IMU_CTRL" in batch.calibration_note
    else:
        assert batch.calibration_note == ""


def test_px4_does_not_wait_for_ardupilot_parameters():
    """PX4 never answers INS_GYR_CAL: its stream waits for EKF2_IMU_CTRL only, and an ArduPilot
    parameter name from a PX4 means nothing."""
    ing = ImuIngest()
    first = ing.feed({"HEARTBEAT": heartbeat(12), "PARAM_VALUE": params(INS_GYR_CAL=0.0),
                      "HIGHRES_IMU": rows("HIGHRES_IMU", 8, dt=20_000)})
    assert first == []  # held: EKF2_IMU_CTRL decides
    out = ing.feed({"PARAM_VALUE": px4_int_param("EKF2_IMU_CTRL", 7, pos=5_000)}) + ing.finish()
    batch = collect(out)["HIGHRES_IMU from system 1/1"]
    assert "EKF2_IMU_CTRL=7" in batch.calibration_note


def test_ardupilot_integer_parameters_are_cast_not_bytewise():
    ing = ImuIngest()
    a = params(INS_GYR_CAL=1.0)
    a["param_type"] = 2  # MAV_PARAM_TYPE_INT8, the value cast to float (ArduPilot)
    ing.feed({"HEARTBEAT": heartbeat(3), "PARAM_VALUE": a})
    assert ing.params[(1, "INS_GYR_CAL")][-1][0] == 1.0


def test_which_parameters_are_asked_of_each_autopilot():
    from companion.autopilot import ARDUPILOT_GYRO_PARAMS, params_to_ask

    assert params_to_ask("px4", {}) == ["EKF2_IMU_CTRL"]  # PX4 does not answer INS_GYR_CAL
    assert params_to_ask("px4", {"EKF2_IMU_CTRL": 7.0}) == []
    assert params_to_ask("px4", {"INS_GYR_CAL": 0.0}) == ["EKF2_IMU_CTRL"]
    assert params_to_ask("ardupilot", {}) == list(ARDUPILOT_GYRO_PARAMS)
    assert params_to_ask("ardupilot", {"INS_GYR_CAL": 0.0}) == []  # no offsets needed
    assert params_to_ask("ardupilot", {"INS_GYR_CAL": 1.0}) == list(ARDUPILOT_GYRO_PARAMS[1:])
    assert params_to_ask("", {}) == ["EKF2_IMU_CTRL", *ARDUPILOT_GYRO_PARAMS]


@given(st.lists(st.integers(-(2**40), 2**40), max_size=60) | st.lists(st.integers(0, 300), max_size=60),
       st.sampled_from([np.int64, np.uint8, np.uint16]))
def test_distinct_ints_is_the_sorted_set_of_values(values, dtype):
    """distinct_ints (which avoids np.unique and its numpy.ma import) against Python's own set."""
    info = np.iinfo(dtype)
    values = [v for v in values if info.min <= v <= info.max]
    assert distinct_ints(np.array(values, dtype=dtype)) == sorted(set(values))
