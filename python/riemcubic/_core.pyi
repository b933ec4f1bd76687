"""Type stubs for the compiled extension (``crates/riemcubic-python``)."""

import numpy as np
from numpy.typing import NDArray

class SolverError(RuntimeError):
    """A solve did not converge; the message names the interval or knot and the residual."""

class RotationSplineCore:
    @staticmethod
    def hermite(
        times: NDArray[np.float64],
        quaternions: NDArray[np.float64],
        angular_velocities: NDArray[np.float64],
        workers: int = 1,
    ) -> RotationSplineCore: ...
    @staticmethod
    def interpolate(
        times: NDArray[np.float64],
        quaternions: NDArray[np.float64],
        bc: str,
        start: list[float] | None = None,
        end: list[float] | None = None,
        workers: int = 1,
    ) -> RotationSplineCore: ...
    def evaluate(self, times: NDArray[np.float64], quantity: str, frame: str) -> NDArray[np.float64]: ...
    def energy(self) -> float: ...
    def interval_energies(self) -> NDArray[np.float64]: ...
    def knot_angular_velocities(self) -> NDArray[np.float64]: ...
    def times(self) -> NDArray[np.float64]: ...

def integrate_reduced(
    w0: list[float], dw0: list[float], c: list[float], times: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]: ...
