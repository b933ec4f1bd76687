"""Riemannian cubic splines on Euclidean space, spheres and hyperbolic space."""

from __future__ import annotations

import numpy as np

from riemcubic import _validation as check
from riemcubic._smoothing import Smoothable, fit
from riemcubic._core import ManifoldSplineCore

BOUNDARY_CONDITIONS = ("natural", "clamped", "periodic")


class _ModelSpace:
    _kind = ""
    _minimum = 1

    def __init__(self, n: int):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < self._minimum:
            raise ValueError(f"{type(self).__name__}(n) needs an integer n >= {self._minimum}, got {n!r}")
        self._n = int(n)

    @property
    def dimension(self) -> int:
        """The intrinsic dimension ``n``."""
        return self._n

    @property
    def ambient_dimension(self) -> int:
        """The length of the coordinate vectors of points and velocities."""
        return self._n + 1

    def __eq__(self, other) -> bool:
        return type(self) is type(other) and self._n == other._n

    def __hash__(self) -> int:
        return hash((type(self).__name__, self._n))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._n})"


class Euclidean(_ModelSpace):
    """Euclidean space ``R^n``: its Riemannian cubic splines are the classical cubic splines.

    Parameters
    ----------
    n : int
        The dimension, ``n >= 1``. Points and velocities have ``n`` coordinates.

    Examples
    --------
    >>> from riemcubic import Euclidean
    >>> Euclidean(3).ambient_dimension
    3
    """

    _kind = "euclidean"

    @property
    def ambient_dimension(self) -> int:
        """The length of the coordinate vectors of points and velocities: ``n``."""
        return self._n


class Sphere(_ModelSpace):
    """The unit sphere ``S^n`` in ``R^(n+1)`` with the round metric (curvature 1).

    Points are unit vectors of length ``n + 1``; a velocity at ``x`` is orthogonal to ``x``.
    ``Sphere(3)`` is the group of unit quaternions: its metric is a quarter of the bi-invariant
    metric ``trace(A^T B) / 2`` of SO(3) (a unit-quaternion curve ``q`` with body angular
    velocity ``w`` has ``|q'| = |w| / 2``), so its cubics project onto the SO(3) cubics of the
    same data, with a quarter of the energy.

    Parameters
    ----------
    n : int
        The dimension, ``n >= 2``.

    Examples
    --------
    >>> from riemcubic import Sphere
    >>> Sphere(2).ambient_dimension
    3
    """

    _kind = "sphere"
    _minimum = 2


class Hyperbolic(_ModelSpace):
    """Hyperbolic space ``H^n`` (curvature -1) in the hyperboloid model.

    Points satisfy ``-x_0^2 + x_1^2 + ... + x_n^2 = -1`` with ``x_0 > 0``; a velocity ``v`` at
    ``x`` satisfies ``<x, v> = 0`` for the Minkowski form ``<u, v> = -u_0 v_0 + u_1 v_1 + ...``,
    which is also the metric on velocities. Coordinates grow like ``e^r`` with the distance
    ``r`` from ``(1, 0, ..., 0)`` and rounding with them: keep data within a few units of
    distance of that point (move them there by a Lorentz boost first if need be).

    Parameters
    ----------
    n : int
        The dimension, ``n >= 2``.

    Examples
    --------
    >>> from riemcubic import Hyperbolic
    >>> Hyperbolic(2).ambient_dimension
    3
    """

    _kind = "hyperbolic"
    _minimum = 2


def _rows(values, n: int, m: int, name: str) -> np.ndarray:
    """An (n, m) array of finite values."""
    v = np.asarray(values, dtype=float)
    if v.shape != (n, m):
        raise ValueError(f"`{name}` must have shape ({n}, {m}), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"`{name}[{check.first_bad(~np.isfinite(v))}]` is not finite")
    return np.ascontiguousarray(v)


class ManifoldSpline(Smoothable):
    """Exact Riemannian cubic spline through points of a manifold, in ambient coordinates.

    On each knot interval the curve is a Riemannian cubic: a critical point of
    ``Phi = integral <D_t x', D_t x'> dt``, with ``D_t`` the covariant derivative. It is solved
    to solver tolerance (the Euler-Lagrange system ``D_t^3 x' + R(D_t x', x') x' = 0`` in
    ambient coordinates), not approximated in a chart. Two problems are solved:

    - with ``velocities``, the Hermite spline: each interval meets the points and velocities at
      its ends; C1 at the knots;
    - without, the C2 interpolating spline: the minimiser of ``Phi`` over C1 interpolants, with
      ``bc`` end conditions;
    - with ``smoothing=lam``, the smoothing spline of noisy points: the minimiser of
      ``J = sum_i w_i d(x(t_i), x_i)^2 + lam Phi`` over C1 curves (``d`` the geodesic
      distance); a Riemannian cubic on each interval, C2, with natural ends, its conditions
      (including the jumps ``(w_i / lam) log_{x(t_i)} x_i`` of ``D_t^2 x'``) solved to solver
      tolerance.

    On `Euclidean` space these are scipy's ``CubicHermiteSpline``, ``CubicSpline`` and
    ``make_smoothing_spline`` (per coordinate, same ``lam`` and weights).

    Parameters
    ----------
    manifold : Euclidean, Sphere or Hyperbolic
        The space.
    times : array_like, shape (N,)
        Knot times, strictly increasing, N >= 2.
    points : array_like, shape (N, m)
        Points on the manifold, ``m = manifold.ambient_dimension``.
    velocities : array_like, shape (N, m), optional
        Tangent velocities at the points (Hermite spline).
    bc : {"natural", "clamped", "periodic"}, optional
        End conditions without ``velocities``. "natural" (default): zero covariant acceleration
        at both ends. "clamped": the velocities at the ends are ``end_velocities``.
        "periodic": a closed curve, C2 across the wrap; needs ``points[0] == points[-1]`` to
        1e-12.
    end_velocities : tuple of two array_like of shape (m,), optional
        ``(v_start, v_end)``, tangent at the first and last points, for ``bc="clamped"``.
    project : bool, optional
        Project points onto the manifold and velocities onto its tangent spaces. Default False:
        a point off the manifold by more than 1e-9 or a velocity that is not tangent (to 1e-9
        relative) raises ``ValueError`` naming its index.
    extrapolate : bool or {"periodic", "raise"}, optional
        What times outside ``[times[0], times[-1]]`` give, as in scipy's ``CubicSpline``.
        True: the end intervals' Riemannian cubics continue, integrated exactly as inside the
        span (on `Euclidean` space, the end cubic polynomials). False: NaN rows. "periodic":
        times wrap with period ``times[-1] - times[0]``. "raise": a ``ValueError`` naming the
        first such time. Default: "periodic" for ``bc="periodic"``, else True.
    smoothing : float or "gcv", optional
        The smoothing parameter ``lam > 0`` (scipy's ``lam``). Default None: interpolate.
        ``"gcv"``: the ``lam`` that generalised cross-validation chooses, scipy's criterion and
        search (``make_smoothing_spline`` with ``lam=None``): the minimum over ``0 < lam < N``
        (bounded Brent) of ``(sum_i d_i^2 / N) / (1 - tr(A) / (N d))^2``, ``d_i`` the residuals,
        ``A`` the influence matrix and ``d`` the dimension. On ``Euclidean(1)`` exactly scipy's; on
        ``Euclidean(n)`` the coordinates' scores summed (one ``lam`` for all); on a curved
        space ``tr(A)`` is that of the conditions linearised at the solution (an estimate); ``smoothing`` is then the
        ``lam`` chosen.
    weights : array_like, shape (N,), optional
        The weights ``w_i >= 0`` of the points, with ``smoothing`` (default all ones; at least
        two positive).
    tol : float, optional
        As for `RotationSpline`: checked the same way (in ``[1e-9, 1e-2]``, not with
        ``smoothing``), but the manifold solver always runs at its default accuracy, which meets
        any ``tol``; it is there so that code can pass one ``tol`` to every spline.

    Raises
    ------
    ValueError
        For bad input, naming the argument and index.
    riemcubic.SolverError
        If a solve fails; the message names the interval or knot and the residual.

    Notes
    -----
    Each interval stores the Taylor coefficients of its integration steps, so evaluation is
    O(1) per query after locating the interval. At a knot, values are those of the interval
    starting there (at the last knot, of the last interval). Continued beyond the span, a
    natural end's cubic is not a geodesic: its covariant acceleration is zero at the knot only.
    Continuing takes up to 20000 integration steps; a time further out raises ``ValueError``.

    Examples
    --------
    >>> import numpy as np
    >>> from riemcubic import ManifoldSpline, Sphere
    >>> points = np.array([[1, 0, 0], [0, 1, 0], [0, 0.6, 0.8], [-0.6, 0, 0.8]])
    >>> spline = ManifoldSpline(Sphere(2), [0.0, 1.0, 2.0, 3.5], points)
    >>> x = spline(np.linspace(0, 3.5, 8))
    >>> x.shape
    (8, 3)
    >>> bool(np.allclose(np.linalg.norm(x, axis=1), 1.0))
    True
    >>> bool(np.allclose(spline.acceleration(0.0), 0.0, atol=1e-9))
    True
    >>> smooth = ManifoldSpline(Sphere(2), [0.0, 1.0, 2.0, 3.5], points, smoothing=0.5)
    >>> bool(np.all(smooth.residuals() > 0))  # geodesic distance to each point
    True
    """

    def __init__(
        self,
        manifold,
        times,
        points,
        velocities=None,
        bc: str = "natural",
        end_velocities=None,
        *,
        project: bool = False,
        extrapolate=None,
        smoothing=None,
        weights=None,
        tol=None,
    ):
        if not isinstance(manifold, _ModelSpace):
            raise ValueError(
                f"`manifold` must be riemcubic.Euclidean, Sphere or Hyperbolic, got {type(manifold).__name__}"
            )
        t = check.knot_times(times)
        m = manifold.ambient_dimension
        x = _rows(points, t.size, m, "points")
        space = (manifold._kind, manifold.dimension)
        self._manifold = manifold
        self._extrapolate = check.extrapolation(extrapolate, bc)
        tol = check.tolerance(tol)
        self._smoothing = check.smoothing(
            smoothing,
            weights,
            velocities=velocities is not None,
            bc=bc != "natural",
            end_velocities=end_velocities is not None,
            tol=tol is not None,
        )
        self._residuals = None
        if self._smoothing is not None:
            w = check.weights(weights, t.size)
            self._core, self._residuals, self._smoothing = fit(
                lambda lam, influence: ManifoldSplineCore.smooth(*space, t, x, lam, bool(project), w, influence),
                self._smoothing,
                t.size,
                manifold.dimension,
            )
            self._kind = "smoothing"
            return
        if bc not in BOUNDARY_CONDITIONS:
            raise ValueError(f"`bc` must be one of {BOUNDARY_CONDITIONS}, got {bc!r}")
        if velocities is not None:
            if bc != "natural" or end_velocities is not None:
                raise ValueError("`bc` and `end_velocities` do not apply when `velocities` are given")
            v = _rows(velocities, t.size, m, "velocities")
            self._core = ManifoldSplineCore.hermite(*space, t, x, v, bool(project), tol=tol)
            self._kind = "hermite"
            return
        if bc == "clamped":
            if end_velocities is None:
                raise ValueError("bc='clamped' needs `end_velocities=(v_start, v_end)`")
            ends = _rows(end_velocities, 2, m, "end_velocities")
            self._core = ManifoldSplineCore.interpolate(
                *space, t, x, bc, bool(project), list(ends[0]), list(ends[1]), tol=tol
            )
        else:
            if end_velocities is not None:
                raise ValueError(f"`end_velocities` apply only to bc='clamped', not {bc!r}")
            self._core = ManifoldSplineCore.interpolate(*space, t, x, bc, bool(project), tol=tol)
        self._kind = bc

    @classmethod
    def _from_core(cls, manifold, core, kind: str, extrapolate: str) -> ManifoldSpline:
        spline = cls.__new__(cls)
        spline._manifold, spline._core, spline._kind = manifold, core, kind
        spline._extrapolate = extrapolate
        spline._smoothing = spline._residuals = None
        return spline

    @property
    def manifold(self):
        """The space the curve lies in."""
        return self._manifold

    @property
    def times(self) -> np.ndarray:
        """Knot times, shape (N,)."""
        return self._core.times()

    @property
    def kind(self) -> str:
        """``"hermite"``, ``"natural"``, ``"clamped"``, ``"periodic"`` or ``"smoothing"``."""
        return self._kind

    @property
    def extrapolate(self):
        """What times outside the span give by default: True, False, "periodic" or "raise"."""
        return check.extrapolation_as_given(self._extrapolate)

    def _sample(self, t, quantity: str, extrapolate=None) -> np.ndarray:
        arr, scalar = check.query_times(t)
        how = self._extrapolate if extrapolate is None else check.extrapolation(extrapolate, self._kind)
        values = self._core.evaluate(arr, quantity, how)
        return values[0] if scalar else values

    def __call__(self, t, extrapolate=None) -> np.ndarray:
        """Points at ``t`` (ambient coordinates), shape (m,) for a scalar ``t`` or (M, m).

        ``extrapolate`` overrides the spline's for this call.
        """
        return self._sample(t, "point", extrapolate)

    def velocity(self, t) -> np.ndarray:
        """Velocity ``x'(t)`` (ambient coordinates), shape (m,) or (M, m)."""
        return self._sample(t, "velocity")

    def acceleration(self, t) -> np.ndarray:
        """Covariant acceleration ``D_t x'`` (ambient coordinates, tangent), shape (m,) or (M, m).

        ``Phi`` is the integral of its squared norm. It is continuous for the C2 splines.
        """
        return self._sample(t, "acceleration")

    def jerk(self, t) -> np.ndarray:
        """Covariant jerk ``D_t^2 x'`` (ambient coordinates), shape (m,) or (M, m); it may jump at knots."""
        return self._sample(t, "jerk")

    def energy(self) -> float:
        """``Phi = integral <D_t x', D_t x'> dt`` over ``[times[0], times[-1]]``."""
        return self._core.energy()

    def interval_energies(self) -> np.ndarray:
        """``Phi`` on each knot interval, shape (N - 1,)."""
        return self._core.interval_energies()

    def knot_velocities(self) -> np.ndarray:
        """Velocities at the knots (ambient coordinates), shape (N, m): given, or solved for."""
        return self._core.knot_velocities()

    def __repr__(self) -> str:
        t = self.times
        return (
            f"ManifoldSpline({self._manifold!r}, {self._kind}, {t.size} knots on "
            f"[{float(t[0])!r}, {float(t[-1])!r}])"
        )
