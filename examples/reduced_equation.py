"""Families of solutions of the paper's reduced equation (4.2), w'' = w' x w + c, and a periodic orbit found numerically.

Run from the repository root: ``python examples/reduced_equation.py``. It prints what it finds
(``docs/reduced-equation.md`` quotes it); ``--figure docs/images/reduced-equation.png`` also draws
that page's picture.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.optimize import least_squares

from riemcubic import integrate_reduced

def circular_orbit(alpha: float, beta: float, t: np.ndarray) -> np.ndarray:
    """The closed-form periodic family: w = alpha e3 + beta (cos alpha t, -sin alpha t, 0), c = -alpha beta^2 e3."""
    return np.column_stack([beta * np.cos(alpha * t), -beta * np.sin(alpha * t), np.full_like(t, alpha)])


def return_map_residual(z: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(w(T) - w(0), w'(T) - w'(0)) for z = (w(0), w'(0), T)."""
    w0, dw0, period = z[:3], z[3:6], z[6]
    end = integrate_reduced(w0, dw0, c, [period])
    return np.concatenate([end.w[0] - w0, end.dw[0] - dw0])


def find_periodic_orbit(c, guess, min_period: float = 1.0):
    """Shoot for (w(0), w'(0), T) with w and w' back where they started after T, by least squares.

    The solutions are not isolated (a time shift, and the level sets of the invariants), so the
    Jacobian is rank deficient: a trust-region least-squares solver copes where plain Newton
    would not. ``min_period`` keeps it away from the trivial T = 0.
    """
    c = np.asarray(c, dtype=float)
    lower = np.r_[np.full(6, -np.inf), min_period]
    found = least_squares(return_map_residual, guess, args=(c,), bounds=(lower, np.inf), xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return found.x[:3], found.x[3:6], found.x[6], float(np.abs(found.fun).max())


def main(figure_path: str | None) -> None:
    # 1. Rotation about one fixed axis: w, w', c parallel; w is the quadratic w0 + w0' t + c t^2 / 2.
    axis = np.array([0.0, 0.6, 0.8])
    t = np.linspace(-2, 2, 81)
    fixed = integrate_reduced(0.5 * axis, -1.0 * axis, 1.5 * axis, t)
    quadratic = (0.5 - 1.0 * t + 0.75 * t**2)[:, None] * axis
    print(f"fixed axis: max |w - (w0 + w0' t + c t^2/2)| = {np.abs(fixed.w - quadratic).max():.2e}")

    # 2. c = 0, the null cubics: |w'| is constant and w'.w grows linearly, so w' never returns.
    t_null = np.linspace(0, 12, 1201)
    null = integrate_reduced([0.3, 0.0, 1.0], [0.0, 0.4, 0.1], [0, 0, 0], t_null)
    print(f"c = 0: |w'| varies by {np.ptp(np.linalg.norm(null.dw, axis=1)):.2e} over 12 s")

    # 3. The circular family, checked against the integrator.
    alpha, beta = 1.0, 0.8
    c = np.array([0.0, 0.0, -alpha * beta**2])
    period = 2 * np.pi / alpha
    t_circle = np.linspace(0, 3 * period, 601)
    circle = integrate_reduced(circular_orbit(alpha, beta, t_circle[:1])[0], [0, -alpha * beta, 0], c, t_circle)
    print(f"circular orbit: max |w - closed form| over 3 periods = {np.abs(circle.w - circular_orbit(alpha, beta, t_circle)).max():.2e}")

    # 4. A periodic orbit found numerically, from perturbed circular starts with the same c. Most
    # starts land on other circles (other alpha, beta with alpha beta^2 the same); keep the first
    # converged orbit that is not a circle about c (w_z not constant).
    rng = np.random.default_rng(3)
    for attempt in range(1, 21):
        guess = np.array([beta, 0.0, alpha, 0.0, -alpha * beta, 0.0, period]) + rng.normal(scale=0.3, size=7)
        w0, dw0, found_period, residual = find_periodic_orbit(c, guess)
        w_z = integrate_reduced(w0, dw0, c, np.linspace(0, found_period, 200)).w[:, 2]
        if residual < 1e-12 and np.ptp(w_z) > 1e-3:
            break
    print(f"numerical orbit: start {attempt} of the search is not a circle")
    t_found = np.linspace(0, 3 * found_period, 1501)
    orbit = integrate_reduced(w0, dw0, c, t_found)
    after = integrate_reduced(w0, dw0, c, found_period * np.arange(1, 6))
    drift = max(np.abs(after.w - w0).max(), np.abs(after.dw - dw0).max())
    print(f"  T = {float(found_period)!r}, shooting residual {residual:.1e}, w(0) = {w0.tolist()}, w'(0) = {dw0.tolist()}")
    print(f"  after 1..5 periods (w, w') is back to within {drift:.1e}; w_z ranges over {np.ptp(orbit.w[:, 2]):.3f} (circles: 0)")
    invariants = {
        "|w''|": np.linalg.norm(np.cross(orbit.dw, orbit.w) + c, axis=1),
        "|w'|^2/2 - c.w": 0.5 * np.sum(orbit.dw**2, axis=1) - orbit.w @ c,
    }
    for name, values in invariants.items():
        print(f"  invariant {name} = {values[0]:.12f}, varies by {np.ptp(values):.1e}")
    rotation_gap = after.rotations[0].magnitude()
    print(f"  the rotation x(T) itself is not periodic: x(0)^-1 x(T) turns by {rotation_gap:.4f} rad")
    steady = (after.rotations[0] * after.rotations[0]).inv() * after.rotations[1]
    print(f"  but it precesses steadily: x(2T) = x(T)^2 to {steady.magnitude():.1e} rad")

    if figure_path is not None:
        draw(figure_path, t, axis, fixed, quadratic, null, circle, orbit, w0, found_period, t_found)


def draw(path, t, axis, fixed, quadratic, null, circle, orbit, w0, found_period, t_found) -> None:
    """The figure of the four families."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(12, 8.5))
    panel = figure.add_subplot(2, 2, 1)
    panel.plot(t, fixed.w @ axis, "k", lw=2, label="integrate_reduced: w . axis")
    panel.plot(t, quadratic @ axis, "y--", lw=1.5, label="w0 + w0' t + c t^2/2")
    panel.set_title("w, w', c parallel: rotation about a fixed axis", fontsize=10)
    panel.set_xlabel("t")
    panel.legend(fontsize=8)
    panel = figure.add_subplot(2, 2, 2, projection="3d")
    panel.plot(*null.w.T, lw=1.5)
    panel.set_title("c = 0: w(t) in so(3); |w'| constant, no return", fontsize=10)
    panel = figure.add_subplot(2, 2, 3, projection="3d")
    panel.plot(*circle.w.T, lw=2.5, label="circular family (closed form)")
    panel.plot(*orbit.w.T, lw=1.5, label=f"found numerically, T = {found_period:.4f}")
    panel.scatter(*w0, color="k", s=15)
    panel.set_title("periodic orbits of w(t) for c = (0, 0, -0.64)", fontsize=10)
    panel.legend(fontsize=8)
    panel = figure.add_subplot(2, 2, 4)
    for k, name in enumerate("xyz"):
        panel.plot(t_found, orbit.w[:, k], lw=1.3, label=f"w{name}")
    for k in range(4):
        panel.axvline(k * found_period, color="0.7", lw=0.8)
    panel.set_title("the numerical orbit over three periods", fontsize=10)
    panel.set_xlabel("t")
    panel.legend(fontsize=8)
    figure.suptitle("Solutions of the reduced equation (4.2): w'' = w' x w + c")
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    print(f"wrote {path}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", metavar="PATH", help="also draw the figure to PATH (.png)")
    main(parser.parse_args().figure)
