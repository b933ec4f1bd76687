"""The ``riemcubic`` command line: argument parsing and dispatch to the modules that do the work."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import signal
import sys
import threading
import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from riemcubic import SolverError, __version__

EXAMPLES = {
    "interpolate": """examples:
  riemcubic interpolate keys.csv -o motion.csv --rate 100
  riemcubic interpolate keys.json -o motion.json --samples 1000 --bc periodic
  riemcubic interpolate keys.csv -o motion.csv --at times.csv --euler ZYX --degrees
  riemcubic interpolate keys.csv -o - --rate 100 --format json      (to standard output)
  riemcubic interpolate clips/ more/*.csv -o motions/ --rate 100 --workers 4
  riemcubic interpolate noisy.csv -o motion.csv --rate 100 --smooth gcv --residuals residuals.csv

The keyframe file (CSV with a header line, or JSON) names its columns: t; the orientation as
qw,qx,qy,qz (any order), rx,ry,rz (rotation vector) or e1,e2,e3 (Euler angles, with --euler);
optionally wx,wy,wz (angular velocity: the Hermite spline through them) and px,py,pz (position:
a pose; with vx,vy,vz for the linear velocity). The output has the columns
t,qw,qx,qy,qz,wx,wy,wz,ax,ay,az (a = covariant angular acceleration) and, for poses,
px,py,pz,vx,vy,vz,dvx,dvy,dvz, every number to full double precision.

Several inputs (files, folders of .csv and .json files, glob patterns) need -o OUTDIR/: each is
written to OUTDIR/STEM.csv or .json. A file that fails does not stop the others; each failure is
one line on stderr, and the exit code is 2 if any failed.

--smooth LAM fits the smoothing spline instead, the minimiser of sum_i d_i^2 + LAM Phi, d_i the
residual at keyframe i: the angle (rad) from the curve at t_i to its orientation (for poses,
d_i^2 = |p(t_i) - p_i|^2 + angle^2, positions in the file's unit). LAM >= 0 is in s^3, as
scipy's lam; 0 is the natural interpolating spline; --smooth gcv chooses it by generalised
cross-validation. Every keyframe weighs the same. The smoothing spline has natural ends: it
takes no --bc clamped or periodic and no wx,wy,wz or vx,vy,vz columns. For each file a line on
stderr gives the lam used (in full: give it again as --smooth to get the same curve) and the
largest and RMS residuals; --residuals FILE (.csv or .json, one input) writes them per
keyframe: columns t,angle (rad) and, for poses, distance.""",
    "compare": """example:
  riemcubic compare keys.csv --plot compare.png
  riemcubic compare noisy.csv --smooth gcv

Compares riemcubic (natural, or Hermite when the file has wx,wy,wz) with scipy's
RotationSpline, piecewise SLERP and SQUAD on the same keyframes: Phi = integral |w'|^2 dt,
the peak |w'| and the largest jump of w at a knot, all measured the same way from each
curve's rotations alone. With --smooth LAM|gcv the riemcubic curve is the smoothing spline of
the orientations (see riemcubic interpolate --help; the peers still interpolate): a line gives
the lam used, and the table the largest and RMS angle (rad) from each curve to the keyframes.""",
    "plot": """examples:
  riemcubic plot keys.csv -o motion.png
  riemcubic plot keys.csv -o motion.html    (interactive; needs pip install 'riemcubic[html]')

Plots the angular velocity and acceleration of the spline through the keyframes against time
(keyframes marked) and the tips of the body axes on the unit sphere.""",
    "demo": """example:
  riemcubic demo

A free rigid body tumbling through the intermediate-axis flip; writes demo.png and demo.csv
(its keyframes) in the current folder and prints how well each method recovers the motion.""",
}


CORE_NUMBER = re.compile(r"(?<![\w./-])-?\d+(?:\.\d+)?e-?(?:0|[1-9]\d*)(?![\w.])")
"""A number as the compiled core writes it in messages, every digit of the double (``1.7579564172570166e0``).

Python's own exponents always have a sign and two digits (``1e-05``, ``1e+16``), so numbers the
package writes in full on purpose (times that must be told apart) do not match.
"""


def readable(message: str) -> str:
    """``message`` with the core's numbers to 4 significant digits, for people."""
    return CORE_NUMBER.sub(lambda number: f"{float(number[0]):.4g}", message)


class UsageError(Exception):
    """A bad command line."""


class Terminated(BaseException):
    """SIGTERM or SIGHUP, raised where the program is, so that it unwinds (and cleans up) as on Ctrl-C."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


TERMINATING = (signal.SIGTERM, signal.SIGHUP)


def _terminate(signum, frame):
    for other in TERMINATING:  # a second signal must not interrupt the clean-up
        signal.signal(other, signal.SIG_IGN)
    raise Terminated(signum)


@contextlib.contextmanager
def _terminating_signals_unwind():
    """SIGTERM and SIGHUP raise `Terminated` inside the block (signals reach only the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {number: signal.signal(number, _terminate) for number in TERMINATING}
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        command = self.prog.partition(" ")[2]
        raise UsageError(f"{command}: {message}" if command else message)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 2:
        raise argparse.ArgumentTypeError(f"need at least 2 samples, got {value}")
    from riemcubic.trajectory import check_sample_count

    try:
        check_sample_count(value, "--samples")
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return value


def _smoothing(text: str) -> float | str:
    from riemcubic.smoothing_report import GCV

    if text == GCV:
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is neither a number nor gcv") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be gcv or a number >= 0, got {text}")
    return value


def _smooth_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--smooth",
        metavar="LAM|gcv",
        type=_smoothing,
        help="the smoothing spline with parameter LAM >= 0 (s^3, scipy's lam; 0 interpolates), or with the lam generalised cross-validation chooses (gcv)",
    )


def _euler_sequence(text: str) -> str:
    try:
        Rotation.from_euler(text, [0.0] * len(text))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not an axis sequence: three of x, y, z (extrinsic) or X, Y, Z (intrinsic), like ZYX"
        ) from None
    if len(text) != 3:
        raise argparse.ArgumentTypeError(f"{text!r}: columns e1,e2,e3 need a sequence of three axes, like ZYX")
    return text


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1 and value != -1:
        raise argparse.ArgumentTypeError(f"must be a positive whole number or -1 (one per CPU), got {value}")
    return value


def _keyframe_options(parser: argparse.ArgumentParser, many: bool = False) -> None:
    """The options every command takes: the keyframes and how to read them, and the end conditions."""
    if many:
        parser.add_argument("keyframes", metavar="KEYFRAMES", nargs="+", help="keyframe files (.csv or .json), folders of them or glob patterns")
    else:
        parser.add_argument("keyframes", metavar="KEYFRAMES", help="keyframe file, .csv or .json")
    parser.add_argument("--euler", metavar="SEQ", type=_euler_sequence, help="columns e1,e2,e3 are Euler angles about SEQ (scipy's convention: ZYX intrinsic, xyz extrinsic)")
    units = parser.add_mutually_exclusive_group()
    units.add_argument("--degrees", action="store_true", help="Euler angles and rotation vectors are in degrees")
    units.add_argument("--radians", action="store_true", help="they are in radians even where an angle is above 2 pi (otherwise an error: degrees taken for radians)")
    parser.add_argument("--frame", choices=("body", "spatial"), default="body", help="frame of the angular velocity and acceleration columns, in and out (default: body)")
    parser.add_argument(
        "--bc",
        choices=("natural", "clamped", "periodic"),
        help="end conditions without angular velocities (default natural); clamped takes wx,wy,wz (and vx,vy,vz) of the first and last rows",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="riemcubic",
        description="Exact Riemannian cubic splines through rotation and pose keyframes: files in, files and pictures out.",
        epilog="examples:\n  riemcubic demo\n  riemcubic interpolate keys.csv -o motion.csv --rate 100\n  riemcubic COMMAND --help",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"riemcubic {__version__}")
    # Not required: with no command, main prints the help (argparse would print one error line).
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    def command(name: str, summary: str) -> argparse.ArgumentParser:
        return commands.add_parser(name, help=summary, description=summary, epilog=EXAMPLES[name], formatter_class=argparse.RawDescriptionHelpFormatter)

    interpolate = command("interpolate", "sample the spline through keyframes into a CSV or JSON file")
    _keyframe_options(interpolate, many=True)
    interpolate.add_argument(
        "-o", "--output", metavar="OUT", required=True, help="output file (.csv or .json), - for standard output, or a folder OUTDIR/ for one output per input"
    )
    interpolate.add_argument("--format", choices=("csv", "json"), help="output format: of standard output (default csv) or of each file in OUTDIR/ (default: the input's)")
    interpolate.add_argument("--workers", metavar="N", type=_workers, default=1, help="with several inputs, interpolate N files at a time in worker processes (-1: one per CPU; default 1)")
    interpolate.add_argument("--force", action="store_true", help="write the output even above 1e9 rows or beyond the free space of its file system")
    _smooth_option(interpolate)
    interpolate.add_argument("--residuals", metavar="FILE", help="with --smooth and one input: write the residual at each keyframe to FILE (.csv or .json)")
    when = interpolate.add_mutually_exclusive_group(required=True)
    when.add_argument("--rate", metavar="HZ", type=_positive_float, help="sample at t0 + k/HZ up to the last keyframe")
    when.add_argument("--samples", metavar="N", type=_count, help="N evenly spaced samples, both ends included")
    when.add_argument("--at", metavar="TIMES_FILE", help="sample at the times in the t column of a .csv or .json file (JSON: or a list of numbers)")
    interpolate.set_defaults(run=_interpolate)

    compare = command("compare", "compare riemcubic with scipy's RotationSpline, SLERP and SQUAD on keyframes")
    _keyframe_options(compare)
    _smooth_option(compare)
    compare.add_argument("--plot", metavar="FILE", help="also draw |w| and |w'| against time (.png, .svg or interactive .html)")
    compare.set_defaults(run=_compare)

    plot = command("plot", "draw the motion through keyframes: .png, .svg or interactive .html")
    _keyframe_options(plot)
    plot.add_argument("-o", "--output", metavar="OUT", required=True, help="picture file: .png, .svg or .html")
    plot.set_defaults(run=_plot)

    demo = command("demo", "a tumbling rigid body, interpolated by riemcubic and its peers")
    demo.set_defaults(run=_demo)
    return parser


STDOUT = "-"
"""``-o -``: the table goes to standard output."""


def _read(args):
    from riemcubic.keyframe_files import read_keyframes

    return read_keyframes(args.keyframes, euler=args.euler, degrees=args.degrees, frame=args.frame, radians=args.radians)


def _not_an_input(output: str, inputs: dict[str, str | None], option: str = "-o") -> None:
    """Refuse an output path (of ``option``) that names one of the input files."""
    for what, path in inputs.items():
        if path is not None and os.path.exists(output) and os.path.exists(path) and os.path.samefile(output, path):
            raise UsageError(f"interpolate: {option} {output} is the {what}; write the output to another file")


def _many(args) -> bool:
    """Whether ``interpolate`` writes one output per input into a folder."""
    from riemcubic.batch_files import expand_inputs

    first = args.keyframes[0]
    return (
        len(args.keyframes) > 1
        or args.output.endswith(("/", os.sep))
        or os.path.isdir(args.output)
        or expand_inputs(first) != [(first, None)]
    )


def _interpolate(args) -> int:
    from riemcubic.smoothing_report import check_smoothing

    if args.residuals is not None and args.smooth is None:
        raise UsageError("interpolate: --residuals needs --smooth: an interpolating spline meets every keyframe")
    check_smoothing(args.smooth, args.bc)
    if _many(args):
        if args.output == STDOUT:
            raise UsageError("interpolate: several inputs need a folder for their outputs (-o OUTDIR/), not standard output")
        if args.residuals is not None:
            raise UsageError("interpolate: --residuals takes one input; with several, each file's line on stderr gives its largest and RMS residuals")
        return _interpolate_many(args)
    report = interpolate_file(argparse.Namespace(**dict(vars(args), keyframes=args.keyframes[0])))
    if report is not None:
        print(f"riemcubic: {report}", file=sys.stderr)
    return 0


def _interpolate_many(args) -> int:
    from riemcubic.batch_files import interpolate_files

    options = {name: getattr(args, name) for name in ("rate", "samples", "at", "bc", "euler", "degrees", "radians", "frame", "format", "force", "workers")}
    results = interpolate_files(args.keyframes, args.output, progress=True, smoothing=args.smooth, **options)
    for result in results:
        if result.report is not None:
            print(f"riemcubic: {result.report}", file=sys.stderr)
    failed = [result for result in results if not result.ok]
    for result in failed:
        print(f"riemcubic: error: {result.error}", file=sys.stderr)
    return 2 if failed else 0


@contextlib.contextmanager
def _table_stream(path: str):
    """An open text stream for a table: standard output, or a file written whole or not at all."""
    from riemcubic.output_files import atomic_output

    if path == STDOUT:
        yield sys.stdout
        sys.stdout.flush()
        return
    with atomic_output(path) as temporary, open(temporary, "w") as stream:
        yield stream


def interpolate_file(args, progress: bool = True) -> str | None:
    """``riemcubic interpolate KEYFRAMES -o OUT`` for one file, as `riemcubic.interpolate_files` runs it for each.

    ``args`` holds the command's options, with ``keyframes`` one path; ``progress`` draws the
    progress bar of the rows on stderr (a terminal only). Returns, for a smoothing spline, the
    line that reports its lam and residuals (naming the file); None otherwise.
    """
    from riemcubic.keyframe_files import read_times
    from riemcubic.output_files import TableWriter, atomic_output, check_room, estimated_size, output_kind
    from riemcubic.progress import ProgressBar
    from riemcubic.trajectory import SampleTimes, evenly_spaced_times, given_times, rate_times, trajectory

    if args.output == STDOUT:
        kind = args.format or "csv"
    else:
        kind = output_kind(args.output)
        if args.format not in (None, kind):
            raise UsageError(f"interpolate: --format {args.format}, but -o {args.output} names a .{kind} file")
        _not_an_input(args.output, {"keyframe file": args.keyframes, "times file": args.at})
    if args.residuals is not None:
        residuals_kind = output_kind(args.residuals)
        _not_an_input(args.residuals, {"keyframe file": args.keyframes, "times file": args.at}, "--residuals")
        if os.path.abspath(args.residuals) == os.path.abspath(args.output):
            raise UsageError(f"interpolate: --residuals {args.residuals} is also -o; write them to another file")
    keyframes = _read(args)
    motion = trajectory(keyframes, args.bc, args.frame, args.smooth)
    start, end = float(keyframes.times[0]), float(keyframes.times[-1])
    if args.rate is not None:
        count, chunks = rate_times(start, end, args.rate)
    elif args.samples is not None:
        count, chunks = evenly_spaced_times(start, end, args.samples)
    else:
        count, chunks = given_times(read_times(args.at, start, end), start)
    # Rows at a few times across the span give the text per row, and so the size of the file.
    spread = np.linspace(0.0, end - start, 16)
    sample = motion.rows(SampleTimes(start + spread, spread))
    if args.output != STDOUT:
        check_room(args.output, count, estimated_size(motion.columns, kind, sample, count), args.force)
    with contextlib.ExitStack() as outputs:
        if args.residuals is not None:
            # Written first and kept until the table is complete: both files appear, or neither.
            with open(outputs.enter_context(atomic_output(args.residuals)), "w") as stream:
                writer = TableWriter(stream, motion.fit.columns, residuals_kind)
                writer.write(motion.fit.rows())
                writer.close()
        with _table_stream(args.output) as stream, ProgressBar(count if progress else 0, "interpolate") as bar:
            writer = TableWriter(stream, motion.columns, kind)
            last = None
            for times in chunks:
                rows = motion.rows(times, last)
                writer.write(rows)
                last = rows[-1, 1:5]
                bar.advance(len(rows))
            writer.close()
    return None if motion.fit is None else f"{keyframes.path}: {motion.fit.summary()}"


def _compare(args) -> int:
    from riemcubic.comparison import compare, format_table, residual_columns
    from riemcubic.progress import ProgressBar
    from riemcubic.smoothing_report import check_smoothing, lam_text
    from riemcubic.trajectory import rotation_spline

    check_smoothing(args.smooth, args.bc)
    if args.plot:
        from riemcubic.plots import picture_kind

        picture_kind(args.plot)
    keyframes = _read(args)
    with ProgressBar(2, "compare") as bar:
        spline = rotation_spline(keyframes, args.bc, smoothing=args.smooth)
        bar.advance(1)
        entries = compare(spline, keyframes.rotations)
        bar.advance(1)
    print(f"{keyframes.path}: {keyframes.times.size} keyframes on [{float(keyframes.times[0]):.4g}, {float(keyframes.times[-1]):.4g}] s\n")
    title = f"{keyframes.path}: riemcubic and its peers"
    extra = None
    if args.smooth is not None:
        lam = spline.smoothing or 0.0  # --smooth 0 is the interpolating spline, which has no lam of its own
        print(f"riemcubic's curve: the smoothing spline of the orientations, {lam_text(lam, args.smooth)}; the peers interpolate\n")
        title = f"{keyframes.path}: riemcubic smoothing (lam = {lam:.4g}) and its peers"
        extra = residual_columns(entries, keyframes.times, keyframes.rotations)
    print(format_table(entries, extra))
    if args.plot:
        from riemcubic.plots import plot_comparison

        plot_comparison(entries, keyframes.times, args.plot, title)
    return 0


def _plot(args) -> int:
    from riemcubic.plots import picture_kind, plot_motion
    from riemcubic.progress import ProgressBar
    from riemcubic.trajectory import rotation_spline

    picture_kind(args.output)
    keyframes = _read(args)
    with ProgressBar(2, "plot") as bar:
        spline = rotation_spline(keyframes, args.bc)
        bar.advance(1)
        plot_motion(spline, args.output, f"{keyframes.path}: riemcubic {spline.kind} spline", args.frame)
        bar.advance(1)
    return 0


def _demo(args) -> int:
    from riemcubic.rigid_body_demo import run_demo

    run_demo()
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (0, 2 on any error, 128 + the signal's number if stopped)."""
    try:
        # numpy's and scipy's RuntimeWarnings (overflow, invalid values) would print lines of
        # their own; what they warn of shows as values that are not finite, which the readers and
        # the writer refuse with an error naming the keyframes.
        with warnings.catch_warnings(), _terminating_signals_unwind():
            warnings.simplefilter("ignore", RuntimeWarning)
            parser = build_parser()
            args = parser.parse_args(argv)
            if args.command is None:
                parser.print_help(sys.stderr)
                return 2
            return args.run(args)
    except BrokenPipeError:
        # Whatever read standard output stopped (`| head`): end quietly, as a writer killed by
        # SIGPIPE would, and keep the interpreter's last flush of stdout from failing again.
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    except (UsageError, ValueError, SolverError, OSError) as error:
        print(f"riemcubic: error: {readable(str(error))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("riemcubic: interrupted", file=sys.stderr)
        return 130
    except Terminated as stop:
        with contextlib.suppress(OSError):  # after SIGHUP the terminal may be gone
            print(f"riemcubic: stopped by {signal.Signals(stop.signum).name}", file=sys.stderr)
        return 128 + stop.signum
