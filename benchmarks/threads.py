"""The speed-up of riemcubic's ``workers=2`` over ``workers=1``, in wall time, in one process.

The keyframes, query times and round-robin timing of compare_scipy.py (median over the rounds
after a warm-up, the contestants alternating), here with the wall clock: process time adds up
all threads. Measured: the natural and the Hermite spline's construction and the evaluation of
angular velocities at 10 N times. Speed-up = time on one thread / time on two. (Importing
compare_scipy sets RAYON_NUM_THREADS=1, as its environment record shows; riemcubic's pools are
sized by ``workers=`` regardless.)

Run ``python benchmarks/threads.py --help`` for the options.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from compare_scipy import SEED, Problem, Timing, environment

import riemcubic

THREADS = (1, 2)


def measure(p: Problem, timing: Timing) -> list[dict]:
    """One row per measurement: the median time on each thread count and the speed-up."""
    splines = {w: riemcubic.RotationSpline(p.times, p.rotations, workers=w) for w in THREADS}
    groups = {
        "construct natural": lambda w: lambda: riemcubic.RotationSpline(p.times, p.rotations, workers=w),
        "construct hermite": lambda w: lambda: riemcubic.RotationSpline(p.times, p.rotations, p.rates, workers=w),
        "angular velocities": lambda w: lambda: splines[w](p.queries, 1),
    }
    rows = []
    for what, call in groups.items():
        result = timing.round_robin({f"{w} threads": call(w) for w in THREADS}, f"N={p.n} {what}")
        one, two = (result[f"{w} threads"]["median_s"] for w in THREADS)
        rows.append({"n": p.n, "measurement": what, "one_thread_s": one, "two_threads_s": two, "speedup": one / two})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1e4,1e5", help="comma-separated N (default 1e4,1e5)")
    parser.add_argument("--repeats", type=int, default=7, help="timed rounds (default 7)")
    parser.add_argument("--warmup", type=int, default=1, help="untimed calls first (default 1)")
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--json", type=Path, help="also write the rows here")
    args = parser.parse_args(argv)
    if (os.cpu_count() or 1) < 2:
        print("threads.py: this machine has one CPU; two threads cannot be faster", file=sys.stderr)
        return 2
    timing = Timing(repeats=args.repeats, warmup=args.warmup, clock="wall")
    rows = []
    for n in (int(float(s)) for s in args.sizes.split(",")):
        rows += measure(Problem.make(n, args.seed), timing)
    print("| measurement | N | 1 thread | 2 threads | speed-up |")
    print("|---|--:|--:|--:|--:|")
    for r in rows:
        one, two = r["one_thread_s"] * 1e3, r["two_threads_s"] * 1e3
        print(f"| {r['measurement']} | {r['n']} | {one:.3g} ms | {two:.3g} ms | x{r['speedup']:.2f} |")
    if args.json:
        args.json.write_text(json.dumps({"environment": environment(), "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
