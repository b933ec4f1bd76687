"""The families of solutions of (4.2) that docs/reduced-equation.md shows, and its periodic-orbit search."""

import os
import sys

import numpy as np
import pytest

from riemcubic import integrate_reduced

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "examples"))
from reduced_equation import circular_orbit, find_periodic_orbit  # noqa: E402


@pytest.mark.parametrize("alpha, beta", [(1.0, 0.8), (-2.0, 0.3), (0.5, 1.5)])
def test_circular_family_solves_the_reduced_equation(alpha, beta):
    t = np.linspace(0, 3 * 2 * np.pi / abs(alpha), 301)
    c = [0.0, 0.0, -alpha * beta**2]
    solution = integrate_reduced(circular_orbit(alpha, beta, t[:1])[0], [0.0, -alpha * beta, 0.0], c, t)
    assert np.abs(solution.w - circular_orbit(alpha, beta, t)).max() < 1e-11


def test_a_circle_with_the_wrong_constant_is_not_a_solution():
    t = np.linspace(0, 2 * np.pi, 101)
    solution = integrate_reduced(circular_orbit(1.0, 0.8, t[:1])[0], [0.0, -0.8, 0.0], [0.0, 0.0, -0.5], t)
    assert np.abs(solution.w - circular_orbit(1.0, 0.8, t)).max() > 1e-2


C = np.array([0.0, 0.0, -0.64])


def docs_orbit():
    """The search of docs/reduced-equation.md from its second start (seed 3)."""
    rng = np.random.default_rng(3)
    rng.normal(size=7)
    return find_periodic_orbit(C, np.array([0.8, 0.0, 1.0, 0.0, -0.8, 0.0, 2 * np.pi]) + rng.normal(scale=0.3, size=7))


def test_the_orbit_found_numerically_is_periodic():
    c = C
    w0, dw0, period, residual = docs_orbit()
    assert residual < 1e-12 and period >= 1.0
    later = integrate_reduced(w0, dw0, c, period * np.arange(1, 6))
    assert np.abs(later.w - w0).max() < 1e-10 and np.abs(later.dw - dw0).max() < 1e-10
    halfway = integrate_reduced(w0, dw0, c, [period / 2])
    assert np.linalg.norm(halfway.w[0] - w0) + np.linalg.norm(halfway.dw[0] - dw0) > 1e-3
    along_c = integrate_reduced(w0, dw0, c, np.linspace(0, period, 200)).w[:, 2]
    assert np.ptp(along_c) > 0.1  # not one of the circles about c


def test_over_a_period_the_body_turns_about_the_constant_spatial_vector():
    """For a periodic w, x(T) turns about x w'' (constant in space), and x(kT) = x(T)^k."""
    w0, dw0, period, _ = docs_orbit()
    x = integrate_reduced(w0, dw0, C, [period, 2 * period]).rotations
    axis = x[0].as_rotvec()
    spatial = np.cross(dw0, w0) + C  # x(0) w''(0) with x(0) = I
    assert np.allclose(axis / np.linalg.norm(axis), spatial / np.linalg.norm(spatial), atol=1e-10)
    assert ((x[0] * x[0]).inv() * x[1]).magnitude() < 1e-12
