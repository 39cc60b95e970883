"""`companion report` of a 1-hour 200 Hz log: target under 10 s for the whole process (issue 13).

Simulates a navigation-grade log (one hour at rest at 200 Hz, with taxi and drive-off: 726,000
HIGHRES_IMU samples), then times `companion report LOG --config CFG --out X.html` as a process
(Python start-up and matplotlib import included) against `companion replay` of the same log, and
prints the medians of --repeats runs, the page size, the peak memory of each process, and where
the report's time goes (one run in this process).

    .venv/bin/python bench/bench_report.py [--hours 1] [--rate 200] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_S = 10.0


def run_timed(cmd: list[str]) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MB) of one child process."""
    t0 = time.perf_counter()
    # /usr/bin/time is not everywhere: the child reports its own peak RSS through a wrapper
    wrapper = ("import resource, runpy, sys; sys.argv = sys.argv[1:]; code = 0\n"
               "try:\n    runpy.run_module(sys.argv[0], run_name='__main__')\n"
               "except SystemExit as e:\n    code = e.code or 0\n"
               "sys.stderr.write(f'\\nmaxrss_kb={resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}\\n')\n"
               "sys.exit(code)")
    out = subprocess.run([sys.executable, "-c", wrapper, *cmd], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{out.stderr}")
    rss = [int(line.split("=")[1]) for line in out.stderr.splitlines() if line.startswith("maxrss_kb=")]
    return wall, rss[-1] / 1024.0 if rss else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_report_") as d:
        log = Path(d) / "hour.tlog"
        cfg = Path(d) / "hour.toml"
        subprocess.run([sys.executable, "-m", "sitl_replay", "simulate", "--out", str(log), "--config-out",
                        str(cfg), "--grade", "navigation", "--rate", str(args.rate), "--duration",
                        str(args.hours * 3600.0), "--taxi", "20", "--drive-off", "10", "--seed", "3"],
                       check=True, stdout=subprocess.DEVNULL)
        out = Path(d) / "report.html"
        report_cmd = ["companion.cli", "report", str(log), "--config", str(cfg), "--out", str(out)]
        replay_cmd = ["companion.cli", "replay", str(log), "--config", str(cfg), "--no-progress"]
        runs_report, runs_replay, rss_report, rss_replay = [], [], [], []
        for _ in range(args.repeats):  # interleaved: the machine's load falls on both alike
            w, r = run_timed(report_cmd)
            runs_report.append(w)
            rss_report.append(r)
            w, r = run_timed(replay_cmd)
            runs_replay.append(w)
            rss_replay.append(r)
        page_mb = out.stat().st_size / 1e6

        from companion.config import load_config
        from companion.report import make_report, write_report

        t0 = time.perf_counter()
        report = make_report(log, load_config(cfg))
        write_report(report, Path(d) / "again.html")
        inproc = time.perf_counter() - t0
        samples = report.result.summary["imu_samples"]
        log_mb = log.stat().st_size / 1e6

    med_report, med_replay = statistics.median(runs_report), statistics.median(runs_replay)
    print(f"log: {args.hours:g} h at {args.rate:g} Hz, {samples} HIGHRES_IMU samples, {log_mb:.0f} MB; "
          f"{os.cpu_count()} cores; median of {args.repeats}")
    print()
    print("| command | wall s (median) | runs s | peak RSS MB |")
    print("|---|---|---|---|")
    print(f"| companion report | {med_report:.2f} | {', '.join(f'{x:.2f}' for x in runs_report)} | "
          f"{max(rss_report):.0f} |")
    print(f"| companion replay | {med_replay:.2f} | {', '.join(f'{x:.2f}' for x in runs_replay)} | "
          f"{max(rss_replay):.0f} |")
    print()
    print(f"page: {page_mb:.2f} MB, {len(report.figures)} figures; convergence: "
          f"{len(report.entries[-1].updates) if report.entries else 0} updates every "
          f"{report.update_interval_s:.3g} s")
    parts = ", ".join(f"{k} {v:.2f} s" for k, v in report.timings_s.items())
    print(f"in-process report {inproc:.2f} s: {parts}")
    ok = med_report < TARGET_S
    print(f"target: report under {TARGET_S:g} s: {'met' if ok else 'NOT met'} ({med_report:.2f} s)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
