"""A motion as a video file: a stick figure in 3D, one image per frame, written as GIF (always) or MP4 (with ffmpeg).

For handouts, slides and bug reports, where a notebook's interactive player cannot go. The camera looks
at the motion's bounding box from a fixed angle; the floor is drawn at y = 0 and hint targets, when given,
as magenta crosses on the frames they constrain.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..checks import as_int, finite_number
from ..export import output_path
from ..skeleton import FPS, KINEMATIC_CHAINS
from .static import CHAIN_COLORS, _check, check_hints

MAX_PIXELS = 4096  # the side of a frame, size * dpi
MAX_FPS = 100      # a GIF stores frame times in hundredths of a second


def save_animation(joints, path, fps: int = FPS, hints=None, elev: float = 15.0, azim: float = -60.0,
                   size: float = 4.0, dpi: int = 80) -> Path:
    """Write global joints ``(N, 22, 3)`` (metres, y up) as ``path`` (``.gif``, or ``.mp4`` when ffmpeg is installed).

    ``hints``: optional ``(positions (N, 22, 3), mask (N, 22))`` or a one-motion ``Hint``, finite everywhere.
    Written to a temporary file, then renamed."""
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter  # optional: only when a figure is drawn
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # optional: only when a figure is drawn
    from matplotlib.figure import Figure  # optional: only when a figure is drawn


    j = _check(joints)
    path = output_path(path, (".gif", ".mp4"))
    suffix = path.suffix.lower()
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ValueError("path: an .mp4 needs ffmpeg on the PATH, which is not installed here; write a .gif instead")
    fps = as_int(fps, "fps", minimum=1)
    if fps > MAX_FPS:
        raise ValueError(f"fps: expected at most {MAX_FPS} frames per second (a GIF counts in hundredths of a second), got {fps}")
    hints = check_hints(hints, j.shape)
    if hints is not None:
        pos, mask = hints
    elev, azim = finite_number(elev, "elev"), finite_number(azim, "azim")
    dpi = as_int(dpi, "dpi", minimum=1)
    size = finite_number(size, "size")
    if not 0 < size * dpi <= MAX_PIXELS:
        raise ValueError(f"size: expected inches > 0 with size * dpi at most {MAX_PIXELS} pixels, got {size} "
                         f"(at dpi {dpi}: {size * dpi:g} pixels)")

    # a Figure of its own (not pyplot): nothing is shown in a notebook, no global backend is touched
    fig = Figure(figsize=(size, size), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    lo, hi = j.reshape(-1, 3).min(0), j.reshape(-1, 3).max(0)
    centre, half = (lo + hi) / 2, max((hi - lo).max() / 2, 1.0)
    # matplotlib's z axis is up: plot (x, z, y)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[2] - half, centre[2] + half)
    ax.set_zlim(0.0, 2 * half)
    ax.view_init(elev=elev, azim=azim)
    ax.set_box_aspect((1, 1, 1))
    ax.set_axis_off()
    gx, gz = np.meshgrid(np.linspace(centre[0] - half, centre[0] + half, 9), np.linspace(centre[2] - half, centre[2] + half, 9))
    ax.plot_wireframe(gx, gz, np.zeros_like(gx), color="0.85", lw=0.5)
    lines = [ax.plot([], [], [], color=c, lw=2)[0] for c in CHAIN_COLORS]
    crosses = ax.plot([], [], [], "x", color="m", ms=8)[0]
    title = ax.set_title("", fontsize=9)

    def draw(f):
        for line, chain in zip(lines, KINEMATIC_CHAINS):
            p = j[f, list(chain)]
            line.set_data_3d(p[:, 0], p[:, 2], p[:, 1])
        if hints is not None and mask[f].any():
            p = pos[f][mask[f]]
            crosses.set_data_3d(p[:, 0], p[:, 2], p[:, 1])
        else:
            crosses.set_data_3d([], [], [])
        title.set_text(f"t = {f / fps:.2f} s")
        return [*lines, crosses, title]

    anim = FuncAnimation(fig, draw, frames=len(j), blit=False)
    writer = PillowWriter(fps=fps) if suffix == ".gif" else FFMpegWriter(fps=fps)
    with atomic_path(path) as tmp:      # the temporary name keeps the suffix, which picks the format
        anim.save(str(tmp), writer=writer)
    return path
