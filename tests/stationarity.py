"""Chart-free test of stationarity: the first variation of Phi from dense samples alone.

A curve on SO(3), given only by its rotation matrices at uniform times, is perturbed to
``X(t) exp(eps hat(eta(t)))`` with ``eta`` vanishing to first order at both ends (so the end
points and end velocities stay fixed). ``Phi`` is computed from the embedded samples: the
covariant acceleration is the tangential projection of the second difference,
``X skew(X^T X'')``, whose norm in the metric ``tr(A^T B) / 2`` is ``|vee(skew(X^T X''))|``.
The derivative in eps is a central difference with one Richardson step (the eps^2 term of a
plain central difference is not small), and the O(dt^2) discretisation error is removed by a
second Richardson step between two grids.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation


def _trapezoid(y: np.ndarray, dx: float) -> float:
    return float(dx * (y.sum() - 0.5 * (y[0] + y[-1])))


def phi_from_samples(matrices: np.ndarray, dt: float) -> float:
    """Phi = integral |D_t x'|^2 dt from rotation matrices sampled every ``dt`` (O(dt^2))."""
    second = np.empty_like(matrices)
    second[1:-1] = matrices[2:] - 2 * matrices[1:-1] + matrices[:-2]
    second[0] = 2 * matrices[0] - 5 * matrices[1] + 4 * matrices[2] - matrices[3]
    second[-1] = 2 * matrices[-1] - 5 * matrices[-2] + 4 * matrices[-3] - matrices[-4]
    m = np.einsum("nji,njk->nik", matrices, second / dt**2)
    skew = 0.5 * (m - np.transpose(m, (0, 2, 1)))
    squared = skew[:, 2, 1] ** 2 + skew[:, 0, 2] ** 2 + skew[:, 1, 0] ** 2
    return _trapezoid(squared, dt)


def random_variation(rng: np.random.Generator, modes: int = 4) -> Callable[[np.ndarray], np.ndarray]:
    """A smooth random field eta(s) on [0, 1], shape (n, 3), zero with its derivative at the ends."""
    coefficients = rng.normal(size=(modes, 3))

    def eta(s: np.ndarray) -> np.ndarray:
        bump = 16 * (s * (1 - s)) ** 2
        waves = np.stack([np.sin((m + 1) * np.pi * s) for m in range(modes)], axis=1)
        return bump[:, None] * (waves @ coefficients)

    return eta


def _derivative(base: np.ndarray, eta: np.ndarray, dt: float) -> float:
    def perturbed(eps: float) -> float:
        return phi_from_samples(base @ Rotation.from_rotvec(eps * eta).as_matrix(), dt)

    def central(eps: float) -> float:
        return (perturbed(eps) - perturbed(-eps)) / (2 * eps)

    eps = 1e-3
    return (4 * central(eps / 2) - central(eps)) / 3


def relative_first_variation(
    curve: Callable[[np.ndarray], Rotation],
    start: float,
    end: float,
    rng: np.random.Generator,
    samples: int = 2001,
    trials: int = 3,
) -> float:
    """Largest |dPhi/deps| / Phi over a few random variations of ``curve`` on [start, end].

    ``curve`` maps an array of times to a ``Rotation``; it is sampled on two uniform grids.
    """
    grids = [np.linspace(0.0, 1.0, samples), np.linspace(0.0, 1.0, 2 * samples - 1)]
    bases = [curve(start + (end - start) * s).as_matrix() for s in grids]
    steps = [(end - start) * (s[1] - s[0]) for s in grids]
    coarse_phi, fine_phi = (phi_from_samples(b, dt) for b, dt in zip(bases, steps))
    phi = (4 * fine_phi - coarse_phi) / 3
    worst = 0.0
    for _ in range(trials):
        eta = random_variation(rng)
        coarse, fine = (_derivative(b, eta(s), dt) for b, s, dt in zip(bases, grids, steps))
        worst = max(worst, abs((4 * fine - coarse) / 3) / phi)
    return worst
