"""Motion quality and control metrics, with OmniControl's definitions (it inherits them from GMD).

Control metrics compare generated global joints with a hint at its constrained entries (keyframe-joint
pairs). Per entry the distance d = ||p_gen - p_hint|| (metres). Per sample: trajectory error = 1 if any
d exceeds the threshold (a strict, all-or-nothing score); location error = share of entries above it;
average error = mean d. Each is averaged over samples. The paper's Table 1 columns use 50 cm; the
20 cm variants are reported too. OmniControl computes them on padded 196-frame tensors, but hints never
sit in padding, so the control metrics agree; foot skating differs (see ``foot_skating_ratio``).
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


def control_errors(joints, hint_positions, hint_mask, thresholds=(0.2, 0.5)) -> dict:
    """Control metrics of generated joints ``(B, N, 22, 3)`` against a hint (positions, mask ``(B, N, 22)``).

    Returns per-sample arrays (for bootstrap intervals) under ``"per_sample"`` and their means:
    ``traj_err_20cm``, ``loc_err_20cm``, ``traj_err_50cm``, ``loc_err_50cm`` and ``avg_err`` (m).
    Samples without any constrained entry are rejected (their errors are undefined).
    """
    j = np.asarray(joints, dtype=np.float64)
    p = np.asarray(hint_positions, dtype=np.float64)
    m = np.asarray(hint_mask, dtype=bool)
    if j.ndim != 4 or j.shape[2:] != (22, 3):
        raise ValueError(f"joints: expected (B, N, 22, 3), got {j.shape}")
    if p.shape != j.shape or m.shape != j.shape[:3]:
        raise ValueError(f"hint: expected positions {j.shape} and mask {j.shape[:3]} (like joints), got {p.shape} and {m.shape}")
    counts = m.reshape(len(m), -1).sum(1)
    if (counts == 0).any():
        raise ValueError(f"hint_mask: samples {np.nonzero(counts == 0)[0].tolist()} have no constrained entry")
    d = np.linalg.norm(j - p, axis=-1)  # (B, N, 22)
    per = {"avg_err": np.array([d[b][m[b]].mean() for b in range(len(d))])}
    for tau in thresholds:
        cm = f"{round(tau * 100)}cm"
        per[f"traj_err_{cm}"] = np.array([float((d[b][m[b]] > tau).any()) for b in range(len(d))])
        per[f"loc_err_{cm}"] = np.array([(d[b][m[b]] > tau).mean() for b in range(len(d))])
    out = {k: float(v.mean()) for k, v in per.items()}
    out["per_sample"] = per
    return out
