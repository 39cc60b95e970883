"""The rotation the gyro measures between two rests (for companion.nav.multiposition): the body
attitude integrated from every sample, on the IMU clock, raw (Earth rate and bias included: the
alignment models both over the integrated time).

C_(k+1) = C_k Exp(theta_k), theta_k = omega_k dt_k (rectangle rule), the rotation vectors summed
over blocks of BLOCK samples before each exponential (Rodrigues' formula; Titterton & Weston,
sec. 11.2.5: a rotation about one axis, as a turn on the ground is, commutes, and the coning left
by summing is of the order of |theta_block|^3): the exponentials of a batch are computed at once
and multiplied in a tree, so a replay pays microseconds per block, not per sample. ``push`` is
the live path's one sample; the two agree to rounding (tests/test_turn.py).
"""

from __future__ import annotations

import math

import numpy as np

from companion.nav.rotation import rodrigues
from companion.stream.kernel import KERNEL

# Samples summed into one rotation vector: 0.64 s at 50 Hz, 0.16 s at 200 Hz (a 180 deg turn in
# 10 s is 12 deg a block at 50 Hz: about one axis, exact; the live path pays one exponential per
# block, 1 us a sample).
BLOCK = 32


def product(mats: np.ndarray) -> np.ndarray:
    """mats[0] @ mats[1] @ ... @ mats[m-1], by pairwise products (associative: any grouping)."""
    while mats.shape[0] > 1:
        if mats.shape[0] % 2:
            mats = np.concatenate([mats, np.eye(3)[None]])
        mats = mats[0::2] @ mats[1::2]
    return mats[0]


def block_sums(theta: np.ndarray) -> np.ndarray:
    """(m BLOCK, 3) rows summed over each block of BLOCK, in row order from 0.0: what
    ``theta.reshape(-1, BLOCK, 3).sum(axis=1)`` gives, bit for bit (tests/test_turn.py), in a third
    of its time (numpy's reduction over the middle axis runs an inner loop of 3 values)."""
    rows = theta.reshape(-1, BLOCK, 3)
    acc = np.zeros((rows.shape[0], 3))
    for i in range(BLOCK):
        acc += rows[:, i]
    return acc


def _theta_blocks_numpy(omega: np.ndarray, dt: np.ndarray, start: int, blocks: int) -> np.ndarray:
    """The rotation vectors of ``blocks`` blocks from row start: theta = omega dt (n, 3) summed
    over each block (:func:`block_sums`). The reference of the compiled theta_blocks
    (companion/stream/_kernel.c), tested equal to it bit for bit."""
    end = start + blocks * BLOCK
    with np.errstate(all="ignore"):
        return block_sums(omega[start:end] * dt[start:end, None])


def _theta_blocks_kernel(omega: np.ndarray, dt: np.ndarray, start: int, blocks: int) -> np.ndarray:
    """:func:`_theta_blocks_numpy` in C: one pass, reading omega where it is (any strides)."""
    return np.frombuffer(KERNEL.module.theta_blocks(omega, dt, start, blocks, BLOCK),
                         np.float64).reshape(blocks, 3)


def theta_blocks(omega: np.ndarray, dt: np.ndarray, start: int, blocks: int) -> np.ndarray:
    """:func:`_theta_blocks_numpy`, by the compiled kernel when it is on (the same floats)."""
    return (_theta_blocks_kernel if KERNEL.on else _theta_blocks_numpy)(omega, dt, start, blocks)


def _rodrigues_one(x: float, y: float, z: float) -> np.ndarray:
    """rodrigues() of one rotation vector in plain floats (the live path: a numpy call per block
    would cost more than the samples' own work)."""
    a2 = x * x + y * y + z * z
    if a2 < 1e-16:
        s, c = 1.0 - a2 / 6.0, 0.5 - a2 / 24.0
    elif a2 == a2 and a2 < math.inf:
        a = math.sqrt(a2)
        s, c = math.sin(a) / a, (1.0 - math.cos(a)) / a2
    else:
        return np.full((3, 3), math.nan)
    # I + s K + c K^2, K = [x y z]x; K^2 = v v^T - a2 I
    return np.array([[1.0 + c * (x * x - a2), -s * z + c * x * y, s * y + c * x * z],
                     [s * z + c * x * y, 1.0 + c * (y * y - a2), -s * x + c * y * z],
                     [-s * y + c * x * z, s * x + c * y * z, 1.0 + c * (z * z - a2)]])


class GyroIntegrator:
    """Integrated attitude C (body now -> body at the start) and the seconds integrated."""

    def __init__(self) -> None:
        self.rotation = np.eye(3)
        self.seconds = 0.0  # time integrated (gaps excluded)
        self._t_last: float | None = None
        self._theta = [0.0, 0.0, 0.0]  # the open block's summed rotation vector
        self._count = 0

    def resume(self) -> None:
        """A gap: the next sample starts afresh (nothing is integrated across it)."""
        self._t_last = None

    def _close_block(self) -> None:
        if self._count:
            with np.errstate(all="ignore"):  # a reading beyond any gyro: the run's rotation is lost
                # (NaN: no alignment joins its rests; a new run starts a new integrator)
                self.rotation = self.rotation @ _rodrigues_one(*self._theta)
            self._theta = [0.0, 0.0, 0.0]
            self._count = 0

    def push(self, t_s: float, w0: float, w1: float, w2: float) -> None:
        """One sample (the reference)."""
        dt = 0.0 if self._t_last is None else t_s - self._t_last
        self._t_last = t_s
        self.seconds += dt
        th = self._theta
        th[0] += w0 * dt
        th[1] += w1 * dt
        th[2] += w2 * dt
        self._count += 1
        if self._count >= BLOCK:
            self._close_block()

    def feed(self, t_s: np.ndarray, omega_b_rad_s: np.ndarray) -> None:
        """Samples (n,), (n, 3): the same as push() for each, blocks at the same places."""
        n = t_s.shape[0]
        if n == 0:
            return
        omega_b_rad_s = np.asarray(omega_b_rad_s, dtype=np.float64)
        first = 0.0 if self._t_last is None else float(t_s[0]) - self._t_last
        dt = np.empty(n)
        dt[0] = first
        dt[1:] = np.diff(t_s)
        self._t_last = float(t_s[-1])
        self.seconds += float(dt.sum())
        head = min(n, BLOCK - self._count)  # what completes the open block
        with np.errstate(all="ignore"):
            self._add(omega_b_rad_s[:head] * dt[:head, None])
        if self._count < BLOCK:
            return
        self._close_block()
        full = (n - head) // BLOCK
        if full:
            with np.errstate(all="ignore"):
                blocks = rodrigues(theta_blocks(omega_b_rad_s, dt, head, full))
                self.rotation = self.rotation @ product(blocks)
        with np.errstate(all="ignore"):
            self._add(omega_b_rad_s[head + full * BLOCK:] * dt[head + full * BLOCK:, None])

    def _add(self, theta: np.ndarray) -> None:
        """Rows of rotation vectors into the open block, in sample order, as push() adds them."""
        th = self._theta
        for row in theta.tolist():
            th[0] += row[0]
            th[1] += row[1]
            th[2] += row[2]
        self._count += theta.shape[0]

    def reference(self) -> tuple[float, np.ndarray]:
        """(seconds integrated, attitude) now: what a rest keeps to compare with the next one."""
        self._close_block()
        return self.seconds, self.rotation.copy()
