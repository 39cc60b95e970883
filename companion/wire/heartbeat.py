"""Who a HEARTBEAT is from and whether it says armed: the numbers of common.xml, without pymavlink.

Replay reads them from decoded arrays; the live link from pymavlink messages. The values are checked
against pymavlink's dialect in tests/test_wire_frames.py.
"""

from __future__ import annotations

import numpy as np

MAV_AUTOPILOT_ARDUPILOTMEGA = 3  # MAV_AUTOPILOT: ArduPilot
MAV_AUTOPILOT_INVALID = 8  # MAV_AUTOPILOT: not an autopilot (a GCS, a companion)
MAV_AUTOPILOT_PX4 = 12  # MAV_AUTOPILOT: PX4
MAV_MODE_FLAG_SAFETY_ARMED = 128  # HEARTBEAT base_mode bit
# HEARTBEAT types that are never the autopilot (pymavlink mavfile.probably_vehicle_heartbeat):
# MAV_TYPE_ANTENNA_TRACKER, GCS, ONBOARD_CONTROLLER, GIMBAL, ADSB, CAMERA.
NON_VEHICLE_TYPES = frozenset({5, 6, 18, 26, 27, 30})


def is_autopilot(autopilot: int, mav_type: int) -> bool:
    return autopilot != MAV_AUTOPILOT_INVALID and mav_type not in NON_VEHICLE_TYPES


def armed_positions(heartbeats: np.ndarray | None, system_id: int | None) -> np.ndarray:
    """Byte positions (sorted) of the decoded HEARTBEAT rows (companion.wire) in which an
    autopilot (of system_id, if given) reported itself armed."""
    if heartbeats is None or not heartbeats.size:
        return np.zeros(0, dtype=np.int64)
    hb = heartbeats
    armed = (hb["base_mode"].astype(np.int64) & MAV_MODE_FLAG_SAFETY_ARMED) != 0
    armed &= hb["autopilot"] != MAV_AUTOPILOT_INVALID
    armed &= ~np.isin(hb["type"], list(NON_VEHICLE_TYPES))
    if system_id is not None:
        armed &= hb["_sysid"] == system_id
    return np.sort(hb["_pos"][armed].astype(np.int64))
