"""Statistics and verdicts: per-case metrics of one method, density-averaged figures with bootstrap
intervals, paired differences between methods, and the verdict on each of the paper's claims."""
from __future__ import annotations

import numpy as np
import torch

from ..metrics import control_errors, diversity, foot_skating_ratio, r_precision_per_sample
from .protocol import COLUMNS, EXTRA, LOWER_IS_BETTER, PAPER_TABLES, Profile

def per_sample_metrics(joints: torch.Tensor, cases: dict, evaluator, profile: Profile) -> dict:
    """Per-case arrays of every metric for one method's joints, plus its motion embeddings."""
    lengths = cases["length"]
    j = joints.numpy()
    e = control_errors(j, cases["hint"].positions.numpy(), cases["hint"].mask.numpy())["per_sample"]
    skate = np.array([foot_skating_ratio(j[i, :n]) for i, n in enumerate(lengths.tolist())])
    with torch.no_grad():
        emb = evaluator.embed_joints(joints, lengths).numpy()
    hits = r_precision_per_sample(cases["text_emb"], emb, profile.rp_batch, draws=profile.rp_draws, seed=profile.seed)
    return {"avg_err": e["avg_err"], "traj_err_50cm": e["traj_err_50cm"], "loc_err_50cm": e["loc_err_50cm"],
            "traj_err_20cm": e["traj_err_20cm"], "loc_err_20cm": e["loc_err_20cm"], "foot_skating": skate,
            "r_precision_top1": hits[:, 0], "r_precision_top2": hits[:, 1], "r_precision": hits[:, 2], "embedding": emb}


def _density_mean(values: np.ndarray, density: np.ndarray) -> float:
    """The paper's convention: the mean over densities of each density's mean."""
    return float(np.mean([values[density == d].mean() for d in np.unique(density)]))


def _statistic(metric: str, per: dict, rows: np.ndarray, density: np.ndarray) -> float:
    if metric == "diversity":
        return diversity(per["embedding"][rows], pairs=300, seed=0) if len(rows) > 1 else float("nan")
    return _density_mean(per[metric][rows], density[rows])


def _resample(rows: np.ndarray, density: np.ndarray, rng) -> np.ndarray:
    """Cases drawn with replacement within each density (the strata of the density average)."""
    return np.concatenate([rng.choice(rows[density[rows] == d], (density[rows] == d).sum())
                           for d in np.unique(density[rows])])


def summarize(per: dict, rows: np.ndarray, density: np.ndarray, boot: int = 1000, seed: int = 0) -> dict:
    """Every column for the cases ``rows``: value and bootstrap 95 % interval."""
    rng = np.random.default_rng(seed)
    draws = [_resample(rows, density, rng) for _ in range(boot)]
    out = {}
    for metric in COLUMNS + EXTRA:
        value = _statistic(metric, per, rows, density)
        samples = [_statistic(metric, per, r, density) for r in draws] if metric != "diversity" else \
            [_statistic(metric, per, np.unique(r), density) for r in draws]  # duplicates would shrink distances
        out[metric] = {"value": value, "ci95": [float(np.nanpercentile(samples, 2.5)), float(np.nanpercentile(samples, 97.5))]}
    out["n"] = int(len(rows))
    return out


def paired_difference(per_a: dict, per_b: dict, metric: str, rows: np.ndarray, density: np.ndarray,
                      boot: int = 2000, seed: int = 0) -> dict:
    """a - b on the same cases, with a paired bootstrap 95 % interval (cases resampled jointly)."""
    rng = np.random.default_rng(seed)
    diff = {metric: per_a[metric] - per_b[metric]}
    value = _density_mean(diff[metric][rows], density[rows])
    samples = [_density_mean(diff[metric][r], density[r]) for r in (_resample(rows, density, rng) for _ in range(boot))]
    return {"value": value, "ci95": [float(np.percentile(samples, 2.5)), float(np.percentile(samples, 97.5))]}


def verdict(diff: dict, lower_is_better: bool) -> str:
    """"holds", "holds (not significant)", "does not hold" or "reversed" for better - worse = ``diff``."""
    lo, hi = diff["ci95"]
    sign = -1 if lower_is_better else 1       # the claim: sign * (better - worse) > 0
    v, lo, hi = sign * diff["value"], min(sign * lo, sign * hi), max(sign * lo, sign * hi)
    if lo == hi == 0:
        return "tie (no difference)"
    if lo > 0:
        return "holds"
    if v > 0:
        return "holds (not significant)"
    return "reversed" if hi < 0 else "does not hold (not significant)"


def paper_holds(metric: str, rows) -> str:
    """Whether the paper's own figures show the claim: "yes (a vs b)", "no (a vs b)" or "not reported"."""
    if rows is None:
        return "not reported"
    table, better, worse = rows
    col = COLUMNS.index(metric)
    a, b = PAPER_TABLES[table][better][col], PAPER_TABLES[table][worse][col]
    ok = a < b if metric in LOWER_IS_BETTER else a > b
    return f"{'yes' if ok else 'no'} ({a:g} vs {b:g})"
