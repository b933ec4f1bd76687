"""Checks of user input that name the offending argument and index."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

FRAMES = ("body", "spatial")


def first_bad(mask: np.ndarray) -> int:
    """Index of the first row where ``mask`` (1-D or 2-D) is true."""
    rows = mask if mask.ndim == 1 else mask.any(axis=1)
    return int(np.flatnonzero(rows)[0])


def knot_times(times) -> np.ndarray:
    """Strictly increasing finite times, at least two."""
    t = np.asarray(times, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"`times` must be one-dimensional, got shape {t.shape}")
    if t.size < 2:
        raise ValueError(f"need at least 2 keyframes, got {t.size}")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"`times[{first_bad(~np.isfinite(t))}]` is not finite")
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = first_bad(steps <= 0) + 1
        raise ValueError(
            f"`times` must be strictly increasing: times[{i}] = {float(t[i])!r} <= times[{i - 1}] = {float(t[i - 1])!r}"
        )
    return t


def rotations(rotations, n: int) -> Rotation:
    """A scipy ``Rotation`` holding ``n`` rotations."""
    if not isinstance(rotations, Rotation):
        raise ValueError(f"`rotations` must be a scipy.spatial.transform.Rotation, got {type(rotations).__name__}")
    shape = np.shape(rotations.as_quat())[:-1]
    if len(shape) > 1:
        raise ValueError(f"`rotations` must be a one-dimensional stack of rotations, got shape {shape}")
    if rotations.single or len(rotations) != n:
        got = 1 if rotations.single else len(rotations)
        raise ValueError(f"`rotations` must hold {n} rotations (one per time), got {got}")
    return rotations


def vectors(values, n: int, name: str) -> np.ndarray:
    """An (n, 3) array of finite vectors."""
    v = np.asarray(values, dtype=float)
    if v.shape != (n, 3):
        raise ValueError(f"`{name}` must have shape ({n}, 3), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"`{name}[{first_bad(~np.isfinite(v))}]` is not finite")
    return v


def workers(value) -> int:
    """A thread count: a positive integer or -1 (one per CPU)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not (value >= 1 or value == -1):
        raise ValueError(f"`workers` must be a positive integer or -1, got {value!r}")
    return int(value)


def tolerance(value) -> float | None:
    """A spline's ``tol``: None (the default accuracy) or a real number, whose range the core checks."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"`tol` must be None or a number in [1e-9, 1e-2], got {value!r}")
    return float(value)


def frame(value: str) -> str:
    if value not in FRAMES:
        raise ValueError(f"`frame` must be 'body' or 'spatial', got {value!r}")
    return value


def query_times(t) -> tuple[np.ndarray, bool]:
    """Finite query times as a 1-D array, and whether ``t`` was a scalar."""
    arr = np.asarray(t, dtype=float)
    scalar = arr.ndim == 0
    arr = np.atleast_1d(arr)
    if arr.ndim != 1:
        raise ValueError(f"`t` must be a scalar or one-dimensional, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"`t[{first_bad(~np.isfinite(arr))}]` is not finite")
    return np.ascontiguousarray(arr), scalar


#: ``extrapolate`` as users give it, and what the compiled core calls it.
_EXTRAPOLATION = {True: "continue", False: "nan", "periodic": "periodic", "raise": "refuse"}


def extrapolation(value, bc: str | None) -> str:
    """The core's name for ``extrapolate``; None is "periodic" for periodic splines, else True."""
    if value is None:
        value = "periodic" if bc == "periodic" else True
    if isinstance(value, np.bool_):
        value = bool(value)
    if not isinstance(value, (bool, str)) or value not in _EXTRAPOLATION:
        raise ValueError(f"`extrapolate` must be True, False, 'periodic' or 'raise', got {value!r}")
    return _EXTRAPOLATION[value]


def extrapolation_as_given(core_name: str):
    """``extrapolate`` as users give it, from the core's name."""
    return next(value for value, name in _EXTRAPOLATION.items() if name == core_name)


def smoothing(value, weights, **others) -> float | str | None:
    """The smoothing parameter: None (interpolate), ``"gcv"`` or a positive finite number;
    ``weights`` only with it, and none of ``others`` (the interpolation-only arguments given, by
    name) with it."""
    if value is None:
        if weights is not None:
            raise ValueError("`weights` apply only with `smoothing`")
        return None
    for name, given in others.items():
        if given:
            raise ValueError(f"`{name}` does not apply with `smoothing` (a smoothing spline has natural ends)")
    if isinstance(value, str) and value == "gcv":
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"`smoothing` must be None, 'gcv' or a positive number, got {value!r}")
    lam = float(value)
    if not (np.isfinite(lam) and lam > 0):
        raise ValueError(f"`smoothing` must be positive and finite, got {value!r}")
    return lam


def weights(values, n: int) -> list | None:
    """Weights for a smoothing spline, shape (n,), as a list (the core checks their values)."""
    if values is None:
        return None
    w = np.asarray(values, dtype=float)
    if w.shape != (n,):
        raise ValueError(f"`weights` must have shape ({n},), got {w.shape}")
    return [float(x) for x in w]
