"""Riemannian cubic splines of rigid-body poses in R^3 x SO(3)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import transform as _transform
from scipy.spatial.transform import Rotation

from riemcubic import _validation as check
from riemcubic._core import PoseSplineCore
from riemcubic._manifold_spline import Euclidean, ManifoldSpline
from riemcubic._smoothing import fit
from riemcubic._rotation_spline import BOUNDARY_CONDITIONS, RotationSpline

#: scipy's ``RigidTransform`` where the installed scipy has it (1.16 on), else ``None``.
RigidTransform = getattr(_transform, "RigidTransform", None)


class PoseSpline:
    """Exact Riemannian cubic spline of rigid-body poses (position, orientation).

    The metric of ``R^3 x SO(3)`` weighs positions by a length scale ``L``: a pose velocity
    with linear velocity ``p'`` and body angular velocity ``w`` has squared norm
    ``|w|^2 + |p'|^2 / L^2``, so

    ``Phi = integral |w'|^2 dt + integral |p''|^2 dt / L^2``.

    This is also SE(3) with the left-invariant metric of unit inertia (the body velocity
    ``(w, R^T p')`` has the same norm, ``R`` being orthogonal). The Euler-Lagrange equation
    splits: the position is the classical cubic spline of the positions and the orientation the
    Riemannian cubic spline of the rotations (`RotationSpline`), whatever ``L``; ``L`` weighs
    the two parts of ``Phi`` only.

    Parameters
    ----------
    times : array_like, shape (N,)
        Knot times (s), strictly increasing, N >= 2.
    positions : array_like, shape (N, 3), or scipy RigidTransform of length N
        Positions (m). A ``RigidTransform`` gives both positions and rotations (then
        ``rotations`` must be None).
    rotations : scipy.spatial.transform.Rotation, length N
        Orientations.
    linear_velocities, angular_velocities : array_like, shape (N, 3), optional
        Velocities at the knots (both or neither): linear in m/s, angular in rad/s in the body
        frame unless ``frame="spatial"``. Given, the spline is the Hermite spline (C1).
    bc : {"natural", "clamped", "periodic"}, optional
        End conditions of the C2 spline without velocities. "clamped" needs
        ``end_linear_velocities`` and ``end_angular_velocities``; "periodic" needs the first and
        last poses to agree.
    length_scale : float, optional
        ``L`` (m), positive. Default 1.
    end_linear_velocities, end_angular_velocities : tuple of two array_like of shape (3,)
        ``(start, end)`` velocities for ``bc="clamped"``.
    frame : {"body", "spatial"}, optional
        Frame of the given angular velocities. Default "body".
    smoothing : float or "gcv", optional
        The smoothing parameter ``lam > 0``: the smoothing spline minimises
        ``sum_i w_i (|p(t_i) - p_i|^2 / L^2 + angle_i^2) + lam Phi``, which splits into
        ``make_smoothing_spline`` of the positions and the `RotationSpline` smoothing spline of
        the orientations with the same ``lam`` (``L`` cancels). Default None: interpolate.
        ``"gcv"``: the ``lam`` that generalised cross-validation chooses, scipy's criterion and
        search (``make_smoothing_spline`` with ``lam=None``): the minimum over ``0 < lam < N``
        (bounded Brent) of ``(sum_i d_i^2 / N) / (1 - tr(A) / (N d))^2``, ``d_i`` the residuals,
        ``A`` the influence matrix and ``d`` the dimension (6), with
        ``d_i^2 = |p(t_i) - p_i|^2 / L^2 + angle_i^2`` and ``tr(A)`` the positions' plus the
        orientations' (linearised at the solution); ``smoothing`` is then the ``lam`` chosen.
    weights : array_like, shape (N,), optional
        The weights ``w_i >= 0`` of the poses, with ``smoothing``.
    tol : float, optional
        As for `RotationSpline`: the orientation's knot conditions met to ``tol``; the
        position's (Euclidean cubics, cheap) at the default accuracy. Not with ``smoothing``.
    extrapolate : bool or {"periodic", "raise"}, optional
        What times outside the span give, as for `RotationSpline`: True (default unless
        ``bc="periodic"``) continues the end intervals' cubics, False gives NaN positions,
        velocities and accelerations (and raises for rotations, which cannot be NaN),
        "periodic" wraps, "raise" raises.

    Raises
    ------
    ValueError
        For bad input, naming the argument and index.
    riemcubic.SolverError
        If a solve fails.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.spatial.transform import Rotation
    >>> from riemcubic import PoseSpline
    >>> times = [0.0, 1.0, 2.0, 3.0]
    >>> positions = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [1, 1, 1]]
    >>> rotations = Rotation.from_rotvec([[0, 0, 0], [0, 0, 0.5], [0.3, 0, 1.0], [0.3, 0.4, 1.2]])
    >>> spline = PoseSpline(times, positions, rotations, length_scale=0.5)
    >>> p, r = spline(np.linspace(0, 3, 4))
    >>> p.shape, len(r)
    ((4, 3), 4)
    >>> bool(np.isclose(spline.energy(), spline.orientation_spline.energy()
    ...                 + spline.position_spline.energy() / 0.5**2))
    True
    """

    def __init__(
        self,
        times,
        positions,
        rotations: Rotation | None = None,
        linear_velocities=None,
        angular_velocities=None,
        bc: str = "natural",
        length_scale: float = 1.0,
        *,
        end_linear_velocities=None,
        end_angular_velocities=None,
        frame: str = "body",
        extrapolate=None,
        smoothing=None,
        weights=None,
        tol=None,
    ):
        t = check.knot_times(times)
        self._extrapolate = check.extrapolation(extrapolate, bc)
        if RigidTransform is not None and isinstance(positions, RigidTransform):
            if rotations is not None:
                raise ValueError("`rotations` must be None when `positions` is a RigidTransform")
            if positions.single or len(positions) != t.size:
                got = 1 if positions.single else len(positions)
                raise ValueError(f"`positions` must hold {t.size} transforms (one per time), got {got}")
            positions, rotations = positions.translation, positions.rotation
        p = check.vectors(positions, t.size, "positions")
        rots = check.rotations(rotations, t.size)
        frame = check.frame(frame)
        scale = float(length_scale)
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"`length_scale` must be positive and finite, got {length_scale!r}")
        quats = np.ascontiguousarray(rots.as_quat())
        tol = check.tolerance(tol)
        self._smoothing = check.smoothing(
            smoothing,
            weights,
            linear_velocities=linear_velocities is not None,
            angular_velocities=angular_velocities is not None,
            bc=bc != "natural",
            end_linear_velocities=end_linear_velocities is not None,
            end_angular_velocities=end_angular_velocities is not None,
            tol=tol is not None,
        )
        self._residuals = None
        if self._smoothing is not None:
            w = check.weights(weights, t.size)
            # The pose metric's squared distance: |dp|^2 / L^2 + angle^2.
            n = t.size
            metric = np.concatenate([np.full(n, scale**-2), np.ones(n)])
            self._core, self._residuals, self._smoothing = fit(
                lambda lam, influence: PoseSplineCore.smooth(t, p, quats, lam, scale, w, influence),
                self._smoothing,
                n,
                6,
                lambda r: metric * r**2,
            )
            self._kind = "smoothing"
            return
        if (linear_velocities is None) != (angular_velocities is None):
            raise ValueError("give both `linear_velocities` and `angular_velocities`, or neither")
        if bc not in BOUNDARY_CONDITIONS:
            raise ValueError(f"`bc` must be one of {BOUNDARY_CONDITIONS}, got {bc!r}")
        given_ends = [v is not None for v in (end_linear_velocities, end_angular_velocities)]
        if linear_velocities is not None:
            if bc != "natural" or any(given_ends):
                raise ValueError("`bc` and end velocities do not apply when velocities are given")
            v = check.vectors(linear_velocities, t.size, "linear_velocities")
            w = check.vectors(angular_velocities, t.size, "angular_velocities")
            if frame == "spatial":
                w = rots.inv().apply(w)
            self._core = PoseSplineCore.hermite(t, p, quats, v, np.ascontiguousarray(w), scale, tol=tol)
            self._kind = "hermite"
            return
        if bc == "clamped":
            if not all(given_ends):
                raise ValueError("bc='clamped' needs `end_linear_velocities` and `end_angular_velocities`")
            v = check.vectors(end_linear_velocities, 2, "end_linear_velocities")
            w = check.vectors(end_angular_velocities, 2, "end_angular_velocities")
            if frame == "spatial":
                w = rots[[0, -1]].inv().apply(w)
            ends = [list(v[0]), list(v[1]), list(w[0]), list(w[1])]
            self._core = PoseSplineCore.interpolate(t, p, quats, bc, scale, ends, tol=tol)
        else:
            if any(given_ends):
                raise ValueError(f"end velocities apply only to bc='clamped', not {bc!r}")
            self._core = PoseSplineCore.interpolate(t, p, quats, bc, scale, tol=tol)
        self._kind = bc

    @property
    def kind(self) -> str:
        """``"hermite"``, ``"natural"``, ``"clamped"``, ``"periodic"`` or ``"smoothing"``."""
        return self._kind

    @property
    def smoothing(self) -> float | None:
        """The smoothing parameter ``lam`` of a smoothing spline; None for an interpolating one."""
        return self._smoothing

    def residuals(self) -> tuple[np.ndarray, np.ndarray]:
        """``(distances, angles)`` from the curve to each pose: position (m) and rotation (rad), each (N,)."""
        n = self.times.size
        if self._residuals is None:
            return np.zeros(n), np.zeros(n)
        return self._residuals[:n].copy(), self._residuals[n:].copy()

    @property
    def length_scale(self) -> float:
        """The length scale ``L`` (m)."""
        return self._core.length_scale()

    @property
    def position_spline(self) -> ManifoldSpline:
        """The position part: the classical cubic spline, a `ManifoldSpline` on ``Euclidean(3)``."""
        return ManifoldSpline._from_core(Euclidean(3), self._core.position(), self._kind, self._extrapolate)

    @property
    def orientation_spline(self) -> RotationSpline:
        """The orientation part: a `RotationSpline`."""
        return RotationSpline._from_core(self._core.orientation(), self._kind, self._extrapolate)

    @property
    def times(self) -> np.ndarray:
        """Knot times (s), shape (N,)."""
        return self.orientation_spline.times

    @property
    def extrapolate(self):
        """What times outside the span give by default: True, False, "periodic" or "raise"."""
        return check.extrapolation_as_given(self._extrapolate)

    def __call__(self, t, extrapolate=None):
        """Poses at ``t``: ``(positions, rotations)``, positions of shape (3,) or (M, 3) (m).

        ``extrapolate`` overrides the spline's for this call.
        """
        return self.position_spline(t, extrapolate), self.orientation_spline(t, extrapolate=extrapolate)

    def transform(self, t):
        """Poses at ``t`` as a scipy ``RigidTransform`` (needs scipy >= 1.16)."""
        if RigidTransform is None:
            raise RuntimeError("the installed scipy has no RigidTransform (scipy >= 1.16 has)")
        p, r = self(t)
        return RigidTransform.from_components(p, r)

    def linear_velocity(self, t) -> np.ndarray:
        """Linear velocity ``p'`` (m/s), shape (3,) or (M, 3)."""
        return self.position_spline.velocity(t)

    def linear_acceleration(self, t) -> np.ndarray:
        """Linear acceleration ``p''`` (m/s^2), shape (3,) or (M, 3)."""
        return self.position_spline.acceleration(t)

    def angular_velocity(self, t, frame: str = "body") -> np.ndarray:
        """Angular velocity (rad/s) in ``frame``, shape (3,) or (M, 3)."""
        return self.orientation_spline.angular_velocity(t, frame)

    def angular_acceleration(self, t, frame: str = "body") -> np.ndarray:
        """Covariant angular acceleration (rad/s^2) in ``frame``, shape (3,) or (M, 3)."""
        return self.orientation_spline.angular_acceleration(t, frame)

    def energy(self) -> float:
        """``Phi = integral |w'|^2 dt + integral |p''|^2 dt / L^2`` over the whole span."""
        return self._core.energy()

    def interval_energies(self) -> np.ndarray:
        """``Phi`` on each knot interval, shape (N - 1,)."""
        return self._core.interval_energies()

    def __repr__(self) -> str:
        t = self.times
        return f"PoseSpline({self._kind}, {t.size} keyframes on [{float(t[0])!r}, {float(t[-1])!r}] s)"
