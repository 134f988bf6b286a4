"""Matplotlib figures of motions: a strip of frames and a top-down trajectory. Always available and
self-contained (PNG), so they serve as the fallback wherever a 3D widget cannot render."""
from __future__ import annotations

import numpy as np

from ..representation import facing_direction
from ..rotations import yaw_matrix
from ..skeleton import KINEMATIC_CHAINS

CHAIN_COLORS = ("#d62728", "#1f77b4", "#555555", "#ff7f0e", "#2ca02c")  # right leg, left leg, spine, right arm, left arm


def _check(joints):
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3):
        raise ValueError(f"joints: expected (N, 22, 3), got {j.shape}")
    return j


def plot_frame_strip(joints, frames=None, n=6, ax=None, spacing=None, title=None, hints=None):
    """Side view of ``n`` frames laid out left to right (forward to the right, each frame turned to its own heading).

    joints: ``(N, 22, 3)``; frames: explicit frame indices; hints: optional ``(N, 22, 3)`` positions with a
    ``(N, 22)`` mask given as a tuple ``(positions, mask)``, drawn as crosses on the shown frames.
    """
    import matplotlib.pyplot as plt  # optional: only when a figure is drawn

    j = _check(joints)
    frames = np.linspace(0, len(j) - 1, n).round().astype(int) if frames is None else np.asarray(frames)
    if ax is None:
        _, ax = plt.subplots(figsize=(2.0 * len(frames), 3.2))
    spacing = 0.9 if spacing is None else spacing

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
            sel = np.asarray(mask)[f]
            if sel.any():
                hp = (np.asarray(pos)[f][sel] - origin) @ turn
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
    if ax is None:
        _, ax = plt.subplots(figsize=(4, 4))
    styles = {0: dict(color="k", lw=2), 10: dict(color="#1f77b4", lw=0.8), 11: dict(color="#d62728", lw=0.8),
              15: dict(color="0.4", lw=1), 20: dict(color="#2ca02c", lw=1), 21: dict(color="#ff7f0e", lw=1)}
    for idx in joints_to_plot:
        ax.plot(j[:, idx, 0], j[:, idx, 2], label=label if idx == 0 and label else None, **styles.get(idx, {}))
    ax.plot(j[0, 0, 0], j[0, 0, 2], "o", color="g")
    if hints is not None:
        pos, mask = hints
        sel = np.asarray(mask)
        ax.scatter(np.asarray(pos)[..., 0][sel], np.asarray(pos)[..., 2][sel], marker="x", color="m", s=40)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, left)")
    ax.set_ylabel("z (m, forward)")
    if title:
        ax.set_title(title)
    return ax
