"""Shared test helpers for simulated data and for importing pymavlink's mavutil cleanly."""

from __future__ import annotations

import os
from typing import Any

from sitl_replay.scenario import Scenario


def rest_scenario(**kw: Any) -> Scenario:
    """The vehicle the detector and pipeline tests use: 45 N, heading 37, tilted, 60 s at rest."""
    base: dict[str, Any] = dict(
        lat_deg=45.0,
        lon_deg=30.0,
        alt_m=150.0,
        heading_deg=37.0,
        roll_deg=1.5,
        pitch_deg=-2.0,
        stationary_s=60.0,
        boot_s=2.0,
    )
    base.update(kw)
    return Scenario(**base)


def import_mavutil():
    """pymavlink.mavutil, imported without leaving its os.environ writes behind."""
    saved = {k: os.environ.get(k) for k in ("MAVLINK20", "MAVLINK_DIALECT")}
    try:
        from pymavlink import mavutil

        return mavutil
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def pymavlink_read(path) -> tuple[list, int]:
    """Every message pymavlink decodes from a tlog, and how many BAD_DATA it reported."""
    conn = import_mavutil().mavlink_connection(str(path), dialect="ardupilotmega")
    msgs, bad = [], 0
    try:
        while (m := conn.recv_match()) is not None:
            if m.get_type() == "BAD_DATA":
                bad += 1
            else:
                msgs.append(m)
    finally:
        conn.close()
    return msgs, bad
