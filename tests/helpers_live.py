"""Helpers for the altitude and recording tests: a short simulated log, SCALED_PRESSURE frames
merged into a tlog by stamp, and `companion run` in a thread against the emulator on loopback."""

from __future__ import annotations

import contextlib
import io
import json
import struct
import threading
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from helpers_net import emulator_process, free_udp_port, udp_bound, wait_until

from companion.config import Config, parse_config
from companion.service.run import run_service
from companion.wire.frames import Stream, encode_tlog
from companion.wire.reader import read_tlog
from sitl_replay import cli as sim_cli
from sitl_replay.relay import LossyRelay

RATE_HZ = 50.0
SPEED = 20.0  # log seconds per wall second


def simulate_rest(out: Path, *args: str) -> tuple[dict, dict]:
    """Navigation grade, HIGHRES_IMU at 50 Hz: boot 5 s, taxi 4 s, rest 30 s (IMU 9..39 s),
    drive-off 5 s; returns (truth, the config `--config-out` wrote, parsed)."""
    toml_path = out.with_suffix(".toml")
    argv = ["simulate", "--out", str(out), "--grade", "navigation", "--message", "HIGHRES_IMU",
            "--rate", str(RATE_HZ), "--boot", "5", "--seed", "3", "--config-out", str(toml_path),
            "--gyro-arw-deg-rth", "0.0003", "--duration", "30", "--taxi", "4", "--drive-off", "5",
            *args]  # fmt: skip
    assert sim_cli.main(argv) == 0
    truth = json.loads(out.with_name(out.stem + ".truth.json").read_text())
    return truth, tomllib.loads(toml_path.read_text())


def phase(truth: dict, kind: str) -> dict:
    return next(p for p in truth["phases"] if p["kind"] == kind)


def tlog_frames(source: Path | bytes) -> list[tuple[int, bytes]]:
    """(stamp usec, frame bytes) of every frame of a tlog (a path or its bytes), in file order."""
    out = []
    for batch in read_tlog(io.BytesIO(source) if isinstance(source, bytes) else source):
        stamps = batch.log_time_usec.tolist()
        out.extend((stamps[i], batch.raw(i)) for i in range(len(batch)))
    return out


def with_scaled_pressure(
    src: Path, dst: Path, press_hpa: Callable[[np.ndarray], np.ndarray], rate_hz: float = 10.0
) -> Path:
    """src plus the autopilot's (1/1) SCALED_PRESSURE at rate_hz over the log's span, press_abs =
    press_hpa(tlog usec), merged by stamp (equal stamps keep the log's frame first)."""
    frames = tlog_frames(src)
    t0, t1 = frames[0][0], frames[-1][0]
    usec = np.arange(t0, t1, round(1e6 / rate_hz), dtype=np.int64)
    fields = {
        "time_boot_ms": ((usec - t0) // 1000).astype(np.uint32),
        "press_abs": np.asarray(press_hpa(usec), dtype=np.float32),
        "temperature": np.full(usec.shape, 2500, dtype=np.int16),
    }
    baro = tlog_frames(encode_tlog([Stream("SCALED_PRESSURE", usec, fields)]))
    with open(dst, "wb") as f:
        for stamp, raw in sorted(frames + baro, key=lambda x: x[0]):
            f.write(struct.pack(">Q", stamp) + raw)
    return dst


def live_config(base: dict, udp_port: int, **sections: dict) -> Config:
    """The simulated log's config for `companion run` on loopback, Zenoh off; sections extend it
    (a value None removes the key)."""
    data = json.loads(json.dumps(base))
    data["mavlink"] = {"url": f"udpin:127.0.0.1:{udp_port}", "imu_rate_hz": RATE_HZ}
    data["estimate"] = {"min_rest_s": 10.0}
    data["zenoh"] = {"enabled": False}
    # 30 s rests test the messages: the origin at the first valid fix (the wait: test_service_run)
    data["inject"] = {**data.get("inject", {}), "origin_wait_s": 0.0}
    for name, table in sections.items():
        merged = {**data.get(name, {}), **table}
        data[name] = {k: v for k, v in merged.items() if v is not None}
    return parse_config(data)


def run_live(
    tlog: Path, make_config: Callable[[int], Config], *emulator_args: str, relay: dict | None = None,
    on_start: Callable[[], Any] | None = None, speed: float = SPEED, events: list[Any] | None = None,
) -> tuple[list[Any], int]:
    """run_service in a thread, the emulator replaying tlog at SPEED to it (through a LossyRelay
    with these arguments, if given; on_start() called first, once the service listens); after the
    log ends the service is stopped. Returns (every event the service observed, its exit code);
    `events`, if given, is the list they go into as they happen (a test may watch it)."""
    port = free_udp_port()
    events = [] if events is None else events
    stop = threading.Event()
    result: list[Any] = []

    def target() -> None:
        try:
            result.append(run_service(make_config(port), stop=stop, observer=events.append))
        except BaseException as exc:  # re-raised below
            result.append(exc)

    thread = threading.Thread(target=target, name="service")
    thread.start()
    with contextlib.ExitStack() as stack:
        stack.callback(thread.join, 10.0)
        stack.callback(stop.set)
        assert wait_until(lambda: udp_bound(port) or result, 10.0)
        if on_start is not None:
            on_start()
        host, to = "127.0.0.1", port
        if relay is not None:
            host, to = stack.enter_context(LossyRelay((host, 0), (host, port), **relay)).listen_address
        with emulator_process(tlog, f"udpout:{host}:{to}", "--speed", str(speed),
                              "--linger", "0.5", *emulator_args) as emu:  # fmt: skip
            assert emu.wait(60) == 0
    assert not thread.is_alive(), "the service did not stop"
    if isinstance(result[0], BaseException):
        raise result[0]
    return events, result[0]
