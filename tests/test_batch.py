"""`companion replay` over many logs: directories and globs expanded, worker processes, one row per
log in the order given, bad and empty files and missing ones in their own rows, the CSV and JSON
lines parsed back; every good row equals that log's single replay."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from helpers_compare import assert_close_nested

from companion.batch import COLUMNS, expand_logs, replay_row, run_batch
from companion.config import load_config
from companion.replay import replay_log
from sitl_replay.cli import main as sitl_main

ROOT = Path(__file__).parent.parent


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """Three good simulated logs (one site and landmark, three noise draws), a file of random bytes,
    an empty file."""
    d = tmp_path_factory.mktemp("batch")
    for k in range(3):
        argv = ["simulate", "--out", str(d / f"good{k}.tlog"), "--grade", "navigation", "--rate", "20",
                "--duration", "600", "--taxi", "3", "--drive-off", "3", "--seed", str(10 + k),
                "--config-out", str(d / "cfg.toml")]  # fmt: skip
        assert sitl_main(argv) == 0
        (d / f"good{k}.truth.json").unlink()
    rng = __import__("random").Random(5)
    (d / "bad.tlog").write_bytes(bytes(rng.randrange(256) for _ in range(20_000)))
    (d / "empty.tlog").write_bytes(b"")
    cfg_path = d.parent / f"{d.name}.toml"
    shutil.move(d / "cfg.toml", cfg_path)
    return d, cfg_path


def test_expand_logs_directories_globs_and_order(folder, tmp_path):
    d, _ = folder
    names = [p.name for p in expand_logs([str(d)])]
    assert names == ["bad.tlog", "empty.tlog", "good0.tlog", "good1.tlog", "good2.tlog"]
    again = expand_logs([str(d / "good1.tlog"), str(d / "good*.tlog")])
    assert [p.name for p in again] == ["good1.tlog", "good0.tlog", "good2.tlog"]  # each once
    with pytest.raises(ValueError, match="matches no file"):
        expand_logs([str(tmp_path / "nothing*.tlog")])


def test_batch_rows_equal_the_single_replays(folder):
    d, cfg_path = folder
    cfg = load_config(cfg_path)
    paths = [*expand_logs([str(d)]), d / "missing.tlog"]
    rows = run_batch(paths, cfg, jobs=2)
    assert [r["log"] for r in rows] == [str(p) for p in paths]
    by = {Path(r["log"]).name: r for r in rows}
    for name in ("bad.tlog", "empty.tlog"):
        assert by[name]["error"] is None and by[name]["valid_fixes"] == 0 and by[name]["reason"]
    assert "No such file" in by["missing.tlog"]["error"]
    for k in range(3):
        row, single = by[f"good{k}.tlog"], replay_log(d / f"good{k}.tlog", cfg)
        assert row["error"] is None and row["rests"] == single.summary["segments"] >= 1
        assert row["valid_fixes"] == single.summary["valid_fixes"]
        last = single.summary["gnss_errors"][-1]
        assert_close_nested(row["error_m"], last["error_m"])
        assert_close_nested(row["error_sigmas"], last["error_sigmas"])
        assert row["sensor_verdict"] == single.fixes[-1].sensor_verdict
    assert_close_nested(rows[:-1], [replay_row(p, cfg) for p in paths[:-1]])  # processes = in-process


def test_cli_table_csv_and_json_lines(folder, tmp_path):
    d, cfg_path = folder
    out_csv = tmp_path / "rows.csv"
    cmd = [sys.executable, "-m", "companion", "replay", str(d), str(d / "missing.tlog"), "--config",
           str(cfg_path), "--csv", str(out_csv), "--jobs", "2"]  # fmt: skip
    table = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert table.returncode == 1  # one log could not be read: scripts notice
    lines = table.stdout.strip().splitlines()
    assert len(lines) == 1 + 6 + 1 and lines[-1] == "6 log(s), 1 unreadable, 3 valid fix(es)"
    assert "Traceback" not in table.stderr
    with open(out_csv, newline="") as f:
        got = list(csv.DictReader(f))
    assert [r["log"] for r in got] == [ln.split()[0] for ln in lines[1:-1]]
    assert list(got[0]) == list(COLUMNS)
    js = subprocess.run([*cmd[:-4], "--json"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    rows = [json.loads(x) for x in js.stdout.splitlines()]
    assert [r["type"] for r in rows] == ["log"] * 6
    for r, c in zip(rows, got, strict=True):
        assert r["log"] == c["log"] and (r["valid_fixes"] or 0) == int(c["valid_fixes"] or 0)
    bad = subprocess.run([*cmd[:5], "--jobs", "0"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1
