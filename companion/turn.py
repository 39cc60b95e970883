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

import numpy as np

from companion.nav.rotation import rodrigues

BLOCK = 8  # samples summed into one rotation vector


def product(mats: np.ndarray) -> np.ndarray:
    """mats[0] @ mats[1] @ ... @ mats[m-1], by pairwise products (associative: any grouping)."""
    while mats.shape[0] > 1:
        if mats.shape[0] % 2:
            mats = np.concatenate([mats, np.eye(3)[None]])
        mats = mats[0::2] @ mats[1::2]
    return mats[0]


class GyroIntegrator:
    """Integrated attitude C (body now -> body at the start) and the seconds integrated."""

    def __init__(self) -> None:
        self.rotation = np.eye(3)
        self.seconds = 0.0  # time integrated (gaps excluded)
        self._t_last: float | None = None
        self._theta = np.zeros(3)  # the open block's summed rotation vector
        self._count = 0

    def resume(self) -> None:
        """A gap: the next sample starts afresh (nothing is integrated across it)."""
        self._t_last = None

    def _close_block(self) -> None:
        if self._count:
            with np.errstate(all="ignore"):  # a reading beyond any gyro: the run's rotation is lost
                # (NaN: no alignment joins its rests; a new run starts a new integrator)
                self.rotation = self.rotation @ rodrigues(self._theta[None])[0]
            self._theta = np.zeros(3)
            self._count = 0

    def push(self, t_s: float, w0: float, w1: float, w2: float) -> None:
        """One sample (the reference)."""
        dt = 0.0 if self._t_last is None else t_s - self._t_last
        self._t_last = t_s
        self.seconds += dt
        self._theta += (w0 * dt, w1 * dt, w2 * dt)
        self._count += 1
        if self._count >= BLOCK:
            self._close_block()

    def feed(self, t_s: np.ndarray, omega_b_rad_s: np.ndarray) -> None:
        """Samples (n,), (n, 3): the same as push() for each, blocks at the same places."""
        n = t_s.shape[0]
        if n == 0:
            return
        first = 0.0 if self._t_last is None else float(t_s[0]) - self._t_last
        dt = np.empty(n)
        dt[0] = first
        dt[1:] = np.diff(t_s)
        self._t_last = float(t_s[-1])
        self.seconds += float(dt.sum())
        with np.errstate(all="ignore"):
            theta = omega_b_rad_s * dt[:, None]
        head = min(n, BLOCK - self._count)  # what completes the open block
        self._theta += theta[:head].sum(axis=0)
        self._count += head
        if self._count < BLOCK:
            return
        self._close_block()
        rest = theta[head:]
        full = rest.shape[0] // BLOCK * BLOCK
        if full:
            with np.errstate(all="ignore"):
                blocks = rodrigues(rest[:full].reshape(-1, BLOCK, 3).sum(axis=1))
                self.rotation = self.rotation @ product(blocks)
        self._theta = rest[full:].sum(axis=0)
        self._count = rest.shape[0] - full

    def reference(self) -> tuple[float, np.ndarray]:
        """(seconds integrated, attitude) now: what a rest keeps to compare with the next one."""
        self._close_block()
        return self.seconds, self.rotation.copy()
