"""Matplotlib figures of motions: a strip of frames and a top-down trajectory. Always available and
self-contained (PNG), so they serve as the fallback wherever a 3D widget cannot render."""
from __future__ import annotations

import numpy as np

from ..checks import as_int, finite_number
from ..data.hints import DENSITIES
from ..export import short_repr, check_metres, real_array
from ..representation import facing_direction
from ..rotations import yaw_matrix
from ..skeleton import JOINT_NAMES, KINEMATIC_CHAINS

CHAIN_COLORS = ("#d62728", "#1f77b4", "#555555", "#ff7f0e", "#2ca02c")  # right leg, left leg, spine, right arm, left arm


def _check(joints, name: str = "joints", what: str = "(N, 22, 3)"):
    j = real_array(joints, name, f"global joints {what} in metres")
    if j.ndim != 3 or j.shape[1:] != (22, 3) or not len(j):
        raise ValueError(f"{name}: expected {what}, got {j.shape}")
    return check_metres(j, name)


def check_hints(hints, shape, name: str = "hints"):
    """``(positions, mask)`` as float64 ``shape`` and bool ``shape[:2]`` arrays, or None.

    ``hints``: None, a pair ``(positions (N, 22, 3), mask (N, 22))`` or a one-motion ``Hint``. Every position
    must be finite (NaN off the mask too) and within :data:`~humous_lite.export.MAX_METRES`."""
    if hints is None:
        return None
    want = f"(positions {tuple(shape)}, mask {tuple(shape[:2])})"
    if hasattr(hints, "positions") and hasattr(hints, "mask"):  # a Hint
        if hints.positions.ndim == 4:
            if len(hints.positions) != 1:
                raise ValueError(f"{name}: expected one motion's hint {want}, got a Hint of {len(hints.positions)} motions")
            hints = (hints.positions[0], hints.mask[0])
        else:
            hints = (hints.positions, hints.mask)
    if isinstance(hints, (str, bytes, dict)) or not isinstance(hints, (tuple, list)) or len(hints) != 2:
        raise ValueError(f"{name}: expected {want} or a Hint, got {type(hints).__name__}")
    pos = real_array(hints[0], f"{name}.positions", f"{tuple(shape)} metres")
    raw = hints[1].detach().cpu().numpy() if hasattr(hints[1], "detach") else np.asarray(hints[1])
    if raw.dtype.kind not in "biuf" or (raw.dtype.kind != "b" and not np.isin(raw, (0, 1)).all()):
        raise ValueError(f"{name}.mask: expected booleans (or 0 and 1), got dtype {raw.dtype}")
    mask = raw.astype(bool)
    if pos.shape != tuple(shape) or mask.shape != tuple(shape[:2]):
        raise ValueError(f"{name}: expected {want}, got {pos.shape} and {mask.shape}")
    bad = ~np.isfinite(pos).all(-1)
    if bad.any():
        f, k = np.argwhere(bad)[0]
        where = "on" if mask[f, k] else "off"
        raise ValueError(f"{name}.positions: expected finite metres, got NaN or infinite values at {int(bad.sum())} "
                         f"entries, the first at frame {f}, joint {k} ({JOINT_NAMES[k]}), {where} the mask")
    check_metres(pos, f"{name}.positions")
    return pos, mask


def _frames(frames, n: int) -> np.ndarray:
    f = real_array(frames, "frames", f"frame indices 0..{n - 1}")
    if f.ndim != 1 or not len(f) or not (f == np.round(f)).all() or f.min() < 0 or f.max() >= n:
        raise ValueError(f"frames: expected a list of frame indices 0..{n - 1}, got {short_repr(f.tolist())}")
    return f.astype(int)


def plot_frame_strip(joints, frames=None, n=6, ax=None, spacing=None, title=None, hints=None):
    """Side view of ``n`` frames laid out left to right (forward to the right, each frame turned to its own heading).

    joints: ``(N, 22, 3)``; frames: explicit frame indices; hints: optional ``(N, 22, 3)`` positions with a
    ``(N, 22)`` mask given as a tuple ``(positions, mask)``, drawn as crosses on the shown frames.
    """
    import matplotlib.pyplot as plt  # optional: only when a figure is drawn

    j = _check(joints)
    hints = check_hints(hints, j.shape)
    if frames is None:
        n = as_int(n, "n", minimum=1)
        frames = np.linspace(0, len(j) - 1, n).round().astype(int)
    else:
        frames = _frames(frames, len(j))
    if ax is None:
        _, ax = plt.subplots(figsize=(2.0 * len(frames), 3.2))
    spacing = 0.9 if spacing is None else finite_number(spacing, "spacing")

    for k, f in enumerate(frames):
        # each frame in its own heading frame, so the strip always shows the body's side profile
        fwd = facing_direction(j[f])
        turn = yaw_matrix(np.arctan2(fwd[0], fwd[2]))
        origin = np.array([j[f, 0, 0], 0.0, j[f, 0, 2]])
        pose = (j[f] - origin) @ turn
        # project on the plane facing the camera: x to the right, y up, using z as depth
        for chain, color in zip(KINEMATIC_CHAINS, CHAIN_COLORS):
            ax.plot(pose[list(chain), 2] + k * spacing, pose[list(chain), 1], color=color, lw=2)
        ax.scatter(pose[:, 2] + k * spacing, pose[:, 1], s=6, color="k", zorder=3)
        if hints is not None:
            pos, mask = hints
            sel = mask[f]
            if sel.any():
                hp = (pos[f][sel] - origin) @ turn
                ax.scatter(hp[:, 2] + k * spacing, hp[:, 1], marker="x", s=60, color="m", zorder=4)
        ax.text(k * spacing, -0.12, f"t={f / 20:.1f}s", ha="center", fontsize=8)
    ax.axhline(0.0, color="0.6", lw=1)
    ax.set_aspect("equal")
    ax.set_ylim(-0.2, 2.0)
    ax.axis("off")
    if title:
        ax.set_title(title)
    return ax


def plot_trajectory(joints, ax=None, joints_to_plot=(0, 10, 11), title=None, hints=None, label=None):
    """Top-down (x-z) paths of some joints; the start is marked with a circle and the facing with an arrow."""
    import matplotlib.pyplot as plt  # optional: only when a figure is drawn

    j = _check(joints)
    hints = check_hints(hints, j.shape)
    if isinstance(joints_to_plot, (str, bytes)) or not all(
            isinstance(i, (int, np.integer)) and not isinstance(i, bool) and 0 <= i < 22 for i in np.atleast_1d(joints_to_plot)):
        raise ValueError(f"joints_to_plot: expected joint indices 0..21, got {joints_to_plot!r}")
    if ax is None:
        _, ax = plt.subplots(figsize=(4, 4))
    styles = {0: dict(color="k", lw=2), 10: dict(color="#1f77b4", lw=0.8), 11: dict(color="#d62728", lw=0.8),
              15: dict(color="0.4", lw=1), 20: dict(color="#2ca02c", lw=1), 21: dict(color="#ff7f0e", lw=1)}
    for idx in np.atleast_1d(joints_to_plot).tolist():
        ax.plot(j[:, idx, 0], j[:, idx, 2], label=label if idx == 0 and label else None, **styles.get(idx, {}))
    ax.plot(j[0, 0, 0], j[0, 0, 2], "o", color="g")
    if hints is not None:
        pos, sel = hints
        ax.scatter(pos[..., 0][sel], pos[..., 2][sel], marker="x", color="m", s=40)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, left)")
    ax.set_ylabel("z (m, forward)")
    if title:
        ax.set_title(title)
    return ax


def plot_against_hint(motions: dict, hints, axes=None, title=None):
    """Each motion's constrained joints against the hint, as two panels: top-down (x-z) paths with a grey
    segment from every hint point to where the joint is at that frame, and each joint's height against
    the frame. ``motions``: ``{label: joints (N, 22, 3)}`` (one clip, padding cut, lengths may differ);
    ``hints``: ``(positions (N, 22, 3), mask (N, 22))`` or a one-motion ``Hint``, at the longest clip's N.
    The legend gives each motion's mean distance at the hint (cm), the figure's own average error.
    Returns the two axes."""
    import matplotlib.pyplot as plt  # optional: only when a figure is drawn

    if not isinstance(motions, dict) or not motions:
        raise ValueError(f"motions: expected a non-empty dict of label -> joints (N, 22, 3), got {short_repr(motions)}")
    clips = {str(k): _check(v, f"motions[{k!r}]") for k, v in motions.items()}
    n = max(len(c) for c in clips.values())
    if hints is None:
        raise ValueError(f"hints: expected (positions ({n}, 22, 3), mask ({n}, 22)) or a one-motion Hint, got None")
    pos, mask = check_hints(hints, (n, 22, 3))
    controlled = np.flatnonzero(mask.any(0))
    if not len(controlled):
        raise ValueError("hints: expected at least one constrained entry, got an empty mask")
    made = axes is None
    if made:
        _, axes = plt.subplots(1, 2, figsize=(10, 3.6), gridspec_kw={"width_ratios": [1, 1.6]})
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for c, (label, j) in enumerate(clips.items()):
        on = mask[:len(j)]
        frames, joint_ids = np.nonzero(on)
        err = np.linalg.norm(j[frames, joint_ids] - pos[frames, joint_ids], axis=-1)
        colour = colors[c % len(colors)]
        for k in controlled:
            distance = f"{err.mean() * 100:.1f} cm" if len(err) else f"no hint within its {len(j)} frames"
            axes[0].plot(j[:, k, 0], j[:, k, 2], color=colour, lw=1.2, label=f"{label}: {distance}" if k == controlled[0] else None)
            axes[1].plot(np.arange(len(j)), j[:, k, 1], color=colour, lw=1.2)
        for f, k in zip(frames, joint_ids):
            axes[0].plot([pos[f, k, 0], j[f, k, 0]], [pos[f, k, 2], j[f, k, 2]], color="0.6", lw=0.6, zorder=1)
    f, k = np.nonzero(mask)
    for ax, (x, y) in zip(axes, ((pos[f, k, 0], pos[f, k, 2]), (f, pos[f, k, 1]))):
        ax.scatter(x, y, marker="x", color="deeppink", s=30, zorder=3, label="hint" if ax is axes[0] else None)
    names = ", ".join(JOINT_NAMES[i] for i in controlled)
    axes[0].set_aspect("equal", adjustable="datalim")
    axes[0].set_xlabel("x (m)"); axes[0].set_ylabel("z (m)"); axes[0].set_title(f"top down: {names}", fontsize=9)
    axes[1].set_xlabel("frame"); axes[1].set_ylabel("height y (m)"); axes[1].set_title("height against frame", fontsize=9)
    axes[0].legend(fontsize=7, title="distance at the hint", title_fontsize=7)
    if title:
        axes[0].figure.suptitle(title, fontsize=10)
    if made:
        axes[0].figure.tight_layout()
    return axes


def plot_by_density(series: dict, band: str | None = None, ax=None, ylabel: str = "average error (m)", title=None):
    """A metric against keyframe density, one line per method with its 95 % interval as error bars;
    ``band``: the label of a reference series (e.g. the text-only model) drawn as a shaded band instead, so
    a method below it beats the reference at that density. ``series``: ``{label: {density: (value, lo, hi)}}``
    (densities 1, 2, 5 are keyframes, 25 and 100 per cent of the frames). Returns the axes."""
    import matplotlib.pyplot as plt  # optional: only when a figure is drawn

    if not isinstance(series, dict) or not series:
        raise ValueError(f"series: expected a non-empty dict of label -> {{density: (value, lo, hi)}}, got {short_repr(series)}")
    if band is not None and band not in series:
        raise ValueError(f"band: expected one of the series' labels {sorted(series)}, got {band!r}")
    for label, s in series.items():
        if not isinstance(s, dict) or not s:
            raise ValueError(f"series[{label!r}]: expected a non-empty dict of density -> (value, lo, hi), got {short_repr(s)}")
        for d, v in s.items():
            if isinstance(d, bool) or not isinstance(d, (int, np.integer, str)) or str(d) not in {str(x) for x in DENSITIES}:
                raise ValueError(f"series[{label!r}]: expected densities among {DENSITIES}, got {d!r}")
            a = real_array(v, f"series[{label!r}][{d!r}]", "(value, lo, hi)")
            if a.shape != (3,) or not np.isfinite(a).all() or not a[1] <= a[0] <= a[2]:
                raise ValueError(f"series[{label!r}][{d!r}]: expected finite (value, lo, hi) with lo <= value <= hi, got {short_repr(v)}")
    densities = sorted({int(d) for s in series.values() for d in s})
    made = ax is None
    if made:
        _, ax = plt.subplots(figsize=(6, 3.6))
    x_of = {d: i for i, d in enumerate(densities)}
    for label, s in series.items():
        ds = sorted(s, key=int)
        x = [x_of[int(d)] for d in ds]
        v, lo, hi = (np.array([s[d][i] for d in ds], dtype=float) for i in range(3))
        if label == band:
            ax.fill_between(x, lo, hi, color="0.85", label=f"{label} (95 % interval)")
            ax.plot(x, v, color="0.45", ls="--", lw=1)
        else:
            ax.errorbar(np.array(x) + 0.06 * (list(series).index(label) - len(series) / 2), v, yerr=[v - lo, hi - v],
                        marker="o", capsize=3, label=label)
    ax.set_xticks(range(len(densities)), [f"{d} kf" if d < 25 else f"{d} %" for d in densities])
    ax.set_xlabel("keyframe density"); ax.set_ylabel(ylabel)
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title, fontsize=10)
    if made:
        ax.figure.tight_layout()
    return ax
