"""A run as one picture: the paper's Figs. 3, 4 and 5 side by side, and below them what
the terms beyond the paper are about: the angular gaps, the distance between robots and
the safety filter's activity over time.  numpy only, no ROS.

matplotlib is imported inside :func:`plot_run`, so ``import formation_ros.plot`` works
without it.  The figure is drawn with :class:`matplotlib.figure.Figure` and the Agg
canvas directly: no pyplot, no global backend change, safe inside any caller.
"""
from __future__ import annotations

import contextlib
import os
import tempfile

import numpy as np

from .core.law import LawParams
from .core.visual import obstacle_clearance, target_distance  # re-exported: the plot's distances

__all__ = ["plot_run", "check_output", "written_beside", "obstacle_clearance", "target_distance"]

#: Panel titles, in order (the tests look them up).
TITLES = (
    "Trajectories (paper Fig. 3)",
    "Distance to the obstacle (paper Fig. 4)",
    "Distance to the target (paper Fig. 5)",
    "Angular gaps around the target",
    "Distance to the nearest robot",
    "Safety filter",
)


def check_output(path) -> str:
    """The format the extension of ``path`` names, which matplotlib writes (``png``,
    ``pdf``, ``svg``, ...), checked with the path before any work: an unknown extension,
    a format whose program is missing (``pgf`` needs LaTeX) or a path that cannot be
    written is a :class:`~formation_ros.core.schema.ScenarioError` on ``-o``."""
    import shutil

    from matplotlib import rcParams
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from .core.schema import ScenarioError, path_problem

    ext = os.path.splitext(str(path))[1].lower().lstrip(".")
    formats = FigureCanvasAgg.get_supported_filetypes()
    if ext not in formats:
        raise ScenarioError("-o", f"{path}: the format is chosen by the extension, one of "
                                  f"{', '.join('.' + f for f in sorted(formats))}")
    if ext == "pgf" and shutil.which(rcParams["pgf.texsystem"]) is None:
        raise ScenarioError("-o", f"{path}: .pgf needs {rcParams['pgf.texsystem']}, which is not on PATH")
    problem = path_problem(str(path))
    if problem:
        raise ScenarioError("-o", problem)
    return ext


def _metres(x: float) -> str:
    """``0.2 -> '0.20 m'``, ``0.005 -> '0.005 m'``: two decimals unless that loses the value."""
    s = f"{x:.2f}"
    return f"{s} m" if abs(float(s) - x) <= 1e-12 else f"{x:.3g} m"


def _colours(n: int):
    from matplotlib import colormaps

    if n <= 10:
        cmap = colormaps["tab10"]
        return [cmap(i) for i in range(n)]
    cmap = colormaps["viridis"]
    return [cmap(i / max(n - 1, 1)) for i in range(n)]


def _check(times, control_points, names, start_points):
    times = np.asarray(times, dtype=float)
    q = np.asarray(control_points, dtype=float)
    names = [str(x) for x in names]
    if times.ndim != 1 or times.size == 0:
        raise ValueError(f"times: expected a non-empty 1-D array (T,) in s, got shape {times.shape}")
    n = len(names)
    if n == 0:
        raise ValueError("names: expected at least one robot name, got none")
    if q.shape != (times.size, n, 2):
        raise ValueError(
            "control_points: expected shape (T, n, 2) with T = len(times) and n = len(names), "
            f"got {q.shape} with T = {times.size}, n = {n}")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(q))):
        raise ValueError("times, control_points: must be finite (no NaN or inf)")
    if start_points is None:
        start = q[0]
    else:
        start = np.asarray(start_points, dtype=float)
        if start.shape != (n, 2):
            raise ValueError(
                f"start_points: expected shape (n, 2) with n = len(names) = {n}, got {start.shape}")
    return times, q, names, start


def _time_legend(ax, names) -> None:
    """Legend of a time panel: the robots (left out past 8 of them: panel (a) names them
    in the same colours) and the reference lines."""
    handles, labels = ax.get_legend_handles_labels()
    if len(names) > 8:
        keep = [k for k, lab in enumerate(labels) if lab not in set(names)]
        handles, labels = [handles[k] for k in keep], [labels[k] for k in keep]
    ax.legend(handles, labels, loc="upper right", fontsize=8, framealpha=0.9)


def _corner_load(ax, pts: np.ndarray, w: float, h: float) -> dict[str, int]:
    """How many of ``pts`` (data coords) fall in each ``w x h`` corner box (axes fractions)."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    fx = (pts[:, 0] - x0) / (x1 - x0)
    fy = (pts[:, 1] - y0) / (y1 - y0)
    left, right, low, up = fx < w, fx > 1 - w, fy < h, fy > 1 - h
    return {"lower left": int(np.sum(left & low)), "lower right": int(np.sum(right & low)),
            "upper left": int(np.sum(left & up)), "upper right": int(np.sum(right & up))}


def _finish_plane(fig, ax, q, start, C, l, colours) -> None:
    """Panel (a)'s legend and, when the target circle is tiny, a zoom on it, in the emptiest
    corners of the final (laid out, equal-aspect) panel."""
    from matplotlib.patches import Circle

    fig.canvas.draw()  # apply the layout and the equal aspect: the final data limits
    pts = np.concatenate([q.reshape(-1, 2), start])
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    zoom = max(x1 - x0, y1 - y0) > 25 * l
    n = q.shape[1]
    ncol = 2 if n > 4 else 1
    # a legend of n + 5 entries; the zoom takes about 0.3 x 0.3 of the panel
    corners = _corner_load(ax, pts, 0.42 if ncol == 2 else 0.25, 0.08 + 0.045 * -(-(n + 5) // ncol))
    order = sorted(corners, key=lambda k: (corners[k], k != "upper left"))
    legend_at = order[0]
    ax.legend(loc=legend_at, fontsize=8, ncol=ncol, framealpha=0.9)
    if not zoom:
        return
    size = 0.21  # of the panel, plus room for the tick labels outside it
    inset = _corner_load(ax, pts, size + 0.08, size + 0.08)
    where = min((k for k in inset if k != legend_at), key=lambda k: (inset[k], k != "lower left"))
    fx = 0.06 if "left" in where else 0.98 - size
    fy = 0.05 if "lower" in where else 0.98 - size
    ins = ax.inset_axes([fx, fy, size, size])
    for i in range(n):
        ins.plot(q[:, i, 0], q[:, i, 1], color=colours[i], lw=1.0)
        ins.plot(*q[-1, i], marker="o", ms=4, color=colours[i], mec="k", mew=0.5, ls="none")
    ins.add_patch(Circle(C, l, fill=False, edgecolor="k", ls="--", lw=0.8))
    ins.plot(*C, marker="*", ms=8, color="k", ls="none")
    r = 2.0 * l
    ins.set_xlim(C[0] - r, C[0] + r)
    ins.set_ylim(C[1] - r, C[1] + r)
    ins.set_aspect("equal")
    ins.set_xticks([C[0] - l, C[0], C[0] + l])
    ins.set_yticks([C[1] - l, C[1], C[1] + l])
    ins.tick_params(labelsize=6.5, pad=1.5, length=2)
    ins.text(0.04, 0.96, "zoom on C", transform=ins.transAxes, ha="left", va="top",
             fontsize=6.5, color="0.25")
    ins.text(0.04, 0.04, "dots: end", transform=ins.transAxes, ha="left", va="bottom",
             fontsize=6.5, color="0.25")
    ins.grid(True, alpha=0.3)
    ins.set_facecolor((1, 1, 1, 0.92))


def plot_run(out_path, times, control_points, names, law: LawParams, min_clearance: float = 0.0,
             title: str = "", start_points=None, targets=None, min_separation: float = 0.0,
             filter_status=None):
    """Draw a run as the paper's Figs. 3-5 and three panels on the terms beyond the paper,
    in one 2x3 figure; save it in the format of the extension, return the Figure.

    Parameters
    ----------
    out_path : str or path-like
        Where the figure is written, in the format its extension names (``.png``,
        ``.pdf``, ``.svg``, ...: :func:`check_output`; the directory must exist).
    times : (T,) array
        Sample times, s.
    control_points : (T, n, 2) array
        Control points ``q_i`` of the ``n`` robots at each sample, m.
    names : sequence of n str
        Robot names (legend of panel a).
    law : LawParams
        Supplies the target ``C`` (m), the circle radius ``l`` (m) and the obstacle
        circles (centres ``O_j``, radii ``r_j``, m).
    min_clearance : float
        The claimed clearance bound, m; drawn as a dashed line in panel (b) if > 0.
    title : str
        Figure title (suptitle); empty for none.
    start_points : (n, 2) array, optional
        Start markers, m; default ``control_points[0]``.
    targets : (T, 2) array, optional
        A moving target's C at each sample, m (its path is drawn in panel a, and panel c
        is the distance to it); default: ``law.target`` throughout.
    min_separation : float
        The claimed separation bound, m; drawn as a dashed line in panel (e) if > 0.
    filter_status : (T - 1, n) array, optional
        The safety filter's status at each control step (0 inactive, 1 acted, 2 braked),
        for panel (f); default: the filter is off.

    Panels: (a) the control-point paths in the plane with the target, the target circle
    and the obstacles (equal aspect); (b) ``min_j (|q_i - O_j| - r_j)`` vs time;
    (c) ``|q_i - C|`` vs time with a dashed line at ``l``; (d) each robot's angular gap
    to the next one counter-clockwise around C (deg) with the even gap 360/N dashed;
    (e) each robot's distance to the nearest other control point, the minimum over
    all pairs in black, the claimed bound dashed; (f) how many robots' safety filter
    acted (and braked) at each step.  One colour per robot throughout.  When the target
    circle is tiny next to the paths, panel (a) gets a zoom on C (an inset, not one of
    ``fig.axes``) in its emptiest corner.  The figure is 16 x 10.4 in at 120 dpi, a
    1920 x 1248 px PNG.

    Raises ``ValueError`` if the shapes disagree and ``RuntimeError`` if matplotlib is missing.
    """
    times, q, names, start = _check(times, control_points, names, start_points)
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.patches import Circle
    except ImportError:
        raise RuntimeError("plot needs matplotlib: pip install matplotlib") from None

    n = len(names)
    colours = _colours(n)
    C = law.target
    l = float(law.circle_radius)
    centers, radii = law.obstacle_centers, law.obstacle_radii

    fig = Figure(figsize=(16.0, 10.4), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    t_span = (times[0], times[-1] if times[-1] > times[0] else times[0] + 1.0)
    (ax_xy, ax_obs, ax_tgt), (ax_gap, ax_sep, ax_filter) = fig.subplots(
        2, 3, gridspec_kw={"width_ratios": [1.15, 1.0, 1.0], "height_ratios": [1.0, 0.8]})
    if targets is not None:
        targets = np.asarray(targets, dtype=float).reshape(times.size, 2)
    if title:
        fig.suptitle(title, fontsize=13)

    # (a) trajectories in the plane -------------------------------------------------------
    ax = ax_xy
    for j, (o, r) in enumerate(zip(centers, radii)):
        ax.add_patch(Circle(o, r, facecolor="0.85", edgecolor="0.3", hatch="///", lw=1.2, zorder=1,
                            label="obstacle" if j == 0 else None))
        ax.annotate(f"O{j}  (r = {_metres(r)})" if len(radii) > 1 else f"obstacle (r = {_metres(r)})",
                    xy=(o[0], o[1] + r), xytext=(0, 6), textcoords="offset points",
                    ha="center", va="bottom", fontsize=8.5, color="0.2", zorder=5)
    ax.add_patch(Circle(C, l, fill=False, edgecolor="k", ls="--", lw=1.0, zorder=4,
                        label=f"circle l = {_metres(l)}"))
    for i in range(n):
        ax.plot(q[:, i, 0], q[:, i, 1], color=colours[i], lw=1.4, label=names[i], zorder=3)
        ax.plot(*start[i], marker="o", ms=6, mfc="white", mec=colours[i], mew=1.5, ls="none", zorder=4)
    ax.plot([], [], marker="o", ms=6, mfc="white", mec="0.3", ls="none", label="start")
    if targets is not None and np.any(targets != targets[0]):
        ax.plot(targets[:, 0], targets[:, 1], color="k", ls=":", lw=1.2, zorder=5, label="target path")
        ax.add_patch(Circle(targets[-1], l, fill=False, edgecolor="k", ls="--", lw=1.0, zorder=4))
        ax.plot(*targets[-1], marker="*", ms=9, color="0.4", ls="none", zorder=6)
    ax.plot(*C, marker="*", ms=13, color="k", mec="white", mew=0.6, ls="none", zorder=6, label="target C")
    # equal aspect by widening the data limits (not by shrinking the panel); autoscaling
    # frames the paths, the start markers, the obstacle and target circles
    ax.set_aspect("equal", adjustable="datalim")
    ax.margins(0.05)
    ax.set_title(TITLES[0])
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.35)

    # (b) and (c) first: the layout must be final before panel (a)'s corners are judged
    # (b) distance to the obstacle ----------------------------------------------------------
    ax = ax_obs
    ax.set_title(TITLES[1])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("distance to obstacle circle [m]")
    ax.grid(True, alpha=0.35)
    if radii.size == 0:
        ax.text(0.5, 0.5, "no obstacle in this scenario", transform=ax.transAxes,
                ha="center", va="center", fontsize=11, color="0.35")
        ax.set_xlim(*t_span)
    else:
        clear = obstacle_clearance(q, law)  # (T, n)
        for i in range(n):
            ax.plot(times, clear[:, i], color=colours[i], lw=1.4, label=names[i])
        if min_clearance > 0:
            ax.axhline(min_clearance, color="k", ls="--", lw=1.1,
                       label=f"claimed bound {_metres(min_clearance)}")
        k_min, i_min = np.unravel_index(np.argmin(clear), clear.shape)
        worst = float(clear[k_min, i_min])
        ax.plot(times[k_min], worst, marker="v", ms=7, color=colours[i_min], mec="k", ls="none",
                label=f"min {_metres(worst)} ({names[i_min]}, t = {times[k_min]:.2f} s)")
        lo, hi = min(0.0, worst), max(float(np.max(clear)), min_clearance, 0.0)
        rng = hi - lo if hi > lo else 1.0
        ax.set_ylim(lo - 0.03 * rng, hi + 0.05 * rng)
        ax.set_xlim(*t_span)
        _time_legend(ax, names)

    # (c) distance to the target ------------------------------------------------------------
    ax = ax_tgt
    dist = target_distance(q, law, targets)  # (T, n)
    for i in range(n):
        ax.plot(times, dist[:, i], color=colours[i], lw=1.4, label=names[i])
    ax.axhline(l, color="k", ls="--", lw=1.1, label=f"circle radius l = {_metres(l)}")
    err = float(np.max(np.abs(dist[-1] - l)))
    ax.plot([], [], ls="none", label=f"at t = {times[-1]:.1f} s: max | |q - C| - l | = {err:.2g} m")
    ax.set_ylim(0.0, 1.05 * max(float(np.max(dist)), l))
    ax.set_xlim(*t_span)
    ax.set_title(TITLES[2])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("distance to target [m]")
    ax.grid(True, alpha=0.35)
    _time_legend(ax, names)

    _plot_gaps(ax_gap, times, q, targets if targets is not None else np.broadcast_to(C, (times.size, 2)),
               names, colours, t_span)
    _plot_separation(ax_sep, times, q, names, colours, t_span, min_separation)
    _plot_filter(ax_filter, times, filter_status, n, t_span)

    _finish_plane(fig, ax_xy, q, start, C, l, colours)
    fmt = check_output(out_path)
    with written_beside(out_path, f".{fmt}") as part:
        fig.savefig(part, format=fmt, dpi=120)
    return fig


@contextlib.contextmanager
def written_beside(out_path, suffix: str):
    """A new file's path beside ``out_path`` (ending in ``suffix``) that replaces
    ``out_path`` once the block ends, and is removed if it raises: an existing file is
    replaced whole or left as it was.  Used by the plot and the animation."""
    folder = os.path.dirname(os.path.abspath(out_path))
    fd, part = tempfile.mkstemp(dir=folder, prefix=".formation-", suffix=suffix)
    os.close(fd)
    try:
        yield part
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(part, 0o666 & ~umask)  # as a file opened for writing gets (mkstemp makes it private)
        os.replace(part, out_path)
    finally:
        if os.path.exists(part):
            os.remove(part)


def _no_data(ax, text, t_span):
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=11, color="0.35")
    ax.set_xlim(*t_span)


def _plot_gaps(ax, times, q, targets, names, colours, t_span) -> None:
    """(d) each robot's gap to the next one counter-clockwise around C, in degrees."""
    from .core.metrics import angular_gaps

    ax.set_title(TITLES[3])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("gap to the next robot [deg]")
    ax.grid(True, alpha=0.35)
    n = len(names)
    if n < 2:
        _no_data(ax, "one robot: no gap", t_span)
        return
    gaps = np.degrees(angular_gaps(q, targets))
    for i in range(n):
        ax.plot(times, gaps[:, i], color=colours[i], lw=1.2, label=names[i])
    even = 360.0 / n
    ax.axhline(even, color="k", ls="--", lw=1.1, label=f"even: 360/N = {even:.1f} deg")
    ax.plot([], [], ls="none", label=f"at t = {times[-1]:.1f} s: {gaps[-1].min():.1f} to {gaps[-1].max():.1f} deg")
    ax.set_ylim(0.0, max(1.05 * float(np.max(gaps)), 1.2 * even))
    ax.set_xlim(*t_span)
    _time_legend(ax, names)


def _plot_separation(ax, times, q, names, colours, t_span, bound) -> None:
    """(e) each robot's distance to the nearest other control point, and the minimum."""
    from .core.metrics import separations

    ax.set_title(TITLES[4])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("distance between control points [m]")
    ax.grid(True, alpha=0.35)
    n = len(names)
    if n < 2:
        _no_data(ax, "one robot: no other robot", t_span)
        return
    sep = separations(q)[0]
    for i in range(n):
        ax.plot(times, sep[:, i], color=colours[i], lw=1.0, alpha=0.8, label=names[i])
    low = sep.min(axis=1)
    k = int(np.argmin(low))
    ax.plot(times, low, color="k", lw=1.8, label="minimum over all pairs")
    ax.plot(times[k], low[k], marker="v", ms=7, color="k", ls="none",
            label=f"min {_metres(float(low[k]))} at t = {times[k]:.2f} s")
    if bound > 0:
        ax.axhline(bound, color="k", ls="--", lw=1.1, label=f"claimed bound {_metres(bound)}")
    top = float(np.percentile(sep, 99))
    ax.set_ylim(0.0, 1.1 * max(top, bound, float(low.max()), 1e-3))
    ax.set_xlim(*t_span)
    _time_legend(ax, names)


def _plot_filter(ax, times, status, n, t_span) -> None:
    """(f) how many robots' safety filter acted, and braked, at each control step."""
    ax.set_title(TITLES[5])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("robots [-]")
    ax.grid(True, alpha=0.35)
    if status is None:
        _no_data(ax, "safety filter off in this scenario", t_span)
        return
    status = np.asarray(status)[: max(times.size - 1, 0)]
    t = times[: status.shape[0]]
    acted = np.count_nonzero(status == 1, axis=1)
    braked = np.count_nonzero(status == 2, axis=1)
    ax.step(t, acted, where="post", color="tab:blue", lw=1.2,
            label=f"filter changed the command ({int(acted.sum())} robot-steps)")
    ax.step(t, braked, where="post", color="tab:red", lw=1.2,
            label=f"no safe command: braked ({int(braked.sum())} robot-steps)")
    ax.set_ylim(-0.05 * n, 1.05 * n)
    ax.set_xlim(*t_span)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
