"""Benchmark companion.wire against pymavlink on simulated HIGHRES_IMU tlogs written by our encoder.

Prints msgs/s and ratios measured in this run (medians of --repeats), peak RSS, damage recovery.
Run: .venv/bin/python bench/bench_parse.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from companion.wire import reader
from companion.wire.frames import Stream, encode_tlog
from companion.wire.reader import read_tlog, scan_tlog


def imu_streams(n_frames: int, seed: int) -> list[Stream]:
    """HIGHRES_IMU at 200 Hz (+1 HEARTBEAT per second) with noisy values, n_frames in all."""
    rng = np.random.default_rng(seed)
    n_hb = n_frames // 201
    n_imu = n_frames - n_hb
    t = np.arange(n_imu, dtype=np.int64) * 5000 + 1_700_000_000_000_000
    fields = {
        "time_usec": t - t[0],
        **{k: rng.normal(0.0, 0.01, n_imu) for k in ("xacc", "yacc", "xmag", "ymag", "zmag")},
        "zacc": rng.normal(-9.81, 0.01, n_imu),
        **{k: rng.normal(0.0, 1e-4, n_imu) for k in ("xgyro", "ygyro", "zgyro")},
        "abs_pressure": rng.normal(1013.0, 0.1, n_imu),
        "temperature": 35.0,
        "fields_updated": 0x1FFF,
    }
    hb_t = t[0] + np.arange(n_hb, dtype=np.int64) * 1_000_000
    return [
        Stream("HIGHRES_IMU", t, fields),
        Stream("HEARTBEAT", hb_t, {"type": 2, "autopilot": 3, "mavlink_version": 3}),
    ]


def write_log(path: Path, n_frames: int, seed: int) -> float:
    t0 = time.perf_counter()
    data = encode_tlog(imu_streams(n_frames, seed))
    dt = time.perf_counter() - t0
    path.write_bytes(data)
    return dt


def pymavlink_parse(path: Path) -> tuple[float, int, int]:
    """Seconds, HIGHRES_IMU count, all messages: mavlink_connection + recv_msg until None."""
    from pymavlink import mavutil

    t0 = time.perf_counter()
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    n_imu = n_all = 0
    while (m := conn.recv_msg()) is not None:
        n_all += 1
        if m.get_type() == "HIGHRES_IMU":
            n_imu += 1
    dt = time.perf_counter() - t0
    conn.close()
    return dt, n_imu, n_all


def reader_parse(path: Path) -> tuple[float, int, int]:
    """Seconds, HIGHRES_IMU count, all frames: scan_tlog decoding HIGHRES_IMU into one array."""
    t0 = time.perf_counter()
    arrays, counters = scan_tlog(path, ["HIGHRES_IMU"])
    dt = time.perf_counter() - t0
    return dt, len(arrays["HIGHRES_IMU"]), counters.total_frames


KERNEL_NOTE = " (compiled kernel)" if reader.kernel_in_use() else " (numpy: kernel not built or off)"


def reference_parse(path: Path) -> tuple[float, int, int]:
    """reader_parse with the numpy reference instead of the compiled kernel."""
    prev = reader.use_kernel(False)
    try:
        return reader_parse(path)
    finally:
        reader.use_kernel(prev)


def median_run(fn, path: Path, repeats: int) -> tuple[float, int, int]:
    runs = [fn(path) for _ in range(repeats)]
    return statistics.median(r[0] for r in runs), runs[0][1], runs[0][2]


def peak_rss_kb() -> int:
    """Peak resident memory of this process. VmHWM where Linux has it: getrusage's ru_maxrss
    of an exec'd child still counts the parent's memory copied at fork."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def child(mode: str, path: str) -> None:
    """Run in a fresh process: wall time incl. interpreter start and imports, peak RSS."""
    t0 = time.perf_counter()
    frames = 0
    if mode == "stream":  # decode batch by batch, keep nothing: memory must not grow
        for batch in read_tlog(path):
            frames += len(batch.decode("HIGHRES_IMU"))
    else:  # scan: the whole log's HIGHRES_IMU in one array (the result itself grows)
        frames = len(scan_tlog(path, ["HIGHRES_IMU"])[0]["HIGHRES_IMU"])
    print(json.dumps({"seconds": time.perf_counter() - t0, "frames": frames, "rss_kb": peak_rss_kb()}))


def run_child(mode: str, path: Path) -> dict:
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, __file__, "--child", mode, str(path)],
        check=True,
        capture_output=True,
        text=True,
        timeout=600,
    )
    result = json.loads(out.stdout)
    result["process_seconds"] = time.perf_counter() - t0
    return result


def flip_bytes(data: bytes, fraction: float, seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    buf = np.frombuffer(data, dtype=np.uint8).copy()
    where = rng.choice(buf.shape[0], size=int(buf.shape[0] * fraction), replace=False)
    buf[where] ^= rng.integers(1, 256, where.shape[0], dtype=np.uint8)
    return buf.tobytes()


def pymavlink_damaged(path: Path, timeout_s: float) -> tuple[str, float]:
    """pymavlink's HIGHRES_IMU count on a damaged log, in a child process with a time limit."""
    code = (
        "import sys; from pymavlink import mavutil\n"
        "c = mavutil.mavlink_connection(sys.argv[1], dialect='ardupilotmega'); n = 0\n"
        "while (m := c.recv_msg()) is not None: n += m.get_type() == 'HIGHRES_IMU'\n"
        "print(n)\n"
    )
    t0 = time.perf_counter()
    try:
        out = subprocess.run(
            [sys.executable, "-c", code, str(path)],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=True,
        )
        return out.stdout.strip(), time.perf_counter() - t0
    except subprocess.TimeoutExpired:
        return f"> {timeout_s:.0f} s, stopped", time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="small logs (20k / 200k frames)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--child", nargs=2, metavar=("MODE", "PATH"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(*args.child)
        return 0
    n_small = 20_000 if args.quick else 200_000
    n_big = 200_000 if args.quick else 2_000_000
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        small = Path(tmp) / "small.tlog"
        big = Path(tmp) / "big.tlog"
        enc_small = write_log(small, n_small, seed=1)
        enc_big = write_log(big, n_big, seed=2)
        print(
            f"encoder: {n_small:,} frames in {enc_small:.2f} s, {n_big:,} in {enc_big:.2f} s "
            f"({n_big / enc_big:,.0f} frames/s); big log {big.stat().st_size / 1e6:.0f} MB",
            file=sys.stderr,
        )

        pm_t, pm_imu, pm_all = median_run(pymavlink_parse, small, args.repeats)
        rd_t, rd_imu, rd_all = median_run(reader_parse, small, args.repeats)
        assert pm_imu == rd_imu and pm_all == rd_all, (pm_imu, rd_imu, pm_all, rd_all)
        rows.append(("pymavlink recv_msg", n_small, pm_t, pm_all / pm_t, 1.0))
        rows.append(("companion.wire scan_tlog" + KERNEL_NOTE, n_small, rd_t, rd_all / rd_t, pm_t / rd_t))
        if reader.kernel_available():
            rf_t, _, rf_all = median_run(reference_parse, small, args.repeats)
            rows.append(("companion.wire, numpy reference", n_small, rf_t, rf_all / rf_t, pm_t / rf_t))

        big_t, _, big_all = median_run(reader_parse, big, args.repeats)
        pm_rate = pm_all / pm_t  # pymavlink's rate on the small log, scaled to the big one
        rows.append(("pymavlink (scaled)", n_big, big_all / pm_rate, pm_rate, 1.0))
        rows.append(("companion.wire scan_tlog" + KERNEL_NOTE, n_big, big_t, big_all / big_t,
                     (big_all / big_t) / pm_rate))
        if reader.kernel_available():
            rf_t, _, rf_all = median_run(reference_parse, big, args.repeats)
            rows.append(("companion.wire, numpy reference", n_big, rf_t, rf_all / rf_t,
                         (rf_all / rf_t) / pm_rate))

        proc_small = run_child("scan", small)
        stream_big = run_child("stream", big)
        scan_big = run_child("scan", big)

        damaged = Path(tmp) / "damaged.tlog"
        n_dmg = 20_000
        clean = encode_tlog(imu_streams(n_dmg, seed=3))
        damaged.write_bytes(flip_bytes(clean, 0.0005, seed=4))
        n_imu_clean = n_dmg - n_dmg // 201
        ours_dmg = len(scan_tlog(damaged, ["HIGHRES_IMU"])[0]["HIGHRES_IMU"])
        pm_dmg, pm_dmg_s = pymavlink_damaged(damaged, timeout_s=120)

    print()
    print("| parser | frames | seconds (median) | msgs/s | ratio vs pymavlink |")
    print("|---|---:|---:|---:|---:|")
    for name, n, sec, rate, ratio in rows:
        print(f"| {name} | {n:,} | {sec:.3f} | {rate:,.0f} | {ratio:.1f}x |")
    print()
    print("| whole process (python start + import + parse + decode) | seconds | peak RSS MB |")
    print("|---|---:|---:|")
    print(
        f"| scan_tlog, {n_small:,} frames | {proc_small['process_seconds']:.2f} | "
        f"{proc_small['rss_kb'] / 1024:.0f} |"
    )
    print(
        f"| read_tlog batch by batch, {n_big:,} frames | {stream_big['process_seconds']:.2f} | "
        f"{stream_big['rss_kb'] / 1024:.0f} |"
    )
    print(
        f"| scan_tlog into one array, {n_big:,} frames | {scan_big['process_seconds']:.2f} | "
        f"{scan_big['rss_kb'] / 1024:.0f} |"
    )
    print(
        f"\npymavlink on {n_small:,} frames: {pm_t:.2f} s; companion.wire process on the same log "
        f"{proc_small['process_seconds']:.2f} s: {pm_t / proc_small['process_seconds']:.0f}x"
    )
    print(
        f"\n0.05 % bytes flipped, {n_imu_clean:,} HIGHRES_IMU frames: companion.wire kept "
        f"{ours_dmg:,} ({100 * ours_dmg / n_imu_clean:.1f} %), pymavlink kept {pm_dmg} "
        f"in {pm_dmg_s:.1f} s"
    )
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")
    raise SystemExit(main())
