"""What the command line reports of a smoothing spline: the lam used and the residual at each keyframe."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GCV = "gcv"
"""``--smooth gcv``: lam chosen by generalised cross-validation."""


def check_smoothing(smoothing, bc: str | None) -> None:
    """A ``ValueError`` naming both options if ``--bc`` asks for ends a smoothing spline does not have."""
    if smoothing is not None and bc not in (None, "natural"):
        raise ValueError(f"--smooth and --bc {bc} do not go together: a smoothing spline has natural ends")


def lam_text(lam: float, smoothing) -> str:
    """``lam = ...`` in full (so that it can be given again as ``--smooth``), and how it was chosen."""
    how = " (chosen by generalised cross-validation)" if smoothing == GCV else ""
    if lam == 0:
        how += ": the natural interpolating spline"
    return f"lam = {lam!r}{how}"


def max_and_rms(values: np.ndarray) -> tuple[float, float]:
    """The largest and the root mean square of ``values``."""
    return float(np.max(values)), float(np.sqrt(np.mean(np.square(values))))


@dataclass
class Fit:
    """A smoothing spline's distance to its keyframes."""

    smoothing: float | str
    """``--smooth`` as given: a number or ``"gcv"``."""
    lam: float
    """The lam used (with ``"gcv"``, the one chosen)."""
    times: np.ndarray
    """The keyframe times, as in the file (s)."""
    angles: np.ndarray
    """The rotation angle from the curve at each keyframe time to the keyframe's orientation (rad)."""
    distances: np.ndarray | None = None
    """For poses, the distance from the curve's position to the keyframe's (the file's length unit)."""

    @property
    def columns(self) -> tuple[str, ...]:
        """The columns of the residuals table."""
        return ("t", "angle") + (("distance",) if self.distances is not None else ())

    def rows(self) -> np.ndarray:
        """The residuals table, one row per keyframe."""
        parts = [self.times, self.angles] + ([self.distances] if self.distances is not None else [])
        return np.column_stack(parts)

    def summary(self) -> str:
        """One line: lam, and the largest and RMS residuals."""
        largest, rms = max_and_rms(self.angles)
        text = f"smoothing {lam_text(self.lam, self.smoothing)}; residuals at the {self.times.size} keyframes: angle max {largest:.4g} rad, RMS {rms:.4g} rad"
        if self.distances is not None:
            largest, rms = max_and_rms(self.distances)
            text += f"; position max {largest:.4g}, RMS {rms:.4g}"
        return text
