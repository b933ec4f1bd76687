"""Time riemcubic against scipy's RotationSpline and Slerp in one process, on one thread.

For each size N: N smooth keyframes (non-uniform steps of 0.5 to 1.5 s, body-frame increments
of at most 30 degrees about a slowly drifting axis, fixed seed; the same recipe and generator
as crates/riemcubic/benches/core.rs) and 10 N sorted query times. Each measurement is a group of
contestants timed round-robin (alternating, the order reversed every other round) after a
warm-up; a contestant's time is the median over the rounds of the mean time of one call. Ratios
are riemcubic time / peer time: lower is better, below 1 riemcubic is faster.

Peak memory of each construction is measured in a fresh subprocess per size and contestant, as
the rise of VmHWM (peak resident set, /proc/self/status) over the resident set just before the
construction, with the high-water mark reset there through /proc/self/clear_refs. Unlike
tracemalloc it sees the Rust core's allocations.

Run ``python benchmarks/compare_scipy.py --help`` for the options; benchmarks/README.md says
what each number means.
"""

from __future__ import annotations

import os

# One thread for the whole run, set before numpy loads its BLAS. OPENBLAS_CORETYPE is left as
# the machine has it and only recorded.
THREAD_VARIABLES = ("RAYON_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
for _name in THREAD_VARIABLES:
    os.environ[_name] = "1"

import argparse  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from importlib import metadata  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Callable  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.spatial.transform import Rotation, Slerp  # noqa: E402
from scipy.spatial.transform import RotationSpline as ScipyRotationSpline  # noqa: E402

import riemcubic  # noqa: E402

HERE = Path(__file__).resolve().parent
SEED = 20260601
QUERIES_PER_KEYFRAME = 10
MAX_SPEED = math.radians(20.0)  # rad/s; with steps below 1.5 s, increments stay below 30 degrees
# A timed round of a fast call repeats it until it lasts this long (s).
MIN_ROUND_SECONDS = 0.02
# Calls slower than this (s) are reported on stderr as they finish.
PROGRESS_SECONDS = 1.0

# The targets for riemcubic time / peer time, and the size they apply at (None: all).
TARGETS = {
    "construct natural": (1.0, 10_000),
    "construct hermite": (0.5, 10_000),
    "rotations": (0.2, None),
    "rotations vs slerp": (0.2, None),
    "angular velocities": (0.2, None),
    "angular accelerations": (0.2, None),
}
SCALING_TARGET = 11.0  # construction time at 10 N over that at N


class Uniform:
    """Uniform numbers in [0, 1) from the 64-bit LCG that the criterion benchmarks use."""

    def __init__(self, seed: int):
        self.state = seed

    def next(self) -> float:
        self.state = (self.state * 6364136223846793005 + 1442695040888963407) % 2**64
        return (self.state >> 11) / 2.0**53

    def in_cube(self) -> np.ndarray:
        return np.array([2.0 * self.next() - 1.0 for _ in range(3)])


def keyframes(n: int, seed: int) -> tuple[np.ndarray, Rotation]:
    """``n`` smooth keyframes: times and rotations (the recipe of benches/core.rs)."""
    rng = Uniform(seed)
    axis = rng.in_cube()
    axis /= np.linalg.norm(axis)
    steps = np.empty(n - 1)
    increments = np.empty((n - 1, 3))
    for k in range(n - 1):
        steps[k] = 0.5 + rng.next()
        increments[k] = axis * (MAX_SPEED * (0.5 + 0.5 * rng.next()) * steps[k])
        axis = axis + 0.3 * rng.in_cube()
        axis /= np.linalg.norm(axis)
    times = np.concatenate([[0.0], np.cumsum(steps)])
    quats = np.empty((n, 4))
    quats[0] = (0.0, 0.0, 0.0, 1.0)
    for k, dq in enumerate(Rotation.from_rotvec(increments).as_quat()):
        quats[k + 1] = _multiply(quats[k], dq)
    return times, Rotation.from_quat(quats)


def _multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product of scalar-last quaternions."""
    pv, pw, qv, qw = p[:3], p[3], q[:3], q[3]
    return np.concatenate([pw * qv + qw * pv + np.cross(pv, qv), [pw * qw - pv @ qv]])


def query_times(times: np.ndarray, m: int, seed: int) -> np.ndarray:
    """``m`` sorted times spread uniformly over the knot range."""
    rng = Uniform(seed)
    u = np.array([rng.next() for _ in range(m)])
    return np.sort(times[0] + (times[-1] - times[0]) * u)


@dataclass
class Problem:
    """One size's keyframes, Hermite data and query times."""

    n: int
    times: np.ndarray
    rotations: Rotation
    rates: np.ndarray  # scipy RotationSpline's angular rates at the knots: the Hermite data
    queries: np.ndarray

    @classmethod
    def make(cls, n: int, seed: int) -> Problem:
        times, rotations = keyframes(n, seed)
        rates = ScipyRotationSpline(times, rotations)(times, 1)
        return cls(n, times, rotations, rates, query_times(times, QUERIES_PER_KEYFRAME * n, seed + 1))


CONSTRUCTIONS: dict[str, Callable[[Problem], object]] = {
    "riemcubic natural": lambda p: riemcubic.RotationSpline(p.times, p.rotations),
    "riemcubic hermite": lambda p: riemcubic.RotationSpline(p.times, p.rotations, p.rates),
    "scipy RotationSpline": lambda p: ScipyRotationSpline(p.times, p.rotations),
}


@dataclass
class Timing:
    """How calls are timed: rounds, warm-up calls, and the clock ("wall" or "cpu": process time,
    which leaves out the time other processes on a shared machine hold the core)."""

    repeats: int
    warmup: int
    clock: str

    def round_robin(self, calls: dict[str, Callable[[], object]], label: str) -> dict:
        """Median time of one call of each contestant, timed alternately."""
        number = {}
        for name, call in calls.items():
            elapsed = min(_timed(call, 1)["wall"] for _ in range(max(self.warmup, 1)))
            number[name] = max(1, math.ceil(MIN_ROUND_SECONDS / max(elapsed, 1e-9)))
            _progress(f"{label}: {name} warm-up {elapsed:.3g} s", elapsed)
        rounds: dict[str, list[dict]] = {name: [] for name in calls}
        names = list(calls)
        for r in range(self.repeats):
            for name in names if r % 2 == 0 else reversed(names):
                seconds = _timed(calls[name], number[name])
                rounds[name].append(seconds)
                message = f"{label}: {name} round {r + 1}/{self.repeats} {seconds['wall']:.3g} s"
                _progress(message, seconds["wall"] * number[name])
        result = {}
        for name, times in rounds.items():
            wall, cpu = [t["wall"] for t in times], [t["cpu"] for t in times]
            chosen = wall if self.clock == "wall" else cpu
            result[name] = {
                "median_s": statistics.median(chosen),
                "rounds_s": chosen,
                "median_wall_s": statistics.median(wall),
                "median_cpu_s": statistics.median(cpu),
                "rounds_wall_s": wall,
                "rounds_cpu_s": cpu,
                "calls_per_round": number[name],
            }
        return result


def _timed(call: Callable[[], object], number: int) -> dict[str, float]:
    """Wall and process time of one call, averaged over `number` calls."""
    gc.collect()
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(number):
        call()
    return {"wall": (time.perf_counter() - wall) / number, "cpu": (time.process_time() - cpu) / number}


def _progress(message: str, seconds: float) -> None:
    if seconds >= PROGRESS_SECONDS:
        print(f"  {message}", file=sys.stderr, flush=True)


def max_knot_error(spline, p: Problem) -> float:
    """Largest angle (rad) between the spline at the knots and the keyframes."""
    return float(np.max((spline(p.times) * p.rotations.inv()).magnitude()))


def measure_size(p: Problem, timing: Timing, skip: set[str]) -> dict:
    """All timings at one size."""
    label = f"N={p.n}"
    constructions = {k: (lambda f=f: f(p)) for k, f in CONSTRUCTIONS.items() if k not in skip}
    print(f"{label}: construction ({', '.join(constructions)})", file=sys.stderr, flush=True)
    construction = timing.round_robin(constructions, label)

    natural = None if "riemcubic natural" in skip else CONSTRUCTIONS["riemcubic natural"](p)
    hermite = CONSTRUCTIONS["riemcubic hermite"](p)
    evaluated = "natural" if natural is not None else "hermite"
    spline = natural if natural is not None else hermite
    scipy_spline = ScipyRotationSpline(p.times, p.rotations)
    slerp = Slerp(p.times, p.rotations)
    t = p.queries
    print(f"{label}: evaluation of the {evaluated} spline at {t.size} times", file=sys.stderr, flush=True)
    evaluation = {
        order: timing.round_robin(
            {"riemcubic": lambda o=order: spline(t, o), "scipy RotationSpline": lambda o=order: scipy_spline(t, o)}
            | ({"scipy Slerp": lambda: slerp(t)} if order == 0 else {}),
            f"{label} order {order}",
        )
        for order in (0, 1, 2)
    }
    accuracy = {"hermite_knot_rotation_error_rad": max_knot_error(hermite, p)}
    if natural is not None:
        accuracy["natural_knot_rotation_error_rad"] = max_knot_error(natural, p)
    return {
        "n": p.n,
        "queries": int(t.size),
        "evaluated_spline": evaluated,
        "construction": construction,
        "evaluation": {f"order {o}": v for o, v in evaluation.items()},
        "accuracy": accuracy,
    }


def comparisons(size: dict) -> list[dict]:
    """The ratio rows of one size: riemcubic time / peer time for each measurement."""
    n, m = size["n"], size["queries"]
    c, e = size["construction"], size["evaluation"]
    rows = []

    def add(what, ours, peer_name, peer, units, unit):
        if ours is None or peer is None:
            return
        target, at = TARGETS[what]
        applies = at is None or at == n
        ratio = ours["median_s"] / peer["median_s"]
        rows.append(
            {
                "n": n,
                "measurement": what,
                "peer": peer_name,
                "riemcubic_s": ours["median_s"],
                "peer_s": peer["median_s"],
                "ratio": ratio,
                # Round by round (each pair timed back to back): how much the ratio moved.
                "round_ratios": [a / b for a, b in zip(ours["rounds_s"], peer["rounds_s"])],
                "riemcubic_rate": units / ours["median_s"],
                "peer_rate": units / peer["median_s"],
                "rate_unit": unit,
                "target": target if applies else None,
                "meets_target": (ratio <= target) if applies else None,
            }
        )

    scipy_c = c.get("scipy RotationSpline")
    add("construct natural", c.get("riemcubic natural"), "RotationSpline", scipy_c, n, "keyframes/s")
    add("construct hermite", c.get("riemcubic hermite"), "RotationSpline", scipy_c, n, "keyframes/s")
    for order, what in ((0, "rotations"), (1, "angular velocities"), (2, "angular accelerations")):
        ev = e[f"order {order}"]
        add(what, ev["riemcubic"], "RotationSpline", ev["scipy RotationSpline"], m, "queries/s")
    ev = e["order 0"]
    add("rotations vs slerp", ev["riemcubic"], "Slerp", ev["scipy Slerp"], m, "queries/s")
    return rows


def scaling(sizes: list[dict]) -> list[dict]:
    """Construction time at 10 N over that at N, for each contestant and pair of sizes."""
    by_n = {s["n"]: s["construction"] for s in sizes}
    rows = []
    for n in sorted(by_n):
        if 10 * n not in by_n:
            continue
        for name in CONSTRUCTIONS:
            small, large = by_n[n].get(name), by_n[10 * n].get(name)
            if small and large:
                ratio = large["median_s"] / small["median_s"]
                rows.append(
                    {
                        "contestant": name,
                        "from_n": n,
                        "to_n": 10 * n,
                        "time_ratio": ratio,
                        "target": SCALING_TARGET,
                        "meets_target": ratio <= SCALING_TARGET,
                    }
                )
    return rows


# --- peak memory, one fresh process per size and construction --------------------------------


def _status_kib(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"{field} not in /proc/self/status")


def memory_probe(name: str, n: int, seed: int) -> dict:
    """In this (fresh) process: the peak resident memory that one construction adds."""
    p = Problem.make(n, seed)
    gc.collect()
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # resets VmHWM to the current resident set
        reset = True
    except OSError:
        reset = False
    before = _status_kib("VmRSS")
    spline = CONSTRUCTIONS[name](p)
    peak, after = _status_kib("VmHWM"), _status_kib("VmRSS")
    del spline
    return {
        "contestant": name,
        "n": n,
        "rss_before_kib": before,
        "peak_kib": peak,
        "rss_with_spline_kib": after,
        "peak_rise_kib": peak - before,
        "retained_kib": after - before,
        "peak_rise_bytes_per_keyframe": (peak - before) * 1024 / n,
        "high_water_mark_reset": reset,
    }


def measure_memory(n: int, seed: int, skip: set[str]) -> list[dict]:
    """`memory_probe` of each construction at size `n`, each in a fresh interpreter."""
    results = []
    for name in CONSTRUCTIONS:
        if name in skip:
            continue
        print(f"N={n}: peak memory of {name} (subprocess)", file=sys.stderr, flush=True)
        out = subprocess.run(
            [sys.executable, __file__, "--memory-probe", name, "--sizes", str(n), "--seed", str(seed)],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        results.append(json.loads(out))
    return results


# --- context of the run --------------------------------------------------------------------


def environment() -> dict:
    """The machine, versions, thread and BLAS settings of this run."""
    cpuinfo = Path("/proc/cpuinfo").read_text().splitlines()
    cpu_model = next((line.split(":", 1)[1].strip() for line in cpuinfo if line.startswith("model name")), None)
    try:
        from threadpoolctl import threadpool_info

        pools = threadpool_info()
    except ImportError:
        pools = "threadpoolctl not installed"
    try:
        blas = np.show_config(mode="dicts").get("Build Dependencies", {}).get("blas")
    except TypeError:  # numpy < 1.25
        blas = None
    try:
        commit = subprocess.run(
            ["git", "-C", str(HERE), "describe", "--always", "--dirty"], capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    return {
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "git": commit,
        "cpu_model": cpu_model,
        "nproc": os.cpu_count(),
        "usable_cpus": len(os.sched_getaffinity(0)),
        "load_average": os.getloadavg(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "riemcubic": metadata.version("riemcubic"),
        "thread_variables": {k: os.environ.get(k) for k in THREAD_VARIABLES},
        "openblas_variables": {k: os.environ.get(k) for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")},
        "threadpools": pools,
        "numpy_blas": blas,
        "memory_method": "VmHWM - VmRSS from /proc/self/status in a fresh process per size and construction, "
        "VmHWM reset via /proc/self/clear_refs just before constructing",
    }


# --- output ----------------------------------------------------------------------------------


def _seconds(s: float) -> str:
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6)):
        if s >= scale:
            return f"{s / scale:.3g} {unit}"
    return f"{s * 1e9:.3g} ns"


def _markdown(header: list[str], rows: list[list], text_columns: int) -> list[str]:
    """A Markdown table (it pastes into benchmarks/README.md): the first `text_columns` columns
    left-aligned, the numbers after them right-aligned."""
    widths = [max(len(str(c)) for c in column) for column in zip(header, *rows)]

    def line(cells):
        return "| " + " | ".join(
            str(c).ljust(w) if i < text_columns else str(c).rjust(w) for i, (c, w) in enumerate(zip(cells, widths))
        ) + " |"

    rule = ["-" * (w + 1) + (" " if i < text_columns else ":") for i, w in enumerate(widths)]
    return [line(header), "|" + "|".join(rule) + "|"] + [line(r) for r in rows]


def _verdict(meets: bool | None, target: float | None) -> str:
    return "" if target is None else f"<= {target:g} " + ("ok" if meets else "NO")


def table(rows: list[dict], scale_rows: list[dict], memory: list[dict]) -> str:
    lines = _markdown(
        ["measurement", "peer", "N", "riemcubic", "peer time", "ratio", "riemcubic rate", "peer rate", "unit"]
        + ["target"],
        [
            [
                r["measurement"],
                r["peer"],
                r["n"],
                _seconds(r["riemcubic_s"]),
                _seconds(r["peer_s"]),
                f"{r['ratio']:.3g}",
                f"{r['riemcubic_rate']:.3g}",
                f"{r['peer_rate']:.3g}",
                r["rate_unit"],
                _verdict(r["meets_target"], r["target"]),
            ]
            for r in rows
        ],
        text_columns=2,
    )
    if scale_rows:
        lines += ["", "Construction time at 10 N over that at N:", ""]
        lines += _markdown(
            ["contestant", "N", "10 N", "time ratio", "target"],
            [
                [s["contestant"], s["from_n"], s["to_n"], f"{s['time_ratio']:.3g}"]
                + [_verdict(s["meets_target"], s["target"])]
                for s in scale_rows
            ],
            text_columns=1,
        )
    if memory:
        lines += ["", "Peak memory of one construction (rise of VmHWM over VmRSS just before; fresh process):", ""]
        lines += _markdown(
            ["contestant", "N", "peak rise (MiB)", "kept (MiB)", "peak bytes/keyframe"],
            [
                [
                    m["contestant"],
                    m["n"],
                    f"{m['peak_rise_kib'] / 1024:.2f}",
                    f"{m['retained_kib'] / 1024:.2f}",
                    f"{m['peak_rise_bytes_per_keyframe']:.0f}",
                ]
                for m in memory
            ],
            text_columns=1,
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="100,1000,10000,100000", help="comma-separated keyframe counts N")
    parser.add_argument("--repeats", type=int, default=5, help="timed rounds per measurement (median; >= 5)")
    parser.add_argument("--warmup", type=int, default=1, help="untimed calls per contestant first")
    parser.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="clock of the table: wall time, or process CPU time (steadier on a busy machine); JSON has both",
    )
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument(
        "--skip",
        action="append",
        default=[],
        metavar="NAME@N",
        help="skip a construction at one size, e.g. 'natural@100000' (natural, hermite, scipy); repeatable",
    )
    parser.add_argument("--no-memory", action="store_true", help="skip the peak-memory subprocesses")
    parser.add_argument("--json", type=Path, default=HERE / "results.json", help="where to write the results")
    parser.add_argument("--memory-probe", choices=list(CONSTRUCTIONS), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    sizes = [int(float(s)) for s in args.sizes.split(",") if s.strip()]

    if args.memory_probe:
        print(json.dumps(memory_probe(args.memory_probe, sizes[0], args.seed)))
        return 0
    if args.repeats < 5:
        print("note: fewer than 5 repeats; the issue asks for a median of at least 5", file=sys.stderr)
    short = {"natural": "riemcubic natural", "hermite": "riemcubic hermite", "scipy": "scipy RotationSpline"}
    skip: dict[int, set[str]] = {n: set() for n in sizes}
    for item in args.skip:
        name, _, n = item.partition("@")
        if name not in short or not n:
            parser.error(f"--skip {item!r}: expected NAME@N with NAME in {sorted(short)}")
        skip.setdefault(int(float(n)), set()).add(short[name])

    timing = Timing(args.repeats, args.warmup, args.clock)
    env = environment()
    results = {"environment": env, "settings": vars(args) | {"json": str(args.json), "sizes": sizes}, "sizes": []}
    results["settings"]["queries_per_keyframe"] = QUERIES_PER_KEYFRAME
    memory = []
    for n in sizes:
        started = time.perf_counter()
        problem = Problem.make(n, args.seed)
        results["sizes"].append(measure_size(problem, timing, skip[n]))
        if not args.no_memory:
            memory += measure_memory(n, args.seed, skip[n])
        print(f"N={n}: done in {time.perf_counter() - started:.1f} s", file=sys.stderr, flush=True)
    rows = [row for size in results["sizes"] for row in comparisons(size)]
    results["ratios"] = rows
    results["scaling"] = scaling(results["sizes"])
    results["memory"] = memory
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=1) + "\n")
    print(
        f"riemcubic {env['riemcubic']} ({env['git']}), numpy {env['numpy']}, scipy {env['scipy']}, "
        f"{env['cpu_model']}, one thread; {args.clock} times, medians of {args.repeats} rounds"
    )
    print(table(rows, results["scaling"], memory))
    print(f"\nwritten to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
