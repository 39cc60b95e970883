"""sitl_replay.degrade against independent truth: degraded tlogs read back with pymavlink (counts,
CRCs, wild IMU times), loss statistics on long synthetic logs, and order properties (hypothesis).
"""

from __future__ import annotations

import itertools
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from helpers_sim import pymavlink_read
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.wire.frames import IFLAG_SIGNED, SIGNATURE_LEN, Stream, encode_tlog, frame_bytes
from companion.wire.reader import scan_tlog
from sitl_replay import degrade as dg
from sitl_replay.cli import main as sitl_main

T0_USEC = 1_700_000_000_000_000
IMU_N = 400  # 20 s at 20 Hz


def sender(m) -> tuple[int, int, int]:
    return m.get_seq(), m.get_srcSystem(), m.get_srcComponent()


def of_type(msgs: list, name: str) -> list:
    return [m for m in msgs if m.get_type() == name]


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    """Short simulated logs: HIGHRES_IMU in MAVLink 2, SCALED_IMU2 in MAVLink 1."""
    d = tmp_path_factory.mktemp("degrade")
    common = ["--grade", "navigation", "--duration", "20", "--rate", "20", "--seed", "4"]
    made = {}
    for key, extra in (("v2", []), ("v1", ["--message", "SCALED_IMU2", "--mavlink-version", "1"])):
        out = d / f"{key}.tlog"
        assert sitl_main(["simulate", "--out", str(out), *common, *extra]) == 0
        made[key] = out
    return made


def synthetic(n: int, heartbeat_every: int = 0) -> bytes:
    """n HIGHRES_IMU frames 1 ms apart, time_usec = index (unique frames), plus optional heartbeats."""
    k = np.arange(n)
    streams = [Stream("HIGHRES_IMU", T0_USEC + k * 1000, {"time_usec": k})]
    if heartbeat_every:
        hb = k[::heartbeat_every]
        streams.append(Stream("HEARTBEAT", T0_USEC + hb * 1000 + 1, {"custom_mode": hb}))
    return encode_tlog(streams)


def degraded(tmp_path: Path, src: Path, spec, seed: int = 1) -> tuple[Path, dict]:
    out, report = dg.degrade(src.read_bytes(), spec, seed)
    path = tmp_path / "out.tlog"
    path.write_bytes(out)
    return path, report


# --- records ------------------------------------------------------------------------------------


def test_split_join_round_trip_v1_v2_and_signed(logs):
    for path in logs.values():
        data = path.read_bytes()
        records = dg.split_records(data)
        assert dg.join_records(records) == data
        assert len(records) == len(pymavlink_read(path)[0])
    signed = bytearray(frame_bytes("HEARTBEAT", 3))
    signed[2] |= IFLAG_SIGNED
    frames = [bytes(signed) + bytes(SIGNATURE_LEN), frame_bytes("HEARTBEAT", 4, mavlink_version=1)]
    records = [(T0_USEC, frames[0]), (T0_USEC + 1, frames[1])]
    assert dg.split_records(dg.join_records(records)) == records


def test_split_names_the_offset_of_bad_input(logs):
    data = logs["v2"].read_bytes()
    with pytest.raises(ValueError, match="truncated"):
        dg.split_records(data[:-1])
    with pytest.raises(ValueError, match="offset 8"):
        dg.split_records(bytes(8) + b"\x00" + data[9:])


# --- loss ---------------------------------------------------------------------------------------


def test_drop_random_counts_match_pymavlink(tmp_path, logs):
    path, report = degraded(tmp_path, logs["v2"], [("drop_random", {"fraction": 0.2})])
    msgs, bad = pymavlink_read(path)
    before = Counter(m.get_type() for m in pymavlink_read(logs["v2"])[0])
    after = Counter(m.get_type() for m in msgs)
    assert bad == 0
    assert 40 <= report["dropped"] <= 120  # binomial(400, 0.2): 80 +- 8
    assert after["HIGHRES_IMU"] == IMU_N - report["dropped"] == report["frames_out"]["HIGHRES_IMU"]
    assert {k: v for k, v in after.items() if k != "HIGHRES_IMU"} == {
        k: v for k, v in before.items() if k != "HIGHRES_IMU"
    }


def test_drop_random_names_none_takes_any_frame(logs):
    records = dg.split_records(logs["v2"].read_bytes())
    out, n = dg.drop_random(records, 1.0, np.random.default_rng(0), names=None)
    assert (out, n) == ([], len(records))
    out, n = dg.drop_random(records, 1.0, np.random.default_rng(0), names=["heartbeat"])
    assert n == 20 and dg.count_names(out).get("HEARTBEAT") is None


def test_gilbert_elliott_formulas():
    p, r = dg.gilbert_elliott_probs(0.1, 5.0)
    assert r == pytest.approx(0.2) and p / (p + r) == pytest.approx(0.1)
    for bad in ((1.0, 5.0), (-0.1, 5.0), (0.1, 0.5), (0.9, 1.0)):
        with pytest.raises(ValueError):
            dg.gilbert_elliott_probs(*bad)


@pytest.mark.parametrize(("mean_loss", "mean_burst"), [(0.1, 5.0), (0.3, 2.0)])
def test_bursty_loss_rate_and_burst_length(mean_loss, mean_burst):
    n = 100_000
    records = dg.split_records(synthetic(n))
    out, dropped = dg.drop_bursty(records, mean_loss, mean_burst, np.random.default_rng(11))
    # Which frames survived, from their stamps (1 ms apart); runs of missing indices are bursts.
    kept = np.zeros(n, dtype=bool)
    kept[(np.array([s for s, _ in out]) - T0_USEC) // 1000] = True
    assert dropped == n - kept.sum()
    edges = np.diff(np.r_[0, (~kept).astype(int), 0])
    runs = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    # Markov-correlated loss: sd of the rate ~ 0.003 here, of the mean run ~ 0.1 frames.
    assert dropped / n == pytest.approx(mean_loss, abs=0.015)
    assert runs.mean() == pytest.approx(mean_burst, abs=0.4)


def test_bursty_counts_match_pymavlink(tmp_path, logs):
    spec = [("drop_bursty", {"mean_loss": 0.25, "mean_burst": 4})]
    path, report = degraded(tmp_path, logs["v2"], spec)
    msgs, bad = pymavlink_read(path)
    assert bad == 0 and report["dropped"] > 0
    assert len(of_type(msgs, "HIGHRES_IMU")) == IMU_N - report["dropped"]


def test_outage_removes_imu_frames_in_the_window_only(tmp_path, logs):
    original, _ = pymavlink_read(logs["v2"])
    t0_s = original[0]._timestamp
    lo_s, hi_s = t0_s + 5.0, t0_s + 8.0

    def inside(m) -> bool:
        return lo_s - 1e-7 <= m._timestamp < hi_s - 1e-7

    path, report = degraded(tmp_path, logs["v2"], [("drop_outage", {"start_s": 5.0, "duration_s": 3.0})])
    msgs, bad = pymavlink_read(path)
    imu_inside = [m for m in of_type(original, "HIGHRES_IMU") if inside(m)]
    assert bad == 0 and len(imu_inside) == 60 == report["dropped"]
    assert not [m for m in of_type(msgs, "HIGHRES_IMU") if inside(m)]
    assert len(of_type(msgs, "HIGHRES_IMU")) == IMU_N - 60
    assert [m.get_msgbuf() for m in msgs if m.get_type() != "HIGHRES_IMU"] == [
        m.get_msgbuf() for m in original if m.get_type() != "HIGHRES_IMU"
    ]


# --- repeats, swaps -----------------------------------------------------------------------------


def test_repeats_are_adjacent_identical_copies(tmp_path, logs):
    path, report = degraded(tmp_path, logs["v2"], [("repeat_frames", {"fraction": 0.1})])
    msgs, bad = pymavlink_read(path)
    imu = [bytes(m.get_msgbuf()) for m in of_type(msgs, "HIGHRES_IMU")]
    assert bad == 0 and report["repeated"] > 10
    assert len(imu) == IMU_N + report["repeated"]
    assert sum(a == b for a, b in itertools.pairwise(imu)) == report["repeated"]


def test_swaps_keep_stamps_and_the_multiset_of_frames(tmp_path, logs):
    path, report = degraded(tmp_path, logs["v2"], [("swap_adjacent", {"fraction": 0.1})])
    msgs, bad = pymavlink_read(path)
    original, _ = pymavlink_read(logs["v2"])
    assert bad == 0 and report["swapped_pairs"] > 5
    assert [m._timestamp for m in msgs] == [m._timestamp for m in original]
    assert Counter(bytes(m.get_msgbuf()) for m in msgs) == Counter(bytes(m.get_msgbuf()) for m in original)
    times = np.array([m.time_usec for m in of_type(msgs, "HIGHRES_IMU")], dtype=np.int64)
    assert int((np.diff(times) < 0).sum()) == report["swapped_pairs"]


# --- corruption ---------------------------------------------------------------------------------


@pytest.mark.parametrize(("key", "name", "field", "per_s", "top"), [
    ("v2", "HIGHRES_IMU", "time_usec", 10**6, 2**64 - 1),
    ("v1", "SCALED_IMU2", "time_boot_ms", 10**3, 2**32 - 1),
])  # fmt: skip
def test_wild_restamps_decode_with_a_valid_crc(tmp_path, logs, key, name, field, per_s, top):
    path, report = degraded(tmp_path, logs[key], [("restamp_wild", {"count_or_fraction": 30})])
    msgs, bad = pymavlink_read(path)
    original, _ = pymavlink_read(logs[key])
    assert bad == 0 and report["restamped"] == 30
    _, counters = scan_tlog(path, [name])
    assert counters.crc_failures == 0 and counters.bytes_skipped == 0
    pairs = list(zip(of_type(original, name), of_type(msgs, name), strict=True))
    changed = [(a, b) for a, b in pairs if getattr(a, field) != getattr(b, field)]
    assert len(changed) == 30
    kinds = Counter()
    for a, b in changed:
        old, new = getattr(a, field), getattr(b, field)
        kinds[{old + 10 * per_s: "ahead", 0: "zero", top: "max"}[new]] += 1
        assert b._timestamp == a._timestamp  # the tlog stamp stays
        assert sender(b) == sender(a)  # sequence number, sysid, compid
        assert b.get_msgbuf()[0] == a.get_msgbuf()[0]  # MAVLink version (magic byte)
        assert {k: v for k, v in b.to_dict().items() if k != field} == {
            k: v for k, v in a.to_dict().items() if k != field
        }
    assert set(kinds) == {"ahead", "zero", "max"}


def test_flips_make_crc_failures(tmp_path, logs):
    data = logs["v2"].read_bytes()
    path, report = degraded(tmp_path, logs["v2"], [("flip_bytes", {"fraction": 0.002})])
    assert report["flipped_bytes"] == round(0.002 * len(data)) > 50
    changed = np.frombuffer(path.read_bytes(), np.uint8) ^ np.frombuffer(data, np.uint8)
    assert int(np.count_nonzero(changed)) == report["flipped_bytes"]
    assert all(bin(b).count("1") == 1 for b in changed[changed != 0].tolist())
    _, bad = pymavlink_read(path)
    arrays, counters = scan_tlog(path, ["HIGHRES_IMU"])
    assert bad > 0 and counters.crc_failures > 0
    lost = IMU_N - arrays["HIGHRES_IMU"].shape[0]
    assert 0 < lost <= report["flipped_bytes"]


# --- composition, CLI ---------------------------------------------------------------------------


def test_degrade_is_deterministic_and_rejects_bad_specs(logs):
    data = logs["v2"].read_bytes()
    spec = [("drop_random", {"fraction": 0.1}), ("swap_adjacent", {"fraction": 0.1})]
    assert dg.degrade(data, spec, 3) == dg.degrade(data, spec, 3)
    assert dg.degrade(data, spec, 3)[0] != dg.degrade(data, spec, 4)[0]
    with pytest.raises(ValueError, match="last step"):
        dg.degrade(data, [("flip_bytes", {"fraction": 0.1}), *spec], 0)
    with pytest.raises(ValueError, match="unknown degrade step"):
        dg.degrade(data, [("shred", {})], 0)
    with pytest.raises(ValueError, match="fraction"):
        dg.degrade(data, [("repeat_frames", {"fraction": 1.5})], 0)


def test_cli_degrade_prints_a_report_that_pymavlink_confirms(tmp_path, logs, capsys):
    out = tmp_path / "cli.tlog"
    args = ["--drop", "0.1", "--outage", "2", "1", "--burst-loss", "0.1", "--burst-len", "3"]
    args += ["--repeat", "0.05", "--swap", "0.05", "--wild", "4", "--seed", "9"]
    assert sitl_main(["degrade", str(logs["v2"]), str(out), *args]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1
    report = json.loads(lines[0])
    assert [s["step"] for s in report["steps"]] == [
        "drop_outage", "drop_bursty", "drop_random", "repeat_frames", "swap_adjacent", "restamp_wild",
    ]  # fmt: skip
    msgs, bad = pymavlink_read(out)
    assert bad == 0 and report["restamped"] == 4
    assert len(of_type(msgs, "HIGHRES_IMU")) == IMU_N - report["dropped"] + report["repeated"]
    assert report["frames_out"] == dict(sorted(Counter(m.get_type() for m in msgs).items()))
    assert sitl_main(["degrade", str(logs["v2"]), str(out), "--burst-loss", "0.1"]) == 2
    assert sitl_main(["degrade", str(logs["v2"]), str(out), "--drop", "2"]) == 2
    assert "error" in capsys.readouterr().err


# --- properties ---------------------------------------------------------------------------------

POOL = dg.split_records(synthetic(60, heartbeat_every=3))


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(0, len(POOL)),
    fraction=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_drop_repeat_swap_keep_the_order_of_untouched_frames(n, fraction, seed):
    records = POOL[:n]
    rng = np.random.default_rng(seed)

    def is_imu(r: dg.Record) -> bool:
        return dg.frame_name(r[1]) == "HIGHRES_IMU"

    others = [r for r in records if not is_imu(r)]

    kept, dropped = dg.drop_random(records, fraction, rng)
    it = iter(records)
    assert all(r in it for r in kept)  # a subsequence, in order
    assert len(kept) == n - dropped and [r for r in kept if not is_imu(r)] == others

    doubled, repeated = dg.repeat_frames(records, fraction, rng)
    once = [r for i, r in enumerate(doubled) if i == 0 or r != doubled[i - 1]]
    assert once == records and len(doubled) == n + repeated

    swapped, pairs = dg.swap_adjacent(records, fraction, rng)
    assert [s for s, _ in swapped] == [s for s, _ in records]
    assert [r for r in swapped if not is_imu(r)] == others
    imu_in = [f for s, f in records if is_imu((s, f))]
    imu_out = [f for s, f in swapped if is_imu((s, f))]
    k = moved = 0
    while k < len(imu_in):  # disjoint transpositions of neighbours
        if imu_out[k] == imu_in[k]:
            k += 1
        else:
            assert imu_out[k : k + 2] == imu_in[k : k + 2][::-1]
            moved, k = moved + 1, k + 2
    assert moved == pairs
