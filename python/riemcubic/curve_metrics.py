"""Phi, peak angular acceleration and angular-velocity jumps of any rotation curve, from samples alone.

Every curve compared (riemcubic's, scipy's, SLERP, SQUAD, a ground truth) is measured the same
way, from its rotations only, never from derivatives it reports about itself:

1. On each knot interval, sample the unit quaternion ``q(t)`` at the ``n + 1`` Chebyshev points
   (of the second kind, ends included), with signs made continuous. Each curve is smooth inside
   an interval, so the polynomial interpolant of the four components converges spectrally.
2. Differentiate that interpolant in R^4 (the Chebyshev differentiation matrix). For a unit
   quaternion with ``q' = q (0, w) / 2``, the body angular velocity is ``w = 2 vec(conj(q) q')``
   and its derivative is ``w' = 2 vec(conj(q) q'')`` (the term ``conj(q') q'`` is real). These
   identities hold in no chart.
3. ``Phi = integral |w'|^2 dt`` by Clenshaw-Curtis quadrature on the same points; the peak of
   ``|w'|`` over a fine uniform grid of the interpolant; the jump of ``w`` at an interior knot
   as the difference between the two intervals' end values there.

A curve whose angular velocity jumps at a knot (piecewise SLERP) has an impulse in ``w'`` there:
its true Phi is infinite. The Phi reported sums the open intervals and the jump is reported
beside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.polynomial import chebyshev

NODES = 32
"""Polynomial degree per interval: spectrally accurate for curves smooth inside each interval."""
FINE = 64
"""Uniform points per interval for peaks and plots."""


@lru_cache(maxsize=4)
def _chebyshev(n: int, fine: int):
    """Nodes on [-1, 1], differentiation matrix, quadrature weights, interpolation to a fine grid."""
    x = -np.cos(np.pi * np.arange(n + 1) / n)
    weights = np.ones(n + 1)
    weights[0] = weights[-1] = 0.5
    weights *= (-1.0) ** np.arange(n + 1)
    differences = x[:, None] - x[None, :] + np.eye(n + 1)
    d = (weights[None, :] / weights[:, None]) / differences
    np.fill_diagonal(d, 0.0)
    np.fill_diagonal(d, -d.sum(axis=1))
    vander = chebyshev.chebvander(x, n)
    moments = np.array([2.0 / (1 - k * k) if k % 2 == 0 else 0.0 for k in range(n + 1)])
    quadrature = np.linalg.solve(vander.T, moments)
    grid = np.linspace(-1.0, 1.0, fine)
    to_grid = chebyshev.chebvander(grid, n) @ np.linalg.inv(vander)
    return x, d, quadrature, grid, to_grid


def _vec_conj_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Vector part of ``conj(a) b`` for quaternions (w, x, y, z) in the last axis."""
    return a[..., :1] * b[..., 1:] - b[..., :1] * a[..., 1:] - np.cross(a[..., 1:], b[..., 1:])


@dataclass
class CurveMetrics:
    """What `measure` finds on one curve."""

    phi: float
    """``integral |w'|^2 dt`` over the open knot intervals (rad^2/s^3)."""
    interval_phi: np.ndarray
    peak_acceleration: float
    """Largest ``|w'|`` (rad/s^2)."""
    knot_jumps: np.ndarray
    """``|w(t_k+) - w(t_k-)|`` at the interior knots (rad/s), shape (N - 2,)."""
    t: np.ndarray
    """A fine grid of each interval (knots repeated: one per side), for plots."""
    speed: np.ndarray
    """``|w|`` on ``t`` (rad/s)."""
    acceleration: np.ndarray
    """``|w'|`` on ``t`` (rad/s^2)."""

    @property
    def largest_jump(self) -> float:
        return float(self.knot_jumps.max()) if self.knot_jumps.size else 0.0


def measure(curve, times, n: int = NODES, fine: int = FINE) -> CurveMetrics:
    """Measure a rotation curve on the knot intervals of ``times`` from its rotations alone.

    Parameters
    ----------
    curve : callable
        Maps an array of times in ``[times[0], times[-1]]`` to a scipy ``Rotation``.
    times : array_like, shape (N,)
        Knot times; the curve must be smooth inside each interval.
    n : int, optional
        Chebyshev degree per interval.
    fine : int, optional
        Uniform points per interval for the peak and the plotted series.

    Returns
    -------
    CurveMetrics
    """
    times = np.asarray(times, dtype=float)
    x, d, quadrature, grid, to_grid = _chebyshev(n, fine)
    half = np.diff(times)[:, None] / 2
    t = np.clip(times[:-1, None] + half * (x + 1), times[0], times[-1])
    xyzw = curve(t.ravel()).as_quat().reshape(t.shape + (4,))
    q = xyzw[..., [3, 0, 1, 2]]
    steps = np.einsum("ijk,ijk->ij", q[:, 1:], q[:, :-1])
    flips = np.cumprod(np.where(steps < 0, -1.0, 1.0), axis=1)
    q[:, 1:] *= flips[..., None]
    dq = np.einsum("jk,ikl->ijl", d, q) / half[..., None]
    ddq = np.einsum("jk,ikl->ijl", d, dq) / half[..., None]
    w = 2 * _vec_conj_product(q, dq)
    dw = 2 * _vec_conj_product(q, ddq)
    interval_phi = half[:, 0] * (np.sum(dw * dw, axis=2) @ quadrature)
    fine_q = np.einsum("jk,ikl->ijl", to_grid, q)
    fine_w = 2 * _vec_conj_product(fine_q, np.einsum("jk,ikl->ijl", to_grid, dq)) / np.sum(fine_q**2, -1)[..., None]
    fine_dw = 2 * _vec_conj_product(fine_q, np.einsum("jk,ikl->ijl", to_grid, ddq)) / np.sum(fine_q**2, -1)[..., None]
    acceleration = np.linalg.norm(fine_dw, axis=2)
    return CurveMetrics(
        phi=float(interval_phi.sum()),
        interval_phi=interval_phi,
        peak_acceleration=float(acceleration.max()),
        knot_jumps=np.linalg.norm(w[1:, 0] - w[:-1, -1], axis=1),
        t=(times[:-1, None] + half * (grid + 1)).ravel(),
        speed=np.linalg.norm(fine_w, axis=2).ravel(),
        acceleration=acceleration.ravel(),
    )
