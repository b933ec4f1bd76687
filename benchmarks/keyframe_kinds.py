"""Construction time against scipy's RotationSpline on several kinds of keyframes, in one run.

Kinds (fixed seeds): smooth turning at 10-20 and at 40-80 deg/s about a drifting axis (steps of
0.5 to 1.5 s); random walks, each step about a new random axis, of up to 0.2, 0.5 and 1 rad
(steps of 1 s); 100 Hz motion capture of a smooth motion with 1e-3 rad of noise on every
sample; and large steps of 120 to 179 degrees (steps of 1 s). For each kind and size N the
natural and Hermite riemcubic splines (the Hermite one through scipy's knot rates) and scipy's
RotationSpline are built round-robin on one thread, timed by process time as in
``compare_scipy.py`` (median over the rounds). Ratios are riemcubic / scipy: below 1 riemcubic
is faster. A construction that raises is reported as such.

    python benchmarks/keyframe_kinds.py --sizes 1000 10000 --repeats 5
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import compare_scipy  # sets one thread for the whole run before numpy loads  # noqa: I001
import numpy as np
from scipy.spatial.transform import Rotation
from scipy.spatial.transform import RotationSpline as ScipyRotationSpline

import riemcubic

HERE = Path(__file__).resolve().parent


def turning(n: int, rng: np.random.Generator, speed_deg: tuple[float, float]):
    """Smooth turning about a slowly drifting axis at speeds in ``speed_deg`` (deg/s)."""
    steps = rng.uniform(0.5, 1.5, n - 1)
    axis = rng.normal(size=3)
    increments = np.empty((n - 1, 3))
    for k in range(n - 1):
        axis = axis / np.linalg.norm(axis)
        increments[k] = axis * math.radians(rng.uniform(*speed_deg)) * steps[k]
        axis = axis + 0.3 * rng.normal(size=3)
    return np.concatenate([[0.0], np.cumsum(steps)]), _walk(increments)


def random_walk(n: int, rng: np.random.Generator, largest: float, smallest: float = 0.0):
    """Steps of 1 s, each about a new random axis, by angles uniform in [smallest, largest] (rad)."""
    axes = rng.normal(size=(n - 1, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(smallest, largest, (n - 1, 1))
    return np.arange(n, dtype=float), _walk(axes * angles)


def motion_capture(n: int, rng: np.random.Generator):
    """100 Hz samples of a smooth motion (two slow sinusoids per axis) with 1e-3 rad of noise."""
    t = np.arange(n) / 100.0
    phases = rng.uniform(0, 2 * np.pi, (2, 3))
    rotvec = 0.8 * np.sin(0.3 * t[:, None] + phases[0]) + 0.4 * np.sin(1.1 * t[:, None] + phases[1])
    noise = Rotation.from_rotvec(rng.normal(scale=1e-3, size=(n, 3)))
    return t, Rotation.from_rotvec(rotvec) * noise


def _walk(increments: np.ndarray) -> Rotation:
    """The rotations reached by applying ``increments`` (body-frame rotation vectors) in turn."""
    steps = Rotation.from_rotvec(increments)
    quats = np.empty((len(increments) + 1, 4))
    quats[0] = (0.0, 0.0, 0.0, 1.0)
    current = Rotation.identity()
    for k, step in enumerate(steps):
        current = current * step
        quats[k + 1] = current.as_quat()
    return Rotation.from_quat(quats)


KINDS = {
    "turning 10-20 deg/s": lambda n, rng: turning(n, rng, (10.0, 20.0)),
    "turning 40-80 deg/s": lambda n, rng: turning(n, rng, (40.0, 80.0)),
    "random walk <= 0.2 rad": lambda n, rng: random_walk(n, rng, 0.2),
    "random walk <= 0.5 rad": lambda n, rng: random_walk(n, rng, 0.5),
    "random walk <= 1 rad": lambda n, rng: random_walk(n, rng, 1.0),
    "motion capture 100 Hz, 1e-3 rad noise": motion_capture,
    "large steps 120-179 deg": lambda n, rng: random_walk(n, rng, math.radians(179), math.radians(120)),
}


def raises(build) -> str | None:
    """The error a construction raises, or None."""
    try:
        build()
    except (riemcubic.SolverError, ValueError) as error:
        return f"{type(error).__name__}: {error}"
    return None


def measure(kind: str, n: int, timing: compare_scipy.Timing, seed: int) -> dict:
    times, rotations = KINDS[kind](n, np.random.default_rng(seed))
    rates = ScipyRotationSpline(times, rotations)(times, 1)
    calls = {
        "natural": lambda: riemcubic.RotationSpline(times, rotations),
        "hermite": lambda: riemcubic.RotationSpline(times, rotations, rates),
        "scipy": lambda: ScipyRotationSpline(times, rotations),
    }
    errors = {name: raises(call) for name, call in calls.items()}
    timed = timing.round_robin({name: call for name, call in calls.items() if errors[name] is None}, f"{kind}, N = {n}")
    row = {"kind": kind, "n": n, "errors": {k: v for k, v in errors.items() if v}}
    for name in calls:
        row[f"{name}_s"] = timed[name]["median_s"] if name in timed else None
    for name in ("natural", "hermite"):
        ours, peer = row[f"{name}_s"], row["scipy_s"]
        row[f"{name}_ratio"] = ours / peer if ours is not None and peer else None
    return row


def table(rows: list[dict]) -> str:
    lines = [
        "| keyframes | N | scipy (s) | natural (s) | natural / scipy | Hermite (s) | Hermite / scipy |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:

        def cell(name):
            seconds, ratio = r[f"{name}_s"], r.get(f"{name}_ratio")
            if seconds is None:
                return "raises", "-"
            return f"{seconds:.3g}", f"{ratio:.2f}"

        natural, hermite = cell("natural"), cell("hermite")
        lines.append(f"| {r['kind']} | {r['n']} | {r['scipy_s']:.3g} | {natural[0]} | {natural[1]} | {hermite[0]} | {hermite[1]} |")
    return "\n".join(lines)


def run(argv: list[str] | None, measure, table, description: str, sizes: list[int], json_path: Path) -> int:
    """The command line shared by the benchmarks over these kinds: ``measure(kind, n, timing,
    seed)`` for every kind and size, the ``table`` of the rows printed, errors to stderr and
    everything to JSON."""
    parser = argparse.ArgumentParser(description=description.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=sizes)
    parser.add_argument("--kinds", nargs="+", choices=list(KINDS), default=list(KINDS))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--clock", choices=("cpu", "wall"), default="cpu")
    parser.add_argument("--seed", type=int, default=20261225)
    parser.add_argument("--json", type=Path, default=json_path, help="where to write the results")
    args = parser.parse_args(argv)
    timing = compare_scipy.Timing(repeats=args.repeats, warmup=1, clock=args.clock)
    rows = [measure(kind, n, timing, args.seed) for kind in args.kinds for n in args.sizes]
    print(table(rows))
    for r in rows:
        for name, error in r["errors"].items():
            print(f"{r['kind']}, N = {r['n']}: {name} raises {error}", file=sys.stderr)
    args.json.write_text(json.dumps({"environment": compare_scipy.environment(), "rows": rows}, indent=1))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(argv, measure, table, __doc__, [1000, 10000], HERE / "keyframe_kinds.json")

if __name__ == "__main__":
    sys.exit(main())
