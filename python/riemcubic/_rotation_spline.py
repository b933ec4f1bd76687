"""Riemannian cubic splines of rotations."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from riemcubic import _validation as check
from riemcubic._smoothing import Smoothable, fit
from riemcubic._core import RotationSplineCore

BOUNDARY_CONDITIONS = ("natural", "clamped", "periodic")


class RotationSpline(Smoothable):
    """Exact Riemannian cubic spline through rotations: the smoothest motion in SO(3).

    On each knot interval the curve is a Riemannian cubic for the bi-invariant metric of SO(3):
    a critical point of ``Phi = integral |w'(t)|^2 dt``, where ``w`` is the body angular
    velocity (``dR/dt = R hat(w)``). It is solved to solver tolerance, not approximated in a
    chart. Two problems are solved:

    - with ``angular_velocities``, the Hermite spline of Noakes, Heinzinger and Paden (1989):
      each interval meets the rotations and angular velocities at its ends; C1 at the knots;
    - without, the C2 interpolating spline: the minimiser of ``Phi`` over C1 interpolants,
      with ``bc`` end conditions. On rotations about one fixed axis it is scipy's
      ``CubicSpline`` of the angle;
    - with ``smoothing=lam``, the smoothing spline of noisy rotations: the minimiser of
      ``J = sum_i w_i angle(R(t_i)^T R_i)^2 + lam Phi`` over C1 curves (on rotations about one
      axis, scipy's ``make_smoothing_spline`` of the angle). A Riemannian cubic on each
      interval, C2, with natural ends; its conditions, including the jumps
      ``(w_i / lam) log(R(t_i)^T R_i)`` of ``w''`` at the knots, are solved to solver tolerance.

    Parameters
    ----------
    times : array_like, shape (N,)
        Knot times in seconds, strictly increasing, N >= 2.
    rotations : scipy.spatial.transform.Rotation, length N
        Keyframe rotations. The sign of a quaternion does not matter.
    angular_velocities : array_like, shape (N, 3), optional
        Angular velocities at the knots in rad/s (body frame unless ``frame="spatial"``).
    frame : {"body", "spatial"}, optional
        Frame of ``angular_velocities`` and ``end_angular_velocities``. Default "body".
    bc : {"natural", "clamped", "periodic"}, optional
        End conditions without ``angular_velocities``. "natural" (default): zero angular
        acceleration at both ends. "clamped": the angular velocities at the ends are
        ``end_angular_velocities``. "periodic": a closed motion, C2 across the wrap; needs
        ``rotations[0] == rotations[-1]`` to 1e-12 rad.
    end_angular_velocities : tuple of two array_like of shape (3,), optional
        ``(w_start, w_end)`` in rad/s, for ``bc="clamped"``.
    smoothing : float or "gcv", optional
        The smoothing parameter ``lam > 0`` (s^3, as scipy's ``lam``). Default None: interpolate.
        Small ``lam`` approaches the natural interpolating spline, large ``lam`` the
        least-squares geodesic.
        ``"gcv"``: the ``lam`` that generalised cross-validation chooses, scipy's criterion and
        search (``make_smoothing_spline`` with ``lam=None``): the minimum over ``0 < lam < N``
        (bounded Brent) of ``(sum_i d_i^2 / N) / (1 - tr(A) / (N d))^2``, ``d_i`` the residuals,
        ``A`` the influence matrix and ``d`` the dimension (3). ``tr(A)`` is that of the conditions linearised at
        the solution (an estimate on this curved space); ``smoothing`` is then the
        ``lam`` chosen.
    weights : array_like, shape (N,), optional
        The weights ``w_i >= 0`` of the keyframes, with ``smoothing`` (default all ones; at
        least two positive).
    extrapolate : bool or {"periodic", "raise"}, optional
        What times outside ``[times[0], times[-1]]`` give, as in scipy's ``CubicSpline``.
        True: the end intervals' Riemannian cubics continue (see Notes). False: NaN rows of
        rates and accelerations; rotations there raise ``ValueError`` (a scipy ``Rotation``
        holds no NaN). "periodic": times wrap with period ``times[-1] - times[0]``. "raise": a ``ValueError``
        naming the first such time. Default: "periodic" for ``bc="periodic"``, else True.
    workers : int, optional
        Threads for construction and for evaluating long inputs (as in scipy: default 1, -1
        for one per CPU). The result is the same for every number of threads. The GIL is
        released throughout.
    tol : float, optional
        How accurately the knot conditions are met, in ``[1e-9, 1e-2]``: rotations to ``tol``
        rad, velocities to ``tol`` times the velocity scale, C2 continuity and natural ends to
        ``tol`` times the acceleration scale (see ``docs/reliability.md``). Looser is faster
        (``tol=1e-6`` builds in about a third of the time on smooth keyframes). Default None:
        the solver's own accuracy (conditions met to 1e-9, residuals near 1e-14). A
        construction-only option: not stored, so not pickled. Not with ``smoothing``.

    Raises
    ------
    ValueError
        For bad input, naming the argument and index.
    riemcubic.SolverError
        If a solve fails; the message names the interval or knot and the residual.

    Notes
    -----
    The metric is ``<A, B> = trace(A^T B) / 2`` on so(3), so that ``|R hat(w)| = |w|``. The
    body angular velocity obeys ``w'' = w' x w + c`` on each interval (equation (4.2) of the
    paper, see `integrate_reduced`). Each interval stores the Taylor coefficients of its
    integration steps, so evaluation is O(1) per query after locating the interval. At a knot,
    values are those of the interval starting there (at the last knot, of the last interval).

    Extrapolated, the curve before ``times[0]`` is the first interval's Riemannian cubic
    continued backwards and the curve after ``times[-1]`` the last one's continued forwards,
    integrated exactly as inside the span: C-infinity across the ends. A natural end has zero
    angular acceleration at the knot only; the continued curve is that cubic, not a geodesic,
    so far from the span it turns as the cubic does (as scipy's extrapolation continues its
    end polynomials). Continuing costs one integration step per end interval length or so, up
    to ``20000`` steps; a time further out raises ``ValueError``.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.spatial.transform import Rotation
    >>> from riemcubic import RotationSpline
    >>> times = [0.0, 1.0, 2.5, 3.0]
    >>> rotations = Rotation.from_rotvec([[0, 0, 0], [0.5, 0.2, 0], [0.4, 1.0, -0.3], [0, 1.2, 0.2]])
    >>> spline = RotationSpline(times, rotations)
    >>> spline(1.7).as_rotvec().shape  # a single Rotation
    (3,)
    >>> spline(np.linspace(0, 3, 5), 1).shape  # body angular velocities, as scipy's order=1
    (5, 3)
    >>> bool(np.allclose(spline.angular_acceleration(0.0), 0.0, atol=1e-9))
    True
    >>> smooth = RotationSpline(times, rotations, smoothing=0.1)
    >>> smooth.smoothing, smooth.residuals().shape  # lam, and the angle to each keyframe (rad)
    (0.1, (4,))
    """

    def __init__(
        self,
        times,
        rotations: Rotation,
        angular_velocities=None,
        *,
        frame: str = "body",
        bc: str | None = None,
        end_angular_velocities=None,
        extrapolate=None,
        workers: int = 1,
        smoothing=None,
        weights=None,
        tol=None,
    ):
        workers = check.workers(workers)
        tol = check.tolerance(tol)
        self._smoothing = check.smoothing(
            smoothing,
            weights,
            angular_velocities=angular_velocities is not None,
            bc=bc is not None,
            end_angular_velocities=end_angular_velocities is not None,
            tol=tol is not None,
        )
        self._residuals = None
        self._extrapolate = check.extrapolation(extrapolate, bc)
        t = check.knot_times(times)
        rots = check.rotations(rotations, t.size)
        frame = check.frame(frame)
        quats = np.ascontiguousarray(rots.as_quat())
        self._rotations = rots
        if self._smoothing is not None:
            w = check.weights(weights, t.size)
            self._core, self._residuals, self._smoothing = fit(
                lambda lam, influence: RotationSplineCore.smooth(t, quats, lam, w, workers, influence), self._smoothing, t.size, 3
            )
            self._kind = "smoothing"
            return
        if angular_velocities is not None:
            if bc is not None or end_angular_velocities is not None:
                raise ValueError("`bc` and `end_angular_velocities` do not apply when `angular_velocities` are given")
            w = check.vectors(angular_velocities, t.size, "angular_velocities")
            if frame == "spatial":
                w = rots.inv().apply(w)
            self._core = RotationSplineCore.hermite(t, quats, np.ascontiguousarray(w), workers=workers, tol=tol)
            self._kind = "hermite"
            return
        bc = "natural" if bc is None else bc
        if bc not in BOUNDARY_CONDITIONS:
            raise ValueError(f"`bc` must be one of {BOUNDARY_CONDITIONS}, got {bc!r}")
        if bc == "clamped":
            if end_angular_velocities is None:
                raise ValueError("bc='clamped' needs `end_angular_velocities=(w_start, w_end)`")
            ends = check.vectors(end_angular_velocities, 2, "end_angular_velocities")
            if frame == "spatial":
                ends = rots[[0, -1]].inv().apply(ends)
            self._core = RotationSplineCore.interpolate(
                t, quats, bc, list(ends[0]), list(ends[1]), workers=workers, tol=tol
            )
        else:
            if end_angular_velocities is not None:
                raise ValueError(f"`end_angular_velocities` apply only to bc='clamped', not {bc!r}")
            self._core = RotationSplineCore.interpolate(t, quats, bc, workers=workers, tol=tol)
        self._kind = bc

    @classmethod
    def _from_core(cls, core: RotationSplineCore, kind: str, extrapolate: str) -> RotationSpline:
        spline = cls.__new__(cls)
        spline._core, spline._kind, spline._extrapolate = core, kind, extrapolate
        spline._rotations = None
        spline._smoothing = spline._residuals = None
        return spline

    @property
    def times(self) -> np.ndarray:
        """Knot times (s), shape (N,)."""
        return self._core.times()

    @property
    def rotations(self) -> Rotation:
        """Keyframe rotations, length N, as given."""
        if self._rotations is None:
            # A spline built elsewhere (a pose's orientation): its keyframes are its knot values.
            self._rotations = Rotation.from_quat(self._core.evaluate(self.times, "rotation", "body"))
        return self._rotations

    @property
    def extrapolate(self):
        """What times outside the span give by default: True, False, "periodic" or "raise"."""
        return check.extrapolation_as_given(self._extrapolate)

    @property
    def kind(self) -> str:
        """``"hermite"``, ``"natural"``, ``"clamped"``, ``"periodic"`` or ``"smoothing"``."""
        return self._kind

    def _sample(self, t, quantity: str, frame: str, extrapolate=None):
        arr, scalar = check.query_times(t)
        how = self._extrapolate if extrapolate is None else check.extrapolation(extrapolate, self._kind)
        if how == "nan" and quantity == "rotation":
            how = "refuse"  # a Rotation cannot hold NaN
        values = self._core.evaluate(arr, quantity, check.frame(frame), how)
        return values[0] if scalar else values

    def __call__(self, times, order: int = 0, extrapolate=None):
        """Evaluate the spline, as scipy's ``RotationSpline.__call__``.

        Parameters
        ----------
        times : float or array_like, shape (M,)
            Times (s).
        order : {0, 1, 2}, optional
            0: rotations; 1: body angular velocity (rad/s); 2: body angular acceleration
            (rad/s^2). Default 0.
        extrapolate : bool or {"periodic", "raise"}, optional
            Overrides the spline's ``extrapolate`` for this call.

        Returns
        -------
        Rotation or ndarray
            A ``Rotation`` (a single one for scalar ``times``) for order 0; otherwise an
            array of shape (3,) or (M, 3).
        """
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order not in (0, 1, 2):
            raise ValueError(f"`order` must be 0, 1 or 2, got {order!r}")
        quantity = ("rotation", "angular_velocity", "angular_acceleration")[order]
        values = self._sample(times, quantity, "body", extrapolate)
        return Rotation.from_quat(values) if order == 0 else values

    def angular_velocity(self, t, frame: str = "body") -> np.ndarray:
        """Angular velocity ``w`` (rad/s), shape (3,) or (M, 3).

        In the body frame ``dR/dt = R hat(w)``; in the spatial frame ``dR/dt = hat(R w) R``.
        """
        return self._sample(t, "angular_velocity", frame)

    def angular_acceleration(self, t, frame: str = "body") -> np.ndarray:
        """Covariant acceleration ``D_t R'`` as a vector (rad/s^2), shape (3,) or (M, 3).

        In the body frame it is ``dw/dt``: ``D_t R' = R hat(dw/dt)``. In the spatial frame it is
        ``R dw/dt``, which is also the time derivative of the spatial angular velocity.
        ``Phi`` is the integral of its squared norm.
        """
        return self._sample(t, "angular_acceleration", frame)

    def angular_jerk(self, t, frame: str = "body") -> np.ndarray:
        """Covariant jerk ``D_t^2 R'`` as a vector (rad/s^3), shape (3,) or (M, 3).

        In the body frame this is ``w'' + (w x w') / 2`` (``w''`` the second time derivative of
        the body angular velocity); in the spatial frame, ``R`` times that. It may jump at the
        knots.
        """
        return self._sample(t, "angular_jerk", frame)

    def energy(self) -> float:
        """``Phi = integral |w'(t)|^2 dt`` over ``[times[0], times[-1]]`` (rad^2/s^3)."""
        return self._core.energy()

    def interval_energies(self) -> np.ndarray:
        """``Phi`` on each knot interval (rad^2/s^3), shape (N - 1,)."""
        return self._core.interval_energies()

    def knot_angular_velocities(self, frame: str = "body") -> np.ndarray:
        """Angular velocities at the knots (rad/s), shape (N, 3): given, or solved for."""
        w = self._core.knot_angular_velocities()
        if check.frame(frame) == "spatial":
            w = self(self.times).apply(w)
        return w

    def __repr__(self) -> str:
        t = self.times
        return f"RotationSpline({self._kind}, {t.size} keyframes on [{float(t[0])!r}, {float(t[-1])!r}] s)"
