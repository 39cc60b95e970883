"""`sitl-replay simulate` command line: outputs, options, and one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sitl_replay import cli

BASE = ["simulate", "--duration", "6", "--rate", "20", "--boot", "3"]


def run(tmp_path, *extra):
    out = tmp_path / "run.tlog"
    code = cli.main([*BASE, "--out", str(out), *extra])
    truth = json.loads((tmp_path / "run.truth.json").read_text()) if code == 0 else None
    return code, truth


def test_brief_example_command(tmp_path):
    out = tmp_path / "X.tlog"
    argv = [
        "simulate", "--out", str(out), "--lat", "48", "--lon", "30", "--alt", "100", "--heading", "37",
        "--roll", "1.5", "--pitch", "-2", "--grade", "navigation", "--message", "HIGHRES_IMU",
        "--rate", "100", "--duration", "30", "--seed", "3",
    ]  # fmt: skip
    assert cli.main(argv) == 0
    truth = json.loads((tmp_path / "X.truth.json").read_text())
    assert truth["rate_hz"] == 100.0 and truth["message"] == "HIGHRES_IMU" and truth["seed"] == 3
    assert truth["scenario"]["lat_deg"] == 48.0 and truth["scenario"]["heading_deg"] == 37.0
    (seg,) = truth["stationary_segments"]
    assert seg["samples"] == 3000 and seg["heading_deg"] == 37.0
    assert seg["tlog_start_usec"] == truth["clock"]["start_epoch_usec"]
    assert out.stat().st_size > 3000 * 70
    assert truth["command"].startswith("sitl-replay simulate --out X.tlog --lat 48")


def test_turns_taxi_drive_off_vibration_gyro_cal_and_overrides(tmp_path):
    code, truth = run(
        tmp_path, "--turn", "180", "--turn", "90,-45", "--turn-duration", "3", "--taxi", "5",
        "--drive-off", "2", "--vibration", "40", "--vibration-accel", "0.2,0.2,0.5",
        "--vibration-harmonics", "1,0.3", "--gyro-cal", "--vehicle", "rover", "--grade", "tactical",
        "--gyro-bias-deg-h", "0.7", "--arw-deg-rth", "0.01", "--accel-bias-mg", "0.2",
        "--message", "scaled_imu3",
    )  # fmt: skip
    assert code == 0
    kinds = [p["kind"] for p in truth["phases"]]
    assert kinds == ["boot", "taxi"] + ["stationary", "turn"] * 3 + ["stationary", "drive_off"]
    headings = [s["heading_deg"] for s in truth["stationary_segments"]]
    assert headings == [37.0, 217.0, 307.0, 262.0]
    assert sum(s["samples"] for s in truth["stationary_segments"]) == 6 * 20  # --duration is the total
    assert truth["grade"]["gyro_bias_deg_h"] == 0.7 and truth["grade"]["gyro_arw_deg_rth"] == 0.01
    assert truth["grade"]["accel_bias_mg"] == 0.2 and truth["grade"]["gyro_bias_instability_deg_h"] == 0.1
    assert truth["vibration"]["frequency_hz"] == 40.0 and truth["vibration"]["harmonics"] == [1.0, 0.3]
    assert truth["gyro_cal"]["enabled"] is True and truth["message"] == "SCALED_IMU3"
    assert truth["options"]["vehicle"] == "rover"


@pytest.mark.parametrize(
    "extra",
    [
        ["--lat", "95"],
        ["--lat", "north"],
        ["--rate", "0"],
        ["--grade", "strategic"],
        ["--message", "ATTITUDE"],
        ["--duration", "-5"],
        ["--turn", "abc"],
        ["--vibration", "50", "--vibration-accel", "1,2"],
        ["--gyro-bias-deg-h", "-1"],
        ["--taxi", "0.5"],
        ["--start-epoch", "-3"],
        ["--seed", "-1"],
        ["--vehicle", "plane"],
    ],
)
def test_bad_arguments_give_one_line_error_and_exit_2(tmp_path, capsys, extra):
    code, _ = run(tmp_path, *extra)
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in err
    assert not (tmp_path / "run.tlog").exists()


def test_missing_out_and_unwritable_path(tmp_path, capsys):
    assert cli.main(["simulate"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert cli.main([*BASE, "--out", str(tmp_path / "no" / "dir" / "x.tlog")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No such file" in err[0]


def test_help_lists_stream_slot_and_sample_command(capsys):
    assert cli.main(["--help"]) == 0
    assert "stream" in capsys.readouterr().out
    assert cli.main(["simulate", "--help"]) == 0
    assert cli.SAMPLE_COMMAND.split()[-1] in capsys.readouterr().out.replace("\n", " ")


def test_python_dash_m_entry_point(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "sitl_replay", *BASE, "--out", str(tmp_path / "m.tlog")],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "m.tlog").stat().st_size > 0 and (tmp_path / "m.truth.json").exists()
    bad = subprocess.run(
        [sys.executable, "-m", "sitl_replay", "simulate", "--out", str(tmp_path / "b.tlog"), "--pitch", "95"],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
