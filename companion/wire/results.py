"""MAV_RESULT (COMMAND_ACK.result) names from MAVLink's common.xml, all of them.

pymavlink's ardupilotmega dialect (2.4.50) lacks 6 CANCELLED and calls 9 "ENUM_END", the number
a real PX4 answers for a COMMAND_INT in a frame it does not take (docs/autopilots.md). Checked against
pymavlink's names where it has them in tests/test_wire_frames.py.
"""

from __future__ import annotations

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5
MAV_RESULT_CANCELLED = 6
MAV_RESULT_COMMAND_LONG_ONLY = 7
MAV_RESULT_COMMAND_INT_ONLY = 8
MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME = 9

_NAMES = {
    MAV_RESULT_ACCEPTED: "ACCEPTED",
    MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
    MAV_RESULT_DENIED: "DENIED",
    MAV_RESULT_UNSUPPORTED: "UNSUPPORTED",
    MAV_RESULT_FAILED: "FAILED",
    MAV_RESULT_IN_PROGRESS: "IN_PROGRESS",
    MAV_RESULT_CANCELLED: "CANCELLED",
    MAV_RESULT_COMMAND_LONG_ONLY: "COMMAND_LONG_ONLY",
    MAV_RESULT_COMMAND_INT_ONLY: "COMMAND_INT_ONLY",
    MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME: "COMMAND_UNSUPPORTED_MAV_FRAME",
}


def result_name(result: int) -> str:
    """COMMAND_ACK.result -> its common.xml name without the prefix; an unknown number says so."""
    name = _NAMES.get(result)
    return name if name is not None else f"MAV_RESULT {result} (unknown)"
