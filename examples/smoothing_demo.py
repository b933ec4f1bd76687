"""Noisy samples of a tumbling body, smoothed on SO(3) and by the usual alternatives.

The free rigid body of ``riemcubic demo`` (tumbling through the intermediate-axis flip) is
sampled at 20 Hz for 20 s, each sample turned by a random rotation of RMS angle ``sigma``. Each
method's curve is compared with the integrated motion at 4001 times (RMS rotation angle):

- riemcubic's natural interpolating spline, and scipy's ``RotationSpline``, through the noise;
- the tangent-space hack: scipy's ``make_smoothing_spline`` (its own GCV) on the rotation
  vectors relative to the samples' mean rotation, mapped back;
- riemcubic's smoothing spline, the exact minimiser of ``sum_i angle(R(t_i)^T R_i)^2 + lam Phi``
  on SO(3), for each ``lam`` of ``--lams`` (``gcv``: chosen by generalised cross-validation).

Run from the repository root: ``python examples/smoothing_demo.py`` (``docs/smoothing.md``
quotes what it prints); ``--figure PATH`` also draws the angular velocity of each curve at the
middle noise level against the integrated motion's.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.interpolate import make_smoothing_spline
from scipy.spatial.transform import Rotation
from scipy.spatial.transform import RotationSpline as ScipyRotationSpline

from riemcubic import RotationSpline
from riemcubic.rigid_body_demo import GroundTruth

SAMPLE_STEP = 0.05
NOISE_LEVELS = (1e-3, 1e-2, 3e-2)


def rms_angle(curve: Rotation, exact: Rotation) -> float:
    """RMS of the rotation angle between two stacks of rotations (rad)."""
    return float(np.sqrt(np.mean((curve.inv() * exact).magnitude() ** 2)))


def tangent_space_smoothing(t: np.ndarray, samples: Rotation, at: np.ndarray) -> Rotation:
    """scipy's smoothing spline of each rotation-vector component about the samples' mean."""
    mean = samples.mean()
    rotvec = (mean.inv() * samples).as_rotvec()
    smoothed = np.column_stack([make_smoothing_spline(t, rotvec[:, k])(at) for k in range(3)])
    return mean * Rotation.from_rotvec(smoothed)


def draw(path: str, dense: np.ndarray, truth: GroundTruth, curves: dict, sigma: float) -> None:
    """The body angular velocity of each curve over the first 6 s, beside the integrated one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    window = dense <= 6.0
    figure, panels = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    for k, (panel, name) in enumerate(zip(panels, "xyz")):
        panel.plot(dense[window], truth.angular_velocity(dense[window])[:, k], color="0.6", lw=5, label="integrated motion")
        for label, (rates, style) in curves.items():
            panel.plot(dense[window], rates[window, k], style, lw=1.2, label=label)
        panel.set_ylabel(f"w{name}, body frame (rad/s)")
    panels[-1].set_xlabel("time t (s)")
    panels[0].set_title(f"samples at 20 Hz with {sigma:g} rad of noise")
    panels[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=80)
    print(f"wrote {path}")


def main(lams: list[str], seed: int, figure_path: str | None) -> None:
    truth = GroundTruth()
    t = np.arange(0.0, 20.0 + SAMPLE_STEP / 2, SAMPLE_STEP)
    dense = np.linspace(0.0, 20.0, 4001)
    exact = truth(dense)
    rng = np.random.default_rng(seed)
    print(f"RMS angle to the integrated motion over 4001 times (rad); {t.size} samples at {1 / SAMPLE_STEP:g} Hz")
    for sigma in NOISE_LEVELS:
        noise = Rotation.from_rotvec(rng.normal(scale=sigma / np.sqrt(3), size=(t.size, 3)))
        samples = truth(t) * noise
        rows = [
            ("riemcubic interpolation", rms_angle(RotationSpline(t, samples)(dense), exact)),
            ("scipy RotationSpline", rms_angle(ScipyRotationSpline(t, samples)(dense), exact)),
            ("tangent space, make_smoothing_spline", rms_angle(tangent_space_smoothing(t, samples, dense), exact)),
        ]
        smoothed = {}
        for lam in lams:
            spline = RotationSpline(t, samples, smoothing=lam if lam == "gcv" else float(lam))
            smoothed[lam] = spline
            rows.append((f"riemcubic smoothing, lam = {lam} ({spline.smoothing:.3g})", rms_angle(spline(dense), exact)))
        print(f"noise {sigma:g} rad (RMS angle of the samples' errors {rms_angle(samples, truth(t)):.3g}):")
        for name, error in rows:
            print(f"  {name:48s} {error:.3g}")
        if figure_path is not None and sigma == NOISE_LEVELS[1]:
            best = min(smoothed, key=lambda lam: rms_angle(smoothed[lam](dense), exact))
            curves = {
                "riemcubic interpolation": (RotationSpline(t, samples)(dense, 1), "C3-"),
                f"riemcubic smoothing, lam = {best}": (smoothed[best](dense, 1), "C0-"),
            }
            draw(figure_path, dense, truth, curves, sigma)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lams", nargs="+", default=["1e-4", "1e-3", "1e-2"], help="smoothing parameters, or gcv")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--figure", metavar="PATH", help="also draw the angular velocities to PATH (.png)")
    args = parser.parse_args()
    main(args.lams, args.seed, args.figure)
