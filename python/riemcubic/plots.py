"""Pictures of motions: PNG and SVG with matplotlib, interactive HTML with plotly (the ``[html]`` extra)."""

from __future__ import annotations

import os

import numpy as np

from riemcubic.keyframe_files import InputError
from riemcubic.output_files import atomic_output

FORMATS = (".png", ".svg", ".html")
MAX_POINTS = 20000
AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")


def picture_kind(path: str, formats=FORMATS) -> str:
    """The extension of a picture's path, if it is one of ``formats``; else an `InputError`."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in formats:
        raise InputError(f"{path}: cannot tell the picture format from extension {ext or '(none)'!r}; use {', '.join(formats)}")
    return ext


def pyplot():
    """matplotlib.pyplot on the headless Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(figure, path: str) -> None:
    """Save a matplotlib figure to ``path`` (format from its extension), whole or not at all."""
    plt = pyplot()
    with atomic_output(path) as temporary:
        figure.savefig(temporary, format=os.path.splitext(path)[1][1:], dpi=110)
    plt.close(figure)


class MotionSamples:
    """Dense samples of a rotation spline for plotting: times, w, w', body axes in space."""

    def __init__(self, spline, frame: str = "body"):
        knots = spline.times
        count = min(MAX_POINTS, 64 * (knots.size - 1) + 1)
        self.t = np.union1d(np.linspace(knots[0], knots[-1], count), knots)
        self.knots = knots
        self.frame = frame
        self.w = spline.angular_velocity(self.t, frame)
        self.dw = spline.angular_acceleration(self.t, frame)
        self.axes = spline(self.t).as_matrix()  # columns: the body axes in the fixed frame
        self.knot_axes = spline(knots).as_matrix()
        self.knot_w = spline.angular_velocity(knots, frame)
        self.knot_dw = spline.angular_acceleration(knots, frame)


def plot_motion(spline, path: str, title: str, frame: str = "body") -> None:
    """Angular velocity and acceleration against time, keyframes marked, and the body axes' tips on the sphere."""
    kind = picture_kind(path)
    samples = MotionSamples(spline, frame)
    if kind == ".html":
        _plot_motion_html(samples, path, title)
    else:
        _plot_motion_matplotlib(samples, path, title)


def _plot_motion_matplotlib(s: MotionSamples, path: str, title: str) -> None:
    plt = pyplot()
    figure = plt.figure(figsize=(13, 6.5))
    grid = figure.add_gridspec(2, 2, width_ratios=(1.5, 1))
    series = [
        (figure.add_subplot(grid[0, 0]), s.w, s.knot_w, f"angular velocity ({s.frame}), rad/s", "w"),
        (figure.add_subplot(grid[1, 0]), s.dw, s.knot_dw, f"angular acceleration ({s.frame}), rad/s$^2$", "a"),
    ]
    for axes, values, at_knots, label, symbol in series:
        for k, colour in enumerate(AXIS_COLOURS):
            axes.plot(s.t, values[:, k], color=colour, lw=1.2, label=f"{symbol}{'xyz'[k]}")
        axes.plot(s.t, np.linalg.norm(values, axis=1), color="k", lw=1.6, label=f"|{symbol}|")
        axes.plot(s.knots, np.linalg.norm(at_knots, axis=1), "ko", ms=4, label="keyframes")
        for knot in s.knots:
            axes.axvline(knot, color="0.85", lw=0.8, zorder=0)
        axes.set_ylabel(label)
        axes.legend(loc="upper right", fontsize=8, ncol=5)
        axes.grid(alpha=0.3)
    series[1][0].set_xlabel("t (s)")
    sphere = figure.add_subplot(grid[:, 1], projection="3d")
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 37), np.linspace(0, np.pi, 19))
    sphere.plot_wireframe(np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v), color="0.85", lw=0.4)
    for k, colour in enumerate(AXIS_COLOURS):
        tip = s.axes[:, :, k]
        sphere.plot(tip[:, 0], tip[:, 1], tip[:, 2], color=colour, lw=1.4, label=f"body {'xyz'[k]} axis")
        knot_tip = s.knot_axes[:, :, k]
        sphere.scatter(knot_tip[:, 0], knot_tip[:, 1], knot_tip[:, 2], color=colour, s=14, edgecolor="k", depthshade=False)
    sphere.set_box_aspect((1, 1, 1))
    sphere.set_title("tips of the body axes on the unit sphere", fontsize=10)
    sphere.legend(loc="upper left", fontsize=8)
    figure.suptitle(title)
    figure.tight_layout()
    save_figure(figure, path)


def _plotly():
    try:
        import plotly.graph_objects as go
        from plotly.subplots import make_subplots
    except ImportError:
        raise InputError("an .html picture needs plotly: pip install 'riemcubic[html]'") from None
    return go, make_subplots


def _plot_motion_html(s: MotionSamples, path: str, title: str) -> None:
    go, make_subplots = _plotly()
    figure = make_subplots(
        rows=2,
        cols=2,
        column_widths=(0.58, 0.42),
        specs=[[{"type": "xy"}, {"type": "scene", "rowspan": 2}], [{"type": "xy"}, None]],
        subplot_titles=(
            f"angular velocity ({s.frame}), rad/s",
            "tips of the body axes on the unit sphere",
            f"angular acceleration ({s.frame}), rad/s^2",
        ),
    )
    for row, values, at_knots, symbol in ((1, s.w, s.knot_w, "w"), (2, s.dw, s.knot_dw, "a")):
        for k, colour in enumerate(("red", "green", "blue")):
            figure.add_trace(go.Scatter(x=s.t, y=values[:, k], name=f"{symbol}{'xyz'[k]}", line={"color": colour}), row, 1)
        figure.add_trace(go.Scatter(x=s.t, y=np.linalg.norm(values, axis=1), name=f"|{symbol}|", line={"color": "black"}), row, 1)
        figure.add_trace(
            go.Scatter(x=s.knots, y=np.linalg.norm(at_knots, axis=1), mode="markers", name=f"keyframes |{symbol}|", marker={"color": "black"}),
            row,
            1,
        )
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 37), np.linspace(0, np.pi, 19))
    figure.add_trace(
        go.Surface(x=np.cos(u) * np.sin(v), y=np.sin(u) * np.sin(v), z=np.cos(v), opacity=0.15, showscale=False, hoverinfo="skip"),
        1,
        2,
    )
    for k, colour in enumerate(("red", "green", "blue")):
        tip, knot_tip = s.axes[:, :, k], s.knot_axes[:, :, k]
        figure.add_trace(go.Scatter3d(x=tip[:, 0], y=tip[:, 1], z=tip[:, 2], mode="lines", name=f"body {'xyz'[k]} axis", line={"color": colour}), 1, 2)
        figure.add_trace(
            go.Scatter3d(x=knot_tip[:, 0], y=knot_tip[:, 1], z=knot_tip[:, 2], mode="markers", name=f"keyframes, {'xyz'[k]} axis", marker={"color": colour, "size": 3}),
            1,
            2,
        )
    figure.update_xaxes(title_text="t (s)", row=2, col=1)
    figure.update_layout(title=title, height=720, scene={"aspectmode": "cube"})
    with atomic_output(path) as temporary:
        # Self-contained: the page works offline, with no script fetched from the network.
        figure.write_html(temporary, include_plotlyjs=True, full_html=True)


def plot_comparison(entries, knots: np.ndarray, path: str, title: str) -> None:
    """|w| and |w'| against time for each compared curve, knots marked."""
    picture_kind(path, (".png", ".svg"))
    plt = pyplot()
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    for entry in entries:
        m = entry.metrics
        top.plot(m.t, m.speed, lw=1.3, label=entry.name)
        bottom.plot(m.t, m.acceleration, lw=1.3, label=entry.name)
    for axes in (top, bottom):
        for knot in knots:
            axes.axvline(knot, color="0.85", lw=0.8, zorder=0)
        axes.grid(alpha=0.3)
    top.set_ylabel("|w| (rad/s)")
    bottom.set_ylabel("|w'| (rad/s$^2$)")
    bottom.set_xlabel("t (s)")
    top.legend(fontsize=8)
    figure.suptitle(title)
    figure.tight_layout()
    save_figure(figure, path)
