"""Construction time at the default accuracy against ``tol=1e-6``, on the kinds of keyframes of
``keyframe_kinds.py``, in one run.

For each kind and size N the natural and the Hermite splines (the Hermite one through scipy's
knot rates) are built at the default tolerance and with ``tol=1e-6``, round-robin on one thread,
timed by process time as in ``compare_scipy.py`` (median over the rounds). The ratio is default /
tol=1e-6: above 1 the looser spline is faster. A construction that raises is reported as such.

    python benchmarks/tolerance.py --sizes 10000 --repeats 5
"""

from __future__ import annotations

import sys
from pathlib import Path

import compare_scipy  # sets one thread for the whole run before numpy loads  # noqa: I001
import numpy as np
from scipy.spatial.transform import RotationSpline as ScipyRotationSpline

import riemcubic
from keyframe_kinds import KINDS, raises, run

HERE = Path(__file__).resolve().parent
TOL = 1e-6


def measure(kind: str, n: int, timing: compare_scipy.Timing, seed: int) -> dict:
    times, rotations = KINDS[kind](n, np.random.default_rng(seed))
    rates = ScipyRotationSpline(times, rotations)(times, 1)
    calls = {}
    for name, extra in (("natural", ()), ("hermite", (rates,))):
        calls[f"{name} default"] = lambda extra=extra: riemcubic.RotationSpline(times, rotations, *extra)
        calls[f"{name} tol"] = lambda extra=extra: riemcubic.RotationSpline(times, rotations, *extra, tol=TOL)
    errors = {name: raises(call) for name, call in calls.items()}
    timed = timing.round_robin({name: call for name, call in calls.items() if errors[name] is None}, f"{kind}, N = {n}")
    row = {"kind": kind, "n": n, "tol": TOL, "errors": {k: v for k, v in errors.items() if v}}
    for name in calls:
        row[f"{name}_s"] = timed[name]["median_s"] if name in timed else None
    for name in ("natural", "hermite"):
        default, loose = row[f"{name} default_s"], row[f"{name} tol_s"]
        row[f"{name}_ratio"] = default / loose if default is not None and loose else None
    return row


def table(rows: list[dict]) -> str:
    lines = [
        "| keyframes | N | natural (s) | tol=1e-6 (s) | ratio | Hermite (s) | tol=1e-6 (s) | ratio |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:

        def cells(name):
            default, loose, ratio = r[f"{name} default_s"], r[f"{name} tol_s"], r[f"{name}_ratio"]
            show = lambda s: "raises" if s is None else f"{s:.3g}"  # noqa: E731
            return show(default), show(loose), "-" if ratio is None else f"{ratio:.2f}"

        lines.append(f"| {r['kind']} | {r['n']} | " + " | ".join(cells("natural") + cells("hermite")) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    return run(argv, measure, table, __doc__, [10000], HERE / "tolerance.json")

if __name__ == "__main__":
    sys.exit(main())
