"""What smoothing splines add to the splines: the smoothing parameter and the residuals."""

from __future__ import annotations

import numpy as np


class Smoothable:
    """Mixin of `RotationSpline` and `ManifoldSpline`: ``_smoothing`` and ``_residuals`` are
    None for interpolating splines."""

    _smoothing: float | None
    _residuals: np.ndarray | None

    @property
    def smoothing(self) -> float | None:
        """The smoothing parameter ``lam`` of a smoothing spline; None for an interpolating one."""
        return self._smoothing

    def residuals(self) -> np.ndarray:
        """Geodesic distance from the curve to each keyframe, ``d(x(t_i), x_i)``, shape (N,).

        On SO(3) the rotation angle ``angle(R(t_i)^T R_i)`` (rad). Zero for interpolating splines.
        """
        if self._residuals is None:
            return np.zeros(self.times.size)
        return self._residuals.copy()
