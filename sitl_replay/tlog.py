"""Writes a SimResult as a MAVLink tlog (via companion.wire.frames.encode_tlog) plus its truth JSON.

Same simulation and options -> same bytes: nothing here reads a clock or a random source.

API:
    tlog_bytes(sim, options) -> bytes
    truth_record(sim, options, command=None) -> dict   sim.truth + message options + tlog times
    write_tlog(path, sim, options=None, *, truth_path=None, command=None) -> dict
        writes `path` and `truth_path` (default: path with .truth.json instead of .tlog) and
        returns the truth dict that was written.
    truth_path_for(path) -> Path
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from companion.wire.frames import Stream, encode_tlog
from sitl_replay.imu import SimResult
from sitl_replay.messages import MessageOptions, gyro_cal_params, log_time_usec, to_messages


def tlog_bytes(sim: SimResult, options: MessageOptions | None = None) -> bytes:
    """The whole tlog: 8-byte big-endian epoch-usec stamp before each frame, log-time order."""
    options = options or MessageOptions()
    streams = [
        Stream(s.name, s.log_time_usec, s.fields, sysid=s.sysid, compid=s.compid)
        for s in to_messages(sim, options)
    ]
    return encode_tlog(streams, mavlink_version=options.mavlink_version)


def truth_path_for(path: str | os.PathLike) -> Path:
    p = Path(path)
    stem = p.name[: -len(".tlog")] if p.name.endswith(".tlog") else p.name
    return p.with_name(stem + ".truth.json")


def truth_record(sim: SimResult, options: MessageOptions, command: str | None = None) -> dict:
    """sim.truth extended with the message options and every phase's tlog (epoch usec) times."""
    truth = json.loads(json.dumps(sim.truth))  # deep copy of plain data
    first_usec = int(sim.time_usec[0]) if sim.time_usec.size else 0

    def tlog_usec(t_s: float) -> int:
        usec = int(np.rint(t_s * 1e6))
        return int(log_time_usec(sim, options, np.array([usec]))[0])

    for rows in (truth["phases"], truth["stationary_segments"]):
        for row in rows:
            row["tlog_start_usec"] = tlog_usec(row["t_start_s"])
            row["tlog_end_usec"] = tlog_usec(row["t_end_s"])
    truth["message"] = options.message
    truth["options"] = options.as_dict()
    truth["clock"]["tlog_clock"] = "epoch microseconds = start_epoch_usec + (imu_time_usec - log_start_usec)"
    truth["clock"]["start_epoch_usec"] = int(options.start_epoch_usec)
    truth["clock"]["log_start_usec"] = first_usec
    truth["gyro_cal"]["enabled"] = bool(options.gyro_cal)
    truth["gyro_cal"]["params"] = [
        {"param_id": name, "param_value": value, "param_type": ptype}
        for name, value, ptype in gyro_cal_params(sim, options)
    ]
    if command is not None:
        truth["command"] = command
    return truth


def write_tlog(
    path: str | os.PathLike,
    sim: SimResult,
    options: MessageOptions | None = None,
    *,
    truth_path: str | os.PathLike | None = None,
    command: str | None = None,
) -> dict:
    """Write the tlog and its truth JSON; return the truth dict. OSError if a file cannot be written."""
    options = options or MessageOptions()
    data = tlog_bytes(sim, options)
    truth = truth_record(sim, options, command)
    tpath = Path(truth_path) if truth_path is not None else truth_path_for(path)
    Path(path).write_bytes(data)
    tpath.write_text(json.dumps(truth, indent=1) + "\n", encoding="utf-8")
    return truth
