"""A run as a moving picture: ``formation-ros animate BAG -o run.gif`` (or ``.mp4``).

Each frame shows the target circle and the target, the obstacle circles (with the claimed
clearance as a dotted ring), the line through C and each obstacle, every robot (a dot at
its position, a line along its heading, a small dot at its control point q) with the
trail of its control point so far, and the time.  Colours are the robots' own
(:func:`formation_ros.core.visual.robot_colour`), the same as in the plot and the live
markers.  Frames are evenly spaced in the run's time: ``fps`` frames per second of the
picture, ``speed`` seconds of the run per second of the picture.

No ROS: the run comes from :func:`formation_ros.recording.recorded.load_recorded_run`.
matplotlib draws the frames (Agg, no pyplot); Pillow (which matplotlib needs anyway)
writes the GIF; an MP4 needs the ``ffmpeg`` program on ``PATH``.  The file is written
beside ``-o`` and moved there once whole.
"""
from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .core.law import LawParams, control_point
from .core.visual import circle_points, robot_colour, side_line
from .plot import written_beside

__all__ = ["AnimateError", "Animation", "animate_run", "check_output", "frame_times", "MAX_FRAMES"]

FORMATS = (".gif", ".mp4")
#: Frames an animation may have (25 s of a run at 10 fps and speed 2 is 126).
MAX_FRAMES = 20_000
#: Bytes a GIF frame takes per pixel while the frames are collected (RGB and its palette).
GIF_BYTES_PER_PIXEL = 4


class AnimateError(ValueError):
    """A request that cannot be met (format, ffmpeg missing, bad numbers): one line."""


@dataclass
class Animation:
    """What was written: ``frame_times (F,)`` s of the run, ``indices (F,)`` the sample
    shown in each frame, the frame size in pixels, and the mapping from the plane (m) to
    pixel coordinates in a frame (``to_pixel(x, y) -> (column, row)``)."""

    path: Path
    frame_times: np.ndarray
    indices: np.ndarray
    width: int
    height: int
    to_pixel: Callable[[float, float], tuple[float, float]]

    @property
    def frames(self) -> int:
        return len(self.frame_times)


def frame_times(times: np.ndarray, fps: float, speed: float) -> tuple[np.ndarray, np.ndarray]:
    """``(frame times, sample index of each)``: one frame every ``speed / fps`` s of the
    run from its first sample, the last sample always shown."""
    if not (fps > 0 and np.isfinite(fps)):
        raise AnimateError(f"--fps: must be > 0 (got {fps})")
    if not (speed > 0 and np.isfinite(speed)):
        raise AnimateError(f"--speed: must be > 0 (got {speed})")
    t0, t1 = float(times[0]), float(times[-1])
    step = speed / fps
    count = np.floor((t1 - t0) / step + 1e-9) + 1
    if not count <= MAX_FRAMES:
        raise AnimateError(f"--fps, --speed: {(t1 - t0):.3g} s of the run at {fps:g} fps and speed {speed:g} is "
                           f"{count:.3g} frames, more than the {MAX_FRAMES} an animation may have")
    ft = t0 + step * np.arange(int(count))
    if ft[-1] < t1 - 1e-9:
        ft = np.append(ft, t1)
    idx = np.clip(np.searchsorted(times, ft + 1e-9, side="right") - 1, 0, len(times) - 1)
    return ft, idx


#: Largest frame side, pixels.
MAX_SIZE = 4096


def check_output(out: Path) -> str | None:
    """Refuse an output the animation cannot write (:class:`AnimateError`): an unknown
    format, a directory that is not writable, ``.mp4`` without ffmpeg.  Returns the
    ffmpeg program for ``.mp4``.  Checked before any work."""
    from .core.schema import path_problem

    if out.suffix.lower() not in FORMATS:
        raise AnimateError(f"-o: {out}: the format is chosen by the extension: .gif or .mp4")
    problem = path_problem(str(out))
    if problem:
        raise AnimateError(f"-o: {problem}")
    if out.suffix.lower() != ".mp4":
        return None
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        raise AnimateError("writing .mp4 needs the ffmpeg program, which is not on PATH "
                           "(apt install ffmpeg); .gif needs nothing more")
    return ffmpeg


def _limits(q: np.ndarray, poses: np.ndarray, law: LawParams, margin: float = 0.08):
    pts = [q.reshape(-1, 2), poses[..., :2].reshape(-1, 2), circle_points(law.target, law.circle_radius, 32)]
    for o, r in zip(law.obstacle_centers, law.obstacle_radii):
        pts.append(circle_points(o, r, 32))
    pts = np.concatenate(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 1e-3) * (1 + margin)
    return (centre[0] - half, centre[0] + half), (centre[1] - half, centre[1] + half)


def animate_run(output, times, poses, names, law: LawParams, *, min_clearance: float = 0.0, fps: float = 10.0,
                speed: float = 2.0, size: int = 480, title: str = "",
                progress: Callable | None = None) -> Animation:
    """Write the animation of a run to ``output`` (``.gif`` or ``.mp4``).

    ``times (T,)`` s, ``poses (T, n, 3)`` robot poses (m, m, rad) at those times,
    ``names`` the robots; ``law`` gives the target, circle, obstacles and ``d``;
    ``size``: frame width and height in pixels (even); ``progress(done, total, text)``.
    Raises :class:`AnimateError` (one line) for an unknown format, a missing ffmpeg or a
    bad number, ``RuntimeError`` if matplotlib is missing."""
    out = Path(output)
    ffmpeg = check_output(out)
    if not (isinstance(size, int) and 64 <= size <= MAX_SIZE):
        raise AnimateError(f"--size: must be an integer from 64 to {MAX_SIZE} (got {size})")
    size += size % 2  # video encoders want even sizes
    times = np.asarray(times, dtype=float)
    poses = np.asarray(poses, dtype=float)
    n = len(names)
    if times.ndim != 1 or not times.size or poses.shape != (times.size, n, 3):
        raise AnimateError(f"poses: expected shape (T, n, 3) = ({times.size}, {n}, 3), got {poses.shape}")
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.patches import Circle
    except ImportError:
        raise RuntimeError("animate needs matplotlib: pip install matplotlib") from None
    from PIL import Image

    ft, idx = frame_times(times, fps, speed)
    if ffmpeg is None:  # a GIF's frames are all held until it is written
        from .core.memory import check_fits

        check_fits(len(ft) * size * size * GIF_BYTES_PER_PIXEL, "--size",
                   f"animate: {len(ft)} frames of {size}x{size}", remedy="lower --size or --fps, or raise --speed")
    q = control_point(poses, law.control_point_offset)
    colours = [robot_colour(r, i) for i, r in enumerate(names)]
    dpi = 100
    fig = Figure(figsize=(size / dpi, size / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))  # the plane fills the frame: pixels map linearly
    (x0, x1), (y0, y1) = _limits(q, poses, law)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_axis_off()
    ax.grid(False)
    fig.patch.set_facecolor("white")
    span = x1 - x0
    # the scene
    for j, (o, r) in enumerate(zip(law.obstacle_centers, law.obstacle_radii)):
        ax.plot(*side_line(law, j, span).T, color="0.75", lw=0.8, ls=":", zorder=1)
        ax.add_patch(Circle(o, r, facecolor="0.80", edgecolor="0.35", lw=1.0, zorder=2))
        if min_clearance > 0:
            ax.add_patch(Circle(o, r + min_clearance, fill=False, edgecolor="0.55", ls=":", lw=0.8, zorder=2))
    ax.add_patch(Circle(law.target, law.circle_radius, fill=False, edgecolor="k", ls="--", lw=1.0, zorder=3))
    ax.plot(*law.target, marker="+", ms=9, mew=1.5, color="k", zorder=3)
    # the robots
    trails = [ax.plot([], [], color=c, lw=1.2, alpha=0.55, zorder=4)[0] for c in colours]
    heads = [ax.plot([], [], color=c, lw=2.0, solid_capstyle="round", zorder=6)[0] for c in colours]
    bodies = [ax.plot([], [], marker="o", ms=7, color=c, mec="k", mew=0.6, ls="none", zorder=7, label=r)[0]
              for c, r in zip(colours, names)]
    points = [ax.plot([], [], marker="o", ms=2.5, color="k", ls="none", zorder=8)[0] for _ in colours]
    stamp = ax.text(0.02, 0.98, "", transform=ax.transAxes, ha="left", va="top", fontsize=11,
                    family="monospace", zorder=9, bbox=dict(facecolor="white", edgecolor="none", alpha=0.8))
    if n <= 12:
        ax.legend(handles=bodies, loc="lower left", fontsize=7, framealpha=0.85, ncol=2 if n > 6 else 1)
    if title:
        ax.text(0.98, 0.02, title, transform=ax.transAxes, ha="right", va="bottom", fontsize=8, color="0.3",
                zorder=9)
    head_len = 0.045 * span

    def to_pixel(x: float, y: float) -> tuple[float, float]:
        return (x - x0) / (x1 - x0) * size, (y1 - y) / (y1 - y0) * size

    with written_beside(out, out.suffix) as part:  # an existing file is replaced whole or kept
        writer = None
        frames: list = []
        try:
            if ffmpeg is not None:
                writer = subprocess.Popen(
                    [ffmpeg, "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{size}x{size}",
                     "-r", f"{fps:g}", "-i", "-", "-an", "-c:v", "libx264", "-pix_fmt", "yuv420p", part],
                    stdin=subprocess.PIPE, stderr=subprocess.PIPE)
            for f, (t, k) in enumerate(zip(ft, idx)):
                for i in range(n):
                    trails[i].set_data(q[: k + 1, i, 0], q[: k + 1, i, 1])
                    x, y, th = poses[k, i]
                    heads[i].set_data([x, x + head_len * np.cos(th)], [y, y + head_len * np.sin(th)])
                    bodies[i].set_data([x], [y])
                    points[i].set_data([q[k, i, 0]], [q[k, i, 1]])
                stamp.set_text(f"t = {t:.2f} s")
                canvas.draw()
                rgb = np.asarray(canvas.buffer_rgba())[..., :3]
                if writer is not None:
                    try:
                        writer.stdin.write(np.ascontiguousarray(rgb).tobytes())
                    except BrokenPipeError:  # ffmpeg stopped: say why
                        err = writer.stderr.read().decode(errors="replace").strip()
                        why = err.splitlines()[-1] if err else "it stopped reading"
                        raise AnimateError(f"ffmpeg failed: {why}") from None
                else:
                    frames.append(Image.fromarray(rgb.copy()))
                if progress is not None:
                    progress(f + 1, len(ft), f"frame {f + 1}/{len(ft)}")
            if writer is not None:
                writer.stdin.close()
                err = writer.stderr.read().decode(errors="replace").strip()
                if writer.wait() != 0:
                    why = err.splitlines()[-1] if err else f"exit code {writer.returncode}"
                    raise AnimateError(f"ffmpeg failed: {why}")
            else:
                # one palette for every frame (from the last one, which holds every colour), no dithering
                palette = frames[-1].quantize(colors=255, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
                pal = [fr.quantize(palette=palette, dither=Image.Dither.NONE) for fr in frames]
                pal[0].save(part, format="GIF", save_all=True, append_images=pal[1:],
                            duration=int(round(1000 / fps)), loop=0, optimize=False)
        finally:
            if writer is not None and writer.poll() is None:
                writer.kill()
                writer.wait()
    return Animation(out, ft, idx, size, size, to_pixel)
