"""Exact Riemannian cubic splines: the smoothest motions through keyframes on curved spaces.

A Riemannian cubic minimises the mean squared covariant acceleration
``Phi = integral |D_t x'|^2 dt`` among curves meeting its data (Noakes, Heinzinger and
Paden, 1989). On SO(3) with the bi-invariant metric, ``Phi = integral |w'|^2 dt`` with ``w``
the body angular velocity. Units are radians and seconds; angular velocities are in the body
frame unless a ``frame="spatial"`` argument says otherwise.
"""

from riemcubic._core import SolverError
from riemcubic._reduced import ReducedSolution, integrate_reduced
from riemcubic._rotation_spline import RotationSpline

__all__ = ["RotationSpline", "ReducedSolution", "SolverError", "integrate_reduced"]
