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
        tol: float | None = None,
    ) -> RotationSplineCore: ...
    @staticmethod
    def interpolate(
        times: NDArray[np.float64],
        quaternions: NDArray[np.float64],
        bc: str,
        start: list[float] | None = None,
        end: list[float] | None = None,
        workers: int = 1,
        tol: float | None = None,
    ) -> RotationSplineCore: ...
    @staticmethod
    def smooth(
        times: NDArray[np.float64],
        quaternions: NDArray[np.float64],
        lam: float,
        weights: list[float] | None = None,
        workers: int = 1,
        influence: bool = True,
    ) -> tuple[RotationSplineCore, NDArray[np.float64], float | None]: ...
    def evaluate(
        self, times: NDArray[np.float64], quantity: str, frame: str, extrapolate: str = "refuse"
    ) -> NDArray[np.float64]: ...
    def energy(self) -> float: ...
    def interval_energies(self) -> NDArray[np.float64]: ...
    def knot_angular_velocities(self) -> NDArray[np.float64]: ...
    def times(self) -> NDArray[np.float64]: ...
    def to_bytes(self) -> bytes: ...
    @staticmethod
    def from_bytes(data: bytes, workers: int = 1) -> RotationSplineCore: ...
    def __reduce__(self) -> tuple[object, tuple[bytes, int]]: ...

def integrate_reduced(
    w0: list[float], dw0: list[float], c: list[float], times: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]: ...

class ManifoldSplineCore:
    @staticmethod
    def hermite(
        kind: str,
        n: int,
        times: NDArray[np.float64],
        points: NDArray[np.float64],
        velocities: NDArray[np.float64],
        project: bool,
        tol: float | None = None,
    ) -> ManifoldSplineCore: ...
    @staticmethod
    def interpolate(
        kind: str,
        n: int,
        times: NDArray[np.float64],
        points: NDArray[np.float64],
        bc: str,
        project: bool,
        start: list[float] | None = None,
        end: list[float] | None = None,
        tol: float | None = None,
    ) -> ManifoldSplineCore: ...
    @staticmethod
    def smooth(
        kind: str,
        n: int,
        times: NDArray[np.float64],
        points: NDArray[np.float64],
        lam: float,
        project: bool,
        weights: list[float] | None = None,
        influence: bool = True,
    ) -> tuple[ManifoldSplineCore, NDArray[np.float64], float | None]: ...
    def evaluate(
        self, times: NDArray[np.float64], quantity: str, extrapolate: str = "refuse"
    ) -> NDArray[np.float64]: ...
    def energy(self) -> float: ...
    def interval_energies(self) -> NDArray[np.float64]: ...
    def knot_velocities(self) -> NDArray[np.float64]: ...
    def times(self) -> NDArray[np.float64]: ...
    def to_bytes(self) -> bytes: ...
    @staticmethod
    def from_bytes(kind: str, n: int, data: bytes) -> ManifoldSplineCore: ...
    def __reduce__(self) -> tuple[object, tuple[str, int, bytes]]: ...

class PoseSplineCore:
    @staticmethod
    def hermite(
        times: NDArray[np.float64],
        positions: NDArray[np.float64],
        quaternions: NDArray[np.float64],
        linear_velocities: NDArray[np.float64],
        angular_velocities: NDArray[np.float64],
        length_scale: float,
        tol: float | None = None,
    ) -> PoseSplineCore: ...
    @staticmethod
    def interpolate(
        times: NDArray[np.float64],
        positions: NDArray[np.float64],
        quaternions: NDArray[np.float64],
        bc: str,
        length_scale: float,
        ends: list[list[float]] | None = None,
        tol: float | None = None,
    ) -> PoseSplineCore: ...
    @staticmethod
    def smooth(
        times: NDArray[np.float64],
        positions: NDArray[np.float64],
        quaternions: NDArray[np.float64],
        lam: float,
        length_scale: float,
        weights: list[float] | None = None,
        influence: bool = True,
    ) -> tuple[PoseSplineCore, NDArray[np.float64], float | None]: ...
    def position(self) -> ManifoldSplineCore: ...
    def orientation(self) -> RotationSplineCore: ...
    def length_scale(self) -> float: ...
    def energy(self) -> float: ...
    def interval_energies(self) -> NDArray[np.float64]: ...
    def to_bytes(self) -> bytes: ...
    @staticmethod
    def from_bytes(data: bytes) -> PoseSplineCore: ...
    def __reduce__(self) -> tuple[object, tuple[bytes]]: ...
