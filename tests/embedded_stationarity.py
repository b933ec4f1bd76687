"""Chart-free stationarity on embedded manifolds: the first variation of Phi from dense samples.

The manifolds are the unit sphere (Euclidean form), the hyperboloid ``<x, x> = -1`` (Minkowski
form ``-x0 y0 + x1 y1 + ...``) and Euclidean space. A curve, given only by its ambient points at
uniform times, is perturbed to ``exp_x(t)(eps eta(t))`` with ``eta`` a tangent field; ``Phi`` is
computed from the samples alone: the covariant acceleration is the tangential projection of the
second difference, its squared norm the form. The derivative in eps is a central difference with
one Richardson step and the O(dt^2) discretisation error is removed by a second Richardson step
between two grids, as in ``stationarity.py`` for SO(3).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

SPACES = ("sphere", "hyperbolic", "euclidean")


def inner(kind: str, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise ambient form."""
    products = u * v
    if kind == "hyperbolic":
        products[..., 0] *= -1
    return products.sum(axis=-1)


def project(kind: str, x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise tangential projection at the points ``x``."""
    if kind == "sphere":
        return v - inner(kind, x, v)[:, None] * x
    if kind == "hyperbolic":
        return v + inner(kind, x, v)[:, None] * x
    return v


def exp(kind: str, x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise exponential map."""
    if kind == "euclidean":
        return x + v
    theta = np.sqrt(np.maximum(inner(kind, v, v), 0.0))[:, None]
    safe = np.where(theta > 0, theta, 1.0)
    if kind == "sphere":
        return np.cos(theta) * x + np.where(theta > 0, np.sin(safe) / safe, 1.0) * v
    return np.cosh(theta) * x + np.where(theta > 0, np.sinh(safe) / safe, 1.0) * v


def phi_from_samples(kind: str, points: np.ndarray, dt: float) -> float:
    """Phi = integral <D_t x', D_t x'> dt from ambient points sampled every ``dt`` (O(dt^2))."""
    second = np.empty_like(points)
    second[1:-1] = points[2:] - 2 * points[1:-1] + points[:-2]
    second[0] = 2 * points[0] - 5 * points[1] + 4 * points[2] - points[3]
    second[-1] = 2 * points[-1] - 5 * points[-2] + 4 * points[-3] - points[-4]
    acceleration = project(kind, points, second / dt**2)
    squared = inner(kind, acceleration, acceleration)
    return float(dt * (squared.sum() - 0.5 * (squared[0] + squared[-1])))


def hermite_envelope(s: np.ndarray) -> np.ndarray:
    """Zero with its derivative at s = 0 and 1: the variation fixes end points and velocities."""
    return 16 * (s * (1 - s)) ** 2


def knot_envelope(knots: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Smooth and zero at every knot (scaled span [0, 1]): the variation fixes the points only."""
    scaled = (knots - knots[0]) / (knots[-1] - knots[0])

    def envelope(s: np.ndarray) -> np.ndarray:
        g = np.prod([s - k for k in scaled], axis=0)
        return g / np.abs(g).max()

    return envelope


def _derivative(kind: str, base: np.ndarray, eta: np.ndarray, dt: float) -> float:
    def central(eps: float) -> float:
        plus = phi_from_samples(kind, exp(kind, base, eps * eta), dt)
        minus = phi_from_samples(kind, exp(kind, base, -eps * eta), dt)
        return (plus - minus) / (2 * eps)

    eps = 1e-3
    return (4 * central(eps / 2) - central(eps)) / 3


def relative_first_variation(
    kind: str,
    curve: Callable[[np.ndarray], np.ndarray],
    start: float,
    end: float,
    rng: np.random.Generator,
    envelope: Callable[[np.ndarray], np.ndarray] = hermite_envelope,
    samples: int = 2001,
    trials: int = 3,
    modes: int = 4,
) -> float:
    """Largest |dPhi/deps| / Phi over a few random tangent variations of ``curve`` on [start, end].

    ``curve`` maps an array of times to ambient points (M, m). The variation is ``envelope(s)``
    times random smooth waves in ``s = (t - start) / (end - start)``, projected to the tangent
    spaces.
    """
    grids = [np.linspace(0.0, 1.0, samples), np.linspace(0.0, 1.0, 2 * samples - 1)]
    bases = [curve(start + (end - start) * s) for s in grids]
    steps = [(end - start) * (s[1] - s[0]) for s in grids]
    coarse_phi, fine_phi = (phi_from_samples(kind, b, dt) for b, dt in zip(bases, steps))
    phi = (4 * fine_phi - coarse_phi) / 3
    m = bases[0].shape[1]
    worst = 0.0
    for _ in range(trials):
        coefficients = rng.normal(size=(modes, m))

        def eta(s: np.ndarray, base: np.ndarray) -> np.ndarray:
            waves = np.stack([np.sin((j + 1) * np.pi * s + j) for j in range(modes)], axis=1)
            return project(kind, base, envelope(s)[:, None] * (waves @ coefficients))

        coarse, fine = (_derivative(kind, b, eta(s, b), dt) for b, s, dt in zip(bases, grids, steps))
        worst = max(worst, abs((4 * fine - coarse) / 3) / phi)
    return worst
