"""Injection of a fix into the autopilot (EKF origin, home, GPS_INPUT, external position estimate):
a state machine on the IMU clock, fix + at-rest in, MAVLink messages and outcome events out.

No I/O here: the service loop sends Injector.update()'s messages and feeds back the autopilot's
COMMAND_ACK / GPS_GLOBAL_ORIGIN / HOME_POSITION through on_message(). Rules: docs/autopilots.md.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.autopilot import PX4
from companion.fix import Fix
from companion.wire import results as R
from companion.wire.results import result_name

log = logging.getLogger(__name__)

MODES = ("origin", "home", "gps_input", "external_position")
# In MAVLink's development.xml only, not yet in the ardupilotmega dialect pymavlink ships.
MAV_CMD_DO_SET_GLOBAL_ORIGIN = 611
MAV_CMD_EXTERNAL_POSITION_ESTIMATE = mavlink2.MAV_CMD_EXTERNAL_POSITION_ESTIMATE  # 43003
MAV_CMD_DO_SET_HOME = mavlink2.MAV_CMD_DO_SET_HOME  # 179
MAV_CMD_REQUEST_MESSAGE = mavlink2.MAV_CMD_REQUEST_MESSAGE  # 512

# ArduPilot's EKF "good to align" limits for a GPS (docs/autopilots.md): above them GPS_INPUT is ignored.
EKF_MAX_HORIZ_ACCURACY_M = 5.0
# HDOP = sigma_horizontal / sigma_UERE (Misra & Enge, "Global Positioning System", sec. 6.1).
# A 2 m UERE makes ArduPilot's two checks agree: 5 m accuracy <-> HDOP 2.5.
DOP_UERE_M = 2.0
DOP_MAX = 99.99  # the conventional "no geometry" value; ArduPilot keeps hdop * 100 in a uint16
# MAV_CMD_EXTERNAL_POSITION_ESTIMATE param1 wraps; the spec's example: 10 h gives about 1 ms.
TRANSMISSION_TIME_WRAP_S = 36_000.0
# A clock that runs back by more than this means the autopilot rebooted (time since boot).
REBOOT_BACKSTEP_S = 1.0
# COMMAND_INT frames for a location in degE7 (x, y) and metres AMSL (z), in the order tried: a
# real ArduCopter took MAV_FRAME_GLOBAL; a real PX4 takes only MAV_FRAME_GLOBAL_INT and answers 9
# (COMMAND_UNSUPPORTED_MAV_FRAME) to the other (docs/autopilots.md, "Measured on real SITLs").
FRAMES_TRIED = {"": (mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT),
                PX4: (mavlink2.MAV_FRAME_GLOBAL_INT, mavlink2.MAV_FRAME_GLOBAL)}
FRAME_NAMES = {
    mavlink2.MAV_FRAME_GLOBAL: "MAV_FRAME_GLOBAL",
    mavlink2.MAV_FRAME_GLOBAL_INT: "MAV_FRAME_GLOBAL_INT",
}
COMMAND_NAMES = {
    MAV_CMD_DO_SET_GLOBAL_ORIGIN: "MAV_CMD_DO_SET_GLOBAL_ORIGIN",
    MAV_CMD_DO_SET_HOME: "MAV_CMD_DO_SET_HOME",
    MAV_CMD_EXTERNAL_POSITION_ESTIMATE: "MAV_CMD_EXTERNAL_POSITION_ESTIMATE",
}
# The origin (set once per boot) goes out before origin_wait_s when the fix's horizontal 1-sigma
# is within this fraction above its floor (Fix.sigma_floor_m: the T -> inf limit of the 1/T model
# of companion.nav.fusion.rest_time_to_sigma_s): no longer rest could sharpen it by 10 %, while
# the rest may end any moment.
ORIGIN_NEAR_FLOOR = 0.10
# Agreement of a reported origin/home with what we sent: float32 COMMAND_LONG degrees carry
# about 1e-5 deg at 180 deg (24-bit mantissa), i.e. 100 degE7.
MATCH_TOLERANCE_E7 = 200


def parse_modes(mode: str) -> frozenset[str]:
    """'origin+home' -> {'origin', 'home'}; 'none' -> {}. ValueError names what is accepted."""
    if not isinstance(mode, str):
        raise ValueError(f"inject.mode must be a string, got {type(mode).__name__}")
    text = mode.strip()
    if text == "none":
        return frozenset()
    parts = [p.strip() for p in text.split("+")]
    bad = [p for p in parts if p not in MODES]
    if not text or bad:
        raise ValueError(f"inject.mode: {mode!r} must be 'none' or any of {', '.join(MODES)} joined by '+'")
    return frozenset(parts)


@dataclass(frozen=True)
class InjectSettings:
    """[inject]. Times are seconds of the IMU clock (see Injector for why)."""

    modes: frozenset[str] = frozenset({"origin", "home"})
    max_sigma_m: float = 5000.0  # never inject a fix whose horizontal 1-sigma is larger
    accuracy_scale: float = 1.0  # GPS_INPUT accuracies x this: may only make them larger
    gps_input_rate_hz: float = 5.0  # ArduPilot drops the GPS after about 4 s of silence
    # GPS_INPUT vert_accuracy is the fix's own sigma_alt_m ([vehicle] sigma_alt_m with alt_m, the
    # barometer's otherwise); this one only for a fix that carries none (made by hand or before
    # fixes had it), whose altitude can only be the configured one. 30 m: a conservative map figure.
    sigma_alt_m: float = 30.0
    speed_accuracy_m_s: float = 0.1  # at rest by the detector's standard: speed is ~0
    # No satellites are involved. The count only feeds the driver's align check (>= 6); the
    # honest accuracy fields are what keep a km-level fix from being trusted (docs/autopilots.md).
    # [inject] satellites_visible: lower it to keep a vehicle's GPS checks from ever passing.
    satellites_visible: int = 10
    max_sigma_heading_deg: float = 5.0  # send yaw only when known this well, else 0 = unknown
    retry_delays_s: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0)  # waits after try 1..; 5 tries
    external_min_interval_s: float = 5.0  # a new fix resets the EKF position at most this often
    # ArduPilot keeps the first origin for the whole boot: a valid fix becomes it only once its
    # rest has lasted this long (IMU seconds the fix averages, from the rest's start) or its
    # 1-sigma is within ORIGIN_NEAR_FLOOR of its floor. 0 here: the first valid fix (a bare
    # Injector); the service takes [inject] origin_wait_s, whose default and range are the config's.
    origin_wait_s: float = 0.0
    gps_id: int = 0

    def __post_init__(self) -> None:
        bad = set(self.modes) - set(MODES)
        if bad:
            raise ValueError(f"inject.mode: unknown {', '.join(sorted(bad))}; known: {', '.join(MODES)}")
        if not (self.max_sigma_m >= 0 and math.isfinite(self.max_sigma_m)):
            raise ValueError(f"inject.max_sigma_m must be a finite number >= 0, got {self.max_sigma_m}")
        if not (self.accuracy_scale >= 1.0 and math.isfinite(self.accuracy_scale)):
            raise ValueError(
                f"inject.accuracy_scale must be >= 1 (accuracy may only grow), got {self.accuracy_scale}"
            )
        if not 0 < self.gps_input_rate_hz <= 50:
            raise ValueError(f"inject.gps_input_rate_hz must be in (0, 50], got {self.gps_input_rate_hz}")
        if not self.retry_delays_s or any(not d > 0 for d in self.retry_delays_s):
            raise ValueError("inject.retry_delays_s must be positive numbers")
        if not (self.sigma_alt_m > 0 and self.speed_accuracy_m_s > 0):
            raise ValueError("inject.sigma_alt_m and speed_accuracy_m_s must be > 0")
        if not 0 <= self.satellites_visible <= 255:
            raise ValueError("inject.satellites_visible must be 0..255")

    @property
    def max_tries(self) -> int:
        return len(self.retry_delays_s) + 1

    @classmethod
    def from_config(cls, inject_cfg: Any, vehicle_cfg: Any = None, **overrides: Any) -> InjectSettings:
        """From companion.config's InjectConfig (mode, max_sigma_m, gps_input_rate_hz, ...) and
        VehicleConfig (sigma_alt_m: the configured site altitude is as good as its source)."""
        kwargs: dict[str, Any] = {
            "modes": parse_modes(inject_cfg.mode),
            "max_sigma_m": inject_cfg.max_sigma_m,
            "accuracy_scale": inject_cfg.accuracy_scale,
            "gps_input_rate_hz": inject_cfg.gps_input_rate_hz,
            "satellites_visible": inject_cfg.satellites_visible,
            "origin_wait_s": inject_cfg.origin_wait_s,
        }
        if vehicle_cfg is not None:
            kwargs["sigma_alt_m"] = vehicle_cfg.sigma_alt_m
        return cls(**{**kwargs, **overrides})


@dataclass(frozen=True)
class InjectEvent:
    """An outcome for logs and Zenoh. outcome: sent, retry, accepted, confirmed, refused,
    no_answer, origin_already_set, fallback, skipped, started, stopped, warning, reset."""

    time_s: float  # IMU clock
    action: str  # origin, home, gps_input, external_position
    outcome: str
    reason: str
    tries: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "time_s": self.time_s,
            "action": self.action,
            "outcome": self.outcome,
            "reason": self.reason,
            "tries": self.tries,
        }


@dataclass
class InjectOutput:
    messages: list[Any] = field(default_factory=list)
    events: list[InjectEvent] = field(default_factory=list)


def _e7(deg: float) -> int:
    return round(deg * 1e7)


def wrap_lon_deg(lon_deg: float) -> float:
    """Longitude in [-180, 180): degE7 is an int32 (+-214.7 deg), and config allows 0..360."""
    return (lon_deg + 180.0) % 360.0 - 180.0


def f32_at_least(x: float) -> float:
    """The smallest float32 >= x: GPS_INPUT accuracies are float32 on the wire, and plain
    rounding could report a hair less uncertainty than the fix has."""
    y = np.float32(x)
    if float(y) < x:
        y = np.nextafter(y, np.float32(np.inf))
    return float(y)


def _dop(accuracy_m: float) -> float:
    return min(DOP_MAX, max(accuracy_m / DOP_UERE_M, 0.01))


def yaw_cdeg(heading_deg: float) -> int:
    """GPS_INPUT yaw: centidegrees 1..36000, north sent as 36000 because 0 means 'not available'."""
    c = round(heading_deg * 100.0) % 36000
    return 36000 if c == 0 else c


def gps_input_message(fix: Fix, imu_time_s: float, s: InjectSettings) -> Any:
    """GPS_INPUT (232) for a fix at rest: every field set honestly, so no ignore bit (docs/autopilots.md).
    horiz_accuracy is the fix's horizontal 1-sigma (times accuracy_scale >= 1), never less."""
    h_acc = f32_at_least(fix.sigma_horizontal_m * s.accuracy_scale)
    sigma_alt_m = fix.sigma_alt_m if fix.sigma_alt_m is not None else s.sigma_alt_m
    v_acc = f32_at_least(sigma_alt_m * s.accuracy_scale)
    known_heading = math.isfinite(fix.sigma_heading_deg) and fix.sigma_heading_deg <= s.max_sigma_heading_deg
    return mavlink2.MAVLink_gps_input_message(
        time_usec=round(imu_time_s * 1e6),
        gps_id=s.gps_id,
        ignore_flags=0,  # alt, DOPs, velocities (zero: at rest) and all accuracies are given
        time_week_ms=0,
        time_week=0,  # only used when > 0 (docs/autopilots.md): no GNSS time here
        fix_type=3,  # 3D
        lat=_e7(fix.lat_deg),
        lon=_e7(wrap_lon_deg(fix.lon_deg)),
        alt=float(fix.alt_m),  # AMSL, always sent: the ALT ignore bit would leave 0
        hdop=_dop(h_acc),
        vdop=_dop(v_acc),
        vn=0.0,
        ve=0.0,
        vd=0.0,
        speed_accuracy=f32_at_least(s.speed_accuracy_m_s * s.accuracy_scale),
        horiz_accuracy=h_acc,
        vert_accuracy=v_acc,
        satellites_visible=s.satellites_visible,
        yaw=yaw_cdeg(fix.heading_deg) if known_heading else 0,
    )


class _Retry:
    """Tries and back-off of one command on the IMU clock."""

    def __init__(self, delays_s: tuple[float, ...]) -> None:
        self.delays_s = delays_s
        self.tries = 0
        self.next_s: float | None = None  # None: send at the next update

    def due(self, t_s: float) -> bool:
        return self.next_s is None or t_s >= self.next_s

    def exhausted(self) -> bool:
        return self.tries > len(self.delays_s)

    def sent(self, t_s: float) -> None:
        self.tries += 1
        self.next_s = t_s + self.delays_s[min(self.tries - 1, len(self.delays_s) - 1)]

    def backoff(self, t_s: float) -> None:
        """Refused for now (FAILED, TEMPORARILY_REJECTED): wait the current delay, then retry."""
        self.next_s = t_s + self.delays_s[min(max(self.tries - 1, 0), len(self.delays_s) - 1)]


_ACTION = {MAV_CMD_DO_SET_GLOBAL_ORIGIN: "origin", MAV_CMD_DO_SET_HOME: "home",
           MAV_CMD_EXTERNAL_POSITION_ESTIMATE: "external_position"}
_FINAL = frozenset({"confirmed", "accepted", "exists", "refused", "no_answer"})


class Injector:
    """The injection state machine for the configured modes.

    Clock: every time here is the IMU message clock (seconds), including retries and back-off.
    One clock keeps the machine deterministic (a replayed tlog and the live stream behave the
    same, tests need no sleeping); live it is the autopilot's own clock, so it runs at wall rate;
    and when the link dies the IMU clock stops, so no retry is wasted on a dead link. If the
    clock runs back (the autopilot rebooted), everything starts again: origin is per boot.

    Never injected: while moving, an invalid or restored fix, a fix from before the last motion,
    one whose horizontal 1-sigma exceeds max_sigma_m, or with no autopilot locked. While the
    pipeline checks whether the vehicle moved during an outage (hold()), nothing is sent either,
    but nothing is forgotten: a command lost just before resumes its retries if the rest goes on.
    The origin, kept by the autopilot for the whole boot, waits for a fix worth keeping
    (origin_rule: the rest has lasted origin_wait_s, or the 1-sigma is within 10 % of its floor).

    Per link, not per boot (the firmware does not change at a reboot): the COMMAND_INT frame the
    autopilot takes (FRAMES_TRIED, learned from its answers) and whether it lacks
    MAV_CMD_DO_SET_GLOBAL_ORIGIN (then the SET_GPS_GLOBAL_ORIGIN message is used at once).
    """

    def __init__(self, settings: InjectSettings) -> None:
        self.s = settings
        self.counters: dict[str, int] = {
            "gps_input_sent": 0,
            "commands_sent": 0,
            "retries": 0,
            "acks": 0,
        }
        self._last_t: float | None = None
        self.autopilot_kind = ""  # companion.autopilot kind of the locked autopilot ("" unknown)
        self._frame: int | None = None  # the COMMAND_INT frame the autopilot was seen to take
        self._frames_refused: set[int] = set()  # answered COMMAND_UNSUPPORTED_MAV_FRAME
        self._sent_frame: dict[int, int] = {}  # command -> frame of its last COMMAND_INT
        self._origin_via_message = False  # 611 unsupported or unanswered: SET_GPS_GLOBAL_ORIGIN
        self._home_as_int = False  # MAV_CMD_DO_SET_HOME answered COMMAND_INT_ONLY
        self._reset_boot()

    def _reset_boot(self) -> None:
        self.origin_state = "idle"  # idle, command, message, await_origin, + _FINAL
        self.home_state = "idle"  # idle, command, await_home, + _FINAL
        self.ext_state = "idle"  # idle, command, + _FINAL (per fix)
        self._origin_retry = _Retry(self.s.retry_delays_s)
        self._home_retry = _Retry(self.s.retry_delays_s)
        self._ext_retry = _Retry(self.s.retry_delays_s)
        self._request_retry: _Retry | None = None  # REQUEST_MESSAGE for a confirmation
        self._origins_sent: list[tuple[int, int]] = []
        self._told_existing = False  # the existing origin's position was reported
        self._home_sent: list[tuple[int, int]] = []
        self._ext_fix_key: tuple[float, float] | None = None
        self._ext_started_s = -math.inf
        self._gps_streaming = False
        self._gps_next_s: float | None = None
        self._gps_warned = False
        self._last_motion_s = -math.inf
        self.origin_rule: str | None = None  # "sigma_floor" or "origin_wait_s": what sent it (status)
        self.origin_rule_reason = ""  # the same in words, with the numbers
        self._skip_reason: dict[str, str] = {}
        self.autopilot_origin: tuple[int, int, int] | None = None  # as reported (degE7, mm)
        self.autopilot_home: tuple[int, int, int] | None = None
        self.outcomes: dict[str, InjectEvent] = {}  # last outcome per action, for status

    # --- helpers -------------------------------------------------------------------------------

    def _event(
        self, out: InjectOutput, t: float, action: str, outcome: str, reason: str, tries: int = 0
    ) -> None:
        e = InjectEvent(t, action, outcome, reason, tries)
        out.events.append(e)
        if outcome != "sent":
            self.outcomes[action] = e
        level = logging.WARNING if outcome in ("refused", "no_answer", "warning") else logging.INFO
        log.log(level, "inject %s %s: %s", action, outcome, reason)

    def _skip(self, out: InjectOutput, t: float, action: str, reason: str) -> None:
        """A 'skipped' event only when the reason changes, not at every update."""
        if self._skip_reason.get(action) != reason:
            self._skip_reason[action] = reason
            self._event(out, t, action, "skipped", reason)

    def _unusable(
        self, fix: Fix | None, at_rest: bool, target: tuple[int, int] | None, *, need_alt: bool
    ) -> str | None:
        """Why this fix must not be injected now, or None."""
        if not at_rest:
            return "vehicle moving"
        if target is None:
            return "no autopilot locked"
        if fix is None:
            return "no fix yet"
        if fix.restored:
            return "restored fix (from before a restart) is published, not injected"
        if not fix.valid:
            return f"fix invalid: {fix.reason}" if fix.reason else "fix invalid"
        if fix.lon_deg is None or not math.isfinite(fix.lon_deg):
            return "fix has no longitude"
        if not (math.isfinite(fix.lat_deg) and abs(fix.lat_deg) <= 90 and abs(fix.lon_deg) <= 360):
            return f"fix position out of range ({fix.lat_deg}, {fix.lon_deg})"
        sigma = fix.sigma_horizontal_m
        if not math.isfinite(sigma) or sigma > self.s.max_sigma_m:
            return f"horizontal 1-sigma {sigma:.0f} m > max_sigma_m {self.s.max_sigma_m:.0f} m"
        if need_alt and (fix.alt_m is None or not math.isfinite(fix.alt_m)):
            return "fix has no altitude"
        if fix.t_end_s < self._last_motion_s:
            return "fix predates the last motion"
        return None

    @staticmethod
    def _matches(reported: tuple[int, int], sent: list[tuple[int, int]]) -> bool:
        return any(
            abs(reported[0] - a) <= MATCH_TOLERANCE_E7 and abs(reported[1] - b) <= MATCH_TOLERANCE_E7
            for a, b in sent
        )

    def frame(self) -> int | None:
        """The COMMAND_INT frame to use now: the one the autopilot took, else the first of
        FRAMES_TRIED for its kind not refused yet; None when it refused them all."""
        if self._frame is not None:
            return self._frame
        tried = FRAMES_TRIED.get(self.autopilot_kind, FRAMES_TRIED[""])
        return next((f for f in tried if f not in self._frames_refused), None)

    def _location_int(self, target: tuple[int, int], command: int, *params: float) -> Any:
        """A COMMAND_INT with a location (params 1-4, x degE7, y degE7, z) in frame()."""
        frame = self.frame()
        assert frame is not None  # callers check
        self._sent_frame[command] = frame
        return mavlink2.MAVLink_command_int_message(target[0], target[1], frame, command, 0, 0, *params)

    def _frame_answer(self, cmd: int, result: int, out: InjectOutput, t: float) -> bool:
        """Learn the frame from an answer to a COMMAND_INT; True when the answer was only that
        the frame is wrong (COMMAND_UNSUPPORTED_MAV_FRAME) and the command goes again in the next."""
        sent = self._sent_frame.pop(cmd, None)
        if sent is None:
            return False  # not sent as COMMAND_INT (or answered already)
        if result != R.MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME:
            self._frame = sent  # any other answer means the frame was understood
            return False
        self._frames_refused.add(sent)
        if self._frame == sent:
            self._frame = None
        nxt = self.frame()
        if nxt is None:
            return False  # no frame left: the caller treats it as refused
        retry = {MAV_CMD_DO_SET_GLOBAL_ORIGIN: self._origin_retry, MAV_CMD_DO_SET_HOME: self._home_retry,
                 MAV_CMD_EXTERNAL_POSITION_ESTIMATE: self._ext_retry}[cmd]
        retry.next_s = None  # at the next update, in the next frame
        self._event(out, t, _ACTION[cmd], "retry",
                    f"{COMMAND_NAMES[cmd]} {result_name(result)} in {FRAME_NAMES[sent]}: "
                    f"sending it in {FRAME_NAMES[nxt]}", retry.tries)
        return True

    def _request(self, target: tuple[int, int], msg_id: int) -> Any:
        return mavlink2.MAVLink_command_long_message(
            target[0], target[1], MAV_CMD_REQUEST_MESSAGE, 0, float(msg_id), 0, 0, 0, 0, 0, 0
        )

    def _send_cmd(self, out: InjectOutput, t: float, action: str, msg: Any, retry: _Retry, what: str) -> None:
        if retry.tries:
            self.counters["retries"] += 1
        retry.sent(t)
        self.counters["commands_sent"] += 1
        out.messages.append(msg)
        self._event(out, t, action, "retry" if retry.tries > 1 else "sent", what, retry.tries)

    # --- the step function ---------------------------------------------------------------------

    def update(
        self, fix: Fix | None, at_rest: bool, imu_time_s: float, target: tuple[int, int] | None
    ) -> InjectOutput:
        """One step at IMU time imu_time_s: messages to send now, and what happened.

        With at_rest False nothing at all is returned to send (GPS_INPUT stops in this very
        step) and pending retries are cancelled; they start afresh, with a fix of the new rest.
        """
        out = InjectOutput()
        t = float(imu_time_s)
        if self._last_t is not None and t < self._last_t - REBOOT_BACKSTEP_S:
            self._reset_boot()
            self._event(
                out, t, "all", "reset", f"IMU clock went back {self._last_t - t:.1f} s: autopilot rebooted"
            )
        self._last_t = t
        if not at_rest:
            self._on_motion(out, t)
            return out
        modes = self.s.modes
        if "origin" in modes:
            self._step_origin(out, fix, t, target)
        if "home" in modes:
            self._step_home(out, fix, t, target)
        if "gps_input" in modes:
            self._step_gps_input(out, fix, t, target)
        if "external_position" in modes:
            self._step_external(out, fix, t, target)
        return out

    def hold(self, imu_time_s: float, why: str) -> InjectOutput:
        """Send nothing for now, forget nothing: whether the vehicle is still at rest is being
        checked (an outage of the IMU stream). GPS_INPUT stops; pending retries wait, and go on
        at the next update() at rest, or are cancelled by one that says the vehicle moved."""
        out = InjectOutput()
        t = float(imu_time_s)
        self._gps_next_s = None
        if self._gps_streaming:
            self._gps_streaming = False
            self._event(out, t, "gps_input", "stopped", why)
        for action in self.s.modes:
            self._skip(out, t, action, why)
        return out

    def _on_motion(self, out: InjectOutput, t: float) -> None:
        self._last_motion_s = t
        self._gps_next_s = None
        if self._gps_streaming:
            self._gps_streaming = False
            self._event(out, t, "gps_input", "stopped", "vehicle moving")
        # Retries not yet sent are cancelled; a late COMMAND_ACK is still understood.
        if self.origin_state in ("command", "message"):
            self.origin_state = "idle"
            self._origin_retry = _Retry(self.s.retry_delays_s)
            self.origin_rule, self.origin_rule_reason = None, ""  # the next rest decides again
        if self.home_state == "command":
            self.home_state = "idle"
            self._home_retry = _Retry(self.s.retry_delays_s)
        if self.ext_state == "command":
            self.ext_state = "idle"
            self._ext_retry = _Retry(self.s.retry_delays_s)
        self._request_retry = None
        # Origin and home are set once per boot: a final outcome (confirmed, refused, ...) stays
        # the one the status reports; only what is still to be done is held back by the motion.
        pending = {"origin": self.origin_state not in _FINAL, "home": self.home_state not in _FINAL,
                   "gps_input": True, "external_position": True}
        for action in ("origin", "home", "gps_input", "external_position"):
            if action in self.s.modes and pending[action]:
                self._skip(out, t, action, "vehicle moving")

    # --- origin --------------------------------------------------------------------------------

    def _step_origin(
        self, out: InjectOutput, fix: Fix | None, t: float, target: tuple[int, int] | None
    ) -> None:
        st = self.origin_state
        if st in _FINAL:
            return
        if st == "await_origin":
            self._step_confirmation(out, t, target, "origin", mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            return
        why = self._unusable(fix, True, target, need_alt=True)
        if why is not None:
            self._skip(out, t, "origin", why)
            return
        if st == "idle":
            rule = origin_rule(fix, self.s.origin_wait_s)
            if rule is None:
                self._skip(out, t, "origin", (
                    f"waiting for a sharper fix (the origin is set once per boot): until the rest lasts "
                    f"origin_wait_s = {self.s.origin_wait_s:g} s or the 1-sigma is within "
                    f"{ORIGIN_NEAR_FLOOR * 100:g} % of what this rest can reach"))
                return
            self.origin_rule, self.origin_rule_reason = rule
        retry = self._origin_retry
        if not retry.due(t):
            return
        if st == "idle":
            via_message = self._origin_via_message or self.frame() is None
            self.origin_state = st = "message" if via_message else "command"
        if retry.exhausted():
            if st == "command":
                self._fallback_to_message(
                    out, t, f"no answer to MAV_CMD_DO_SET_GLOBAL_ORIGIN after {retry.tries} tries"
                )
                retry = self._origin_retry
            else:
                self.origin_state = "no_answer"
                self._event(
                    out,
                    t,
                    "origin",
                    "no_answer",
                    f"no GPS_GLOBAL_ORIGIN after {retry.tries} SET_GPS_GLOBAL_ORIGIN",
                    retry.tries,
                )
                return
        lat, lon, alt_m = _e7(fix.lat_deg), _e7(wrap_lon_deg(fix.lon_deg)), float(fix.alt_m)
        self._origins_sent.append((lat, lon))
        if self.origin_state == "command":
            # COMMAND_INT: x/y degE7, z metres AMSL, in the frame the autopilot takes (FRAMES_TRIED).
            msg = self._location_int(target, MAV_CMD_DO_SET_GLOBAL_ORIGIN, 0, 0, 0, 0, lat, lon, alt_m)
            what = (f"MAV_CMD_DO_SET_GLOBAL_ORIGIN {fix.lat_deg:.6f} {fix.lon_deg:.6f} {alt_m:.1f} m "
                    f"({FRAME_NAMES[msg.frame]})")
        else:
            # SET_GPS_GLOBAL_ORIGIN (48): degE7 and altitude in mm; never acknowledged.
            msg = mavlink2.MAVLink_set_gps_global_origin_message(
                target[0], lat, lon, round(alt_m * 1000), round(t * 1e6)
            )
            what = f"SET_GPS_GLOBAL_ORIGIN {fix.lat_deg:.6f} {fix.lon_deg:.6f} {alt_m:.1f} m"
        self._send_cmd(out, t, "origin", msg, retry, f"{what}: {self.origin_rule_reason}")

    def _fallback_to_message(self, out: InjectOutput, t: float, why: str) -> None:
        self.origin_state = "message"
        self._origin_via_message = True
        self._origin_retry = _Retry(self.s.retry_delays_s)
        self._event(out, t, "origin", "fallback", f"{why}: trying SET_GPS_GLOBAL_ORIGIN")

    def _origin_reported(self, msg: Any, out: InjectOutput, t: float) -> None:
        self.autopilot_origin = (int(msg.latitude), int(msg.longitude), int(msg.altitude))
        where = f"{msg.latitude * 1e-7:.6f} {msg.longitude * 1e-7:.6f} {msg.altitude * 1e-3:.1f} m"
        if self.origin_state == "confirmed" or "origin" not in self.s.modes:
            return
        if self._matches((int(msg.latitude), int(msg.longitude)), self._origins_sent):
            # Ours, even after a FAILED: an earlier try was taken and its ACK lost.
            self.origin_state = "confirmed"
            self._request_retry = None
            self._event(out, t, "origin", "confirmed", f"GPS_GLOBAL_ORIGIN {where}")
        elif self.origin_state != "exists" or not self._told_existing:
            self._told_existing = True
            self.origin_state = "exists"
            self._request_retry = None
            self._event(out, t, "origin", "origin_already_set", f"the autopilot's origin is {where}")

    # --- home ----------------------------------------------------------------------------------

    def _origin_ready(self) -> bool:
        if "origin" not in self.s.modes:
            return True
        return self.origin_state in ("confirmed", "accepted", "exists")

    def _step_home(
        self, out: InjectOutput, fix: Fix | None, t: float, target: tuple[int, int] | None
    ) -> None:
        st = self.home_state
        if st in _FINAL:
            return
        if "origin" in self.s.modes and self.origin_state in ("refused", "no_answer"):
            self.home_state = "refused"
            self._event(out, t, "home", "refused", f"not sent: the origin was not set ({self.origin_state})")
            return
        if st == "await_home":
            self._step_confirmation(out, t, target, "home", mavlink2.MAVLINK_MSG_ID_HOME_POSITION)
            return
        if not self._origin_ready():
            self._skip(out, t, "home", "waiting for the origin (" + (
                "PX4 takes home without one; sent after it, both come from one fix)"
                if self.autopilot_kind == PX4 else "Copter sets home only near an origin)"))
            return
        why = self._unusable(fix, True, target, need_alt=True)
        if why is not None:
            self._skip(out, t, "home", why)
            return
        if (
            "origin" in self.s.modes
            and self.origin_state == "exists"
            and not self._existing_origin_agrees(out, fix, t, target)
        ):
            return
        retry = self._home_retry
        if not retry.due(t):
            return
        if retry.exhausted():
            self.home_state = "no_answer"
            self._event(out, t, "home", "no_answer", f"no COMMAND_ACK after {retry.tries} tries", retry.tries)
            return
        self.home_state = "command"
        lat_deg, lon_deg, alt_m = fix.lat_deg, wrap_lon_deg(fix.lon_deg), float(fix.alt_m)
        self._home_sent.append((_e7(lat_deg), _e7(lon_deg)))
        if self._home_as_int and self.frame() is not None:
            msg = self._location_int(target, MAV_CMD_DO_SET_HOME, 0, 0, 0, math.nan,
                                     _e7(lat_deg), _e7(lon_deg), alt_m)
        else:
            # COMMAND_LONG (taken by ArduPilot and PX4): param1 0 = use this location, param4
            # yaw NaN = keep, param5/6/7 lat/lon/alt.
            msg = mavlink2.MAVLink_command_long_message(
                target[0], target[1], MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, math.nan, lat_deg, lon_deg, alt_m
            )
        self._send_cmd(
            out, t, "home", msg, retry, f"MAV_CMD_DO_SET_HOME {lat_deg:.6f} {lon_deg:.6f} {alt_m:.1f} m"
        )

    def _existing_origin_agrees(self, out: InjectOutput, fix: Fix, t: float, target: tuple[int, int]) -> bool:
        """An origin set by someone else (a real GNSS?) far from our fix: leave home alone.
        True when home may be sent; asks for GPS_GLOBAL_ORIGIN first if it is not known."""
        if self.autopilot_origin is None:
            if not self._ask(out, t, target, "home", mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN):
                return False
            self._request_retry = None
            return True  # nobody says where it is: Copter checks home against it itself
        lat_e7, lon_e7, _ = self.autopilot_origin
        d_m = _flat_distance_m(fix.lat_deg, fix.lon_deg, lat_e7 * 1e-7, lon_e7 * 1e-7)
        limit_m = 3.0 * fix.sigma_horizontal_m + 100.0
        if d_m > limit_m:
            self.home_state = "refused"
            why = f"the autopilot's origin is {d_m:.0f} m from our fix (> 3 sigma + 100 m = {limit_m:.0f} m)"
            self._event(out, t, "home", "refused", f"not sent: {why}")
            return False
        return True

    def _home_reported(self, msg: Any, out: InjectOutput, t: float) -> None:
        self.autopilot_home = (int(msg.latitude), int(msg.longitude), int(msg.altitude))
        if self.home_state not in ("await_home", "command", "accepted"):
            return
        where = f"{msg.latitude * 1e-7:.6f} {msg.longitude * 1e-7:.6f} {msg.altitude * 1e-3:.1f} m"
        if self._matches((int(msg.latitude), int(msg.longitude)), self._home_sent):
            self.home_state = "confirmed"
            self._request_retry = None
            self._event(out, t, "home", "confirmed", f"HOME_POSITION {where}")

    # --- confirmation by REQUEST_MESSAGE ---------------------------------------------------------

    def _ask(self, out: InjectOutput, t: float, target: tuple[int, int], action: str, msg_id: int) -> bool:
        """MAV_CMD_REQUEST_MESSAGE msg_id with back-off; True once the tries are used up."""
        if self._request_retry is None:
            self._request_retry = _Retry(self.s.retry_delays_s)
        r = self._request_retry
        if not r.due(t):
            return False
        if r.exhausted():
            return True
        self._send_cmd(out, t, action, self._request(target, msg_id), r, f"MAV_CMD_REQUEST_MESSAGE {msg_id}")
        return False

    def _step_confirmation(
        self, out: InjectOutput, t: float, target: tuple[int, int] | None, action: str, msg_id: int
    ) -> None:
        """ACCEPTED but the message that shows it has not come yet: ask for it, with back-off."""
        if target is None:
            return
        if self._request_retry is None and action == "origin":
            # GPS_GLOBAL_ORIGIN follows the ACK unasked (ArduPilot, PX4): give it a moment.
            self._request_retry = _Retry(self.s.retry_delays_s)
            self._request_retry.next_s = t + self.s.retry_delays_s[0]
            return
        if not self._ask(out, t, target, action, msg_id):
            return
        tries = self._request_retry.tries if self._request_retry else 0
        name = "GPS_GLOBAL_ORIGIN" if action == "origin" else "HOME_POSITION"
        if action == "origin":
            self.origin_state = "accepted"
        else:
            self.home_state = "accepted"
        self._request_retry = None
        self._event(out, t, action, "accepted", f"ACCEPTED, but no {name} came ({tries} requests)", tries)

    # --- GPS_INPUT -----------------------------------------------------------------------------

    def _step_gps_input(
        self, out: InjectOutput, fix: Fix | None, t: float, target: tuple[int, int] | None
    ) -> None:
        why = self._unusable(fix, True, target, need_alt=True)
        if why is not None:
            self._gps_next_s = None
            if self._gps_streaming:
                self._gps_streaming = False
                self._event(out, t, "gps_input", "stopped", why)
            self._skip(out, t, "gps_input", why)
            return
        period = 1.0 / self.s.gps_input_rate_hz
        due = self._gps_next_s
        # Phase-locked schedule with a small tolerance, so update() calls on a 50 ms grid give
        # 5.0 Hz and not 4 Hz from float rounding; a gap (or a clock step back) restarts it.
        if self._gps_streaming and due is not None and due - period * 1e-3 > t > due - 2 * period:
            return
        msg = gps_input_message(fix, t, self.s)
        if not self._gps_streaming:
            self._gps_streaming = True
            self._skip_reason.pop("gps_input", None)
            self._event(
                out,
                t,
                "gps_input",
                "started",
                f"GPS_INPUT at {self.s.gps_input_rate_hz:g} Hz, horiz_accuracy {msg.horiz_accuracy:.0f} m",
            )
            if msg.horiz_accuracy > EKF_MAX_HORIZ_ACCURACY_M and not self._gps_warned:
                self._gps_warned = True
                why = (
                    f"horiz_accuracy {msg.horiz_accuracy:.0f} m > {EKF_MAX_HORIZ_ACCURACY_M:g} m: "
                    "ArduPilot's EKF will not use this GPS (sent honestly on purpose; origin+home works)"
                )
                self._event(out, t, "gps_input", "warning", why)
        self._gps_next_s = due + period if due is not None and abs(t - due) < period else t + period
        self.counters["gps_input_sent"] += 1
        out.messages.append(msg)

    # --- external position ---------------------------------------------------------------------

    def _step_external(
        self, out: InjectOutput, fix: Fix | None, t: float, target: tuple[int, int] | None
    ) -> None:
        why = self._unusable(fix, True, target, need_alt=False)
        if why is not None:
            self._skip(out, t, "external_position", why)
            return
        key = (fix.t_start_s, fix.t_end_s)
        if self.ext_state in _FINAL:
            if key == self._ext_fix_key or t - self._ext_started_s < self.s.external_min_interval_s:
                return
            self.ext_state = "idle"  # a new fix: a new attempt
            self._ext_retry = _Retry(self.s.retry_delays_s)
        retry = self._ext_retry
        if not retry.due(t):
            return
        if retry.exhausted():
            self.ext_state = "no_answer" if self.ext_state == "command" else "refused"
            self._event(
                out, t, "external_position", self.ext_state, f"after {retry.tries} tries", retry.tries
            )
            return
        if self.frame() is None:
            self.ext_state = "refused"
            self._event(out, t, "external_position", "refused", "the autopilot takes COMMAND_INT in no "
                        "location frame (COMMAND_UNSUPPORTED_MAV_FRAME in each)", retry.tries)
            return
        if self.ext_state != "command":
            self._ext_started_s = t
        self.ext_state = "command"
        self._ext_fix_key = key
        sigma = f32_at_least(fix.sigma_horizontal_m)
        # param1 transmission time (our clock, wrapped), param2 processing time = age of the data,
        # param3 1-sigma m, x/y degE7, z NaN (common.xml MAV_CMD_EXTERNAL_POSITION_ESTIMATE).
        msg = self._location_int(
            target, MAV_CMD_EXTERNAL_POSITION_ESTIMATE,
            t % TRANSMISSION_TIME_WRAP_S, max(0.0, t - fix.t_end_s), sigma, math.nan,
            _e7(fix.lat_deg), _e7(wrap_lon_deg(fix.lon_deg)), math.nan,
        )  # fmt: skip
        self._send_cmd(
            out,
            t,
            "external_position",
            msg,
            retry,
            f"{fix.lat_deg:.6f} {fix.lon_deg:.6f} 1-sigma {sigma:.0f} m",
        )

    # --- what the autopilot says ---------------------------------------------------------------

    def on_message(self, msg: Any, imu_time_s: float) -> list[InjectEvent]:
        """Feed COMMAND_ACK, GPS_GLOBAL_ORIGIN and HOME_POSITION from the autopilot (others are
        ignored). Follow-up messages, if any, come out of the next update()."""
        out = InjectOutput()
        t = float(imu_time_s)
        kind = msg.get_type()
        if kind == "COMMAND_ACK":
            self._on_ack(msg, out, t)
        elif kind == "GPS_GLOBAL_ORIGIN":
            self._origin_reported(msg, out, t)
        elif kind == "HOME_POSITION":
            self._home_reported(msg, out, t)
        return out.events

    def _on_ack(self, msg: Any, out: InjectOutput, t: float) -> None:
        cmd, result = int(msg.command), int(msg.result)
        name = result_name(result)
        if cmd in _ACTION and self._frame_answer(cmd, result, out, t):
            self.counters["acks"] += 1
            return
        if cmd == MAV_CMD_DO_SET_GLOBAL_ORIGIN:
            self.counters["acks"] += 1
            if self.origin_state in ("confirmed", "exists") or "origin" not in self.s.modes:
                return
            if result == R.MAV_RESULT_ACCEPTED:
                if self.origin_state not in ("accepted", "await_origin"):
                    self.origin_state = "await_origin"
                    self._request_retry = None
                    self._event(
                        out,
                        t,
                        "origin",
                        "accepted",
                        "MAV_CMD_DO_SET_GLOBAL_ORIGIN ACCEPTED",
                        self._origin_retry.tries,
                    )
            elif result == R.MAV_RESULT_FAILED:
                # ArduPilot sets the origin once per boot: FAILED means it has one already.
                self.origin_state = "exists"
                self._event(
                    out,
                    t,
                    "origin",
                    "origin_already_set",
                    "MAV_CMD_DO_SET_GLOBAL_ORIGIN FAILED: origin already set",
                )
            elif (
                result in (R.MAV_RESULT_UNSUPPORTED, R.MAV_RESULT_COMMAND_LONG_ONLY,
                           R.MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME)
                and self.origin_state != "message"
            ):
                # PX4 does not implement 611 (UNSUPPORTED in MAV_FRAME_GLOBAL_INT: docs/autopilots.md).
                self._fallback_to_message(out, t, f"MAV_CMD_DO_SET_GLOBAL_ORIGIN {name}")
            elif result in (R.MAV_RESULT_TEMPORARILY_REJECTED, R.MAV_RESULT_IN_PROGRESS,
                            R.MAV_RESULT_CANCELLED):
                self._origin_retry.backoff(t)
            elif self.origin_state != "message":
                self.origin_state = "refused"
                self._event(
                    out,
                    t,
                    "origin",
                    "refused",
                    f"MAV_CMD_DO_SET_GLOBAL_ORIGIN {name}",
                    self._origin_retry.tries,
                )
        elif cmd == MAV_CMD_DO_SET_HOME:
            self.counters["acks"] += 1
            if self.home_state in ("confirmed",) or "home" not in self.s.modes:
                return
            if result == R.MAV_RESULT_ACCEPTED:
                if self.home_state not in ("await_home", "accepted"):
                    self.home_state = "await_home"
                    self._request_retry = None
                    self._event(
                        out, t, "home", "accepted", "MAV_CMD_DO_SET_HOME ACCEPTED", self._home_retry.tries
                    )
                    # HOME_POSITION is asked for at once (MAV_CMD_REQUEST_MESSAGE 242).
                    self._request_retry = _Retry(self.s.retry_delays_s)
            elif (result == R.MAV_RESULT_COMMAND_INT_ONLY and not self._home_as_int
                  and self.frame() is not None):
                self._home_as_int = True
                self.home_state = "idle"
                self._home_retry.next_s = None
                self._event(out, t, "home", "retry", f"MAV_CMD_DO_SET_HOME {name}: sending it as "
                            "COMMAND_INT", self._home_retry.tries)
            elif result in (R.MAV_RESULT_FAILED, R.MAV_RESULT_TEMPORARILY_REJECTED,
                            R.MAV_RESULT_IN_PROGRESS, R.MAV_RESULT_CANCELLED):
                if self._home_retry.exhausted():
                    self.home_state = "refused"
                    self._event(
                        out, t, "home", "refused", f"MAV_CMD_DO_SET_HOME {name}", self._home_retry.tries
                    )
                else:
                    self.home_state = "idle"
                    self._home_retry.backoff(t)
                    self._event(
                        out,
                        t,
                        "home",
                        "retry",
                        f"MAV_CMD_DO_SET_HOME {name}: will retry",
                        self._home_retry.tries,
                    )
            else:
                self.home_state = "refused"
                self._event(out, t, "home", "refused", f"MAV_CMD_DO_SET_HOME {name}", self._home_retry.tries)
        elif cmd == MAV_CMD_EXTERNAL_POSITION_ESTIMATE:
            self.counters["acks"] += 1
            if self.ext_state != "command":
                return
            r = self._ext_retry
            if result == R.MAV_RESULT_ACCEPTED:
                self.ext_state = "accepted"
                self._event(
                    out,
                    t,
                    "external_position",
                    "accepted",
                    "MAV_CMD_EXTERNAL_POSITION_ESTIMATE ACCEPTED",
                    r.tries,
                )
            elif (result in (R.MAV_RESULT_FAILED, R.MAV_RESULT_TEMPORARILY_REJECTED, R.MAV_RESULT_CANCELLED)
                  and not r.exhausted()):
                # ArduPilot: FAILED unless dead-reckoning; it may start to, so back off and retry.
                r.backoff(t)
                self._event(out, t, "external_position", "retry", f"{name}: will retry", r.tries)
            else:
                self.ext_state = "refused"
                self._event(
                    out,
                    t,
                    "external_position",
                    "refused",
                    f"MAV_CMD_EXTERNAL_POSITION_ESTIMATE {name}",
                    r.tries,
                )

    def status(self) -> dict[str, Any]:
        """For the Zenoh status: states, counters and the last outcome of each action."""
        return {
            "modes": sorted(self.s.modes),
            "origin": self.origin_state,
            "origin_rule": self.origin_rule,  # None until sent: "sigma_floor" or "origin_wait_s"
            "origin_rule_reason": self.origin_rule_reason,
            "home": self.home_state,
            "gps_input": "streaming" if self._gps_streaming else "idle",
            "external_position": self.ext_state,
            "counters": dict(self.counters),
            "outcomes": {k: v.to_dict() for k, v in self.outcomes.items()},
        }


def origin_rule(fix: Fix, origin_wait_s: float) -> tuple[str, str] | None:
    """Whether a usable fix is worth keeping as the origin for the whole boot: (rule, words), or
    None to wait. "sigma_floor": its horizontal 1-sigma is within ORIGIN_NEAR_FLOOR of its floor
    (sigma_floor_m), so no longer rest can sharpen it by more; "origin_wait_s": its rest has lasted
    that long. The rest is counted from its start, not from its first valid fix: a short average
    (few batch means) is what makes early sigmas too small, and a rest that becomes valid late is
    long already."""
    sigma, floor = fix.sigma_horizontal_m, fix.sigma_floor_m
    if floor is not None and math.isfinite(floor) and sigma <= floor * (1.0 + ORIGIN_NEAR_FLOOR):
        return "sigma_floor", (f"1-sigma {sigma:.1f} m is within {ORIGIN_NEAR_FLOOR * 100:g} % of the "
                               f"{floor:.1f} m an endless rest would reach")
    rest_s = fix.t_end_s - fix.t_start_s
    if rest_s >= origin_wait_s:
        return "origin_wait_s", f"rest of {rest_s:.1f} s >= origin_wait_s {origin_wait_s:g} s"
    return None


def _flat_distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Equirectangular distance on a 6371 km sphere: fine for a km-level consistency check."""
    lat_m = math.radians(0.5 * (lat1_deg + lat2_deg))
    dn = math.radians(lat2_deg - lat1_deg)
    de = math.radians((lon2_deg - lon1_deg + 180.0) % 360.0 - 180.0) * math.cos(lat_m)
    return 6_371_000.0 * math.hypot(dn, de)
