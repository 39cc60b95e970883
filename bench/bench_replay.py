"""The whole `companion replay` process against pymavlink merely parsing the same tlog, in one run.

Targets (issue 22, against pymavlink with fastcrc as pip installs it: 2.4.50 parses 35-50k msgs/s
here): >= 20x on a 200,000-message HIGHRES_IMU log (wall time of the whole process, Python start-up
included) and >= 50x in messages per second on a log of 3 million messages; peak memory of the
replay process must not grow with the log. Medians of --repeats runs.
With --baseline REV the big log is also replayed by that git revision (a temporary worktree,
whose kernels this script builds there first), or with --baseline-tree DIR by a checkout already
built (e.g. `git archive REV | tar -x -C DIR`, then `python setup.py build_ext --inplace` in DIR),
its runs interleaved with this tree's, both logs: a before/after in one run.
The replays and the reader run with the compiled kernels (companion/wire/_kernel.c,
companion/detect/_kernel.c, companion/solve/_kernel.c and companion/stream/_kernel.c, when
built) and with their numpy references (COMPANION_KERNEL=numpy), interleaved, so the kernels'
share shows.
fasttlogparser (the C++/pybind11 tlog parser on PyPI) parsing the big log in-process is measured
too when it is importable here, or in the interpreter --fasttlogparser-python names; it compiles
from source: `pip install scikit-build-core pybind11 numpy`, then
`pip install --no-build-isolation fasttlogparser` (about 1.5 minutes on this machine).

    .venv/bin/python bench/bench_replay.py [--big-samples 3000000] [--repeats 3]
        [--baseline REV | --baseline-tree DIR] [--fasttlogparser-python /path/to/venv/bin/python]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pymavlink import mavutil

REPO = Path(__file__).resolve().parents[1]


def simulate(out: Path, samples: int, rate_hz: float = 100.0) -> None:
    duration = samples / rate_hz - 30.0
    cmd = [sys.executable, "-m", "sitl_replay", "simulate", "--out", str(out), "--grade", "navigation",
           "--rate", str(rate_hz), "--duration", f"{duration:.2f}", "--taxi", "20", "--drive-off", "10",
           "--seed", "1", "--config-out", str(out.with_suffix(".toml"))]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def pymavlink_version() -> str:
    """'pymavlink 2.4.50 with fastcrc 0.5.0': the baseline the ratios are against."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        crc = f"with fastcrc {version('fastcrc')}"
    except PackageNotFoundError:
        crc = "without fastcrc (its pure-Python CRC)"
    return f"pymavlink {version('pymavlink')} {crc}"


def pymavlink_parse_s(path: Path) -> tuple[float, int]:
    t0 = time.perf_counter()
    m = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    n = 0
    while m.recv_msg() is not None:
        n += 1
    return time.perf_counter() - t0, n


# An installed package runs from compiled bytecode; this machine sets PYTHONDONTWRITEBYTECODE,
# which would make every start compile ~15,000 lines again (~0.1 s), so the bench lets Python
# cache bytecode as it does on a vehicle, and warms that cache with one untimed run.
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


# The replay runs in a child that reports its own peak RSS (VmHWM of its address space). The
# rusage maxrss from wait4 is not used: Linux carries the pre-exec RSS into it, and a child
# spawned by this (large) process would report the bench's own peak instead of the replay's.
_CHILD = """import runpy, sys
sys.argv = ["companion", *sys.argv[1:]]
try:
    runpy.run_module("companion", run_name="__main__", alter_sys=True)
finally:
    with open("/proc/self/status") as status:
        sys.stderr.write("".join(line for line in status if line.startswith("VmHWM")))
"""


REFERENCE = {"COMPANION_KERNEL": "numpy"}


def replay_process(
    path: Path, tree: Path | None = None, extra_env: dict | None = None
) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MB) of `companion replay --json` as a separate process; of the
    companion package in ``tree`` (a checkout) instead of the installed one, if given."""
    cmd = [sys.executable, "-c", _CHILD, "replay", str(path), "--config", str(path.with_suffix(".toml")),
           "--json", "--no-progress"]
    env = ENV if tree is None else {**ENV, "PYTHONPATH": str(tree)}
    env = {**env, **(extra_env or {})}
    # `python -c` puts the working directory first on sys.path: run the child in the tree it
    # measures, so that the repository's own companion/ never shadows the baseline's.
    cwd = tree if tree is not None else REPO
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, text=True, cwd=cwd)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"companion replay failed with {proc.returncode}: {proc.stderr[-500:]}")
    hwm = [line.split() for line in proc.stderr.splitlines() if line.startswith("VmHWM")]
    return wall, float(hwm[-1][1]) / 1024 if hwm else math.nan


def frames_in(path: Path) -> int:
    from companion.wire.reader import read_tlog

    return sum(len(b) for b in read_tlog(path))


def reader_only_s(path: Path, kernel: bool = True) -> float:
    """In-process seconds of the tlog reader alone (frames found and CRC-checked, the replay's
    messages decoded): the floor under the whole replay, with no pipeline at all; with the
    compiled kernel or its numpy reference."""
    from companion.replay import WANTED
    from companion.wire import reader

    prev = reader.use_kernel(kernel)
    try:
        t0 = time.perf_counter()
        for batch in reader.read_tlog(path, names=WANTED):
            batch.arrays()
        return time.perf_counter() - t0
    finally:
        reader.use_kernel(prev)


def kernel_built() -> bool:
    from companion.wire.reader import kernel_available

    return kernel_available()


def kernels_built() -> str:
    """Which of the four optional kernels this tree has built, for the report."""
    from companion.detect.stats import KERNEL as detect
    from companion.solve.segment import KERNEL as solve
    from companion.stream.kernel import KERNEL as stream

    built = {"wire": kernel_built(), "detect": detect.available, "solve": solve.available,
             "stream": stream.available}
    return ", ".join(f"{name} {'built' if ok else 'NOT built'}" for name, ok in built.items())


_FTP = """import sys, time
import fasttlogparser
t0 = time.perf_counter()
messages, _ = fasttlogparser.parseTLog(sys.argv[1])
print(time.perf_counter() - t0, sum(len(next(iter(v.values()))) for v in messages.values() if v))
"""


def fasttlogparser_parse_s(path: Path, python: str) -> tuple[float, int] | None:
    """(in-process seconds, messages) of fasttlogparser.parseTLog on path, or None if absent."""
    proc = subprocess.run([python, "-c", _FTP, str(path)], capture_output=True, text=True)
    if proc.returncode != 0:
        return None
    t, n = proc.stdout.split()
    return float(t), int(n)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small-samples", type=int, default=200_000)
    ap.add_argument("--big-samples", type=int, default=3_000_000)
    ap.add_argument("--repeats", type=int, default=3)
    base_args = ap.add_mutually_exclusive_group()
    base_args.add_argument("--baseline", metavar="REV", help="also replay both logs with this git revision")
    base_args.add_argument("--baseline-tree", metavar="DIR", type=Path,
                           help="also replay both logs with the checkout in DIR (kernels built there)")
    ap.add_argument("--fasttlogparser-python", default=sys.executable, metavar="PYTHON",
                    help="an interpreter that has fasttlogparser (default: this one)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        small, big = Path(tmp) / "small.tlog", Path(tmp) / "big.tlog"
        simulate(small, args.small_samples)
        simulate(big, args.big_samples)
        # the replay processes first, while this process is still small (it forks them)
        replay_process(small)  # warm the bytecode cache (untimed)
        kernel = kernel_built()
        ours_small, ref_small, ref_big = [], [], []
        for _ in range(args.repeats):  # kernel and numpy reference interleaved
            ours_small.append(replay_process(small))
            if kernel:
                ref_small.append(replay_process(small, extra_env=REFERENCE))
        base_big: list[tuple[float, float]] = []
        base_small: list[tuple[float, float]] = []
        if args.baseline or args.baseline_tree:
            base = args.baseline_tree or Path(tmp) / "baseline"
            if args.baseline:
                subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(base),
                                args.baseline], check=True)
                subprocess.run([sys.executable, "setup.py", "build_ext", "--inplace"], cwd=base,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
            try:
                replay_process(small, base)  # its bytecode cache
                ours_big = []
                for _ in range(args.repeats):  # interleaved: both see the same machine load
                    base_small.append(replay_process(small, base))
                    ours_big.append(replay_process(big))
                    base_big.append(replay_process(big, base))
                    if kernel:
                        ref_big.append(replay_process(big, extra_env=REFERENCE))
            finally:
                if args.baseline:
                    subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(base)],
                                   check=False)
        else:
            ours_big = []
            for _ in range(args.repeats):
                ours_big.append(replay_process(big))
                if kernel:
                    ref_big.append(replay_process(big, extra_env=REFERENCE))
        pym = [pymavlink_parse_s(small) for _ in range(args.repeats)]
        reader_big, reader_ref = [], []
        for _ in range(args.repeats):
            reader_big.append(reader_only_s(big, kernel))
            if kernel:
                reader_ref.append(reader_only_s(big, False))
        ftp = [fasttlogparser_parse_s(big, args.fasttlogparser_python) for _ in range(args.repeats)]
        n_small, n_big = frames_in(small), frames_in(big)
        assert all(n == n_small for _, n in pym), "pymavlink and companion.wire disagree on the count"
    pym_s = statistics.median(t for t, _ in pym)
    small_s = statistics.median(t for t, _ in ours_small)
    big_s = statistics.median(t for t, _ in ours_big)
    pym_rate, big_rate = n_small / pym_s, n_big / big_s
    reader_s = statistics.median(reader_big)
    print(f"{'':42} {'messages':>10} {'seconds':>8} {'msgs/s':>10} {'peak MB':>8}")
    print(f"{'pymavlink parse only (200k log)':42} {n_small:>10,} {pym_s:>8.2f} {pym_rate:>10,.0f} {'':>8}")
    print(f"{'companion replay, whole process (200k log)':42} {n_small:>10,} {small_s:>8.2f} "
          f"{n_small / small_s:>10,.0f} {max(m for _, m in ours_small):>8.0f}")
    print(f"{'companion replay, whole process (big log)':42} {n_big:>10,} {big_s:>8.2f} "
          f"{big_rate:>10,.0f} {max(m for _, m in ours_big):>8.0f}")
    print(f"{'companion.wire reader alone, in-process (big)':42} {n_big:>10,} {reader_s:>8.2f} "
          f"{n_big / reader_s:>10,.0f} {'':>8}")
    if kernel:
        rs, rb, rr = (statistics.median(t for t, _ in ref_small), statistics.median(t for t, _ in ref_big),
                      statistics.median(reader_ref))
        print(f"{'  numpy reference: replay (200k log)':42} {n_small:>10,} {rs:>8.2f} {n_small / rs:>10,.0f} "
              f"{max(m for _, m in ref_small):>8.0f}")
        print(f"{'  numpy reference: replay (big log)':42} {n_big:>10,} {rb:>8.2f} {n_big / rb:>10,.0f} "
              f"{max(m for _, m in ref_big):>8.0f}")
        print(f"{'  numpy reference: reader alone (big)':42} {n_big:>10,} {rr:>8.2f} {n_big / rr:>10,.0f}")
    else:
        print("compiled kernel: not built (pip install -e . with a C compiler); all of this is numpy")
    ftp_s = statistics.median(t for t, _ in ftp) if all(ftp) else None
    if ftp_s is not None:
        print(f"{'fasttlogparser parse only, in-process (big)':42} {ftp[0][1]:>10,} {ftp_s:>8.2f} "
              f"{ftp[0][1] / ftp_s:>10,.0f} {'':>8}")
    else:
        print("fasttlogparser: not installed (see this file's docstring)")
    print(f"ratio, 200k log, whole process vs pymavlink parse: {pym_s / small_s:.1f}x (target >= 20x)")
    print(f"ratio, big log, msgs/s vs pymavlink's:             {big_rate / pym_rate:.1f}x (target >= 50x)")
    print(f"ratio, big log, reader alone vs pymavlink's:       {n_big / reader_s / pym_rate:.1f}x")
    if kernel:
        print(f"numpy reference instead: {pym_s / rs:.1f}x / {n_big / rb / pym_rate:.1f}x / "
              f"{n_big / rr / pym_rate:.1f}x; kernel vs reference: replay {rs / small_s:.2f}x / "
              f"{rb / big_s:.2f}x, reader {rr / reader_s:.2f}x")
    if ftp_s is not None:
        print(f"ratio, big log, whole replay vs fasttlogparser's parse alone: {ftp_s / big_s:.2f}x "
              "(target > 1: the whole replay ahead of the C++ parser)")
    if base_big:
        name = args.baseline or args.baseline_tree
        base_s, base_small_s = (statistics.median(t for t, _ in base_big),
                                statistics.median(t for t, _ in base_small))
        print(f"baseline {name}: 200k log {base_small_s:.2f} s ({pym_s / base_small_s:.1f}x pymavlink), "
              f"big log {base_s:.2f} s ({n_big / base_s / pym_rate:.1f}x; "
              f"peak {max(m for _, m in base_big):.0f} MB)")
        print(f"ratio, this tree vs {name}: 200k log {base_small_s / small_s:.2f}x, big log "
              f"{base_s / big_s:.2f}x (target >= 1)")
    print(f"medians of {args.repeats}; {os.cpu_count()} cores; machine shared, compare within this run; "
          f"{pymavlink_version()}; load average {os.getloadavg()[0]:.1f} at the end; "
          f"kernels: {kernels_built()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
