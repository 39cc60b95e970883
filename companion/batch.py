"""Validation of many logs at once: `companion replay A.tlog B.tlog logs/ 'runs/*.tlog' --jobs N`.

Each log is one companion.replay.replay_log in a worker process (a log is the unit of work: one
process parses and replays it, exactly as a single replay does), and gives one row: rests,
fixes, valid fixes, the error of its fix against the GNSS it recorded (metres and reported
sigmas), the sensor verdict and the reason. A log that cannot be read gets its row with the error;
the others go on. Rows come back in the order the logs were given.
"""

from __future__ import annotations

import concurrent.futures
import csv
import glob
import io
import json
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, TextIO

from companion.config import Config

# Row keys, in the CSV's column order.
COLUMNS = ("log", "rests", "fixes", "valid_fixes", "error_m", "error_sigmas", "error_north_m",
           "sensor_verdict", "reason", "error")
LOG_SUFFIXES = (".tlog",)


class BatchError(ValueError):
    """A log argument that matches nothing, in one line."""


def expand_logs(args: Sequence[str]) -> list[Path]:
    """Files as given; directories: every *.tlog below them, sorted; a pattern the shell did not
    expand (quoted): its matches, sorted. Each log once, in the order first named."""
    out: list[Path] = []
    for a in args:
        p = Path(a)
        if p.is_dir():
            found = sorted(q for q in p.rglob("*") if q.suffix in LOG_SUFFIXES and q.is_file())
        elif p.exists() or not glob.has_magic(a):
            found = [p]  # a missing file gets its own row with the error
        else:
            found = sorted(Path(m) for m in glob.glob(a, recursive=True))
            if not found:
                raise BatchError(f"{a!r} matches no file")
        out.extend(found)
    seen: set[Path] = set()
    return [p for p in out if not (p in seen or seen.add(p))]


def _fix_of(fixes: list[Any]) -> int | None:
    """The fix a log is judged by: its last valid one, else its last one."""
    valid = [i for i, f in enumerate(fixes) if f.valid]
    return valid[-1] if valid else (len(fixes) - 1 if fixes else None)


def replay_row(path: Path, cfg: Config) -> dict[str, Any]:
    """One log's row (never raises for a bad log: the error is in the row)."""
    from companion.replay import replay_log
    from companion.wire.reader import TlogError

    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    row["log"] = str(path)
    try:
        result = replay_log(path, cfg)
    except (TlogError, OSError, ValueError) as exc:
        row["error"] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return row
    s, fixes = result.summary, result.fixes
    row.update(rests=s["segments"], fixes=len(fixes), valid_fixes=s["valid_fixes"])
    k = _fix_of(fixes)
    if k is not None:
        fix = fixes[k]
        row["sensor_verdict"] = fix.sensor_verdict
        row["reason"] = fix.reason or None
        err = next((e for e in s["gnss_errors"] if e["fix"] == k), None)
        if err is not None:
            row.update(error_m=err["error_m"], error_sigmas=err["error_sigmas"],
                       error_north_m=err["error_north_m"])
    else:
        row["reason"] = s.get("reason")
    return row


class _Progress:
    """One line per finished log and the overall count, on stderr when it is a terminal."""

    def __init__(self, total: int, stream: TextIO | None) -> None:
        self.total, self.done = total, 0
        self.stream = stream if stream is not None and stream.isatty() else None

    def update(self, row: dict[str, Any]) -> None:
        self.done += 1
        if self.stream is None:
            return
        what = f"error: {row['error']}" if row["error"] else f"{row['valid_fixes']} valid fix(es)"
        self.stream.write(f"\r[{self.done}/{self.total}] {row['log']}: {what}\033[K\n")
        self.stream.flush()


def run_batch(paths: Sequence[Path], cfg: Config, *, jobs: int | None = None,
              progress: TextIO | None = None) -> list[dict[str, Any]]:
    """Rows for paths, replayed by `jobs` worker processes (default: the number of cores)."""
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(paths)))
    bar = _Progress(len(paths), progress)
    rows: list[dict[str, Any] | None] = [None] * len(paths)
    if jobs == 1:
        for i, p in enumerate(paths):
            rows[i] = replay_row(p, cfg)
            bar.update(rows[i])
        return rows  # type: ignore[return-value]
    with concurrent.futures.ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(replay_row, p, cfg): i for i, p in enumerate(paths)}
        for fut in concurrent.futures.as_completed(futures):
            i = futures[fut]
            try:
                rows[i] = fut.result()
            except Exception as exc:  # a worker died (out of memory, killed): that log's row says so
                rows[i] = {**dict.fromkeys(COLUMNS), "log": str(paths[i]),
                           "error": f"worker failed: {type(exc).__name__}: {exc}"}
            bar.update(rows[i])
    return rows  # type: ignore[return-value]


def write_csv(rows: Iterable[dict[str, Any]], out: TextIO) -> None:
    w = csv.DictWriter(out, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r[k] is None else r[k]) for k in COLUMNS})


def json_lines(rows: Iterable[dict[str, Any]]) -> str:
    return "".join(json.dumps({"type": "log", **r}, allow_nan=False) + "\n" for r in rows)


def format_rows(rows: Sequence[dict[str, Any]]) -> str:
    """The table on stdout: one line per log, then the totals."""
    buf = io.StringIO()
    name_w = max([len("log"), *(len(r["log"]) for r in rows)])
    buf.write(f"{'log':<{name_w}} {'rests':>5} {'fixes':>5} {'valid':>5} {'err_m':>8} {'err_sig':>7}  "
              "verdict / reason\n")
    for r in rows:
        if r["error"]:
            dashes = f"{'-':>5} {'-':>5} {'-':>5} {'-':>8} {'-':>7}"
            buf.write(f"{r['log']:<{name_w}} {dashes}  error: {r['error']}\n")
            continue
        err_m = f"{r['error_m']:.0f}" if r["error_m"] is not None else "-"
        err_s = f"{r['error_sigmas']:.2f}" if r["error_sigmas"] is not None else "-"
        words = "; ".join(x for x in (r["sensor_verdict"], r["reason"]) if x)
        buf.write(f"{r['log']:<{name_w}} {r['rests']:>5} {r['fixes']:>5} {r['valid_fixes']:>5} {err_m:>8} "
                  f"{err_s:>7}  {words}\n")
    bad = sum(1 for r in rows if r["error"])
    valid = sum(r["valid_fixes"] or 0 for r in rows)
    buf.write(f"{len(rows)} log(s), {bad} unreadable, {valid} valid fix(es)\n")
    return buf.getvalue()


def main_batch(args: Any, cfg: Config) -> int:
    """`companion replay` with several logs (or --csv/--jobs): the table or JSON lines on stdout."""
    paths = expand_logs(args.log)
    rows = run_batch(paths, cfg, jobs=args.jobs, progress=None if args.no_progress else sys.stderr)
    if args.csv:
        with open(args.csv, "w", encoding="utf-8", newline="") as f:
            write_csv(rows, f)
    sys.stdout.write(json_lines(rows) if args.json else format_rows(rows))
    return 1 if any(r["error"] for r in rows) else 0  # scripts notice a log that could not be read
