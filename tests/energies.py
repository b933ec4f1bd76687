"""Phi of any curve from outside, computed the same way for every spline compared."""

import numpy as np

NODES, WEIGHTS = np.polynomial.legendre.leggauss(24)
PANELS = 4


def phi(acceleration, times) -> float:
    """Phi = integral |w'|^2 dt by Gauss-Legendre quadrature of `acceleration(t)` (the angular
    acceleration, shape (M, 3)) on PANELS panels of every interval of `times`."""
    edges = np.linspace(times[:-1], times[1:], PANELS + 1)
    lo, hi = edges[:-1].ravel(), edges[1:].ravel()
    t = lo[:, None] + (hi - lo)[:, None] * (NODES + 1) / 2
    squared = np.sum(acceleration(t.ravel()) ** 2, axis=1).reshape(t.shape)
    return float(np.sum(squared @ WEIGHTS * (hi - lo) / 2))
