"""The paper's reduced equation (4.2) on its own."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from riemcubic import _core
from riemcubic import _validation as check


class ReducedSolution(NamedTuple):
    """Samples of a solution of ``w'' = w' x w + c``."""

    w: np.ndarray
    """Body angular velocity (rad/s), shape (M, 3)."""
    dw: np.ndarray
    """Its time derivative (rad/s^2), shape (M, 3)."""
    rotations: Rotation
    """Rotations ``x(t)`` with ``x(0) = I`` and ``dx/dt = x hat(w)``."""


def _vector(value, name: str) -> list:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,):
        raise ValueError(f"`{name}` must have shape (3,), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"`{name}` is not finite")
    return v.tolist()


def integrate_reduced(w0, dw0, c, times) -> ReducedSolution:
    """Integrate equation (4.2) of Noakes, Heinzinger and Paden: ``w'' = w' x w + c``.

    ``w`` is the body angular velocity of a Riemannian cubic on SO(3) (bi-invariant metric),
    ``dx/dt = x hat(w)``. Every Riemannian cubic is a fixed rotation times such a solution, and
    along it ``|w''|``, ``x w''`` and ``|w'|^2 / 2 - c . w`` are constant.

    Parameters
    ----------
    w0, dw0, c : array_like, shape (3,)
        ``w(0)`` (rad/s), ``w'(0)`` (rad/s^2) and the constant ``c`` (rad/s^3).
    times : array_like, shape (M,)
        Finite times (s), before or after 0, in any order.

    Returns
    -------
    ReducedSolution
        ``w``, ``dw`` of shape (M, 3) and ``rotations`` (a ``Rotation`` of length M).

    Examples
    --------
    A rotation about a fixed axis with constant angular acceleration (``c = 0``):

    >>> from riemcubic import integrate_reduced
    >>> sol = integrate_reduced([0, 0, 1], [0, 0, 0.5], [0, 0, 0], [1.0])
    >>> sol.w.round(12).tolist()
    [[0.0, 0.0, 1.5]]
    >>> round(float(sol.rotations.magnitude()[0]), 12)
    1.25
    """
    t, _ = check.query_times(times)
    w, dw, quats = _core.integrate_reduced(_vector(w0, "w0"), _vector(dw0, "dw0"), _vector(c, "c"), t)
    return ReducedSolution(w, dw, Rotation.from_quat(quats))
