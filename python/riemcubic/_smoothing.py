"""What smoothing splines add to the splines: the smoothing parameter and the residuals."""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.optimize import minimize_scalar

from riemcubic._core import SolverError


def fit(build: Callable, smoothing, n: int, dimension: int, misfit: Callable = np.square):
    """The smoothing spline ``build(lam) -> (core, residuals, trace of the influence matrix)`` at
    ``smoothing``, or at the ``lam`` that generalised cross-validation chooses if it is
    ``"gcv"``; returns the core, its residuals and ``lam``.

    GCV is scipy's (``make_smoothing_spline`` with ``lam=None``): it minimises
    ``(sum_i misfit(r_i) / n) / (1 - tr(A) / (n d))^2`` (unweighted, as scipy's numerator) over
    ``0 < lam < n`` by bounded Brent (``minimize_scalar(method="bounded")``), for ``N = n``
    keyframes in a space of dimension ``d``. On ``Euclidean(1)`` this is scipy's criterion and
    search; on ``R^d`` the sum of the coordinates' scores (one ``lam`` for all); on a curved
    space ``tr(A)`` is that of the conditions linearised at the solution.
    """
    if smoothing != "gcv":
        return (*build(smoothing)[:2], smoothing)
    best = {}

    def score(lam: float) -> float:
        core, residuals, influence = build(lam)
        value = float(np.sum(misfit(residuals)) / n / (1.0 - influence / (n * dimension)) ** 2)
        if not best or value < best["score"]:
            best.update(score=value, lam=lam, core=core, residuals=residuals)
        return value

    result = minimize_scalar(score, bounds=(0, n), method="bounded")
    if not result.success:
        raise SolverError(f"generalised cross-validation found no minimum: {result.message}")
    lam = float(result.x)
    if lam != best["lam"]:  # a tie the search broke the other way
        return (*build(lam)[:2], lam)
    return best["core"], best["residuals"], lam


class Smoothable:
    """Mixin of `RotationSpline` and `ManifoldSpline`: ``_smoothing`` and ``_residuals`` are
    None for interpolating splines."""

    _smoothing: float | None
    _residuals: np.ndarray | None

    @property
    def smoothing(self) -> float | None:
        """The smoothing parameter ``lam`` of a smoothing spline (with ``smoothing="gcv"``, the one
        generalised cross-validation chose); None for an interpolating one."""
        return self._smoothing

    def residuals(self) -> np.ndarray:
        """Geodesic distance from the curve to each keyframe, ``d(x(t_i), x_i)``, shape (N,).

        On SO(3) the rotation angle ``angle(R(t_i)^T R_i)`` (rad). Zero for interpolating splines.
        """
        if self._residuals is None:
            return np.zeros(self.times.size)
        return self._residuals.copy()
