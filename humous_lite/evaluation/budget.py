"""The anytime curve: each method's control, text fidelity and skating against the compute it spent.

    for each method and budget:  the profile's cases (one per (joint, density) cell)  --generate_all-->
        joints, worker-seconds  -->  "All" avg. error, R-precision, foot skating   -->  budget.json, budget.png

The paper compares methods at unequal budgets (400 refinement iterations against one guided sampling
pass). Here every refining method runs at several iteration counts and OmniControl-lite at several DDIM
step counts (its paper samples with DDPM-1000), on the same cases, hints and seeds as the evaluation;
cost is the worker-seconds the chunks took, per motion. Each point is its own run with its own schedule
(:func:`schedule`: warm-up a quarter of the iterations, at most the paper's 50, then cosine decay to 0;
40 iterations give the full profile's 10, 400 the paper's 50), not a prefix of a longer run, because the
cosine decay depends on the total. Chunks are cached and resumed as the evaluation's are
(:func:`~humous_lite.evaluation.generation.generate_all`, with a Dask client for ``--workers``).
"""
from __future__ import annotations

import datetime
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from ..weights import zoo
from ..atomic import atomic_path, write_text
from .methods import METHODS
from ..machine import machine
from .statistics import bootstrap_ci
from ..checks import as_int
from .generation import code_version, generate_all
from .protocol import PROFILES, Profile, load_cases
from .reports import BUDGET_METRICS as METRICS, LABELS, _color
from .statistics import per_sample_metrics

CURVE_METHODS = ("ours", "no_initialization", "no_regularization", "dno_lite")
GUIDED_METHOD = "omnicontrol_lite"
ITERATIONS = (10, 20, 40, 100, 200)
GUIDED_STEPS = (10, 100, 1000)


def schedule(steps: int) -> int:
    """The warm-up of a ``steps``-iteration point: a quarter of them, at least 1 and at most 50."""
    return min(50, max(1, round(steps / 4)))


def increasing(values, name: str) -> tuple[int, ...]:
    """``values`` as a tuple of strictly increasing integers >= 1, or a clear error naming ``name``."""
    values = tuple(as_int(v, name, minimum=1) for v in values)
    if not values or any(b <= a for a, b in zip(values, values[1:])):
        raise ValueError(f"{name}: expected increasing integers >= 1 such as 10,20,40, got {list(values)}")
    return values


def points(iterations=ITERATIONS, guided_steps=GUIDED_STEPS, methods=CURVE_METHODS) -> list[tuple[str, int]]:
    """(method, budget) pairs: refinement iterations for ``methods``, DDIM steps for OmniControl-lite."""
    iterations, guided_steps = increasing(iterations, "iterations"), increasing(guided_steps, "guided_steps")
    for m in methods:
        if m not in METHODS or METHODS[m][1] != "refine":
            raise ValueError(f"methods: expected refining methods of {sorted(k for k, v in METHODS.items() if v[1] == 'refine')}, got {m!r}")
    return [(m, s) for m in methods for s in iterations] + [(GUIDED_METHOD, s) for s in guided_steps]


def point_profile(method: str, budget: int, samples_per_cell: int = 1, base: Profile = PROFILES["full"]) -> Profile:
    """The evaluation profile of one point: ``base``'s cases, lengths and settings with this budget."""
    samples_per_cell = as_int(samples_per_cell, "samples_per_cell", minimum=1)
    if METHODS[method][1] == "refine":
        refine = replace(base.refine, steps=budget, warmup=schedule(budget))
    else:
        refine = replace(base.refine, ddim_steps=budget)
    return replace(base, name="budget", samples_per_cell=samples_per_cell, methods=(method,), refine=refine)


def run_budget(out, data: str | None = None, samples_per_cell: int = 1, iterations=ITERATIONS,
               guided_steps=GUIDED_STEPS, methods=CURVE_METHODS, client=None, progress: bool = True,
               base: Profile = PROFILES["full"], command: str | None = None, only: list | None = None) -> dict:
    """Generate every point (cached under ``out/budget/<method>-<budget>/partial``) and summarise it into
    ``out/budget.json`` and ``out/budget.png``; returns the summary. ``only``: a list of (method, budget)
    pairs from those points, generated and summarised in that order (a run cut short keeps what is done)."""
    todo = points(iterations, guided_steps, methods)
    if only is not None:
        unknown = [p for p in only if tuple(p) not in todo]
        if unknown:
            raise ValueError(f"only: expected (method, budget) pairs of the curve's points, got {unknown}")
        todo = [tuple(p) for p in only]
    out = Path(out)
    data = data or zoo.load("spatial_cycle").meta["train_config"]["data"]
    evaluator = zoo.load_evaluator()
    def one(point):
        method, budget = point
        profile = point_profile(method, budget, samples_per_cell, base)
        cases = load_cases(profile, data)
        with torch.no_grad():
            cases["text_emb"] = evaluator.embed_text(cases["caption"]).numpy()
        gen = generate_all(profile, cases, out / "budget" / f"{method}-{budget}", data, progress=progress, client=client)
        return profile, cases, gen

    if client is None:
        made = [one(p) for p in todo]
    else:  # as many points in flight as workers: no worker waits for a point's last chunk, and points finish in order
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(min(len(todo), max(_workers(client), 1))) as pool:  # points finish in order
            made = list(pool.map(one, todo))
    rows = []
    for (method, budget), (profile, cases, gen) in zip(todo, made):
        per = per_sample_metrics(gen["joints"][method], cases, evaluator, profile)
        single = np.array(cases["joint"]) != "all"
        row = {"method": method, "budget": budget, "unit": "iterations" if METHODS[method][1] == "refine" else "DDIM steps",
               "warmup": profile.refine.warmup if METHODS[method][1] == "refine" else None,
               "cases": len(cases["caption"]), "worker_seconds_per_motion": gen["seconds"][method] / len(cases["caption"]),
               "clock": gen["clock"]}
        for k in METRICS:
            row[k], row[k + "_ci95"] = bootstrap_ci(per[k][single])
        rows.append(row)
    summary = {"command": command or "humous budget", "date": datetime.date.today().isoformat(),
               "code_version": code_version(), "data": data, "samples_per_cell": samples_per_cell,
               "base_profile": base.name, "workers": _workers(client), "points": rows, "machine": machine()}
    write_text(out / "budget.json", json.dumps(summary, indent=1))
    plot_budget(summary, out / "budget.png")
    return summary


def _workers(client) -> int:
    return len(client.scheduler_info()["workers"]) if client is not None else 0


def plot_budget(summary: dict, path) -> Path:
    """Three panels (avg. error, R-precision, foot skating) against worker-seconds per motion, log x."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import ticker
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    methods = list(dict.fromkeys(r["method"] for r in summary["points"]))
    for ax, k, title in zip(axes, METRICS, ("avg. error (m), All", "R-precision (top 3)", "foot skating")):
        for m in methods:
            rs = sorted((r for r in summary["points"] if r["method"] == m), key=lambda r: r["budget"])
            x = [r["worker_seconds_per_motion"] for r in rs]
            y = [r[k] for r in rs]
            lo = [r[k] - r[k + "_ci95"][0] for r in rs]
            hi = [r[k + "_ci95"][1] - r[k] for r in rs]
            ax.errorbar(x, y, yerr=[lo, hi], marker="o", capsize=2, label=LABELS.get(m, m), color=_color(m))
            for r, xi, yi in zip(rs, x, y):
                ax.annotate(str(r["budget"]), (xi, yi), textcoords="offset points", xytext=(3, 3), fontsize=7)
        ax.set_xscale("log")
        ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(ticker.NullFormatter())  # the 2x, 3x, ... labels overlap
        ax.set_xlabel("worker-seconds per motion")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"cost against quality, {summary['points'][0]['cases']} cases (labels: iterations, or DDIM steps "
                 "for OmniControl-lite)", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path
