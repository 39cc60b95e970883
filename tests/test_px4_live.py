"""`companion run` against both personalities of the emulated autopilot (sitl_replay's
`--autopilot ardupilot|px4`), through the lossy relay and on a clean link.

PX4 as docs/autopilots.md records it: COMMAND_INT only in MAV_FRAME_GLOBAL_INT (else result 9), 611
unsupported, the origin by the SET_GPS_GLOBAL_ORIGIN message, home by COMMAND_LONG, EKF2_IMU_CTRL
answered bytewise and, while its bit 0 is set, HIGHRES_IMU with EKF2's bias estimate (the Earth
rate) subtracted. Checked: origin and home confirmed (and within 2 s of IMU time of the first fix
under max_sigma_m on a clean link), and with EKF2_IMU_CTRL = 7 an invalid fix giving the PX4
reason, never the ArduPilot one, and nothing injected.
"""

from __future__ import annotations

import struct

import pytest
from helpers_live import live_config, phase, run_live, simulate_rest, tlog_frames
from helpers_net import read_record

from companion.pipeline import FixUpdate
from companion.service.inject import InjectEvent

pytestmark = pytest.mark.e2e

MODES = {"ardupilot": "origin+home", "px4": "origin+home+external_position"}


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    d = tmp_path_factory.mktemp("px4_live")
    truth, base = simulate_rest(d / "rest.tlog")
    return d, truth, base


def _run(sim, autopilot: str, *emulator_args: str, relay: dict | None = None, record=None,
         speed: float = 10.0):
    d, _, base = sim

    def make_config(port: int):
        return live_config(base, port, inject={"mode": MODES[autopilot]})

    extra = ("--record", str(record)) if record is not None else ()
    return run_live(d / "rest.tlog", make_config, "--autopilot", autopilot, *emulator_args, *extra,
                    relay=relay, speed=speed)


def _outcomes(events):
    return [(e.action, e.outcome) for e in events if isinstance(e, InjectEvent)]


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_origin_and_home_confirmed_through_a_lossy_radio(sim, autopilot):
    args = ("--ekf2-imu-ctrl", "6") if autopilot == "px4" else ()
    relay = {"drop": 0.03, "repeat": 0.01, "delay": 0.01, "seed": 11}
    events, rc = _run(sim, autopilot, *args, relay=relay)
    assert rc == 0
    got = _outcomes(events)
    assert ("origin", "confirmed") in got and ("home", "confirmed") in got, got
    reasons = [e.reason for e in events if isinstance(e, InjectEvent)]
    assert not any("ENUM_END" in r for r in reasons)
    if autopilot == "px4":
        assert ("origin", "fallback") in got  # 611 is not implemented: the message did it


def test_px4_origin_and_home_within_2_s_of_the_first_good_fix(sim, tmp_path):
    _, truth, base = sim
    record = tmp_path / "vehicle.jsonl"
    speed = 4.0  # the 2 s are wall seconds (a service loop takes 0.1 s): 8 s of IMU time here
    events, rc = _run(sim, "px4", "--ekf2-imu-ctrl", "6", record=record, speed=speed)
    assert rc == 0
    max_sigma_m = 5000.0  # the config's default
    good = [e.fix for e in events if isinstance(e, FixUpdate) and e.fix.valid
            and e.fix.sigma_horizontal_m <= max_sigma_m]  # fmt: skip
    assert good, "no fix under max_sigma_m"
    t_fix = good[0].t_end_s
    done = {e.action: e.time_s for e in events
            if isinstance(e, InjectEvent) and e.outcome == "confirmed"}  # fmt: skip
    assert done.keys() >= {"origin", "home"}, _outcomes(events)
    # the fix is known once its last sample has passed the detector's trim (edge_trim_s, 1 s)
    trim_s = base.get("detector", {}).get("edge_trim_s", 1.0)
    for action in ("origin", "home"):
        assert done[action] - (t_fix + trim_s) <= 2.0 * speed, (action, done[action], t_fix)
    print(f"PX4: origin {done['origin'] - t_fix - trim_s:.2f} s, home {done['home'] - t_fix - trim_s:.2f} s "
          f"of IMU time at {speed:g}x after the first fix under max_sigma_m")
    sent = [r for r in read_record(record) if (r["sysid"], r["compid"]) == (1, 191)]
    frames = {r["fields"]["frame"] for r in sent if r["type"] == "COMMAND_INT"}
    assert frames == {6 - 1}  # MAV_FRAME_GLOBAL_INT (5) from the start: the HEARTBEAT said PX4
    assert any(r["type"] == "SET_GPS_GLOBAL_ORIGIN" for r in sent)
    asked = {r["fields"]["param_id"] for r in sent if r["type"] == "PARAM_REQUEST_READ"}
    assert asked <= {"EKF2_IMU_CTRL"}  # never INS_GYR_CAL of a PX4
    assert done["origin"] < phase(truth, "drive_off")["t_start_s"]


@pytest.fixture(scope="module")
def booted_long_ago(tmp_path_factory):
    """The same vehicle at rest since its boot 120 s before the log starts (no taxi): EKF2's bias
    estimate (a 10 s time constant in the emulator) has converged on the Earth rate, as on the
    real PX4 (a bias still converging reads as a slow turn, and no rest is found at all)."""
    d = tmp_path_factory.mktemp("px4_boot")
    truth, base = simulate_rest(d / "rest.tlog", "--boot", "120", "--taxi", "0")
    return d, truth, base


def test_px4_with_ekf2_gyro_bias_estimation_gives_the_px4_reason_and_injects_nothing(booted_long_ago):
    events, rc = _run(booted_long_ago, "px4", "--ekf2-imu-ctrl", "7")
    assert rc == 0
    fixes = [e.fix for e in events if isinstance(e, FixUpdate)]
    assert fixes and not any(f.valid for f in fixes)
    reason = fixes[-1].reason
    assert "EKF2_IMU_CTRL" in reason and "INS_GYR_CAL" not in reason, reason
    sent = [o for o in _outcomes(events) if o[1] in ("sent", "confirmed", "accepted")]
    assert not sent, sent


def test_px4_takes_the_external_position_estimate_without_gnss(sim, tmp_path):
    """GNSS-denied (the log's GPS_RAW_INT removed): PX4's EKF2 resets its position to the estimate
    on the ground without GPS (PX4-Autopilot src/modules/ekf2/EKF2.cpp, emulated)."""
    d, _, base = sim
    denied = tmp_path / "denied.tlog"
    with open(denied, "wb") as f:
        for stamp, raw in tlog_frames(d / "rest.tlog"):
            msg_id = raw[7] | raw[8] << 8 | raw[9] << 16 if raw[0] == 0xFD else raw[5]
            if msg_id != 24:  # GPS_RAW_INT
                f.write(struct.pack(">Q", stamp) + raw)

    def make_config(port: int):
        return live_config(base, port, inject={"mode": "external_position"})

    events, rc = run_live(denied, make_config, "--autopilot", "px4", "--ekf2-imu-ctrl", "6", speed=10.0)
    assert rc == 0
    got = [(e.outcome, e.reason) for e in events
           if isinstance(e, InjectEvent) and e.action == "external_position"]  # fmt: skip
    assert ("accepted", "MAV_CMD_EXTERNAL_POSITION_ESTIMATE ACCEPTED") in got, got
    assert not any(o == "retry" and "FRAME" in r for o, r in got)  # sent in GLOBAL_INT from the start
