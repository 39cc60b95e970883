"""The gyro integrator between rests: a turn about one axis integrates to its exact rotation, and
the vectorised feed() equals the one-sample push() for any batch split (the live and replay paths)."""

from __future__ import annotations

import math
import shutil
import sysconfig

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.nav.rotation import dcm_body_to_ned, rodrigues
from companion.stream import turn
from companion.stream.turn import BLOCK, GyroIntegrator, block_sums, product

needs_kernel = pytest.mark.skipif(
    not turn.KERNEL.available, reason="the compiled kernel is not built (no C compiler at install)"
)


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


@pytest.mark.skipif(shutil.which((sysconfig.get_config_var("CC") or "cc").split()[0]) is None,
                    reason="no C compiler here")
def test_the_kernel_is_built_where_a_compiler_is():
    assert turn.KERNEL.available, ("companion/stream/_kernel.c did not build, or is stale: "
                                   "python setup.py build_ext --inplace (or pip install -v -e .)")


@needs_kernel
def test_the_kernel_refuses_wrong_dtypes_and_shapes():
    k = turn.KERNEL.module
    w, dt = np.zeros((64, 3)), np.zeros(64)
    for args in [(w.astype(np.float32), dt, 0, 2, BLOCK), (w[:, :2], dt, 0, 2, BLOCK),
                 (w, dt[:63], 0, 1, BLOCK), (w, dt, 1, 2, BLOCK), (w, dt, -1, 1, BLOCK),
                 (w, dt, 0, -1, BLOCK), (w, dt, 0, 1, 0), (w, dt.astype(np.float32), 0, 1, BLOCK),
                 (w.reshape(-1), dt, 0, 1, BLOCK)]:
        with pytest.raises(ValueError):
            k.theta_blocks(*args)


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 12), st.integers(0, 40), st.integers(-12, 2),
       st.sampled_from(["contiguous", "half of rows", "fortran"]), st.booleans(), st.integers(0, 2**31))
def test_theta_blocks_equal_the_numpy_reference_bit_for_bit(blocks, start, scale, layout, zeros, seed):
    rng = np.random.default_rng(seed)
    n = start + blocks * BLOCK + int(rng.integers(0, BLOCK))
    x = rng.normal(0, 10.0**scale, (n, 6))
    if zeros:
        x[rng.random(x.shape) < 0.3] = -0.0
    w = {"contiguous": x[:, :3].copy(), "half of rows": x[:, 3:],
         "fortran": np.asfortranarray(x[:, :3])}[layout]
    dt = rng.uniform(0.004, 0.006, n)
    want = turn._theta_blocks_numpy(w, dt, start, blocks)
    assert want.tobytes() == block_sums((w * dt[:, None])[start:start + blocks * BLOCK]).tobytes()
    if turn.KERNEL.available:
        assert turn._theta_blocks_kernel(w, dt, start, blocks).tobytes() == want.tobytes()


@needs_kernel
@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(1, 300), min_size=1, max_size=8), st.integers(0, 2**31))
def test_feed_is_the_same_with_the_kernel_and_without(cuts, seed):
    rng = np.random.default_rng(seed)
    n = sum(cuts)
    t = np.cumsum(rng.uniform(0.004, 0.006, n))
    x = rng.normal(0, 0.2, (n, 6))  # the pipeline's layout: omega the first half of each row
    out = []
    prev = turn.KERNEL.use(True)
    try:
        for on in (False, True):
            turn.KERNEL.use(on)
            g, i = GyroIntegrator(), 0
            for c in cuts:
                g.feed(t[i:i + c], x[i:i + c, :3])
                i += c
            out.append(g.reference())
    finally:
        turn.KERNEL.use(prev)
    assert out[0][0] == out[1][0]
    assert out[0][1].tobytes() == out[1][1].tobytes()
