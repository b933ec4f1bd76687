"""riemcubic against its peers on the same keyframes: the numbers and the table."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from riemcubic import RotationSpline
from riemcubic.curve_metrics import CurveMetrics, measure
from riemcubic.peers import peer_curves
from riemcubic.smoothing_report import max_and_rms

JUMP_TOLERANCE = 1e-6
"""Angular velocity jumps (rad/s, relative to the peak speed) above this mark a curve as not C1."""


@dataclass
class Entry:
    """One curve of a comparison."""

    name: str
    curve: object
    metrics: CurveMetrics

    @property
    def smooth(self) -> bool:
        """Whether the angular velocity is continuous at the knots (else the true Phi is infinite)."""
        return self.metrics.largest_jump <= JUMP_TOLERANCE * max(1.0, float(self.metrics.speed.max()))


def riemcubic_name(spline: RotationSpline) -> str:
    """The table's name for a riemcubic spline, with its kind."""
    return f"riemcubic ({spline.kind})"


def compare(spline: RotationSpline, rotations) -> list[Entry]:
    """Measure ``spline`` and the peers through the same keyframes, all in the same way."""
    times = spline.times
    curves = {riemcubic_name(spline): spline, **peer_curves(times, rotations)}
    return [Entry(name, curve, measure(curve, times)) for name, curve in curves.items()]


def residual_columns(entries: list[Entry], times, rotations) -> dict[str, list[str]]:
    """`format_table` columns of each curve's largest and RMS angle to the keyframes (rad).

    Measured as the rest, from each curve's rotations alone: at each keyframe time, the angle
    of ``curve(t_i)^-1 R_i``. Interpolants meet the keyframes (to round-off); a smoothing spline
    does not.
    """
    stats = [max_and_rms((entry.curve(np.asarray(times)).inv() * rotations).magnitude()) for entry in entries]
    return {
        "max residual (rad)": [_small(largest, ".4g") for largest, _ in stats],
        "RMS residual (rad)": [_small(rms, ".4g") for _, rms in stats],
    }


def _small(value: float, spec: str) -> str:
    """Values below what the sample-based measurement resolves print as such, not as round-off digits."""
    return "< 1e-12" if value < 1e-12 else format(value, spec)


def _digits_that_tell_apart(values: list[float], least: int = 4, most: int = 10) -> list[str]:
    """``values`` to ``least`` significant digits, or as many more as it takes for unequal values
    to print unequal (so that a table still shows which of two close curves has the lower Phi)."""
    resolved = {value if value >= 1e-12 else 0.0 for value in values}
    for digits in range(least, most + 1):
        texts = [_small(value, f".{digits}g") for value in values]
        if len(set(texts)) == len(resolved):
            break
    return texts


def format_table(entries: list[Entry], extra: dict[str, list[str]] | None = None) -> str:
    """A plain-text table: Phi, peak |w'|, largest knot jump of |w|, and ``extra`` columns first."""
    extra = extra or {}
    header = [*extra, "Phi (rad^2/s^3)", "peak |w'| (rad/s^2)", "max jump of w at a knot (rad/s)"]
    phi = _digits_that_tell_apart([entry.metrics.phi for entry in entries])
    peak = _digits_that_tell_apart([entry.metrics.peak_acceleration for entry in entries])
    rows = []
    for k, entry in enumerate(entries):
        mark = "" if entry.smooth else " *"
        rows.append(
            [entry.name]
            + [values[k] for values in extra.values()]
            + [f"{phi[k]}{mark}", f"{peak[k]}{mark}", _small(entry.metrics.largest_jump, ".3g")]
        )
    names = ["method", *header]
    widths = [max(len(str(row[i])) for row in [names, *rows]) for i in range(len(names))]
    lines = ["  ".join(str(cell).ljust(widths[i]) if i == 0 else str(cell).rjust(widths[i]) for i, cell in enumerate(row)) for row in [names, *rows]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    if not all(entry.smooth for entry in entries):
        lines.append(
            "* the angular velocity jumps at a knot: w' has an impulse there, so the true Phi and peak are\n"
            "  infinite; the numbers shown are over the open knot intervals only."
        )
    return "\n".join(lines)
