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

from .skeleton import FPS, TOE_JOINTS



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


# ------------------------------------------------------------------ embedding metrics (Guo et al. 2022)
def _as_np(x) -> np.ndarray:
    return np.asarray(x.detach().cpu().numpy() if hasattr(x, "detach") else x, dtype=np.float64)


def r_precision(text_emb, motion_emb, batch_size: int = 32, top_k: int = 3, seed: int = 0) -> np.ndarray:
    """R-precision top-1..``top_k``: in shuffled batches of ``batch_size`` matching pairs, how often the true
    motion is among the k nearest (Euclidean) of each caption's 32 candidates. Returns ``(top_k,)``.

    Guo et al.'s protocol: one true motion among 31 mismatched ones; pairs left over after the last full
    batch are dropped (as in their code). Chance level is k / batch_size.
    """
    t, m = _as_np(text_emb), _as_np(motion_emb)
    if t.shape != m.shape or t.ndim != 2:
        raise ValueError(f"text_emb, motion_emb: expected two (B, E) arrays of one shape, got {t.shape} and {m.shape}")
    if len(t) < batch_size:
        raise ValueError(f"text_emb: expected at least batch_size = {batch_size} pairs, got {len(t)}")
    order = np.random.default_rng(seed).permutation(len(t))
    hits, count = np.zeros(top_k), 0
    for b in range(len(t) // batch_size):
        idx = order[b * batch_size:(b + 1) * batch_size]
        d = np.linalg.norm(t[idx, None] - m[None, idx], axis=-1)          # (32 captions, 32 motions)
        rank = (d < np.diag(d)[:, None]).sum(1)                           # motions strictly nearer than the true one
        hits += np.array([(rank < k).sum() for k in range(1, top_k + 1)])
        count += batch_size
    return hits / count


def multimodal_distance(text_emb, motion_emb) -> float:
    """Mean Euclidean distance between each caption's embedding and its motion's."""
    return float(np.linalg.norm(_as_np(text_emb) - _as_np(motion_emb), axis=-1).mean())


def diversity(motion_emb, pairs: int = 300, seed: int = 0) -> float:
    """Mean Euclidean distance between ``pairs`` random pairs of motion embeddings (Guo et al.: 300)."""
    m = _as_np(motion_emb)
    if len(m) < 2:
        raise ValueError(f"motion_emb: expected at least 2 embeddings, got {len(m)}")
    rng = np.random.default_rng(seed)
    a, b = rng.integers(0, len(m), pairs), rng.integers(0, len(m), pairs)
    same = a == b
    b[same] = (b[same] + 1) % len(m)
    return float(np.linalg.norm(m[a] - m[b], axis=-1).mean())


def frechet_distance(real_emb, gen_emb) -> float:
    """FID between two sets of embeddings: ||mu_r - mu_g||^2 + tr(S_r + S_g - 2 (S_r S_g)^(1/2)),
    with scipy's matrix square root (its tiny imaginary part from round-off is dropped)."""
    from scipy import linalg
    r, g = _as_np(real_emb), _as_np(gen_emb)
    mu_r, mu_g = r.mean(0), g.mean(0)
    s_r, s_g = np.cov(r, rowvar=False), np.cov(g, rowvar=False)
    covmean = linalg.sqrtm(s_r @ s_g)
    if not np.isfinite(covmean).all():  # singular product: nudge both diagonals (as the reference FID code does)
        eps = np.eye(len(s_r)) * 1e-6
        covmean = linalg.sqrtm((s_r + eps) @ (s_g + eps))
    covmean = np.real(covmean)
    return float(np.sum((mu_r - mu_g) ** 2) + np.trace(s_r) + np.trace(s_g) - 2 * np.trace(covmean))


def r_precision_per_sample(text_emb: np.ndarray, motion_emb: np.ndarray, batch_size: int = 32, top_k: int = 3,
                           draws: int = 20, seed: int = 0) -> np.ndarray:
    """``(B, top_k)`` hit rates: how often motion i is among the k motions nearest to caption i, when
    ranked with ``batch_size - 1`` other motions of the same set drawn at random (``draws`` times).

    The mean over samples has the expectation of Guo et al.'s R-precision (shuffled batches of 32 pairs)."""
    t, m = np.asarray(text_emb, dtype=np.float64), np.asarray(motion_emb, dtype=np.float64)
    b = len(t)
    if b < batch_size:
        raise ValueError(f"motion_emb: expected at least batch_size = {batch_size} motions, got {b}")
    rng = np.random.default_rng(seed)
    d = np.linalg.norm(t[:, None] - m[None], axis=-1)  # (captions, motions)
    hits = np.zeros((b, top_k))
    for i in range(b):
        others = np.delete(np.arange(b), i)
        for _ in range(draws):
            pick = rng.choice(others, batch_size - 1, replace=False)
            rank = (d[i, pick] < d[i, i]).sum()
            hits[i] += rank < np.arange(1, top_k + 1)
    return hits / draws
