"""Many files at once: `interpolate_files` on one process, on two threads and on two worker processes.

Writes ``--files`` keyframe files of ``--keyframes`` random-walk rotations each (0.3 to 1 s
apart, seeded), then times interpolating all of them at ``--rate`` Hz, wall clock, median over
``--repeats`` rounds with the contestants alternating: ``workers=1``; the same per-file work on a
thread pool of two (what ``workers=2`` would do with threads); and ``workers=2`` (spawned
processes, their start-up included). It also prints the share of one file's time spent writing
rows as text, the part that holds the GIL, and the CPU time of each contestant (the workers'
included). The load average is printed beside the results: on a machine busy with other work the
parallel figures mean little (where the kernel groups the processes started from one terminal
for scheduling, as Linux's autogroup does, more of them get no more CPU than one).

Run ``python benchmarks/batch_files.py --help`` for the options.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import os
import resource
import shutil
import statistics
import tempfile
import time

import numpy as np
from scipy.spatial.transform import Rotation

from riemcubic import interpolate_files
from riemcubic.batch_files import _checked_options, _planned, _run


def write_files(folder: str, files: int, keyframes: int, seed: int) -> list[str]:
    rng = np.random.default_rng(seed)
    paths = []
    for k in range(files):
        t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.3, 1.0, keyframes - 1))])
        q = Rotation.from_rotvec(np.cumsum(rng.normal(scale=0.4, size=(keyframes, 3)), axis=0)).as_quat().tolist()
        t = t.tolist()
        path = os.path.join(folder, f"clip{k}.csv")
        with open(path, "w") as f:
            f.write("t,qw,qx,qy,qz\n")
            f.writelines(f"{t[i]!r},{q[i][3]!r},{q[i][0]!r},{q[i][1]!r},{q[i][2]!r}\n" for i in range(keyframes))
        paths.append(path)
    return paths


def on_threads(paths: list[str], out: str, rate: float) -> None:
    jobs, _ = _planned(paths, out, None, _checked_options(rate, None, None, None, None, False, False, "body", False))
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        assert all(result.ok for result in pool.map(_run, jobs))


def writing_share(path: str, out: str, rate: float) -> float:
    """The fraction of one file's interpolation spent in TableWriter.write (formatting and writing rows)."""
    from riemcubic import output_files

    spent = [0.0]
    write = output_files.TableWriter.write

    def timed(self, block):
        start = time.perf_counter()
        write(self, block)
        spent[0] += time.perf_counter() - start

    output_files.TableWriter.write = timed
    try:
        start = time.perf_counter()
        (job,), _ = _planned([path], out, None, _checked_options(rate, None, None, None, None, False, False, "body", False))
        assert _run(job).ok
        return spent[0] / (time.perf_counter() - start)
    finally:
        output_files.TableWriter.write = write


def cpu_time() -> float:
    """CPU seconds of this process and of its finished children (the worker processes)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=8, help="keyframe files (default 8)")
    parser.add_argument("--keyframes", type=int, default=60, help="keyframes per file (default 60)")
    parser.add_argument("--rate", type=float, default=1000.0, help="sample rate, Hz (default 1000)")
    parser.add_argument("--repeats", type=int, default=3, help="timed rounds (default 3)")
    parser.add_argument("--seed", type=int, default=29)
    args = parser.parse_args(argv)
    folder = tempfile.mkdtemp(prefix="riemcubic-batch-")
    try:
        paths = write_files(folder, args.files, args.keyframes, args.seed)
        out = os.path.join(folder, "out")
        os.makedirs(out)
        interpolate_files(paths[:1], out, rate=args.rate)  # warm-up: imports, outside the timings
        contestants = {
            "workers=1": lambda: interpolate_files(paths, out, rate=args.rate),
            "2 threads": lambda: on_threads(paths, out, args.rate),
            "workers=2 (processes)": lambda: interpolate_files(paths, out, rate=args.rate, workers=2),
        }
        times: dict[str, list[float]] = {name: [] for name in contestants}
        cpu: dict[str, list[float]] = {name: [] for name in contestants}
        loads = []
        for _ in range(args.repeats):
            for name, run in contestants.items():
                start, used = time.perf_counter(), cpu_time()
                run()
                times[name].append(time.perf_counter() - start)
                cpu[name].append(cpu_time() - used)
                loads.append(os.getloadavg()[0])
        rows = sum(1 for _ in open(os.path.join(out, "clip0.csv"))) - 1
        share = writing_share(paths[0], out, args.rate)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    one = statistics.median(times["workers=1"])
    print(f"{args.files} files of {args.keyframes} keyframes, {rows} rows each; writing rows: {share:.0%} of a file's time")
    print(f"load average during the runs: {min(loads):.2f} to {max(loads):.2f} on {os.cpu_count()} CPUs\n")
    print("| contestant | median wall time (s) | speed-up | median CPU time (s) |")
    print("|---|--:|--:|--:|")
    for name, values in times.items():
        median = statistics.median(values)
        print(f"| {name} | {median:.3g} | {one / median:.2f} | {statistics.median(cpu[name]):.3g} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
