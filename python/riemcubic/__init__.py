"""Exact Riemannian cubic splines: the smoothest motions through keyframes on curved spaces.

A Riemannian cubic minimises the mean squared covariant acceleration
``Phi = integral |D_t x'|^2 dt`` among curves meeting its data (Noakes, Heinzinger and
Paden, 1989). On SO(3) with the bi-invariant metric, ``Phi = integral |w'|^2 dt`` with ``w``
the body angular velocity. Units are radians and seconds; angular velocities are in the body
frame unless a ``frame="spatial"`` argument says otherwise.

Beyond SO(3): `ManifoldSpline` on `Euclidean`, `Sphere` and `Hyperbolic` space (ambient
coordinates), and `PoseSpline` for rigid-body poses in ``R^3 x SO(3)``.
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _distribution_version

from riemcubic._core import SolverError
from riemcubic._manifold_spline import Euclidean, Hyperbolic, ManifoldSpline, Sphere
from riemcubic._pose_spline import PoseSpline
from riemcubic._reduced import ReducedSolution, integrate_reduced
from riemcubic._rotation_spline import RotationSpline
from riemcubic.batch_files import FileResult, interpolate_files

# The one version number is the Cargo workspace's, which maturin writes into the package metadata.
try:
    __version__: str = _distribution_version("riemcubic")
except PackageNotFoundError:  # imported from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "Euclidean",
    "FileResult",
    "Hyperbolic",
    "ManifoldSpline",
    "PoseSpline",
    "ReducedSolution",
    "RotationSpline",
    "SolverError",
    "Sphere",
    "integrate_reduced",
    "interpolate_files",
]
