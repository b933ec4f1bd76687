"""What smoothing splines add to the splines: the smoothing parameter and the residuals."""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.optimize import minimize_scalar

from riemcubic._core import SolverError


# The lam tried first by generalised cross-validation, as fractions of N: a spline that solves
# at a lam solves at a smaller one far more often than at a larger one (a large lam's curve is
# near one geodesic through the whole motion), so the search climbs from small lam.
FEASIBILITY_GRID = 10.0 ** np.arange(-9, 0)


def fit(build: Callable, smoothing, n: int, dimension: int, misfit: Callable = np.square):
    """The smoothing spline ``build(lam, influence) -> (core, residuals, trace of the influence
    matrix or None)`` at ``smoothing``, or at the ``lam`` that generalised cross-validation
    chooses if it is ``"gcv"``; returns the core, its residuals and ``lam``. Only GCV asks for
    the trace (``influence=True``): it costs about a tenth of the construction.

    GCV is scipy's (``make_smoothing_spline`` with ``lam=None``): it minimises
    ``(sum_i misfit(r_i) / n) / (1 - tr(A) / (n d))^2`` (unweighted, as scipy's numerator) over
    ``0 < lam < n`` by bounded Brent (``minimize_scalar(method="bounded")``), for ``N = n``
    keyframes in a space of dimension ``d``. On ``Euclidean(1)`` this is scipy's criterion and
    search; on ``R^d`` the sum of the coordinates' scores (one ``lam`` for all); on a curved
    space ``tr(A)`` is that of the conditions linearised at the solution.

    A ``lam`` whose spline does not solve is infeasible. The search first climbs the grid
    ``n * FEASIBILITY_GRID`` from small ``lam`` and stops at the first infeasible one; if every
    one solves, scipy's search follows. Where a ``lam`` it tries (or one of the grid) is
    infeasible, the minimum is instead bracketed by the grid's best feasible ``lam`` and its
    neighbours below the infeasible one, and found there by the same bounded Brent, infeasible
    ``lam`` scoring infinity. Raises `SolverError` if the spline solves at none of the grid.
    """
    if smoothing != "gcv":
        return (*build(smoothing, False)[:2], smoothing)
    best = {}

    def score(lam: float) -> float:
        core, residuals, influence = build(lam, True)
        value = float(np.sum(misfit(residuals)) / n / (1.0 - influence / (n * dimension)) ** 2)
        if not best or value < best["score"]:
            best.update(score=value, lam=lam, core=core, residuals=residuals)
        return value

    feasible = []
    for lam in n * FEASIBILITY_GRID:
        try:
            feasible.append((score(lam), lam))
        except SolverError as error:
            if not feasible:
                raise SolverError(
                    "generalised cross-validation: the smoothing spline solves at none of the lam it "
                    f"tries (the smallest {lam:.3g}, {FEASIBILITY_GRID[0]:g} N): {error}"
                ) from error
            return _bracketed(score, best, feasible, ceiling=lam)
    try:
        result = minimize_scalar(score, bounds=(0, n), method="bounded")
    except SolverError:
        return _bracketed(score, best, feasible, ceiling=n)
    if not result.success:
        raise SolverError(f"generalised cross-validation found no minimum: {result.message}")
    lam = float(result.x)
    if lam != best["lam"]:  # a tie the search broke the other way, or a lower grid point
        return (*build(lam, False)[:2], lam)
    return best["core"], best["residuals"], lam


def _bracketed(score: Callable, best: dict, feasible: list, ceiling: float):
    """The lowest score over the grid's ``feasible`` ``(score, lam)`` and a bounded Brent
    search between the neighbours of the grid's best, below ``ceiling`` (infeasible), where
    infeasible ``lam`` score infinity: the core, residuals and ``lam`` of ``best``."""
    lams = [lam for _, lam in feasible]
    i = int(np.argmin([value for value, _ in feasible]))
    low = lams[i - 1] if i > 0 else lams[0] / 10
    high = lams[i + 1] if i + 1 < len(lams) else ceiling
    minimize_scalar(lambda lam: _or_infinite(score, lam), bounds=(low, high), method="bounded")
    return best["core"], best["residuals"], best["lam"]


def _or_infinite(score: Callable, lam: float) -> float:
    """``score(lam)``, or infinity where the spline does not solve."""
    try:
        return score(lam)
    except SolverError:
        return np.inf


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
