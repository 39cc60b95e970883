"""The ingestion's batch path against independent truth, for any split of the log into chunks:
every stream's samples come out once, in time order, with the values of their own rows and the
once-a-second tlog time marks; and the binary-search second marks against their reference."""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.stream import imu
from companion.stream.imu import ImuIngest
from companion.wire.reader import decoded_dtype


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 3.0), min_size=0, max_size=80), st.floats(-50.0, 1e6),
       st.integers(-3, 3), st.booleans())
def test_second_marks_equal_the_reference_for_times_in_order(steps, t0, last_shift, big_gap):
    t = t0 + np.cumsum(np.array(steps, dtype=np.float64))
    if big_gap and t.size > 2:
        t[t.size // 2:] += 1e4  # many more seconds than samples: the reference does it
    if not t.size:
        return
    last = math.floor(t[0]) + last_shift  # marks may start below, at or above the first second
    want = imu._second_marks_numpy(t, last)
    assert np.array_equal(imu.second_marks(t, last), want)


def _log(rng, n_per_stream: int, streams: list[tuple[int, int]]) -> np.ndarray:
    """HIGHRES_IMU rows of several (compid, IMU id) streams interleaved, each at 100 Hz with its
    own values, some neighbours swapped (late arrivals within the reorder window)."""
    parts = []
    for k, (compid, imu_id) in enumerate(streams):
        a = np.zeros(n_per_stream, dtype=decoded_dtype("HIGHRES_IMU"))
        a["time_usec"] = 5_000_000 + 1000 * k + 10_000 * np.arange(n_per_stream)
        a["_sysid"], a["_compid"], a["id"] = 1, compid, imu_id
        for name in ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro"):
            a[name] = rng.normal(size=n_per_stream).astype(np.float32)
        a["fields_updated"] = 0xFFFF
        parts.append(a)
    rows = np.concatenate(parts)
    order = np.argsort(rows["time_usec"] + rng.integers(0, 2, rows.size) * 15_000, kind="stable")
    rows = rows[order]  # arrival order: a sample may come after its stream's next one
    rows["_pos"] = 100 * np.arange(rows.size)
    rows["_log_usec"] = 1_700_000_000_000_000 + 3_333 * np.arange(rows.size)
    return rows


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 700), st.lists(st.integers(0, 2100), max_size=8), st.booleans(),
       st.integers(0, 2**32 - 1))
def test_any_split_gives_each_stream_its_own_rows_in_time_order(n, cuts, two_ids, seed):
    rng = np.random.default_rng(seed)
    streams = [(1, 0), (1, 1), (2, 0)] if two_ids else [(1, 0)]
    rows = _log(rng, n, streams)
    edges = [0, *sorted(c for c in cuts if c < rows.size), rows.size]
    pv = np.zeros(1, dtype=decoded_dtype("PARAM_VALUE"))
    pv["_sysid"], pv["param_id"], pv["param_value"] = 1, b"INS_GYR_CAL", 0.0
    ing = ImuIngest()
    out = ing.feed({"PARAM_VALUE": pv})
    for a, b in itertools.pairwise(edges):
        out += ing.feed({"HIGHRES_IMU": rows[a:b]})
    out += ing.finish()
    got: dict[tuple[int, int], list] = {}
    for key, epoch, batch in out:
        assert epoch == 0
        got.setdefault((key.compid, key.imu_id), []).append(batch)
    assert sorted(got) == sorted(streams)
    for (compid, imu_id), batches in got.items():
        own = rows[(rows["_compid"] == compid) & (rows["id"] == imu_id)]
        own = own[np.argsort(own["time_usec"], kind="stable")]
        t = np.concatenate([b.t_s for b in batches])
        assert np.array_equal(t, own["time_usec"] * 1e-6)  # once each, in time order
        w = np.concatenate([b.omega_b_rad_s for b in batches])
        f = np.concatenate([b.f_b_m_s2 for b in batches])
        for got_x, names in ((w, ("xgyro", "ygyro", "zgyro")), (f, ("xacc", "yacc", "zacc"))):
            assert np.array_equal(got_x, np.stack([own[c].astype(np.float64) for c in names], 1))
        # the tlog time marks: the first sample of every whole second of IMU time
        key = next(k for k in ing.streams if (k.compid, k.imu_id) == (compid, imu_id))
        sec = np.floor(own["time_usec"] * 1e-6)
        first = np.flatnonzero(np.diff(sec, prepend=sec[0] - 1) > 0)
        want = [(float(own["time_usec"][i] * 1e-6), int(own["_log_usec"][i])) for i in first]
        assert ing.streams[key].log_map[0] == want
