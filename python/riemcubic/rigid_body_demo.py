"""``riemcubic demo``: a free asymmetric rigid body tumbling through the intermediate-axis flip.

Euler's equations of a torque-free body, ``I w' = (I w) x w`` with ``dR/dt = R hat(w)``, are
integrated to 1e-12 with scipy's ``solve_ivp`` (DOP853) as the ground truth. The body spins
almost about its intermediate axis, which is unstable: it flips over (the Dzhanibekov effect).
Keyframes every half second, with or without their angular velocities, are interpolated by
riemcubic and the peers, and each curve is compared with the truth.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from riemcubic import RotationSpline
from riemcubic.comparison import Entry, format_table
from riemcubic.curve_metrics import measure
from riemcubic.output_files import TableWriter, atomic_output
from riemcubic.peers import peer_curves
from riemcubic.plots import (
    AXIS_COLOURS,
    TIME_LABEL,
    draw_rates,
    legend_outside,
    mark_knots,
    method_colours,
    pyplot,
    rate_panel_count,
    save_figure,
)
from riemcubic.progress import ProgressBar

INERTIA = np.array([1.0, 2.0, 3.0])
"""Principal moments of inertia (kg m^2): the body y axis is the intermediate one."""
W0 = np.array([0.02, 2.0, 0.02])
"""Initial body angular velocity (rad/s): almost about the intermediate axis."""
DURATION = 20.0
KEYFRAME_STEP = 0.5
ERROR_SAMPLES = 4001
KEYFRAME_COLUMNS = ("t", "qw", "qx", "qy", "qz", "wx", "wy", "wz")


def _free_body(_t, state):
    w, q = state[:3], state[3:]
    dw = np.cross(INERTIA * w, w) / INERTIA
    # q' = q (0, w) / 2 with q = (qw, qx, qy, qz)
    dq = 0.5 * np.concatenate([[-q[1:] @ w], q[0] * w + np.cross(q[1:], w)])
    return np.concatenate([dw, dq])


class GroundTruth:
    """The tumbling body from ``solve_ivp``: rotations and body angular velocities at any time."""

    def __init__(self, duration: float = DURATION):
        self.solution = solve_ivp(
            _free_body, (0.0, duration), np.concatenate([W0, [1.0, 0, 0, 0]]), method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True
        )
        if not self.solution.success:
            raise RuntimeError(f"the ground truth integration failed: {self.solution.message}")

    def angular_velocity(self, t) -> np.ndarray:
        """Body angular velocity (rad/s) at times ``t``, shape (M, 3)."""
        return self.solution.sol(np.asarray(t)).T[..., :3]

    def __call__(self, t) -> Rotation:
        q = self.solution.sol(np.asarray(t, dtype=float)).T[..., 3:]
        return Rotation.from_quat(q[..., [1, 2, 3, 0]])


def run_demo(table_out=print, picture: str = "demo.png", keyframes_file: str = "demo.csv") -> list[Entry]:
    """Run the demo: write the picture and the keyframes, then print the table; return the entries."""
    with ProgressBar(4, "demo") as bar:
        truth = GroundTruth()
        times = np.arange(0.0, DURATION + KEYFRAME_STEP / 2, KEYFRAME_STEP)
        rotations = truth(times)
        velocities = truth.angular_velocity(times)
        bar.advance(1)
        curves = {
            "ground truth (solve_ivp)": truth,
            "riemcubic Hermite (keyframes + w)": RotationSpline(times, rotations, velocities),
            "riemcubic natural (keyframes only)": RotationSpline(times, rotations),
            **peer_curves(times, rotations),
        }
        entries = [Entry(name, curve, measure(curve, times)) for name, curve in curves.items()]
        t = np.linspace(times[0], times[-1], ERROR_SAMPLES)
        reference = truth(t)
        errors = {entry.name: np.degrees((reference.inv() * entry.curve(t)).magnitude()) for entry in entries}
        bar.advance(1)
        save_figure(demo_figure(truth, times, t, entries, errors), picture)
        bar.advance(1)
        with atomic_output(keyframes_file) as temporary, open(temporary, "w") as stream:
            writer = TableWriter(stream, KEYFRAME_COLUMNS, "csv")
            writer.write(np.hstack([times[:, None], rotations.as_quat()[:, [3, 0, 1, 2]], velocities]))
            writer.close()
        bar.advance(1)
    extra = {
        "max error (deg)": [f"{errors[e.name].max():.3g}" for e in entries],
        "rms error (deg)": [f"{np.sqrt(np.mean(errors[e.name] ** 2)):.3g}" for e in entries],
    }
    table_out(
        f"A free rigid body (inertia {INERTIA.tolist()}) spun at w0 = {W0.tolist()} rad/s about its intermediate "
        f"axis flips over and back.\n{times.size} keyframes every {KEYFRAME_STEP} s from the ground truth; orientation "
        f"errors on {ERROR_SAMPLES} times; Phi = integral |w'|^2 dt measured the same way for every curve.\n"
    )
    table_out(format_table(entries, extra))
    table_out(f"\nwrote {picture} and {keyframes_file} (the keyframes; try: riemcubic compare {keyframes_file} --plot compare.png)")
    return entries


def _angles_from_momentum(truth: GroundTruth, times) -> np.ndarray:
    """Angle (deg) of each body axis from the angular momentum at ``times``, shape (M, 3).

    Torque-free, the angular momentum is fixed in space, so these angles show the body turning over.
    """
    momentum = truth(0.0).apply(INERTIA * W0)
    cosines = np.einsum("tik,i->tk", truth(times).as_matrix(), momentum / np.linalg.norm(momentum))
    return np.degrees(np.arccos(np.clip(cosines, -1.0, 1.0)))


def demo_figure(truth: GroundTruth, knots, t, entries, errors):
    """The demo's figure: the flip, each method's orientation error, |w'|, and SLERP's impulses.

    Parameters
    ----------
    truth : GroundTruth
        The integrated motion.
    knots : numpy.ndarray
        The keyframe times (s).
    t : numpy.ndarray
        The times of the orientation errors (s).
    entries : list of riemcubic.comparison.Entry
        The ground truth first, then the interpolants.
    errors : dict
        Orientation error (deg) on ``t`` by entry name.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    reference, methods = entries[0], entries[1:]
    count = rate_panel_count(methods, knots)
    ratios = (1, 1, 1, 0.6)[: 2 + count]
    figure, panels = plt.subplots(2 + count, 1, figsize=(12, 4.5 + 2.9 * count), sharex=True, layout="constrained", gridspec_kw={"height_ratios": ratios})
    flip, error_axes = panels[:2]
    curve, at_knots = _angles_from_momentum(truth, t), _angles_from_momentum(truth, knots)
    for k, name in enumerate("xyz"):
        role = " (intermediate)" if k == 1 else ""
        flip.plot(t, curve[:, k], color=AXIS_COLOURS[k], lw=1.5, label=f"body {name} axis{role}")
        flip.plot(knots, at_knots[:, k], "o", color=AXIS_COLOURS[k], mec="k", mew=0.5, ms=4)
    flip.plot([], [], "o", color="0.7", mec="k", mew=0.5, ms=4, label="keyframes")  # one legend entry for the dots of every axis
    flip.set_yticks([0, 45, 90, 135, 180])
    flip.set_ylabel("angle of body axis from\nangular momentum (deg)")
    flip.set_title("ground truth: the body y axis turns from along the angular momentum to against it, and back", fontsize=10)
    colours = method_colours(methods)
    for entry in methods:
        error_axes.semilogy(t, np.maximum(errors[entry.name], 1e-7), lw=1.2, color=colours[entry.name], label=entry.name)
    error_axes.set_ylim(1e-5, None)
    error_axes.set_ylabel("orientation error from\nthe ground truth (deg)")
    error_axes.set_title("orientation error of each method (zero at the keyframes, which every method meets)", fontsize=10)
    error_axes.set_title("lower is better", loc="right", fontsize=8)
    draw_rates(panels[2:], methods, knots, colours, reference)
    panels[2].set_title("angular acceleration (grey band: the ground truth)", fontsize=10)
    for axes in panels[:2]:
        mark_knots(axes, knots)
        legend_outside(axes)
    for axes in panels:
        axes.grid(alpha=0.3)
    panels[-1].set_xlabel(TIME_LABEL)
    figure.suptitle(f"riemcubic demo: keyframes every {KEYFRAME_STEP} s of a tumbling body, interpolated and compared with the true motion")
    return figure
