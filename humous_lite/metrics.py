"""Motion quality metrics used across the package (the control metrics arrive with spatial control).

Foot skating follows OmniControl, which inherits it from GMD (see ``foot_skating_ratio``).
"""
from __future__ import annotations

import numpy as np

from .skeleton import TOE_JOINTS

FPS = 20


def foot_skating_ratio(joints: np.ndarray, lengths=None, height_threshold: float = 0.05,
                       speed_threshold: float = 0.5) -> float:
    """OmniControl's foot-skating ratio of global joints ``(N, 22, 3)`` or ``(B, N, 22, 3)``.

    For the toe joints 10 and 11 and every frame pair (t, t+1): horizontal speed v_t (m/s) and its
    centred 5-frame mean (zero padding outside the clip); a frame skates when, for either foot, the toe
    is below ``height_threshold`` in both frames and both v_t and its mean exceed ``speed_threshold``.
    Returns the fraction of skating frame pairs, averaged over the batch. ``lengths (B,)`` restricts each
    clip to its real frames (OmniControl itself evaluates the padded 196-frame tensor).
    """
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim == 3:
        j = j[None]
    if j.ndim != 4 or j.shape[2:] != (22, 3):
        raise ValueError(f"joints: expected (N, 22, 3) or (B, N, 22, 3), got {np.shape(joints)}")
    lengths = [j.shape[1]] * j.shape[0] if lengths is None else list(lengths)
    ratios = []
    for b, n in enumerate(lengths):
        toes = j[b, :n][:, list(TOE_JOINTS)]  # (n, 2, 3)
        v = np.linalg.norm(toes[1:, :, [0, 2]] - toes[:-1, :, [0, 2]], axis=-1) * FPS  # (n-1, 2)
        kernel = np.ones(5) / 5
        v_mean = np.stack([np.convolve(v[:, f], kernel, mode="same") for f in range(2)], -1)
        low = (toes[:-1, :, 1] < height_threshold) & (toes[1:, :, 1] < height_threshold)
        skate = low & (v > speed_threshold) & (v_mean > speed_threshold)
        ratios.append(skate.any(-1).sum() / max(n - 1, 1))
    return float(np.mean(ratios))
