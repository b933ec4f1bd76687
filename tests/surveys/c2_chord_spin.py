"""Survey: how natural C2 splines of hard generated keyframes fare, by how fast their first guess
spins.

Each case draws 2 to 12 keyframes with consecutive rotations up to ``pi - 1e-6`` apart (the
property tests' angle mix: repeats, uniform, the limit, just below it) and knot spacings by one of
three recipes, computes the chord spline (the Euclidean natural cubic spline of the accumulated
chords ``log(x_k^-1 x_(k+1))``, the Lie-algebra guess) and its largest ``|w| h`` over the
intervals, then builds the riemcubic natural spline. A returned spline is checked against every
condition of ``spline_conditions.check_spline``. Prints one JSON line per case and a table by
``|w| h`` at the end. Not part of the test run (it takes minutes); docs/reliability.md quotes it.

    python tests/surveys/c2_chord_spin.py --spacing uniform --cases 400 --seed 13
    python tests/surveys/c2_chord_spin.py --spacing walk --cases 100 --seed 11
    python tests/surveys/c2_chord_spin.py --spacing jumps --cases 200 --seed 7

Spacings: ``uniform``: every interval 0.5 to 1.5 times one scale drawn from 1e-6 to 1e6 s;
``walk``: log10 of the spacing a random walk with steps up to 1, within [-6, 6]; ``jumps``: each
spacing 1e-6 s or 1e6 s (a third of them) or log-uniform between, as the slow property profile.
"""

import argparse
import collections
import json
import pathlib
import sys
import time

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from spline_conditions import check_spline  # noqa: E402

import riemcubic  # noqa: E402

NEAR_PI = np.pi - 1e-6
BINS = [(0, np.pi), (np.pi, 0.999 * 2 * np.pi), (0.999 * 2 * np.pi, 4 * np.pi), (4 * np.pi, 1e3), (1e3, np.inf)]


def spacings(rng, mode, n):
    if mode == "uniform":
        return 10.0 ** rng.uniform(-6, 6) * rng.uniform(0.5, 1.5, n - 1)
    if mode == "walk":
        return 10.0 ** np.clip(rng.uniform(-6, 6) + np.cumsum(rng.uniform(-1, 1, n - 1)), -6, 6)
    ends = rng.choice([-6.0, 6.0], n - 1)
    return 10.0 ** np.where(rng.random(n - 1) < 1 / 3, ends, rng.uniform(-6, 6, n - 1))


def step_angle(rng):
    return [0.0, rng.uniform(0, NEAR_PI), NEAR_PI, rng.uniform(NEAR_PI - 1e-3, NEAR_PI)][rng.integers(4)]


def unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def chord_spin(times, rotations):
    """The largest ``|w| h`` of the chord spline over the intervals."""
    chords = (rotations[:-1].inv() * rotations[1:]).as_rotvec()
    h = np.diff(times)
    if h.size == 1:
        w = np.vstack([chords / h, chords / h])
    else:
        w = CubicSpline(times, np.vstack([np.zeros(3), np.cumsum(chords, axis=0)]), bc_type="natural")(times, 1)
    speed = np.maximum(np.linalg.norm(w[:-1], axis=1), np.linalg.norm(w[1:], axis=1))
    return float((speed * h).max())


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--spacing", choices=["uniform", "walk", "jumps"], default="uniform")
    parser.add_argument("--cases", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--failures", help="append the keyframes of every case that raised to this JSON-lines file")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    rows = []
    for _ in range(args.cases):
        n = int(rng.integers(2, 13))
        times = rng.choice([0.0, -1e3, 1e5]) + np.r_[0.0, np.cumsum(spacings(rng, args.spacing, n))]
        if np.any(np.diff(times) <= 0):  # a spacing lost to rounding at a large start time
            continue
        rotations = [Rotation.random(random_state=rng)]
        for _ in range(n - 1):
            rotations.append(rotations[-1] * Rotation.from_rotvec(step_angle(rng) * unit(rng)))
        rotations = Rotation.concatenate(rotations)
        start = time.perf_counter()
        try:
            spline = riemcubic.RotationSpline(times, rotations)
            outcome = "solved"
            try:
                check_spline(spline, times, rotations)
            except AssertionError as error:
                outcome = f"WRONG: {error}"
        except riemcubic.SolverError as error:
            outcome = "SolverError"
            if args.failures:
                with open(args.failures, "a") as file:
                    case = dict(times=times.tolist(), quats_xyzw=rotations.as_quat().tolist(), error=str(error))
                    file.write(json.dumps(case) + "\n")
        rows.append(dict(n=n, spin=chord_spin(times, rotations), outcome=outcome, seconds=time.perf_counter() - start))
        print(json.dumps(rows[-1]), flush=True)
    print(f"{len(rows)} cases ({args.spacing} spacing, seed {args.seed}); chord spline's largest |w| h:")
    for low, high in BINS:
        inside = [r for r in rows if low < r["spin"] <= high]
        counts = collections.Counter(r["outcome"].split(":")[0] for r in inside)
        slowest = max((r["seconds"] for r in inside), default=0.0)
        print(f"  ({low:.4g}, {high:.4g}]: {len(inside)} cases, {dict(counts)}, slowest {slowest:.2f} s")


if __name__ == "__main__":
    main()
