"""Peer interpolants that riemcubic is compared with: SQUAD (here) and, from scipy, SLERP and RotationSpline.

These are approximations in common use, not Riemannian cubics; they exist to be compared with.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.spatial.transform import RotationSpline as ScipyRotationSpline
from scipy.spatial.transform import Slerp

from riemcubic import _validation as check


def _multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion products ``a b``, (w, x, y, z) in the last axis."""
    aw, av, bw, bv = a[..., :1], a[..., 1:], b[..., :1], b[..., 1:]
    return np.concatenate([aw * bw - np.sum(av * bv, -1, keepdims=True), aw * bv + bw * av + np.cross(av, bv)], -1)


def _conjugate(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _log(q: np.ndarray) -> np.ndarray:
    """Logarithm of unit quaternions: a pure quaternion's vector part, of norm in [0, pi]."""
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = np.arctan2(s, q[..., :1])
    return v * np.where(s > 0, angle / np.where(s > 0, s, 1.0), 1.0)


def _exp(v: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.concatenate([np.cos(angle), v * np.sinc(angle / np.pi)], -1)


def _slerp(a: np.ndarray, b: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The great arc of unit quaternions from ``a`` (u = 0) to ``b`` (u = 1), signs as given."""
    return _multiply(a, _exp(u[:, None] * _log(_multiply(_conjugate(a), b))))


class Squad:
    """Shoemake's SQUAD (spherical quadrangle) interpolation of keyframe rotations.

    On the interval ``[t_i, t_{i+1}]``, with ``u = (t - t_i) / (t_{i+1} - t_i)``::

        squad(u) = slerp(slerp(q_i, q_{i+1}, u), slerp(s_i, s_{i+1}, u), 2 u (1 - u))
        s_i = q_i exp(-(log(q_i^-1 q_{i+1}) + log(q_i^-1 q_{i-1})) / 4),   s_0 = q_0, s_N = q_N

    in unit quaternions, after flipping the keyframes' signs so that consecutive ones are less
    than 90 degrees apart in R^4 (the shortest arc between keyframe rotations); the slerps then
    follow the quaternions as they are, so the curve is smooth inside every interval. The
    derivative in ``u`` is continuous at the knots, so the angular velocity is continuous only
    where neighbouring intervals are equally long; elsewhere it jumps in the ratio of their lengths.

    Parameters
    ----------
    times : array_like, shape (N,)
        Strictly increasing knot times, N >= 2.
    rotations : scipy.spatial.transform.Rotation, length N
    """

    def __init__(self, times, rotations: Rotation):
        self.times = check.knot_times(times)
        q = check.rotations(rotations, self.times.size).as_quat()[:, [3, 0, 1, 2]]
        steps = np.einsum("ij,ij->i", q[1:], q[:-1])
        q[1:] *= np.cumprod(np.where(steps < 0, -1.0, 1.0))[:, None]
        self.quaternions = q
        inverse = _conjugate(q[1:-1])
        tangent = _log(_multiply(inverse, q[2:])) + _log(_multiply(inverse, q[:-2]))
        self.controls = np.vstack([q[:1], _multiply(q[1:-1], _exp(-tangent / 4)), q[-1:]]) if len(q) > 2 else q

    def __call__(self, t) -> Rotation:
        """Rotations at times ``t`` in ``[times[0], times[-1]]`` (a single one for scalar ``t``)."""
        arr, scalar = check.query_times(t)
        i = np.clip(np.searchsorted(self.times, arr, side="right") - 1, 0, self.times.size - 2)
        u = (arr - self.times[i]) / (self.times[i + 1] - self.times[i])
        q, s = self.quaternions, self.controls
        result = _slerp(_slerp(q[i], q[i + 1], u), _slerp(s[i], s[i + 1], u), 2 * u * (1 - u))
        rotations = Rotation.from_quat(result[:, [1, 2, 3, 0]])
        return rotations[0] if scalar else rotations


def peer_curves(times, rotations: Rotation) -> dict:
    """The peers by name, each a callable from times to a ``Rotation``."""
    return {
        "scipy RotationSpline": ScipyRotationSpline(times, rotations),
        "SLERP (piecewise)": Slerp(times, rotations),
        "SQUAD": Squad(times, rotations),
    }
