"""CPU of the live service (`companion run`) on a 1 kHz HIGHRES_IMU stream over loopback UDP, as %
of one core, against a plain pymavlink recv_match loop on the same stream; and the GPS_INPUT
stop latency at the drive-off (IMU time and wall time). Medians of --repeats runs.

Run: .venv/bin/python bench/bench_live.py [--seconds 20] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RATE_HZ = 1000.0
TARGET_PCT = 5.0
CLK_TCK = os.sysconf("SC_CLK_TCK")
WARMUP_S = 2.0  # measurement starts this long after the stream does (process start-up excluded)


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def udp_bound(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


def cpu_s(pid: int) -> float:
    """utime + stime of every thread of pid, seconds (proc(5): fields 14 and 15)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def wait_for(pred, timeout_s: float, step_s: float = 0.05) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step_s)
    return False


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)


def simulate(work: Path, seconds: float) -> tuple[Path, dict, str]:
    """A 1 kHz log: taxi 2 s, rest, drive-off 3 s; the config head (landmark) it comes with."""
    from sitl_replay import cli

    tlog = work / "live.tlog"
    rest_s = max(seconds - 5.0, 12.0)
    argv = ["simulate", "--out", str(tlog), "--grade", "navigation", "--gyro-arw-deg-rth", "0.0001",
            "--rate", str(RATE_HZ), "--duration", str(rest_s), "--taxi", "2", "--drive-off", "3",
            "--boot", "5", "--seed", "5", "--config-out", str(work / "base.toml")]  # fmt: skip
    assert cli.main(argv) == 0
    truth = json.loads((work / "live.truth.json").read_text())
    return tlog, truth, (work / "base.toml").read_text().split("[mavlink]")[0]


def stream(tlog: Path, port: int, record: Path | None, receiver: subprocess.Popen) -> dict:
    """Stream the log at speed 1 to receiver's port; its CPU over the stream, after warm-up."""
    cmd = [sys.executable, "-m", "sitl_replay.emulator", str(tlog),
           "--url", f"udpout:127.0.0.1:{port}", "--speed", "1"]  # fmt: skip
    if record is not None:
        cmd += ["--record", str(record)]
    emu = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                           text=True)  # fmt: skip
    try:
        # The emulator says nothing until the log ends; its first frames arrive ~1 s after start.
        time.sleep(1.0 + WARMUP_S)
        c0, w0 = cpu_s(receiver.pid), time.monotonic()
        while emu.poll() is None:
            time.sleep(0.02)
        c1, w1 = cpu_s(receiver.pid), time.monotonic()
    finally:
        stop(emu)
        emu.stderr.close()
    return {"cpu_pct": 100.0 * (c1 - c0) / (w1 - w0), "window_s": w1 - w0}


def run_live(work: Path, tlog: Path, head: str, k: int) -> dict:
    port, zport = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_STREAM)
    cfg = work / f"live{k}.toml"
    cfg.write_text(head + f"""
[estimate]
min_rest_s = 10.0

[mavlink]
url = "udpin:127.0.0.1:{port}"
imu_rate_hz = {RATE_HZ}

[inject]
mode = "origin+home+gps_input"

[zenoh]
key_prefix = "bench/live"
listen = ["tcp/127.0.0.1:{zport}"]
""")
    log_path = work / f"live{k}.log"
    record = work / f"live{k}.record.jsonl"
    with open(log_path, "w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "companion", "run", "--config", str(cfg)],
                                cwd=REPO, stdout=subprocess.DEVNULL, stderr=log)  # fmt: skip
        try:
            if not wait_for(lambda: udp_bound(port), 20.0):
                raise RuntimeError("companion run did not bind its port")
            time.sleep(0.5)
            out = stream(tlog, port, record, proc)
        finally:
            stop(proc)
    text = log_path.read_text()
    out["log"] = text
    out["record"] = [json.loads(x) for x in record.read_text().splitlines() if x.strip()]
    samples = re.findall(r"final fix: .*?, (\d+) samples", text)
    out["final_fix_samples"] = int(samples[-1]) if samples else None
    return out


def run_baseline(work: Path, tlog: Path) -> dict:
    port = free_port(socket.SOCK_DGRAM)
    env = dict(os.environ, MAVLINK20="1")  # pymavlink's own switch to its MAVLink 2 parser
    proc = subprocess.Popen([sys.executable, __file__, "--baseline-worker", str(port)],
                            cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)  # fmt: skip
    try:
        if not wait_for(lambda: udp_bound(port), 20.0):
            raise RuntimeError("baseline did not bind its port")
        out = stream(tlog, port, None, proc)
        proc.send_signal(signal.SIGINT)
        text, _ = proc.communicate(timeout=10.0)
        out["highres_imu"] = int(text.split()[-1]) if text.strip() else None
    finally:
        stop(proc)
        if proc.stdout:
            proc.stdout.close()
    return out


def baseline_worker(port: int) -> int:
    """The usual pymavlink way: mavlink_connection + recv_match(blocking) for HIGHRES_IMU."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1,
                                      source_component=191)  # fmt: skip
    count = 0
    stopping = []
    signal.signal(signal.SIGINT, lambda *_: stopping.append(1))
    while not stopping:
        msg = conn.recv_match(type="HIGHRES_IMU", blocking=True, timeout=0.2)
        if msg is not None:
            count += 1
    print(count, flush=True)
    return 0


def latency(run: dict, truth: dict) -> dict:
    """Truth onset of the drive-off -> the last GPS_INPUT the vehicle got (IMU and wall time)."""
    onset_s = next(p for p in truth["phases"] if p["kind"] == "drive_off")["t_start_s"]
    rec = run["record"]
    gps = [r for r in rec if r["type"] == "GPS_INPUT"]
    motion = re.findall(r"motion at IMU time ([0-9.]+) s", run["log"])
    if not gps:
        return {"gps_input": 0}
    # The emulator sends each frame at t0 + log position (speed 1): wall = offset + IMU time, the
    # offset seen on every recorded message (the last frame sent is at most a period old).
    offset = statistics.median(
        r["wall_s"] - r["imu_time_s"] for r in rec if r["imu_time_s"] is not None
    )
    last = gps[-1]
    return {
        "gps_input": len(gps),
        "onset_s": onset_s,
        "detected_s": float(motion[-1]) if motion else None,
        "last_gps_imu_s": last["fields"]["time_usec"] * 1e-6,
        "imu_latency_s": last["fields"]["time_usec"] * 1e-6 - onset_s,
        "wall_latency_s": last["wall_s"] - (offset + onset_s),
        "after_onset": sum(r["fields"]["time_usec"] * 1e-6 > onset_s for r in gps),
    }


def report(k: int, x: dict) -> str:
    if not x.get("gps_input"):
        return f"  run {k}: no GPS_INPUT reached the vehicle"
    return (
        f"  run {k}: drive-off at IMU {x['onset_s']:.3f} s, detected {x['detected_s']:.3f} s; "
        f"last GPS_INPUT made at IMU {x['last_gps_imu_s']:.3f} s: "
        f"{x['imu_latency_s'] * 1e3:+.0f} ms IMU time, {x['wall_latency_s'] * 1e3:+.0f} ms wall "
        f"after the first moving sample; {x['after_onset']} of {x['gps_input']} GPS_INPUT after it"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=20.0, help="stream length, s (>= 17)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--baseline-worker", type=int, metavar="PORT", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.baseline_worker is not None:
        return baseline_worker(a.baseline_worker)
    from companion.config import load_config
    from companion.replay import replay_log

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        tlog, truth, head = simulate(work, a.seconds)
        span_s = truth["phases"][-1]["t_end_s"] - truth["clock"]["log_start_s"]
        print(f"stream: {tlog.stat().st_size / 1e6:.1f} MB tlog, HIGHRES_IMU at {RATE_HZ:g} Hz "
              f"for {span_s:.0f} s, loopback UDP, speed 1")  # fmt: skip
        live, base, lat = [], [], []
        for k in range(a.repeats):
            b = run_baseline(work, tlog)
            r = run_live(work, tlog, head, k)
            base.append(b["cpu_pct"])
            live.append(r["cpu_pct"])
            lat.append(latency(r, truth))
            print(f"  run {k + 1}: companion run {r['cpu_pct']:5.2f} % of a core, pymavlink "
                  f"recv_match {b['cpu_pct']:5.2f} % ({b['highres_imu']} HIGHRES_IMU); live "
                  f"final fix from {r['final_fix_samples']} samples; window {r['window_s']:.1f} s")
        replayed = replay_log(tlog, load_config(work / "live0.toml")).fixes
        print(f"  replay of the same tlog: final fix from {replayed[-1].samples} samples")
        lv, bl = statistics.median(live), statistics.median(base)
        verdict = "met" if lv <= TARGET_PCT else "NOT met"
        print(f"CPU, median of {a.repeats}: companion run {lv:.2f} % of one core (target <= "
              f"{TARGET_PCT:g} %: {verdict}); pymavlink recv_match baseline {bl:.2f} %; "
              f"ratio companion/baseline {lv / bl:.3f}")
        for k, x in enumerate(lat):
            print(report(k + 1, x))
        ok = [x for x in lat if x.get("gps_input")]
        if ok:
            imu_ms = statistics.median(x["imu_latency_s"] for x in ok) * 1e3
            wall_ms = statistics.median(x["wall_latency_s"] for x in ok) * 1e3
            det_ms = statistics.median(x["detected_s"] - x["onset_s"] for x in ok) * 1e3
            print(f"latency, median: last GPS_INPUT {imu_ms:+.0f} ms IMU time, {wall_ms:+.0f} ms "
                  f"wall after the first moving sample (the detector decides {det_ms:.0f} ms "
                  f"after it; nothing is sent after that)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
