"""A pythreejs 3D player for one or several motions side by side.

The animation lives in the browser: every joint is a sphere and every bone a cylinder, driven by
three.js keyframe tracks (``AnimationClip`` played by an ``AnimationAction``). So the player keeps
playing in an executed notebook exported to HTML, with no kernel. A time slider is linked to the
action in the browser as well (``jslink``), so scrubbing works without a kernel too.

Facts that shaped it (pythreejs 2.4.2, JupyterLab 4, ipywidgets 8.1): directional, point and spot
lights log "Error setting state" in the browser, so only hemisphere and ambient lights are used;
``OrbitControls(target=...)`` is ignored on first render, so the content is centred at the origin
instead of moving the target.
"""
from __future__ import annotations

import io
import os

import numpy as np

from ..checks import as_int, finite_number
from ..skeleton import FPS, KINEMATIC_CHAINS, PARENTS
from .static import CHAIN_COLORS, _check, check_hints, plot_frame_strip, plot_trajectory

HINT_COLOR = "#e377c2"


def _as_list(motions):
    """The motions as ``(N, 22, 3)`` float64 arrays, and the titles of a dict (else None)."""
    titles = None
    if isinstance(motions, dict):
        titles = [str(t) for t in motions]
        items = [(f"motions[{t!r}]", m) for t, m in motions.items()]
    elif isinstance(motions, np.ndarray) or hasattr(motions, "detach"):
        items = [("motions[0]", motions)]
    elif isinstance(motions, (list, tuple)):
        items = [(f"motions[{k}]", m) for k, m in enumerate(motions)]
    else:
        raise ValueError(f"motions: expected an (N, 22, 3) array, a list of them or a dict title -> array, "
                         f"got {type(motions).__name__}")
    out = [_check(m, name, "global joints of shape (N, 22, 3)") for name, m in items]
    if not out:
        raise ValueError("motions: expected at least one motion")
    return out, titles


def _bone_color():
    color = {}
    for chain, c in zip(KINEMATIC_CHAINS, CHAIN_COLORS):
        for j in chain[1:]:
            color[j] = c
    return color


def _quat_from_y(d: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) that turn +Y onto the unit directions ``d (..., 3)`` (three.js order)."""
    y = np.array([0.0, 1.0, 0.0])
    axis = np.cross(y, d)
    w = 1.0 + d[..., 1:2]
    q = np.concatenate([axis, w], -1)
    bad = w[..., 0] < 1e-8  # d == -Y: turn half a circle about x
    q[bad] = [1.0, 0.0, 0.0, 0.0]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def layout_offsets(motions: list[np.ndarray], spacing: float) -> list[np.ndarray]:
    """xz offsets that place the motions side by side along x, the whole group centred at the origin."""
    widths = []
    for m in motions:
        lo, hi = m[..., 0].min(), m[..., 0].max()
        widths.append((lo, hi))
    offsets, cursor = [], 0.0
    for lo, hi in widths:
        offsets.append(cursor - lo)
        cursor += (hi - lo) + spacing
    total = cursor - spacing
    all_z = np.concatenate([m[..., 2].ravel() for m in motions])
    zc = 0.5 * (all_z.min() + all_z.max())
    return [np.array([o - total / 2, 0.0, -zc]) for o in offsets]


def build_player(motions, titles=None, hints=None, trajectories=True, fps: int = FPS, spacing: float = 0.8,
                 width: int = 720, height: int = 420, loop: bool = True, side_by_side: bool = True,
                 extra_objects=(), extent: float | None = None, grid: bool = True, strip: bool | None = None):
    """Build the widgets; returns ``(box, parts)`` where ``parts`` exposes the scene, clip, action, slider.

    Args:
        motions: ``(N, 22, 3)`` array (numpy or torch), a list of them, or a dict title -> array.
        titles: labels shown above the player, one per motion.
        hints: optional, one per motion (or None entries): ``(positions (N, 22, 3), mask (N, 22))``;
            each masked entry is drawn as a pink sphere at its global position.
        trajectories: draw the pelvis path of each motion on the floor.
        side_by_side: place the motions next to each other, centred at the origin; ``False`` keeps
            their own coordinates (motions inside a scene, see :mod:`humous_lite.viz.scene_view`).
        extra_objects: further pythreejs objects for the scene (furniture, paths).
        extent: size of the view in metres (default: from the motions).
        strip: add a matplotlib frame strip of each motion under the player (a PNG in the widget, which
            survives printing and static exports where the WebGL canvas does not). Default: on, unless the
            environment variable ``HUMOUS_PRINT_STRIP`` is "0".
    """
    import ipywidgets as W  # optional: widgets, in a notebook only
    import pythreejs as p3  # optional: widgets, in a notebook only

    motions, dict_titles = _as_list(motions)
    if titles is not None and (isinstance(titles, (str, bytes, dict)) or not isinstance(titles, (list, tuple))):
        raise ValueError(f"titles: expected a list of {len(motions)} titles (one per motion), got {type(titles).__name__} "
                         f"{titles!r:.60}")
    titles = titles or dict_titles
    if titles is not None and len(titles) != len(motions):
        raise ValueError(f"titles: expected {len(motions)} titles (one per motion), got {len(titles)}")
    fps = as_int(fps, "fps", minimum=1)
    spacing = finite_number(spacing, "spacing")
    width, height = as_int(width, "width", minimum=1), as_int(height, "height", minimum=1)
    if extent is not None and not finite_number(extent, "extent") > 0:
        raise ValueError(f"extent: expected a positive number of metres, got {extent!r}")
    if hints is not None:
        if isinstance(hints, (str, bytes, dict)) or not isinstance(hints, (list, tuple)) or len(hints) != len(motions):
            raise ValueError(f"hints: expected a list of {len(motions)} entries (one per motion, None allowed), got "
                             f"{len(hints) if isinstance(hints, (list, tuple)) else type(hints).__name__}")
        hints = [check_hints(h, m.shape, f"hints[{k}]") for k, (h, m) in enumerate(zip(hints, motions))]
    offsets = layout_offsets(motions, spacing) if side_by_side else [np.zeros(3) for _ in motions]
    n_frames = max(len(m) for m in motions)
    times = np.arange(n_frames, dtype=np.float32) / fps

    sphere = p3.SphereBufferGeometry(radius=0.035, widthSegments=10, heightSegments=8)
    cylinder = p3.CylinderBufferGeometry(radiusTop=0.02, radiusBottom=0.02, height=1.0, radialSegments=8)
    joint_mat = p3.MeshLambertMaterial(color="#222222")
    bone_mats = {c: p3.MeshLambertMaterial(color=c) for c in CHAIN_COLORS}
    bone_color = _bone_color()

    objects, tracks = [], []
    for k, (m, off) in enumerate(zip(motions, offsets)):
        # hold the last frame of shorter motions so that all loop together
        m = np.concatenate([m, np.repeat(m[-1:], n_frames - len(m), axis=0)]) + off
        for j in range(22):
            name = f"m{k}_j{j}"
            objects.append(p3.Mesh(sphere, joint_mat, name=name, position=tuple(m[0, j])))
            tracks.append(p3.VectorKeyframeTrack(name=f"{name}.position", times=times,
                                                 values=m[:, j].astype(np.float32).ravel()))
        for j in range(1, 22):
            a, b = m[:, PARENTS[j]], m[:, j]
            vec = b - a
            length = np.linalg.norm(vec, axis=-1, keepdims=True)
            quat = _quat_from_y(vec / np.maximum(length, 1e-9))
            name = f"m{k}_b{j}"
            objects.append(p3.Mesh(cylinder, bone_mats[bone_color[j]], name=name, position=tuple((0.5 * (a + b))[0]),
                                   quaternion=tuple(quat[0]), scale=(1.0, float(length[0, 0]), 1.0)))
            tracks.append(p3.VectorKeyframeTrack(name=f"{name}.position", times=times,
                                                 values=(0.5 * (a + b)).astype(np.float32).ravel()))
            tracks.append(p3.QuaternionKeyframeTrack(name=f"{name}.quaternion", times=times,
                                                     values=quat.astype(np.float32).ravel()))
            if np.ptp(length) > 1e-3:  # bones that change length (model outputs) also need a scale track
                scale = np.concatenate([np.ones_like(length), length, np.ones_like(length)], -1)
                tracks.append(p3.VectorKeyframeTrack(name=f"{name}.scale", times=times,
                                                     values=scale.astype(np.float32).ravel()))
        if trajectories:
            path = m[:, 0].copy()
            path[:, 1] = 0.005
            geom = p3.BufferGeometry(attributes={"position": p3.BufferAttribute(path.astype(np.float32), normalized=False)})
            objects.append(p3.Line(geom, p3.LineBasicMaterial(color="#333333")))
        if hints is not None and hints[k] is not None:
            pos, mask = hints[k]
            hint_geom = p3.SphereBufferGeometry(radius=0.05, widthSegments=10, heightSegments=8)
            hint_mat = p3.MeshLambertMaterial(color=HINT_COLOR, transparent=True, opacity=0.7)
            for point in pos[mask.astype(bool)] + off:
                objects.append(p3.Mesh(hint_geom, hint_mat, position=tuple(float(v) for v in point)))

    if extent is None:
        extent = max(4.0, float(np.max([np.abs(np.asarray(m)[..., [0, 2]] + off[[0, 2]]).max() for m, off in zip(motions, offsets)])) * 2 + 1)
    helpers = [p3.GridHelper(size=float(np.ceil(extent)), divisions=int(np.ceil(extent)) * 2, colorCenterLine="#888888",
                             colorGrid="#cccccc")] if grid else []
    lights = [p3.AmbientLight(color="#ffffff", intensity=0.55),
              p3.HemisphereLight(skyColor="#ffffff", groundColor="#888888", intensity=0.65)]
    scene = p3.Scene(children=objects + list(extra_objects) + helpers + lights, background="#f4f4f4")
    camera = p3.PerspectiveCamera(position=(0.0, 1.6 + 0.15 * extent, 1.5 + 0.6 * extent), up=(0, 1, 0), fov=45,
                                  aspect=width / height, children=[])
    controls = p3.OrbitControls(controlling=camera)
    renderer = p3.Renderer(camera=camera, scene=scene, controls=[controls], width=width, height=height, antialias=True)

    clip = p3.AnimationClip(tracks=tracks, duration=float(times[-1]) if n_frames > 1 else 0.0)
    mixer = p3.AnimationMixer(scene)
    action = p3.AnimationAction(mixer, clip, scene, loop="LoopRepeat" if loop else "LoopOnce")
    slider = W.FloatSlider(value=0.0, min=0.0, max=float(times[-1]), step=1.0 / fps, description="time (s)",
                           readout_format=".2f", continuous_update=True, layout=W.Layout(width=f"{width}px"))
    W.jslink((slider, "value"), (action, "time"))
    header = []
    if titles:
        header = [W.HTML(" &nbsp;|&nbsp; ".join(f"<b>{t}</b>" for t in titles))]
    strip = os.environ.get("HUMOUS_PRINT_STRIP", "1") != "0" if strip is None else strip
    box = W.VBox(header + [renderer, action, slider] + ([_strip_image(motions, titles, hints)] if strip else []))
    parts = {"scene": scene, "renderer": renderer, "clip": clip, "action": action, "slider": slider,
             "offsets": offsets, "tracks": tracks, "camera": camera}
    return box, parts


def _strip_image(motions, titles, hints):
    """A PNG image widget of every motion's frame strip, stacked (for print)."""

    import ipywidgets as W  # optional: widgets, in a notebook only
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # optional: only when a figure is drawn
    from matplotlib.figure import Figure  # optional: only when a figure is drawn

    fig = Figure(figsize=(9, 1.7 * len(motions)), dpi=60)   # not pyplot: the notebook shows only the widget
    FigureCanvasAgg(fig)
    for k, (m, ax) in enumerate(zip(motions, fig.subplots(len(motions), 1, squeeze=False)[:, 0])):
        plot_frame_strip(np.asarray(m), ax=ax, title=titles[k] if titles else None,
                         hints=hints[k] if hints is not None else None)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return W.Image(value=buf.getvalue(), format="png", layout=W.Layout(max_width="720px"))


def show_motion(motions, backend: str = "auto", **kwargs):
    """Show motions: the 3D player (``backend="three"``) or a static matplotlib figure (``"mpl"``).

    ``"auto"`` uses the player unless the environment variable ``HUMOUS_VIZ=mpl`` asks for figures
    (handy for static documentation). Returns the widget or the figure, for the notebook to display.
    """

    if backend == "auto":
        backend = os.environ.get("HUMOUS_VIZ", "three")
    if backend not in ("three", "mpl"):
        raise ValueError(f"backend: expected 'auto', 'three' or 'mpl', got {backend!r}")
    if backend == "three":
        return build_player(motions, **kwargs)[0]
    import matplotlib.pyplot as plt  # optional: only when a figure is drawn

    items, dict_titles = _as_list(motions)
    titles = kwargs.get("titles") or dict_titles or [f"motion {k}" for k in range(len(items))]
    fig, axes = plt.subplots(len(items), 2, figsize=(13, 3.2 * len(items)), squeeze=False,
                             gridspec_kw={"width_ratios": [4, 1]})
    for k, m in enumerate(items):
        plot_frame_strip(m, ax=axes[k, 0], title=titles[k])
        plot_trajectory(m, ax=axes[k, 1])
    fig.tight_layout()
    return fig
