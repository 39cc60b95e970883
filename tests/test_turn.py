"""The gyro integrator between rests: a turn about one axis integrates to its exact rotation, and
the vectorised feed() equals the one-sample push() for any batch split (the live and replay paths)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.nav.rotation import dcm_body_to_ned, rodrigues
from companion.stream.turn import BLOCK, GyroIntegrator, block_sums, product


def test_a_turn_about_the_vertical_integrates_to_its_angle():
    rate_hz, yaw_rate = 50.0, math.radians(18.0)  # 180 deg in 10 s
    t = np.arange(0, 10.0 + 1e-9, 1 / rate_hz)
    w = np.zeros((t.size, 3))
    w[1:, 2] = yaw_rate  # the rectangle rule: each sample's rate over the step before it
    g = GyroIntegrator()
    g.feed(t, w)
    seconds, c = g.reference()
    assert seconds == 10.0 or math.isclose(seconds, 10.0, rel_tol=1e-12)
    np.testing.assert_allclose(c, dcm_body_to_ned(0.0, 0.0, math.pi), atol=1e-9)


def test_rodrigues_and_the_tree_product_match_the_definitions():
    rng = np.random.default_rng(1)
    theta = rng.normal(0, 0.3, (7, 3))
    mats = rodrigues(theta)
    for th, m in zip(theta, mats, strict=True):
        k = np.array([[0, -th[2], th[1]], [th[2], 0, -th[0]], [-th[1], th[0], 0]])
        series = sum(np.linalg.matrix_power(k, n) / math.factorial(n) for n in range(30))
        np.testing.assert_allclose(m, series, atol=1e-12)
    np.testing.assert_allclose(product(mats), np.linalg.multi_dot(list(mats)), atol=1e-12)
    np.testing.assert_allclose(rodrigues(np.zeros((1, 3)))[0], np.eye(3), atol=0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 40), min_size=1, max_size=12), st.integers(0, 2**31))
def test_feed_equals_push_for_any_split(cuts, seed):
    rng = np.random.default_rng(seed)
    n = sum(cuts)
    t = np.cumsum(rng.uniform(0.004, 0.006, n))
    w = rng.normal(0, 0.2, (n, 3))
    a, b = GyroIntegrator(), GyroIntegrator()
    for k in range(n):
        a.push(float(t[k]), *w[k].tolist())
    i = 0
    for c in cuts:
        b.feed(t[i:i + c], w[i:i + c])
        i += c
    sa, ca = a.reference()
    sb, cb = b.reference()
    assert math.isclose(sa, sb, rel_tol=1e-12)
    np.testing.assert_allclose(ca, cb, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 40), st.integers(-12, 4), st.booleans(), st.integers(0, 2**31))
def test_block_sums_are_numpys_reduction_bit_for_bit(blocks, scale, zeros, seed):
    rng = np.random.default_rng(seed)
    theta = rng.normal(0, 10.0**scale, (blocks * BLOCK, 3))
    if zeros:  # signed zeros: a sum of -0.0 starts from +0.0 in both
        theta[rng.random(theta.shape) < 0.5] = -0.0
    got = block_sums(theta)
    assert got.tobytes() == theta.reshape(-1, BLOCK, 3).sum(axis=1).tobytes()
    loop = [[0.0 + sum(theta[k * BLOCK:(k + 1) * BLOCK, c].tolist(), 0.0) for c in range(3)]
            for k in range(blocks)]  # Python's sum: left to right
    assert got.tobytes() == np.array(loop, dtype=np.float64).reshape(blocks, 3).tobytes()
