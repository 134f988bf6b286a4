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


def _row_mean(values: np.ndarray, rows: np.ndarray, density: np.ndarray, group: np.ndarray | None) -> float:
    """A row's figure from per-case ``values``: the density mean of its cases, or with ``group`` (the cases'
    joint settings) the mean over the groups of each group's density mean: the paper's "All" row is the
    mean of its single-joint rows, as OmniControl's is."""
    if group is None:
        return _density_mean(values[rows], density[rows])
    return float(np.mean([_density_mean(values[rows[group[rows] == g]], density[rows[group[rows] == g]])
                          for g in np.unique(group[rows])]))


def _statistic(metric: str, per: dict, rows: np.ndarray, density: np.ndarray, group: np.ndarray | None = None) -> float:
    if metric != "diversity":
        return _row_mean(per[metric], rows, density, group)
    if group is not None:  # diversity of each joint's cases, then their mean
        return float(np.mean([_statistic(metric, per, rows[group[rows] == g], density) for g in np.unique(group[rows])]))
    rows = np.unique(rows)  # a resample's duplicates would shrink the distances
    return diversity(per["embedding"][rows], pairs=300, seed=0) if len(rows) > 1 else float("nan")


def _bootstrap(metric: str, per: dict, draws: np.ndarray, rows: np.ndarray, density: np.ndarray,
               group: np.ndarray | None) -> np.ndarray:
    """:func:`_statistic` of every resample in ``draws``: the means at once, diversity one resample at a time."""
    if metric == "diversity":
        return np.array([_statistic(metric, per, r, density, group) for r in draws])
    return _row_means(per[metric], draws, rows, density, group)


def _draws(rows: np.ndarray, density: np.ndarray, rng, group: np.ndarray | None, boot: int) -> np.ndarray:
    """``boot`` resamples of the row, stacked (boot, len(rows)): its cases drawn with replacement within each
    stratum of its average (each density, or each (joint, density) cell with ``group``), the strata one
    after another in :func:`_blocks`' order."""
    blocks = _blocks(rows, density, group)
    if boot == 0:
        return np.empty((0, len(rows)), dtype=np.asarray(rows).dtype)
    return np.stack([np.concatenate([rng.choice(cases, len(cases)) for _, cases in blocks]) for _ in range(boot)])


def _blocks(rows: np.ndarray, density: np.ndarray, group: np.ndarray | None = None) -> list[tuple]:
    """The row's strata in sorted key order, each as ((joint or None, density), its cases)."""
    key = _strata(rows, density, group)
    return [((None if group is None else group[rows][key == k][0], density[rows][key == k][0]), rows[key == k])
            for k in np.unique(key)]


def _row_means(values: np.ndarray, draws: np.ndarray, rows: np.ndarray, density: np.ndarray,
               group: np.ndarray | None) -> np.ndarray:
    """:func:`_row_mean` of every resample in ``draws`` (boot, n) at once: a resample holds each stratum's
    cases as one block of columns, so a cell's mean is a block's row mean, summed in the same order."""
    at, start = {}, 0
    for cell, cases in _blocks(rows, density, group):
        at[cell], start = slice(start, start + len(cases)), start + len(cases)
    picked = values[draws]

    def density_means(g) -> np.ndarray:
        ds = np.unique([d for (h, d) in at if h == g])
        means = np.stack([picked[:, at[(g, d)]].mean(axis=1) for d in ds], axis=1).mean(axis=1)
        return means.astype(float)   # the joints' average in float64, as the one-at-a-time mean takes it
    if group is None:
        return density_means(None)
    return np.stack([density_means(g) for g in np.unique(group[rows])], axis=1).mean(axis=1)


def _strata(rows: np.ndarray, density: np.ndarray, group: np.ndarray | None = None) -> np.ndarray:
    """The stratum of each of the row's cases: its density, or its (joint, density) cell with ``group``."""
    return density[rows] if group is None else np.array([f"{g}|{d}" for g, d in zip(group[rows], density[rows])])


def small_strata_factor(rows: np.ndarray, density: np.ndarray, group: np.ndarray | None = None) -> float:
    """sqrt(n / (n - 1)) for the row's smallest stratum of n cases (1 when n < 2).

    Resampling n cases with replacement inside a stratum spreads the stratum's mean by sqrt((n - 1) / n)
    of its standard error (the plug-in variance divides by n, not n - 1): at the protocol's 5 cases per
    cell, 0.89 of it. The intervals and the detectable differences are widened by this factor around the
    point estimate so that they are not narrower than the data allow (the rescaling of Rao and Wu, 1988,
    taken for every stratum at the smallest one's size: the safe side when the sizes differ)."""
    n = int(np.unique(_strata(rows, density, group), return_counts=True)[1].min()) if len(rows) else 0
    return float(np.sqrt(n / (n - 1))) if n >= 2 else 1.0


#: the range of each metric (rates and shares in [0, 1], distances from 0); a widened interval stays inside it
RANGE = {"avg_err": (0.0, np.inf), "diversity": (0.0, np.inf)}


def _interval(samples, value: float, factor: float = 1.0, bounds=(-np.inf, np.inf)) -> list[float]:
    """The percentile 95 % interval of the bootstrap ``samples``, widened by ``factor`` around ``value`` and
    kept inside ``bounds`` (the metric's range: a widened rate never reads below 0)."""
    samples = np.asarray(samples, dtype=float)
    if np.isnan(samples).all():  # a statistic undefined on these cases (diversity of one motion)
        return [float("nan"), float("nan")]
    lo, hi = np.nanpercentile(samples, 2.5), np.nanpercentile(samples, 97.5)
    return [float(np.clip(value + factor * (lo - value), *bounds)), float(np.clip(value + factor * (hi - value), *bounds))]


def resolvable(rows: np.ndarray, density: np.ndarray, group: np.ndarray | None = None) -> bool:
    """Whether every stratum of the row holds at least two cases: with one, every resample is the row
    itself, and its interval (zero wide) says nothing about the spread."""
    key = _strata(rows, density, group)
    return bool(len(rows)) and int(np.unique(key, return_counts=True)[1].min()) >= 2


def summarize(per: dict, rows: np.ndarray, density: np.ndarray, boot: int = 1000, seed: int = 0,
              group: np.ndarray | None = None) -> dict:
    """Every column for the row made of the cases ``rows`` (averaged over ``group`` too, when given):
    value and bootstrap 95 % interval, the row's own cases resampled within their strata (the interval
    widened by :func:`small_strata_factor`)."""
    rng = np.random.default_rng(seed)
    draws = _draws(rows, density, rng, group, boot)
    ok = resolvable(rows, density, group)
    factor = small_strata_factor(rows, density, group)
    out = {}
    for metric in COLUMNS + EXTRA:
        value = _statistic(metric, per, rows, density, group)
        out[metric] = {"value": value, "resolvable": ok,
                       "ci95": _interval(_bootstrap(metric, per, draws, rows, density, group), value, factor,
                                         RANGE.get(metric, (0.0, 1.0)))}
    out["n"] = int(len(rows))
    out["interval_factor"] = factor
    return out


#: z_(1 - 0.05/2) + z_(0.8): a true difference this many standard errors away is found 80 % of the time
DETECTABLE_SE = 1.96 + 0.84


def paired_difference(per_a: dict, per_b: dict, metric: str, rows: np.ndarray, density: np.ndarray,
                      boot: int = 2000, seed: int = 0, group: np.ndarray | None = None) -> dict:
    """a - b on the same cases, with a paired bootstrap 95 % interval (cases resampled jointly) and the
    smallest difference this sample could detect (``detectable``: 80 % power at a two-sided 5 % level,
    :data:`DETECTABLE_SE` bootstrap standard errors); both widened by :func:`small_strata_factor`."""
    rng = np.random.default_rng(seed)
    diff = per_a[metric] - per_b[metric]
    value = _row_mean(diff, rows, density, group)
    samples = _row_means(diff, _draws(rows, density, rng, group, boot), rows, density, group)
    ok = resolvable(rows, density, group)
    factor = small_strata_factor(rows, density, group)
    lo, hi = RANGE.get(metric, (0.0, 1.0))
    return {"value": value, "ci95": _interval(samples, value, factor, (lo - hi, hi - lo)), "resolvable": ok,
            "detectable": float(DETECTABLE_SE * factor * np.std(samples)) if ok else None}


def verdict(diff: dict, lower_is_better: bool) -> str:
    """The verdict on "better beats worse" from ``diff`` (better - worse): "holds" (the whole interval on
    the claimed side), "holds (not significant)" (the point there, the interval across zero), "does not
    hold (not significant)" (the point on the other side, the interval across zero), "reversed" (the
    whole interval on the other side), "tie (no difference)" (a zero-wide interval at zero) or
    "undecidable (one case per cell)" when a stratum has a single case (no interval to judge by)."""
    if diff.get("resolvable") is False:
        return "undecidable (one case per cell)"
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


def _resamples(n: int, reps: int, seed: int) -> np.ndarray:
    # one index draw for both statistics, so that a seed gives the same resamples everywhere
    return np.random.default_rng(seed).integers(0, n, (reps, n))


def bootstrap_ci(x, reps: int = 2000, seed: int = 0) -> tuple[float, list[float]]:
    """The mean of the samples ``x`` and its percentile bootstrap 95 % interval ``[low, high]``."""
    x = np.asarray(x, dtype=float)
    means = x[_resamples(len(x), reps, seed)].mean(1)
    return float(x.mean()), [float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))]


def bootstrap_relative_gain(a, b, reps: int = 2000, seed: int = 0) -> tuple[float, list[float]]:
    """``1 - mean(b) / mean(a)`` (a: reference errors, b: new ones, on the same cases) with a paired
    bootstrap 95 % interval: each resample draws the same cases from both."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    idx = _resamples(len(a), reps, seed)
    gains = 1 - b[idx].mean(1) / a[idx].mean(1)
    return float(1 - b.mean() / a.mean()), [float(np.percentile(gains, 2.5)), float(np.percentile(gains, 97.5))]
