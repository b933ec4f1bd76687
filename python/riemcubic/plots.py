"""Pictures of motions: PNG and SVG with matplotlib, interactive HTML with plotly (the ``[html]`` extra)."""

from __future__ import annotations

import os

import numpy as np

from riemcubic.keyframe_files import InputError
from riemcubic.output_files import atomic_output

FORMATS = (".png", ".svg", ".html")
MAX_POINTS = 20000
AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")
METHOD_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
REFERENCE_STYLE = {"color": "0.6", "lw": 7, "alpha": 0.5, "solid_capstyle": "butt", "zorder": 1}
"""A wide grey band under the other curves: a reference they can be read against, not one more curve."""
TIME_LABEL = "time t (s)"
JUMP_LABEL = "jump of w at keyframe\n|w(t+) - w(t-)| (rad/s)"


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


def legend_outside(axes, **options):
    """A legend to the right of ``axes``, where it covers no data."""
    return axes.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8, **options)


def mark_knots(axes, knots, label: str | None = None) -> None:
    """Faint vertical lines at the keyframe times, behind everything else."""
    for k, knot in enumerate(knots):
        axes.axvline(knot, color="0.88", lw=0.8, zorder=0, label=label if k == 0 else None)


def method_colours(entries) -> dict:
    """A colour for each compared curve, by name, the same in every panel."""
    return {entry.name: METHOD_COLOURS[k % len(METHOD_COLOURS)] for k, entry in enumerate(entries)}


def rate_panel_count(entries, knots) -> int:
    """Panels `draw_rates` needs: |w'|, and the knot impulses if any curve has them."""
    return 2 if _impulsive(entries, knots) else 1


def _impulsive(entries, knots) -> list:
    return [entry for entry in entries if not entry.smooth] if len(knots) > 2 else []


def draw_rates(panels, entries, knots, colours: dict, reference=None) -> None:
    """|w'| of each curve on ``panels[0]``; on ``panels[1]``, the impulses of curves whose w jumps at keyframes.

    Parameters
    ----------
    panels : sequence of matplotlib Axes
        `rate_panel_count` of them.
    entries : list of riemcubic.comparison.Entry
        The curves, each with its measurements.
    knots : numpy.ndarray
        The keyframe times (s).
    colours : dict
        Line colour by entry name.
    reference : riemcubic.comparison.Entry, optional
        A curve drawn under the others as a grey band (the ground truth).

    Notes
    -----
    Where a curve's angular velocity jumps, its w' is a Dirac impulse of the jump's size: no value
    on the |w'| axis can show it. Such a curve's |w'| is drawn dotted, for the open intervals only,
    and its jumps as stems at the keyframes on an axis of their own, in rad/s.
    """
    acceleration = panels[0]
    mark_knots(acceleration, knots)
    if reference is not None:
        acceleration.plot(reference.metrics.t, reference.metrics.acceleration, label=reference.name, **REFERENCE_STYLE)
    for entry in entries:
        m = entry.metrics
        if entry.smooth:
            acceleration.plot(m.t, m.acceleration, color=colours[entry.name], lw=1.2, label=entry.name)
        else:
            label = f"{entry.name}: between keyframes;\nat each keyframe an impulse (below)"
            acceleration.plot(m.t, m.acceleration, color=colours[entry.name], lw=1.6, ls=":", label=label)
    acceleration.set_ylabel("angular acceleration\n|w'| (rad/s$^2$)")
    legend_outside(acceleration)
    impulsive = _impulsive(entries, knots)
    if not impulsive:
        return
    impulses = panels[1]
    mark_knots(impulses, knots)
    for k, entry in enumerate(impulsive):
        marker = "oDs^v"[k % 5]  # told apart where stems of several curves stand at the same knot
        stems = impulses.stem(knots[1:-1], entry.metrics.knot_jumps, basefmt=" ", label=f"{entry.name}: impulse in w'")
        stems.markerline.set(color=colours[entry.name], marker=marker, markersize=5)
        stems.stemlines.set(color=colours[entry.name], lw=1.6)
    impulses.set_ylim(0, None)
    impulses.set_ylabel(JUMP_LABEL)
    impulses.set_title("where w jumps at a keyframe, w' there is an impulse (a Dirac delta) of the jump's size", fontsize=10)
    legend_outside(impulses)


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

    def series(self):
        """(quantity, symbol, unit, samples, values at the keyframes) of each time-series panel."""
        return (
            (f"angular velocity, {self.frame} frame", "w", "rad/s", self.w, self.knot_w),
            (f"angular acceleration, {self.frame} frame", "w'", "rad/s^2", self.dw, self.knot_dw),
        )


def plot_motion(spline, path: str, title: str, frame: str = "body") -> None:
    """Angular velocity and acceleration against time, keyframes marked, and the body axes' tips on the sphere."""
    kind = picture_kind(path)
    samples = MotionSamples(spline, frame)
    if kind == ".html":
        _plot_motion_html(samples, path, title)
    else:
        save_figure(motion_figure(samples, title), path)


def motion_figure(s: MotionSamples, title: str):
    """The matplotlib figure of `plot_motion`.

    Parameters
    ----------
    s : MotionSamples
        The spline's samples.
    title : str
        The figure's title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    figure = plt.figure(figsize=(15, 7), layout="constrained")
    grid = figure.add_gridspec(2, 2, width_ratios=(1.6, 1))
    top = figure.add_subplot(grid[0, 0])
    panels = (top, figure.add_subplot(grid[1, 0], sharex=top))
    for axes, (quantity, symbol, unit, values, at_knots) in zip(panels, s.series()):
        mark_knots(axes, s.knots)
        for k, colour in enumerate(AXIS_COLOURS):
            axes.plot(s.t, values[:, k], color=colour, lw=1.2, label=f"{symbol}{'xyz'[k]}")
            axes.plot(s.knots, at_knots[:, k], "o", color=colour, mec="k", mew=0.5, ms=4)
        axes.plot(s.t, np.linalg.norm(values, axis=1), color="k", lw=1.6, label=f"|{symbol}|")
        axes.plot(s.knots, np.linalg.norm(at_knots, axis=1), "o", color="k", ms=4, label="at the keyframes")
        axes.set_ylabel(f"{quantity}\n({unit.replace('^2', '$^2$')})")
        axes.grid(alpha=0.3)
        legend_outside(axes)
    panels[1].set_xlabel(TIME_LABEL)
    sphere = figure.add_subplot(grid[:, 1], projection="3d")
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 37), np.linspace(0, np.pi, 19))
    sphere.plot_wireframe(np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v), color="0.88", lw=0.4)
    for k, colour in enumerate(AXIS_COLOURS):
        tip = s.axes[:, :, k]
        sphere.plot(tip[:, 0], tip[:, 1], tip[:, 2], color=colour, lw=1.2, label=f"body {'xyz'[k]} axis")
        knot_tip = s.knot_axes[:, :, k]
        sphere.scatter(knot_tip[:, 0], knot_tip[:, 1], knot_tip[:, 2], color=colour, s=14, edgecolor="k", depthshade=False)
    for name in "xyz":
        getattr(sphere, f"set_{name}ticks")([-1, 0, 1])
        getattr(sphere, f"set_{name}label")(f"fixed {name}", fontsize=8, labelpad=-6)
    sphere.tick_params(labelsize=7, pad=-2)
    sphere.set_box_aspect((1, 1, 1), zoom=0.9)
    sphere.set_title("tips of the body axes on the unit sphere\n(dots: the keyframes)", fontsize=10)
    sphere.legend(loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=3, fontsize=8)
    figure.suptitle(title)
    return figure


def _plotly():
    try:
        import plotly.graph_objects as go
        from plotly.subplots import make_subplots
    except ImportError:
        raise InputError("an .html picture needs plotly: pip install 'riemcubic[html]'") from None
    return go, make_subplots


def _plot_motion_html(s: MotionSamples, path: str, title: str) -> None:
    go, make_subplots = _plotly()
    series = s.series()
    figure = make_subplots(
        rows=2,
        cols=2,
        column_widths=(0.58, 0.42),
        shared_xaxes=True,
        specs=[[{"type": "xy"}, {"type": "scene", "rowspan": 2}], [{"type": "xy"}, None]],
        subplot_titles=(series[0][0], "tips of the body axes on the unit sphere (dots: the keyframes)", series[1][0]),
    )
    for row, (_quantity, symbol, unit, values, at_knots) in enumerate(series, 1):
        for k, colour in enumerate(("red", "green", "blue")):
            name = f"{symbol}{'xyz'[k]}"
            figure.add_trace(go.Scatter(x=s.t, y=values[:, k], name=name, legendgroup=name, line={"color": colour}), row, 1)
            figure.add_trace(
                go.Scatter(x=s.knots, y=at_knots[:, k], mode="markers", name=f"{name} at the keyframes", legendgroup=name, marker={"color": colour}),
                row,
                1,
            )
        figure.add_trace(go.Scatter(x=s.t, y=np.linalg.norm(values, axis=1), name=f"|{symbol}|", line={"color": "black"}), row, 1)
        figure.add_trace(
            go.Scatter(x=s.knots, y=np.linalg.norm(at_knots, axis=1), mode="markers", name=f"|{symbol}| at the keyframes", marker={"color": "black"}),
            row,
            1,
        )
        figure.update_yaxes(title_text=f"{symbol} ({unit.replace('^2', '<sup>2</sup>')})", row=row, col=1)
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
    figure.update_xaxes(title_text=TIME_LABEL, row=2, col=1)
    scene_axes = {f"{name}axis": {"title": {"text": f"fixed {name}"}} for name in "xyz"}
    figure.update_layout(title=title, height=720, scene={"aspectmode": "cube", **scene_axes})
    with atomic_output(path) as temporary:
        # Self-contained: the page works offline, with no script fetched from the network.
        figure.write_html(temporary, include_plotlyjs=True, full_html=True)


def plot_comparison(entries, knots: np.ndarray, path: str, title: str) -> None:
    """|w| and |w'| against time for each compared curve, knots marked, and any curve's impulses at the knots."""
    if picture_kind(path) == ".html":
        _plot_comparison_html(entries, knots, path, title)
    else:
        save_figure(comparison_figure(entries, knots, title), path)


def _plot_comparison_html(entries, knots: np.ndarray, path: str, title: str) -> None:
    """`comparison_figure`'s panels, interactive: |w|, |w'| (dotted between keyframes where w jumps) and the impulses."""
    from matplotlib.colors import to_hex

    go, make_subplots = _plotly()
    impulsive = _impulsive(entries, knots)
    titles = ["angular speed |w| (rad/s)", "angular acceleration |w'| (rad/s<sup>2</sup>)"]
    if impulsive:
        titles.append("where w jumps at a keyframe, w' there is an impulse (a Dirac delta) of the jump's size: |w(t+) - w(t-)| (rad/s)")
    figure = make_subplots(rows=len(titles), cols=1, shared_xaxes=True, subplot_titles=titles)
    colours = {name: to_hex(colour) for name, colour in method_colours(entries).items()}
    for entry in entries:
        m, line = entry.metrics, {"color": colours[entry.name]}
        figure.add_trace(go.Scatter(x=m.t, y=m.speed, name=entry.name, legendgroup=entry.name, line=line), 1, 1)
        dotted = {} if entry.smooth else {"dash": "dot"}
        figure.add_trace(go.Scatter(x=m.t, y=m.acceleration, name=f"{entry.name}: |w'|", legendgroup=entry.name, showlegend=False, line={**line, **dotted}), 2, 1)
    for entry in impulsive:
        figure.add_trace(go.Bar(x=knots[1:-1], y=entry.metrics.knot_jumps, name=f"{entry.name}: impulse in w'", marker={"color": colours[entry.name]}, width=0.3 * float(np.diff(knots).min())), 3, 1)
    # The keyframe times as faint lines behind each panel, all at once (add_vline per line is slow).
    axes = [("x", "y")] + [(f"x{row}", f"y{row}") for row in range(2, len(titles) + 1)]
    lines = {"type": "line", "y0": 0, "y1": 1, "line": {"color": "#e0e0e0", "width": 1}, "layer": "below"}
    figure.update_layout(shapes=[dict(lines, x0=float(t), x1=float(t), xref=x, yref=f"{y} domain") for x, y in axes for t in knots])
    figure.update_xaxes(title_text=TIME_LABEL, row=len(titles), col=1)
    figure.update_layout(title=title, height=300 * len(titles))
    with atomic_output(path) as temporary:
        figure.write_html(temporary, include_plotlyjs=True, full_html=True)


def comparison_figure(entries, knots: np.ndarray, title: str):
    """The figure of `plot_comparison`.

    Parameters
    ----------
    entries : list of riemcubic.comparison.Entry
        The compared curves.
    knots : numpy.ndarray
        The keyframe times (s).
    title : str
        The figure's title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    count = rate_panel_count(entries, knots)
    ratios = (1, 1, 0.7)[: 1 + count]
    figure, panels = plt.subplots(1 + count, 1, figsize=(12, 3 + 2.6 * count), sharex=True, layout="constrained", gridspec_kw={"height_ratios": ratios})
    colours = method_colours(entries)
    speed = panels[0]
    mark_knots(speed, knots, "keyframe times")
    for entry in entries:
        speed.plot(entry.metrics.t, entry.metrics.speed, lw=1.3, color=colours[entry.name], label=entry.name)
    speed.set_ylabel("angular speed\n|w| (rad/s)")
    legend_outside(speed)
    draw_rates(panels[1:], entries, knots, colours)
    for axes in panels:
        axes.grid(alpha=0.3)
    panels[-1].set_xlabel(TIME_LABEL)
    figure.suptitle(title)
    return figure
