"""Injection state machine: GPS_INPUT fields as pymavlink decodes them, stop on motion, gating,
retries with back-off on the IMU clock; origin then home against the emulator over real UDP."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from helpers_net import (
    emulator_process,
    emulator_thread,
    free_udp_port,
    imu_tlog,
    make_fix,
    read_record,
    wait_until,
)
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.dialects.v20 import development

from companion.service.inject import (
    MAV_CMD_DO_SET_GLOBAL_ORIGIN,
    Injector,
    InjectSettings,
    gps_input_message,
    parse_modes,
)
from companion.service.link import LinkSettings, MavlinkLink

TARGET = (1, 1)



def roundtrip(msg):
    """Pack with one pymavlink codec and decode with another: what the autopilot would see."""
    tx = mavlink2.MAVLink(None, 1, 191)
    return mavlink2.MAVLink(None).decode(bytearray(msg.pack(tx)))


def ack(command: int, result: int):
    return mavlink2.MAVLink_command_ack_message(command, result, 0, 0, 1, 191)


def steps(t0: float, t1: float, hz: float = 20.0):
    """IMU times on a grid k / hz (exact in binary for hz = 20, 100)."""
    k0, k1 = round(t0 * hz), round(t1 * hz)
    return [k / hz for k in range(k0, k1)]


def test_set_global_origin_id_matches_mavlink_development_xml():
    assert development.MAV_CMD_DO_SET_GLOBAL_ORIGIN == MAV_CMD_DO_SET_GLOBAL_ORIGIN


def test_parse_modes():
    assert parse_modes("origin+home") == {"origin", "home"}
    assert parse_modes("none") == frozenset()
    assert parse_modes("gps_input+external_position") == {"gps_input", "external_position"}
    for bad in ("", "origin+", "gps", "origin+home+moon"):
        with pytest.raises(ValueError, match=r"inject\.mode"):
            parse_modes(bad)


def test_settings_refuse_to_shrink_accuracy():
    with pytest.raises(ValueError, match="accuracy_scale"):
        InjectSettings(accuracy_scale=0.5)


# --- GPS_INPUT ---------------------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(
    lat=st.floats(-89.9, 89.9),
    lon=st.floats(-180.0, 179.9999),
    heading=st.floats(0.0, 359.999),
    sigma_n=st.floats(0.5, 20000.0),
    sigma_e=st.floats(0.5, 20000.0),
    scale=st.floats(1.0, 10.0),
    t=st.floats(0.0, 1e5),
)
def test_gps_input_fields_as_decoded(lat, lon, heading, sigma_n, sigma_e, scale, t):
    fix = make_fix(lat_deg=lat, lon_deg=lon, heading_deg=heading, sigma_north_m=sigma_n, sigma_east_m=sigma_e)
    s = InjectSettings(modes=frozenset({"gps_input"}), accuracy_scale=scale)
    m = roundtrip(gps_input_message(fix, t, s))
    assert m.lat == round(lat * 1e7) and m.lon == round(lon * 1e7)
    assert m.alt == pytest.approx(181.5, abs=1e-4)
    assert m.fix_type == 3
    assert m.ignore_flags == 0  # every field honestly set: nothing hidden
    # 1-sigma horizontal = the larger axis here; float32 on the wire never below it.
    assert m.horiz_accuracy >= max(sigma_n, sigma_e) * scale
    assert m.horiz_accuracy == pytest.approx(max(sigma_n, sigma_e) * scale, rel=1e-6)
    assert m.vert_accuracy >= s.sigma_alt_m
    assert m.speed_accuracy >= s.speed_accuracy_m_s
    assert (m.vn, m.ve, m.vd) == (0.0, 0.0, 0.0)
    assert m.satellites_visible == s.satellites_visible
    assert m.hdop == pytest.approx(min(99.99, m.horiz_accuracy / 2.0), rel=1e-5)
    assert 1 <= m.yaw <= 36000
    # yaw cdeg equals the heading on the circle (0 deg is sent as 36000).
    d = (m.yaw / 100.0 - heading + 180.0) % 360.0 - 180.0
    assert abs(d) <= 0.005 + 1e-9
    assert m.time_usec == round(t * 1e6)


def test_gps_input_altitude_sigma_and_satellites_come_from_the_config():
    from companion.config import ConfigError, parse_config

    cfg = parse_config({"vehicle": {"alt_m": 181.5, "sigma_alt_m": 2.5},
                        "inject": {"mode": "gps_input", "satellites_visible": 0, "accuracy_scale": 2.0}})
    s = InjectSettings.from_config(cfg.inject, cfg.vehicle)
    m = roundtrip(gps_input_message(make_fix(), 10.0, s))
    assert m.satellites_visible == 0 and m.vert_accuracy == pytest.approx(5.0) and m.vert_accuracy >= 5.0
    assert InjectSettings.from_config(parse_config({}).inject).sigma_alt_m == 30.0  # no vehicle section
    with pytest.raises(ConfigError, match=r"inject\.satellites_visible"):
        parse_config({"inject": {"satellites_visible": 300}})
    with pytest.raises(ConfigError, match=r"vehicle\.sigma_alt_m"):
        parse_config({"vehicle": {"sigma_alt_m": 0.0}})


def test_gps_input_vert_accuracy_is_the_fix_altitude_sigma():
    # A barometric altitude (alt_source "barometer") carries its own 1-sigma: GPS_INPUT says so.
    inj = Injector(InjectSettings(modes=frozenset({"gps_input"}), sigma_alt_m=2.5, accuracy_scale=2.0))
    fix = make_fix(alt_m=412.0, sigma_alt_m=123.5, alt_source="barometer")
    m = roundtrip(inj.update(fix, True, 10.0, TARGET).messages[0])
    assert m.alt == pytest.approx(412.0) and m.vert_accuracy >= 247.0
    assert m.vert_accuracy == pytest.approx(247.0, rel=1e-6) and m.vdop == pytest.approx(99.99, rel=1e-5)
    # A fix without its own sigma_alt_m: the configured [vehicle] sigma_alt_m.
    m = roundtrip(gps_input_message(make_fix(), 10.0, inj.s))
    assert m.vert_accuracy == pytest.approx(5.0)


@pytest.mark.parametrize(("heading", "yaw"), [(0.0, 36000), (359.996, 36000), (0.004, 36000), (90.0, 9000)])
def test_gps_input_yaw_north_is_36000(heading, yaw):
    m = roundtrip(gps_input_message(make_fix(heading_deg=heading), 1.0, InjectSettings()))
    assert m.yaw == yaw


def test_gps_input_yaw_unknown_when_heading_poor():
    m = roundtrip(gps_input_message(make_fix(sigma_heading_deg=30.0), 1.0, InjectSettings()))
    assert m.yaw == 0  # 0 = not available


def gps_run(inj: Injector, fix_at, rest_at, t0=0.0, t1=10.0, hz=100.0):
    """Drive update() on an IMU grid; returns (t, outputs) for every step."""
    out = []
    for t in steps(t0, t1, hz):
        out.append((t, inj.update(fix_at(t), rest_at(t), t, TARGET)))
    return out


def test_gps_input_5_hz_on_imu_clock():
    inj = Injector(InjectSettings(modes=frozenset({"gps_input"})))
    fix = make_fix()
    run = gps_run(inj, lambda t: fix, lambda t: True, 0.0, 10.0, hz=100.0)
    times = [t for t, o in run for m in o.messages if m.get_type() == "GPS_INPUT"]
    assert len(times) == 50
    assert np.allclose(np.diff(times), 0.2, atol=1e-9)
    # And on a coarser 20 Hz update grid: still 5.0 Hz, not 4 Hz from float rounding.
    inj2 = Injector(InjectSettings(modes=frozenset({"gps_input"})))
    run2 = gps_run(inj2, lambda t: fix, lambda t: True, 0.0, 10.0, hz=20.0)
    assert sum(1 for _, o in run2 for m in o.messages if m.get_type() == "GPS_INPUT") == 50


def test_gps_input_stops_the_step_motion_is_flagged():
    inj = Injector(InjectSettings(modes=frozenset({"gps_input"})))
    old = make_fix(t_end_s=4.0)
    new = make_fix(t_start_s=7.5, t_end_s=8.0, lat_deg=50.46)
    motion_from, motion_to = 5.0, 7.0

    def fix_at(t):
        return new if t >= 8.0 else old

    def rest_at(t):
        return not (motion_from <= t < motion_to)

    run = gps_run(inj, fix_at, rest_at, 0.0, 10.0, hz=100.0)
    sent = [(t, m) for t, o in run for m in o.messages]
    # Not one message at or after the first moving sample until the new fix (t >= 8).
    assert sent and all(t < motion_from or t >= 8.0 for t, _ in sent)
    assert max(t for t, _ in sent if t < motion_from) >= motion_from - 0.2
    first = next(o for t, o in run if t == motion_from)
    assert not first.messages
    assert any(e.outcome == "stopped" for e in first.events)
    # Back at rest with the old fix: it predates the motion, so nothing is sent.
    reasons = {e.reason for t, o in run if motion_to <= t < 8.0 for e in o.events}
    assert "fix predates the last motion" in reasons
    after = [m for t, m in sent if t >= 8.0]
    assert after and all(m.lat == round(50.46e7) for m in after)


UNUSABLE = [
    (None, "no fix yet"),
    (make_fix(valid=False, reason="consumer MEMS"), "fix invalid: consumer MEMS"),
    (make_fix(sigma_east_m=6000.0), "horizontal 1-sigma 6000 m > max_sigma_m 5000 m"),
    (make_fix(lon_deg=None, sigma_east_m=None), "fix has no longitude"),
    (make_fix(restored=True), "restored fix (from before a restart) is published, not injected"),
]


@pytest.mark.parametrize(("fix", "reason"), [*UNUSABLE, (make_fix(alt_m=None), "fix has no altitude")])
def test_nothing_injected_for_unusable_fixes(fix, reason):
    inj = Injector(InjectSettings(modes=frozenset({"origin", "home", "gps_input"}), max_sigma_m=5000.0))
    outs = [inj.update(fix, True, t, TARGET) for t in steps(0.0, 30.0)]
    assert not [m for o in outs for m in o.messages]
    assert reason in {e.reason for o in outs for e in o.events if e.outcome == "skipped"}


@pytest.mark.parametrize(("fix", "reason"), UNUSABLE)
def test_no_external_position_for_unusable_fixes(fix, reason):
    inj = Injector(InjectSettings(modes=frozenset({"external_position"}), max_sigma_m=5000.0))
    outs = [inj.update(fix, True, t, TARGET) for t in steps(0.0, 10.0)]
    assert not [m for o in outs for m in o.messages]
    assert reason in {e.reason for o in outs for e in o.events}


def test_external_position_without_altitude():
    inj = Injector(InjectSettings(modes=frozenset({"external_position", "gps_input"})))
    o = inj.update(make_fix(alt_m=None), True, 41.0, TARGET)
    assert [m.get_type() for m in o.messages] == ["COMMAND_INT"]


def test_nothing_without_autopilot_or_while_moving():
    inj = Injector(InjectSettings(modes=frozenset({"origin", "gps_input"})))
    assert not inj.update(make_fix(), True, 50.0, None).messages
    assert not inj.update(make_fix(), False, 50.1, TARGET).messages


# --- origin / home -----------------------------------------------------------------------------


def test_origin_retries_back_off_then_fallback_then_no_answer():
    """No answer at all: 611 at t0 + 0, 1, 3, 7, 15 (delays 1, 2, 4, 8), then message 48 on the
    same schedule, then 'no_answer'. Times are IMU seconds."""
    s = InjectSettings(modes=frozenset({"origin"}))
    inj = Injector(s)
    fix = make_fix()
    sent = []
    events = []
    for t in steps(100.0, 200.0):
        o = inj.update(fix, True, t, TARGET)
        sent += [(t, m) for m in o.messages]
        events += o.events
    sched = np.concatenate([[0.0], np.cumsum(s.retry_delays_s)])
    cmd = [t for t, m in sent if m.get_type() == "COMMAND_INT"]
    msg48 = [t for t, m in sent if m.get_type() == "SET_GPS_GLOBAL_ORIGIN"]
    assert np.allclose(cmd, 100.0 + sched)
    t_fallback = 100.0 + sched[-1] + s.retry_delays_s[-1]
    assert np.allclose(msg48, t_fallback + sched)
    assert all(m.command == MAV_CMD_DO_SET_GLOBAL_ORIGIN for t, m in sent if m.get_type() == "COMMAND_INT")
    outcomes = [e.outcome for e in events]
    assert outcomes.count("retry") == 2 * (s.max_tries - 1)
    assert "fallback" in outcomes and outcomes[-1] == "no_answer"
    assert inj.origin_state == "no_answer"
    assert inj.counters["retries"] == 2 * (s.max_tries - 1)
    assert inj.counters["commands_sent"] == 2 * s.max_tries


def test_origin_payload_decoded():
    inj = Injector(InjectSettings(modes=frozenset({"origin"})))
    fix = make_fix(lon_deg=210.5)  # config allows 0..360: sent wrapped to -149.5
    (m,) = inj.update(fix, True, 50.0, TARGET).messages
    d = roundtrip(m)
    assert d.command == 611 and d.frame == mavlink2.MAV_FRAME_GLOBAL
    assert (d.target_system, d.target_component) == TARGET
    assert d.x == round(fix.lat_deg * 1e7) and d.y == round(-149.5 * 1e7)
    assert d.z == pytest.approx(181.5)


def test_origin_unsupported_falls_back_and_is_confirmed():
    inj = Injector(InjectSettings(modes=frozenset({"origin"})))
    fix = make_fix()
    inj.update(fix, True, 50.0, TARGET)
    ev = inj.on_message(ack(611, mavlink2.MAV_RESULT_UNSUPPORTED), 50.05)
    assert [e.outcome for e in ev] == ["fallback"]
    (m,) = inj.update(fix, True, 50.1, TARGET).messages
    d = roundtrip(m)
    assert d.get_type() == "SET_GPS_GLOBAL_ORIGIN"
    assert (d.latitude, d.longitude, d.altitude) == (
        round(fix.lat_deg * 1e7),
        round(fix.lon_deg * 1e7),
        181500,
    )
    ev = inj.on_message(
        mavlink2.MAVLink_gps_global_origin_message(d.latitude, d.longitude, d.altitude), 50.11
    )
    assert [e.outcome for e in ev] == ["confirmed"] and inj.origin_state == "confirmed"


def replies(inj: Injector, t0: float, t1: float, answer, fix=None, hz: float = 20.0):
    """Run the injector at rest from t0 to t1; `answer(msg)` gives the autopilot's replies to
    each message sent (fed back 10 ms later). Returns (messages sent, events)."""
    fix = fix or make_fix()
    sent, events = [], []
    for t in steps(t0, t1, hz):
        out = inj.update(fix, True, t, TARGET)
        events += out.events
        for m in out.messages:
            sent.append(roundtrip(m))
            for reply in answer(sent[-1]):
                events += inj.on_message(reply, t + 0.01)
    return sent, events


def px4(msg):
    """What a real PX4 answered (docs/autopilots.md, "Measured on real SITLs")."""
    if msg.get_type() == "COMMAND_INT" and msg.frame != mavlink2.MAV_FRAME_GLOBAL_INT:
        return [ack(msg.command, 9)]  # COMMAND_UNSUPPORTED_MAV_FRAME
    if msg.get_type() in ("COMMAND_INT", "COMMAND_LONG") and msg.command == 611:
        return [ack(611, mavlink2.MAV_RESULT_UNSUPPORTED)]
    if msg.get_type() == "SET_GPS_GLOBAL_ORIGIN":
        return [mavlink2.MAVLink_gps_global_origin_message(msg.latitude, msg.longitude, msg.altitude, 0)]
    if msg.get_type() == "COMMAND_LONG" and msg.command == mavlink2.MAV_CMD_DO_SET_HOME:
        lat, lon, alt = round(msg.param5 * 1e7), round(msg.param6 * 1e7), round(msg.param7 * 1e3)
        home = mavlink2.MAVLink_home_position_message(lat, lon, alt, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
        return [ack(msg.command, mavlink2.MAV_RESULT_ACCEPTED), home]
    return []


@pytest.mark.parametrize("kind", ["px4", ""])
def test_px4_origin_by_message_then_home_whatever_frame_is_tried_first(kind):
    """PX4: 611 unsupported (after the frame rule, when the autopilot's kind is not known),
    then SET_GPS_GLOBAL_ORIGIN confirmed by GPS_GLOBAL_ORIGIN, then home: within 2 s of IMU."""
    inj = Injector(InjectSettings(modes=frozenset({"origin", "home"})))
    inj.autopilot_kind = kind
    sent, events = replies(inj, 50.0, 54.0, px4)
    frames = [m.frame for m in sent if m.get_type() == "COMMAND_INT"]
    if kind == "px4":
        assert frames == [mavlink2.MAV_FRAME_GLOBAL_INT]
    else:
        assert frames == [mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT]
        assert any("COMMAND_UNSUPPORTED_MAV_FRAME in MAV_FRAME_GLOBAL: sending it in "
                   "MAV_FRAME_GLOBAL_INT" in e.reason for e in events)
    assert inj.origin_state == "confirmed" and inj.home_state == "confirmed"
    done = {e.action: e.time_s for e in events if e.outcome == "confirmed"}
    assert done["home"] - 50.0 <= 2.0
    assert inj.frame() == mavlink2.MAV_FRAME_GLOBAL_INT  # learned from the UNSUPPORTED
    assert not any("ENUM_END" in e.reason for e in events)
    # Per link, not per boot: after a reboot the origin goes by message at once.
    inj.update(None, True, 1.0, TARGET)
    (again,) = inj.update(make_fix(t_start_s=0.5, t_end_s=0.9), True, 1.05, TARGET).messages
    assert again.get_type() == "SET_GPS_GLOBAL_ORIGIN"


def test_no_frame_taken_origin_by_message_external_refused():
    inj = Injector(InjectSettings(modes=frozenset({"origin", "external_position"})))

    def nothing_in_any_frame(msg):
        return [ack(msg.command, 9)] if msg.get_type() == "COMMAND_INT" else []

    sent, _ = replies(inj, 50.0, 52.0, nothing_in_any_frame)
    kinds = [(m.get_type(), getattr(m, "frame", None)) for m in sent]
    assert kinds.count(("COMMAND_INT", mavlink2.MAV_FRAME_GLOBAL)) == 2  # 611 and 43003
    assert kinds.count(("COMMAND_INT", mavlink2.MAV_FRAME_GLOBAL_INT)) == 2
    assert ("SET_GPS_GLOBAL_ORIGIN", None) in kinds
    assert inj.frame() is None and inj.ext_state == "refused"
    assert inj.outcomes["external_position"].reason.endswith("COMMAND_UNSUPPORTED_MAV_FRAME")


def test_home_command_int_only_and_cancelled_are_understood():
    inj = Injector(InjectSettings(modes=frozenset({"home"})))
    (m,) = inj.update(make_fix(), True, 50.0, TARGET).messages
    assert m.get_type() == "COMMAND_LONG"
    ev = inj.on_message(ack(m.command, mavlink2.MAV_RESULT_COMMAND_INT_ONLY), 50.01)
    assert "COMMAND_INT_ONLY: sending it as COMMAND_INT" in ev[0].reason
    (m,) = inj.update(make_fix(), True, 50.05, TARGET).messages
    d = roundtrip(m)
    assert d.get_type() == "COMMAND_INT" and d.command == mavlink2.MAV_CMD_DO_SET_HOME
    assert d.x == round(make_fix().lat_deg * 1e7) and d.z == pytest.approx(181.5)
    ev = inj.on_message(ack(d.command, 6), 50.06)
    assert [e.outcome for e in ev] == ["retry"] and "CANCELLED" in ev[0].reason


def test_hold_keeps_a_lost_command_and_its_fix_motion_after_it_does_not():
    """A command lost as an outage began (issue: the valid fix of 490 s of rest was never sent):
    while the pipeline checks the outage nothing goes out, then the retry goes on."""
    inj = Injector(InjectSettings(modes=frozenset({"origin", "gps_input"})))
    fix = make_fix()
    first = inj.update(fix, True, 50.0, TARGET).messages
    assert {m.get_type() for m in first} == {"COMMAND_INT", "GPS_INPUT"}
    held = inj.hold(52.0, "checking an outage")  # 611 lost, the stream stopped for 2 s
    assert not held.messages and "stopped" in [e.outcome for e in held.events]
    assert inj.origin_state == "command"
    again = inj.update(fix, True, 53.0, TARGET).messages  # the rest went on across the outage
    assert {m.get_type() for m in again} == {"COMMAND_INT", "GPS_INPUT"}
    assert inj.counters["retries"] == 1
    inj.hold(60.0, "checking an outage")
    inj.update(fix, False, 61.0, TARGET)  # the check failed: the vehicle may have moved
    assert not inj.update(fix, True, 62.0, TARGET).messages
    assert inj.outcomes["origin"].reason == "fix predates the last motion"


# --- which fix becomes the origin (kept for the whole boot) ------------------------------------

FLOOR_M = 40.0  # what an endless rest reaches
REST_START_S = 10.0


def shrinking_fix(rest_s: float, noise_m2_s: float, floor_m: float = FLOOR_M, **kw):
    """The fix after rest_s of rest when the batch-means part of its variance falls as 1/T above the
    bias floor (companion.nav.fusion.rest_time_to_sigma_s): sigma^2 = floor^2 + noise_m2_s / T."""
    sigma = math.sqrt(floor_m**2 + noise_m2_s / rest_s)
    return make_fix(ellipse_major_m=sigma, ellipse_minor_m=sigma / 3, sigma_north_m=sigma,
                    sigma_east_m=sigma, sigma_floor_m=floor_m, t_start_s=REST_START_S,
                    t_end_s=REST_START_S + rest_s, **kw)  # fmt: skip


def rest_run(inj: Injector, noise_m2_s: float, rests_s, answer=lambda m: [], floor_m: float = FLOOR_M):
    """Each rest_s a new fix at IMU time t_end + 1 s; the autopilot answers via answer(msg).
    Returns [(rest_s, fix, [messages])]."""
    out = []
    for rest_s in rests_s:
        fix = shrinking_fix(rest_s, noise_m2_s, floor_m)
        t = fix.t_end_s + 1.0
        msgs = [roundtrip(m) for m in inj.update(fix, True, t, TARGET).messages]
        for m in msgs:
            for reply in answer(m):
                inj.on_message(reply, t + 0.01)
        out.append((rest_s, fix, msgs))
    return out


def test_origin_waits_past_the_first_valid_fix_until_the_sigma_nears_its_floor():
    """A rest whose 1-sigma shrinks toward a 40 m floor: valid from 10 s on, but the origin goes
    out only at the first fix within 10 % of the floor, i.e. noise / T <= (1.1^2 - 1) floor^2 (the
    1/T model solved for T), long before origin_wait_s; GPS_INPUT follows every fix meanwhile."""
    noise = 20_000.0  # m^2 s: sigma 60 m at 10 s of rest
    crossing_s = noise / ((1.1**2 - 1.0) * FLOOR_M**2)  # 59.5 s
    inj = Injector(InjectSettings(modes=frozenset({"origin", "gps_input"}), origin_wait_s=120.0))
    run = rest_run(inj, noise, [10.0 + k for k in range(80)])
    assert run[0][1].valid and run[0][1].sigma_horizontal_m > 59.0  # the first valid fix...
    origin = [(r, f, m) for r, f, ms in run for m in ms if m.get_type() == "COMMAND_INT"]
    (rest_s, fix, msg), *_ = origin
    assert crossing_s <= rest_s < crossing_s + 1.0  # ...is not the origin: the first one near the floor is
    assert (msg.x, msg.y) == (round(fix.lat_deg * 1e7), round(fix.lon_deg * 1e7))
    assert fix.sigma_horizontal_m <= 1.1 * FLOOR_M < shrinking_fix(rest_s - 1.0, noise).sigma_horizontal_m
    st = inj.status()
    assert st["origin_rule"] == "sigma_floor" and "within 10 % of the 40.0 m" in st["origin_rule_reason"]
    # GPS_INPUT did not wait: one per fix from the first valid one, each with that fix's accuracy
    gps = [(f, m) for _, f, ms in run for m in ms if m.get_type() == "GPS_INPUT"]
    assert len(gps) == len(run) and gps[0][0] is run[0][1]
    assert all(m.horiz_accuracy == pytest.approx(f.sigma_horizontal_m, rel=1e-6) for f, m in gps)


def test_origin_goes_out_when_the_rest_lasts_origin_wait_s():
    """A floor far below reach (noise dominates for hours): the rest's length decides, counted
    from the rest's start (t_start_s), not from its first valid fix."""
    noise = 1e8  # m^2 s: 3.2 km at 10 s, 0.9 km at 120 s, near the 40 m floor only after days
    inj = Injector(InjectSettings(modes=frozenset({"origin"}), origin_wait_s=120.0))
    run = rest_run(inj, noise, [10.0, 60.0, 119.0, 119.999])
    assert not [ms for _, _, ms in run if ms] and inj.status()["origin_rule"] is None
    assert inj.outcomes["origin"].reason.startswith("waiting for a sharper fix (the origin is set once "
                                                    "per boot): until the rest lasts origin_wait_s = 120 s")
    ((_, _, sent),) = rest_run(inj, noise, [120.0])
    assert [m.command for m in sent] == [MAV_CMD_DO_SET_GLOBAL_ORIGIN]
    assert inj.status()["origin_rule"] == "origin_wait_s"
    assert inj.status()["origin_rule_reason"] == "rest of 120.0 s >= origin_wait_s 120 s"
    # origin_wait_s = 0: the first valid fix, as before the rule
    first = Injector(InjectSettings(modes=frozenset({"origin"}), origin_wait_s=0.0))
    assert [r for r, _, ms in rest_run(first, noise, [10.0, 11.0]) if ms] == [10.0, 11.0]  # sent, retried


@settings(max_examples=40, deadline=None)
@given(floor_m=st.floats(0.5, 2000.0), sigma_at_10_s_m=st.floats(1.0, 4900.0), wait_s=st.floats(0.0, 400.0))
def test_the_origin_goes_at_the_first_fix_past_either_rule(floor_m, sigma_at_10_s_m, wait_s):
    """Fixes every second of rest from 10 s (valid: under max_sigma_m), the 1-sigma falling as
    the 1/T model says: the origin goes with the first fix at or past the earlier of origin_wait_s
    and the time the model crosses 1.1 x floor (solved in closed form), never before."""
    sigma0 = max(sigma_at_10_s_m, floor_m * 1.0001)
    noise = (sigma0**2 - floor_m**2) * 10.0
    cross_s = noise / ((1.1**2 - 1.0) * floor_m**2)
    due_s = max(10.0, min(cross_s, wait_s))
    assume(abs(due_s - round(due_s)) > 1e-6 or due_s == 10.0)  # not a float tie at a grid point
    inj = Injector(InjectSettings(modes=frozenset({"origin"}), origin_wait_s=wait_s))
    sent = next((r, f) for k in range(10, 420)
                for r, f, ms in rest_run(inj, noise, [float(k)], floor_m=floor_m) if ms)  # fmt: skip
    assert sent[0] == math.ceil(due_s)
    rule = "sigma_floor" if sent[1].sigma_horizontal_m <= 1.1 * floor_m else "origin_wait_s"
    assert inj.status()["origin_rule"] == rule


@pytest.mark.parametrize("above", [False, True])
def test_the_ten_percent_rule_on_both_sides_of_its_boundary(above):
    from companion.service.inject import ORIGIN_NEAR_FLOOR, origin_rule

    edge = FLOOR_M * (1.0 + ORIGIN_NEAR_FLOOR)
    sigma = np.nextafter(edge, math.inf) if above else edge
    fix = make_fix(ellipse_major_m=sigma, ellipse_minor_m=1.0, sigma_floor_m=FLOOR_M, t_start_s=10.0,
                   t_end_s=30.0)  # fmt: skip
    inj = Injector(InjectSettings(modes=frozenset({"origin"}), origin_wait_s=120.0))
    msgs = inj.update(fix, True, 31.0, TARGET).messages
    assert bool(msgs) is not above
    assert origin_rule(fix, 120.0) == (None if above else (
        "sigma_floor", f"1-sigma {edge:.1f} m is within 10 % of the 40.0 m an endless rest would reach"))
    assert inj.status()["origin_rule"] == (None if above else "sigma_floor")
    # a fix that does not know its floor (older records, a hand-made fix) can only wait
    assert origin_rule(make_fix(ellipse_major_m=1.0, t_start_s=10.0, t_end_s=30.0), 120.0) is None


def test_home_follows_the_origin_then_the_newest_fix_and_motion_starts_the_wait_again():
    """Home waits for the origin (Copter) and then carries the fix of that moment; a drive-off
    before the origin's answer cancels it, and the next rest is judged from its own start."""
    inj = Injector(InjectSettings(modes=frozenset({"origin", "home"}), origin_wait_s=120.0))
    noise = 1e8  # m^2 s: 3.2 km at 10 s, 0.9 km at 120 s, near the 40 m floor only after days
    run = rest_run(inj, noise, [10.0, 50.0, 120.0])
    assert [m.get_type() for _, _, ms in run for m in ms] == ["COMMAND_INT"]  # no home before it
    inj.update(run[-1][1], False, 140.0, TARGET)  # drove off with the origin unanswered
    assert inj.status()["origin_rule"] is None and inj.origin_state == "idle"
    late = make_fix(lat_deg=50.46, ellipse_major_m=900.0, sigma_floor_m=FLOOR_M, t_start_s=150.0,
                    t_end_s=260.0)  # fmt: skip
    assert not inj.update(late, True, 261.0, TARGET).messages  # 110 s of the new rest: wait
    ready = make_fix(lat_deg=50.47, ellipse_major_m=800.0, sigma_floor_m=FLOOR_M, t_start_s=150.0,
                     t_end_s=270.0)  # fmt: skip
    (o,) = inj.update(ready, True, 271.0, TARGET).messages
    assert o.command == MAV_CMD_DO_SET_GLOBAL_ORIGIN and o.x == round(50.47e7)
    inj.on_message(ack(611, mavlink2.MAV_RESULT_ACCEPTED), 271.01)
    inj.on_message(mavlink2.MAVLink_gps_global_origin_message(o.x, o.y, 181500), 271.02)
    newest = make_fix(lat_deg=50.4705, ellipse_major_m=700.0, sigma_floor_m=FLOOR_M, t_start_s=150.0,
                      t_end_s=275.0)  # fmt: skip
    (h,) = inj.update(newest, True, 276.0, TARGET).messages
    assert h.command == mavlink2.MAV_CMD_DO_SET_HOME and h.param5 == pytest.approx(50.4705, abs=1e-5)
    assert inj.status()["origin"] == "confirmed" and inj.status()["origin_rule"] == "origin_wait_s"


def test_origin_wait_s_default_and_range_are_the_configs():
    from companion.config import ConfigError, parse_config

    assert InjectSettings.from_config(parse_config({}).inject).origin_wait_s == 120.0
    with pytest.raises(ConfigError, match=r"inject\.origin_wait_s: -1.0 is outside"):
        parse_config({"inject": {"origin_wait_s": -1.0}})


def test_origin_failed_is_already_set_and_home_checks_the_existing_origin():
    inj = Injector(InjectSettings(modes=frozenset({"origin", "home"})))
    fix = make_fix()  # 1-sigma 1230 m
    inj.update(fix, True, 50.0, TARGET)
    ev = inj.on_message(ack(611, mavlink2.MAV_RESULT_FAILED), 50.05)
    assert [e.outcome for e in ev] == ["origin_already_set"]
    # Home first asks where that origin is.
    (req,) = inj.update(fix, True, 50.1, TARGET).messages
    assert req.command == mavlink2.MAV_CMD_REQUEST_MESSAGE and req.param1 == 49
    # An origin 20 km away (a real GNSS set it?): home is left alone.
    far = mavlink2.MAVLink_gps_global_origin_message(round(50.63e7), round(30.52e7), 150000)
    inj.on_message(far, 50.2)
    out = inj.update(fix, True, 50.25, TARGET)
    assert not out.messages and inj.home_state == "refused"
    assert "origin is" in inj.outcomes["home"].reason


def test_home_after_origin_then_confirmed():
    inj = Injector(InjectSettings(modes=frozenset({"origin", "home"})))
    fix = make_fix()
    (o1,) = inj.update(fix, True, 50.0, TARGET).messages
    assert not inj.update(fix, True, 50.05, TARGET).messages  # home waits for the origin
    inj.on_message(ack(611, mavlink2.MAV_RESULT_ACCEPTED), 50.06)
    inj.on_message(mavlink2.MAVLink_gps_global_origin_message(o1.x, o1.y, 181500), 50.07)
    (h,) = inj.update(fix, True, 50.1, TARGET).messages
    d = roundtrip(h)
    assert d.get_type() == "COMMAND_LONG" and d.command == 179
    assert d.param1 == 0 and math.isnan(d.param4)
    assert d.param5 == pytest.approx(fix.lat_deg, abs=1e-5) and d.param6 == pytest.approx(
        fix.lon_deg, abs=1e-5
    )
    inj.on_message(ack(179, mavlink2.MAV_RESULT_ACCEPTED), 50.12)
    (req,) = inj.update(fix, True, 50.15, TARGET).messages
    assert req.command == mavlink2.MAV_CMD_REQUEST_MESSAGE and req.param1 == 242
    hp = mavlink2.MAVLink_home_position_message(
        round(d.param5 * 1e7), round(d.param6 * 1e7), 181500, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0
    )
    ev = inj.on_message(hp, 50.2)
    assert [e.outcome for e in ev] == ["confirmed"] and inj.home_state == "confirmed"
    assert not [m for t in steps(50.25, 80.0) for m in inj.update(fix, True, t, TARGET).messages]
    # Driving off afterwards: the status keeps "confirmed" for both, not "skipped: vehicle moving".
    out = inj.update(fix, False, 80.1, TARGET)
    assert not out.messages and not [e for e in out.events if e.action in ("origin", "home")]
    assert inj.outcomes["origin"].outcome == inj.outcomes["home"].outcome == "confirmed"


def test_home_failed_is_retried_with_back_off_then_refused():
    s = InjectSettings(modes=frozenset({"home"}))
    inj = Injector(s)
    fix = make_fix()
    sent, acked = [], []
    for t in steps(10.0, 60.0):
        o = inj.update(fix, True, t, TARGET)
        if o.messages:
            sent.append(t)
            acked.append(t + 0.01)  # the answer comes 10 ms later
            inj.on_message(ack(179, mavlink2.MAV_RESULT_FAILED), acked[-1])
    assert len(sent) == s.max_tries
    # Each retry waits its back-off from the refusal: the first 50 ms step after ack + delay.
    wait = np.array(sent[1:]) - np.array(acked[:-1])
    assert np.all(wait >= np.array(s.retry_delays_s)) and np.all(wait < np.array(s.retry_delays_s) + 0.05)
    assert inj.home_state == "refused" and "FAILED" in inj.outcomes["home"].reason


def test_external_position_fields_and_retry_until_accepted():
    inj = Injector(InjectSettings(modes=frozenset({"external_position"})))
    fix = make_fix(t_end_s=40.0)
    (m,) = inj.update(fix, True, 41.0, TARGET).messages
    d = roundtrip(m)
    assert d.command == mavlink2.MAV_CMD_EXTERNAL_POSITION_ESTIMATE and d.frame == mavlink2.MAV_FRAME_GLOBAL
    assert d.param1 == pytest.approx(41.0) and d.param2 == pytest.approx(1.0)
    assert d.param3 >= fix.sigma_horizontal_m and d.param3 == pytest.approx(1230.25)
    assert (d.x, d.y) == (round(fix.lat_deg * 1e7), round(fix.lon_deg * 1e7)) and math.isnan(d.z)
    ev = inj.on_message(ack(43003, mavlink2.MAV_RESULT_FAILED), 41.05)
    assert ev[0].outcome == "retry"
    assert not inj.update(fix, True, 41.5, TARGET).messages  # backing off 1 s
    (m2,) = inj.update(fix, True, 42.05, TARGET).messages
    assert m2.command == 43003
    ev = inj.on_message(ack(43003, mavlink2.MAV_RESULT_ACCEPTED), 42.1)
    assert ev[0].outcome == "accepted" and inj.counters["retries"] == 1
    assert not inj.update(fix, True, 45.0, TARGET).messages  # once per fix
    # A new fix: a new reset, but not more often than external_min_interval_s (5 s).
    assert not inj.update(make_fix(t_end_s=44.0), True, 45.9, TARGET).messages
    (m3,) = inj.update(make_fix(t_end_s=46.0), True, 46.5, TARGET).messages
    assert roundtrip(m3).param2 == pytest.approx(0.5)


def test_reboot_starts_over():
    inj = Injector(InjectSettings(modes=frozenset({"origin"})))
    inj.update(make_fix(), True, 50.0, TARGET)
    inj.on_message(ack(611, mavlink2.MAV_RESULT_FAILED), 50.1)
    assert inj.origin_state == "exists"
    out = inj.update(make_fix(t_start_s=0.5, t_end_s=2.0), True, 3.0, TARGET)  # time since boot went back
    assert any(e.outcome == "reset" for e in out.events)
    assert [m.command for m in out.messages] == [611]


# --- against the emulator over real UDP --------------------------------------------------------


def run_service(link: MavlinkLink, inj: Injector, fix_of, until, timeout_s: float):
    """The live loop in miniature: poll, feed answers, update on the IMU clock, send."""
    imu_t = None
    events = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        r = link.poll(0.05)
        hi = r.decode("HIGHRES_IMU")
        if hi.size:
            imu_t = float(hi["time_usec"][-1]) * 1e-6
        if imu_t is None:
            continue
        for m in r.messages:
            events += inj.on_message(m, imu_t)
        out = inj.update(fix_of(imu_t), True, imu_t, link.autopilot)
        events += out.events
        for m in out.messages:
            link.send(m)
        if until():
            return events
    raise AssertionError(f"timed out; events: {[(e.action, e.outcome, e.reason) for e in events]}")


@pytest.fixture(scope="module")
def tlog(tmp_path_factory) -> Path:
    # Long enough that no test needs --loop (a loop sends the IMU clock back: a "reboot").
    return imu_tlog(tmp_path_factory.mktemp("inject") / "imu.tlog", duration_s=30.0, rate_hz=100.0)


def test_origin_then_home_against_emulator(tlog, tmp_path):
    port = free_udp_port()
    rec = tmp_path / "rec.jsonl"
    fix = make_fix()
    link = MavlinkLink(LinkSettings(url=f"udpin:127.0.0.1:{port}", imu_rate_hz=0))
    link.open()  # bound before the autopilot starts talking
    try:
        with emulator_process(tlog, f"udpout:127.0.0.1:{port}", record=rec):
            inj = Injector(InjectSettings(modes=frozenset({"origin", "home"})))
            run_service(link, inj, lambda t: fix, lambda: inj.home_state == "confirmed", 15.0)
            assert inj.origin_state == "confirmed"
            assert inj.autopilot_origin == (round(fix.lat_deg * 1e7), round(fix.lon_deg * 1e7), 181500)
            # A restarted companion: the autopilot keeps its origin (once per boot).
            inj2 = Injector(InjectSettings(modes=frozenset({"origin", "home"})))
            ev = run_service(link, inj2, lambda t: fix, lambda: inj2.home_state == "confirmed", 15.0)
            # FAILED = "origin already set", then GPS_GLOBAL_ORIGIN shows it is at our fix.
            assert "origin_already_set" in [e.outcome for e in ev]
            assert inj2.origin_state == "confirmed"
            got = wait_until(
                lambda: [r for r in read_record(rec) if r["type"] in ("COMMAND_INT", "COMMAND_LONG")], 2
            )
    finally:
        link.close()
    cmds = [(r["type"], r["fields"]["command"]) for r in got if r["fields"]["command"] in (611, 179)]
    # Origin strictly before home, in each run; the emulator saw our exact degE7 values.
    assert cmds[:2] == [("COMMAND_INT", 611), ("COMMAND_LONG", 179)]
    first = next(r for r in got if r["fields"]["command"] == 611)
    assert (first["fields"]["x"], first["fields"]["y"]) == (
        round(fix.lat_deg * 1e7),
        round(fix.lon_deg * 1e7),
    )
    assert first["sysid"] == 1 and first["compid"] == 191


def test_gps_input_against_emulator_stops_on_motion(tlog, tmp_path):
    port = free_udp_port()
    rec = tmp_path / "rec.jsonl"
    fix = make_fix()
    link = MavlinkLink(LinkSettings(url=f"udpin:127.0.0.1:{port}", imu_rate_hz=0))
    link.open()  # bound before the autopilot starts talking
    try:
        with emulator_thread(tlog, f"udpout:127.0.0.1:{port}", record=rec):
            inj = Injector(InjectSettings(modes=frozenset({"gps_input"}), gps_input_rate_hz=20.0))
            motion_t = None
            n_sent = 0
            end = time.monotonic() + 15.0
            while time.monotonic() < end:
                r = link.poll(0.02)
                hi = r.decode("HIGHRES_IMU")
                if not hi.size:
                    continue
                imu_t = float(hi["time_usec"][-1]) * 1e-6
                if n_sent >= 8 and motion_t is None:
                    motion_t = imu_t
                at_rest = motion_t is None
                out = inj.update(fix, at_rest, imu_t, link.autopilot)
                n_sent += sum(link.send(m) for m in out.messages)
                if motion_t is not None and imu_t > motion_t + 0.5:
                    break
            assert motion_t is not None
            got = wait_until(lambda: [r for r in read_record(rec) if r["type"] == "GPS_INPUT"], 2)
    finally:
        link.close()
    assert len(got) == n_sent == 8
    times = [r["fields"]["time_usec"] * 1e-6 for r in got]
    assert max(times) < motion_t  # nothing stamped at or after the motion
    f = got[0]["fields"]
    assert (f["lat"], f["lon"]) == (round(fix.lat_deg * 1e7), round(fix.lon_deg * 1e7))
    assert f["horiz_accuracy"] >= fix.sigma_horizontal_m and f["fix_type"] == 3 and f["ignore_flags"] == 0
    assert f["yaw"] == 1250


def test_external_position_against_emulator_refused_then_accepted_when_dead_reckoning(tlog, tmp_path):
    """ArduPilot's rule (emulated): FAILED unless dead-reckoning; the injector backs off and
    retries, and is ACCEPTED once a GPS stream has stopped for a while."""
    port = free_udp_port()
    fix = make_fix()
    link = MavlinkLink(LinkSettings(url=f"udpin:127.0.0.1:{port}", imu_rate_hz=0))
    s = InjectSettings(modes=frozenset({"external_position"}), retry_delays_s=(0.3, 0.3, 0.3, 0.3))
    inj = Injector(s)
    link.open()  # bound before the autopilot starts talking
    try:
        with emulator_thread(tlog, f"udpout:127.0.0.1:{port}", "--dead-reckoning-after", "0.5"):
            assert wait_until(lambda: link.poll(0.05).autopilot, 5)
            # A short GPS_INPUT burst, then silence: the emulated EKF is dead-reckoning 0.5 s later.
            g = gps_input_message(fix, 1.0, s)
            link.send(g)
            ev = run_service(
                link,
                inj,
                lambda t: fix,
                lambda: inj.ext_state in ("accepted", "refused", "no_answer"),
                10.0,
            )
    finally:
        link.close()
    assert inj.ext_state == "accepted", [(e.outcome, e.reason) for e in ev]


def test_horizontal_sigma_is_never_smaller_than_what_is_known():
    import math

    assert make_fix(ellipse_major_m=math.inf).sigma_horizontal_m == math.inf
    assert make_fix(sigma_north_m=math.nan).sigma_horizontal_m == math.inf  # e.g. restored from JSON
    assert make_fix(sigma_east_m=None).sigma_horizontal_m == math.inf
    assert make_fix().sigma_horizontal_m == 1230.25
    assert make_fix(ellipse_major_m=1500.0).sigma_horizontal_m == 1500.0


@pytest.mark.parametrize(("kind", "words"), [("px4", "PX4 takes home without one"),
                                             ("ardupilot", "Copter sets home only near an origin"),
                                             ("", "Copter sets home only near an origin")])
def test_home_waits_for_the_origin_and_says_why_in_the_autopilots_terms(kind, words):
    """Issue 19.4: the reason home waits named Copter on a PX4 too."""
    inj = Injector(InjectSettings(modes=frozenset({"origin", "home"}), origin_wait_s=1e9))
    inj.autopilot_kind = kind
    inj.update(make_fix(), True, 50.0, TARGET)
    reason = inj.outcomes["home"].reason
    assert reason.startswith("waiting for the origin (") and words in reason
