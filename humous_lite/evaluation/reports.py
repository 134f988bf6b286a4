"""The reports: ``results.json``, the CSV tables, ``tables.md``, the two plots, and the README's
generated block with RESULTS.md."""
from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

import numpy as np

from ..atomic import atomic_path, write_text
from ..paths import REPO
from .departures import departures as package_departures
from .protocol import ALL_METHODS, COLUMNS, LOWER_IS_BETTER, TABLE1

BUDGET_METRICS = ("avg_err", "r_precision", "foot_skating")

_NUMBERS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}
LABELS = {"ours": "Ours (HuMouS)", "ours_paper_loss": "Ours, paper's loss (no foot term)",
          "omnicontrol_lite": "OmniControl-lite", "dno_lite": "DNO-lite", "no_cycle": "w/o cycle",
          "no_spatial": "w/o spatial", "no_initialization": "w/o initialization",
          "no_regularization": "w/o regularization", "unrefined_nocycle": "no refinement, w/o cycle",
          "unrefined_spatial": "no refinement, with cycle", "unrefined_text": "no refinement, text-only MDM",
          "real": "Real motions"}


def _fmt(cell: dict, digits: int = 3) -> str:
    v, (lo, hi) = cell["value"], cell["ci95"]
    if not np.isfinite(v):
        return "n/a"
    if cell.get("resolvable") is False:
        return f"{v:.{digits}f} [one case per cell: no interval]"
    return f"{v:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def _detectable(diff: dict) -> str:
    # a magnitude in the metric's unit, not an interval's half-width
    return "n/a (one case per cell)" if diff.get("detectable") is None else f"{diff['detectable']:.4f}"


def _single_joints(results: dict) -> str:
    """How many single-joint rows "All" averages, in words (six in the paper's protocol)."""
    n = len([j for j in results["profile"]["joints"] if j != "all"])
    return _NUMBERS.get(n, str(n))


def _setting_label(results: dict, setting: str) -> str:
    """Table 1's row name beside a joint setting."""
    n = _single_joints(results)
    return {"All": f"**All** (mean of the {n})", "all_at_once": f"all {n} at once (beyond the paper)"}.get(
        setting, setting.replace("_", " "))


def _bootstrap_note(results: dict) -> str:
    """How the per-cell percentile bootstrap was corrected in these results (its widening factor per row)."""
    raw = [c.get("interval_factor", 1.0) for by in results["table1"].values() for c in by.values()]
    factors = {round(x, 3) for x in raw}
    if factors <= {1.0}:
        return ""
    f = max(raw)
    n = round(1 / (1 - 1 / f ** 2))  # f = sqrt(n / (n - 1)) for the smallest cell of n cases
    return (f" Resampling {n} cases per cell spreads a mean by sqrt({n - 1}/{n}) = {1 / f:.2f} of its standard error, so "
            f"intervals and detectable differences are widened by sqrt({n}/{n - 1}) = {f:.2f} around the estimate"
            + ("" if len(factors) == 1 else " (the factor of the smallest cell, for every row)")
            + ", inside each metric's range.")


def markdown_tables(results: dict) -> str:
    """Table 1, Table 2 and the paper-versus-package view as markdown (value [95 % interval])."""
    head = "| Method | Joint | R-precision (top 3) | Diversity | Foot skating | Traj. err. (50 cm) | Loc. err. (50 cm) | Avg. err. (m) |"
    lines = ["### Table 1 (this package)", "", head, "|" + "---|" * 8]
    for setting in next(iter(results["table1"].values())):
        for m, by in results["table1"].items():
            c = by[setting]
            label = _setting_label(results, setting)
            lines.append(f"| {LABELS[m]} | {label} | " + " | ".join(_fmt(c[k]) for k in COLUMNS) + " |")
    lines += ["", f"### Table 2 (this package, \"All\": the mean of the {_single_joints(results)} single-joint rows)", "",
              "| Variant | R-precision (top 3) | Diversity | Foot skating | Traj. err. (50 cm) | Loc. err. (50 cm) | Avg. err. (m) |",
              "|" + "---|" * 7]
    for m, c in results["table2"].items():
        lines.append(f"| {LABELS[m]} | " + " | ".join(_fmt(c[k]) for k in COLUMNS) + " |")
    lines += ["", "### The paper's claims, here (on \"All\")", "",
              "| Claim | Metric | Paper's figures show it | Here: difference (better - worse) [95 %] | Detectable at this sample size | Joints in direction | Verdict here |",
              "|---|---|---|---|---|---|---|"]
    for c in results["claims"]:
        lines.append(f"| {c['claim']} | {c['metric']} | {c['paper']} | {_fmt(c['difference'], 4)} | "
                     f"{_detectable(c['difference'])} | {c['joint_settings_in_direction']} | **{c['verdict']}** |")
    lines += ["", "\"Detectable\": the smallest true difference that this many cases would show as significant "
              "80 % of the time (two-sided 5 %; 2.8 paired-bootstrap standard errors). A verdict \"not significant\" "
              "on a difference below it says that the sample is too small to tell, not that there is no difference. "
              "The intervals are percentile bootstraps within each (joint, density) cell." + _bootstrap_note(results)]
    lines += ["", "Departures from the paper's protocol: " + "; ".join(results["departures"]) + "."]
    return "\n".join(lines) + "\n"


def _csv(rows: list[list]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def write_outputs(results: dict, out: Path):
    """``results.json``, ``table1.csv``, ``table2.csv``, ``tables.md`` and three plots, each written atomically."""
    out = Path(out)
    write_text(out / "results.json", json.dumps(results, indent=1, default=float))
    cols = [x for k in COLUMNS for x in (k, f"{k}_lo", f"{k}_hi")]
    t1 = [["method", "joint"] + cols]
    for m, by in results["table1"].items():
        for s, c in by.items():
            t1.append([m, s] + [round(x, 5) for k in COLUMNS for x in (c[k]["value"], *c[k]["ci95"])])
    t2 = [["method"] + cols] + [[m] + [round(x, 5) for k in COLUMNS for x in (c[k]["value"], *c[k]["ci95"])]
                                for m, c in results["table2"].items()]
    write_text(out / "table1.csv", _csv(t1))
    write_text(out / "table2.csv", _csv(t2))
    write_text(out / "tables.md", markdown_tables(results))
    plot(results, out)
    if results["claims"]:
        plot_claims(results, out)


def _color(method: str):
    import matplotlib  # optional: only when a figure is drawn
    order = list(ALL_METHODS) + ["real"]
    return matplotlib.colormaps["tab20"](order.index(method) % 20)


def plot(results: dict, out: Path):
    """``error_vs_density.png`` (average error per density and method) and ``skating_vs_error.png``."""
    import matplotlib  # optional: only when a figure is drawn
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # optional: only when a figure is drawn
    by = results["by_density"]
    fig, ax = plt.subplots(figsize=(6.4, 4), dpi=100)
    for m in [m for m in ALL_METHODS if m in by]:
        ds = list(by[m])
        v = [by[m][d]["avg_err"]["value"] * 100 for d in ds]
        lo = [by[m][d]["avg_err"]["ci95"][0] * 100 for d in ds]
        hi = [by[m][d]["avg_err"]["ci95"][1] * 100 for d in ds]
        style = "-" if m in TABLE1 else ":" if m.startswith("unrefined") else "--"
        ax.plot(range(len(ds)), v, style, marker="o", label=LABELS[m], color=_color(m))
        if m in TABLE1:
            ax.fill_between(range(len(ds)), lo, hi, alpha=0.1, color=_color(m))
    ax.set_xticks(range(len(ds)), [f"{d} kf" if int(d) < 25 else f"{d} %" for d in ds])
    ax.set_yscale("log")
    ax.set_xlabel("keyframe density")
    ax.set_ylabel("average control error (cm, log)")
    ax.legend(fontsize=6, ncol=2)
    ax.set_title(f"Error against density ({results['profile']['name']} profile)", fontsize=9)
    fig.tight_layout()
    with atomic_path(out / "error_vs_density.png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5.6, 4), dpi=100)
    rows = {m: c for m, c in results["table2"].items()} | {m: by_s["All"] for m, by_s in results["table1"].items()}
    for m, c in rows.items():
        x, y = c["avg_err"], c["foot_skating"]
        ax.errorbar(x["value"] * 100, y["value"], xerr=[[x["value"] * 100 - x["ci95"][0] * 100], [x["ci95"][1] * 100 - x["value"] * 100]],
                    yerr=[[y["value"] - y["ci95"][0]], [y["ci95"][1] - y["value"]]], fmt="o", capsize=2, label=LABELS[m], color=_color(m))
    ax.set_xscale("symlog", linthresh=1)
    ax.set_xlabel("average control error (cm)")
    ax.set_ylabel("foot-skating ratio")
    ax.legend(fontsize=6)
    ax.set_title("Foot skating against control error (95 % intervals)", fontsize=9)
    fig.tight_layout()
    with atomic_path(out / "skating_vs_error.png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)


#: each verdict's colour in the forest plot
VERDICT_COLORS = {"holds": "#2ca02c", "holds (not significant)": "#98df8a", "does not hold (not significant)": "#ff9896",
                  "reversed": "#d62728", "tie (no difference)": "0.5", "undecidable (one case per cell)": "0.7"}
METRIC_AXES = {"avg_err": "average error (cm)", "foot_skating": "foot-skating ratio", "r_precision": "R-precision (top 3)",
               "fid": "FID", "diversity": "diversity", "traj_err_50cm": "trajectory error (50 cm)", "loc_err_50cm": "location error (50 cm)"}


def claims_figure(results: dict):
    """A forest plot of the paper's claims: per claim, the paired difference on "All" turned to the claim's
    side (positive: the claimed-better method is better), with its bootstrap 95 % interval, coloured by
    verdict; one panel per metric, since their units differ (errors in cm). Returns the figure."""
    import matplotlib.pyplot as plt  # optional: only when a figure is drawn
    claims = results["claims"]
    if not claims:
        raise ValueError("results['claims']: expected at least one judged claim, got none")
    metrics = list(dict.fromkeys(c["metric"] for c in claims))
    heights = [sum(c["metric"] == m for c in claims) for m in metrics]
    fig, axes = plt.subplots(len(metrics), 1, figsize=(10, 0.3 * len(claims) + 0.8 * len(metrics) + 0.6), dpi=100,
                             gridspec_kw={"height_ratios": heights}, squeeze=False)
    for ax, metric in zip(axes[:, 0], metrics):
        cs = [c for c in claims if c["metric"] == metric]
        scale = (-1 if metric in LOWER_IS_BETTER else 1) * (100 if metric == "avg_err" else 1)
        for y, c in enumerate(cs[::-1]):
            v, (lo, hi) = scale * c["difference"]["value"], sorted(scale * x for x in c["difference"]["ci95"])
            ax.errorbar(v, y, xerr=[[max(0.0, v - lo)], [max(0.0, hi - v)]], fmt="o", capsize=3, color=VERDICT_COLORS.get(c["verdict"], "k"),
                        label=c["verdict"])
        ax.axvline(0, color="0.3", lw=0.8)
        ax.set_yticks(range(len(cs)), [c["claim"] for c in cs[::-1]], fontsize=7)
        ax.set_ylim(-0.6, len(cs) - 0.4)
        ax.set_xlabel(f"advantage as claimed: {METRIC_AXES.get(metric, metric)}", fontsize=8)
    seen = {}
    for ax in axes[:, 0]:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, handle)
    order = [v for v in VERDICT_COLORS if v in seen]
    fig.legend([seen[v] for v in order], order, loc="upper center", ncol=len(order), fontsize=7, frameon=False,
               bbox_to_anchor=(0.5, 0.97))
    fig.suptitle(f"The paper's claims on \"All\" ({results['profile']['name']} profile): right of 0 is the claimed direction",
                 fontsize=9, y=0.995)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return fig


def plot_claims(results: dict, out: Path):
    """``claims_forest.png``: :func:`claims_figure`, written atomically."""
    import matplotlib  # optional: only when a figure is drawn
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # optional: only when a figure is drawn
    fig = claims_figure(results)
    with atomic_path(Path(out) / "claims_forest.png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)


README_BEGIN = "<!-- results:full (generated by `humous reproduce --profile full --update-readme`; do not edit) -->"
README_END = "<!-- /results:full -->"


def _provenance(results: dict) -> str:
    p = results["profile"]
    run = results.get("run_by") or {"kind": "local cluster" if results.get("workers") else "serial",
                                     "workers": results.get("workers", 0)}
    cmd = f"humous reproduce --profile {p['name']}"
    if run["kind"] == "serial":
        how = f"`{cmd}` on {results['machine']}, {results['threads']} threads"
    elif run["kind"] == "local cluster":
        how = f"`{cmd} --workers {run['workers']}` on {results['machine']}, {run['workers']} single-thread workers"
    else:
        how = f"`{cmd} --scheduler ADDRESS` on a cluster of {run['workers']} workers (the client on {results['machine']})"
    worker_minutes = sum(results["generation_seconds"].values()) / 60
    unit, clock = (("CPU-minutes", "CPU time") if results.get("clock") == "cpu" else ("worker-minutes", "time"))
    chunks = results.get("chunks")
    if chunks is None or chunks["made_now"] == chunks["total"]:
        when = f"in {results['wall_seconds'] / 60:.0f} minutes"
    elif chunks["made_now"] == 0:
        when = f"every chunk read back from earlier sessions, the tables computed in {results['wall_seconds'] / 60:.0f} minutes"
    else:  # a resumed run: this session's wall time is not the run's
        when = (f"resumed: the last session made {chunks['made_now']} of its {chunks['total']} chunks in "
                f"{results['wall_seconds'] / 60:.0f} minutes")
    return (f"Run with {how}, {results['date']}: {results['cases']} cases, {when}; the motions took "
            f"{worker_minutes:.0f} {unit} to generate (every chunk's {clock}, summed over all sessions). "
            f"Values are density averages with bootstrap 95 % intervals; plots in `results/{p['name']}/`.")


def start_note(results: dict) -> str:
    """A sentence when the run's refinement started elsewhere than the package's default start now does."""
    from .departures import INIT_READING
    from ..sampling.refine import RefineConfig
    r, now = results["profile"]["refine"], RefineConfig()
    legacy = {"inversion_empty": ("inversion", "empty", None), "inversion_text": ("inversion", "caption", None)}
    ran = legacy.get(r.get("init"), (r.get("init"), r.get("init_text"), r.get("init_cfg_scale")))
    if ran == (now.init, now.init_text, now.init_cfg_scale) or ran[0] != "inversion":
        return ""
    return (f"**These tables predate the package's default start.** Their inversion-initialised rows (Ours, the paper's "
            f"loss, w/o cycle, w/o spatial, w/o regularization) started from {INIT_READING.get(ran[1], ran[1])}; the "
            f"package now starts from {INIT_READING[now.init_text]} (docs/experiments.md, 'Where the refinement starts'). "
            "`humous reproduce --profile full` regenerates them.")


def budget_table(summary: dict) -> str:
    """The curve as a markdown table, one row per point."""
    lines = ["| method | budget | warm-up | worker-s / motion | avg. err. (m) | R-precision | foot skating |",
             "|---|---|---|---|---|---|---|"]
    for r in summary["points"]:
        cell = [f"{r[k]:.3f} [{r[k + '_ci95'][0]:.3f}, {r[k + '_ci95'][1]:.3f}]" for k in BUDGET_METRICS]
        lines.append(f"| {LABELS.get(r['method'], r['method'])} | {r['budget']} {r['unit']} | "
                     f"{r['warmup'] if r['warmup'] is not None else '-'} | {r['worker_seconds_per_motion']:.1f} | "
                     + " | ".join(cell) + " |")
    return "\n".join(lines)


def convergence(budget: dict) -> list[str]:
    """One sentence per method: its error at its two largest budgets, and whether it still falls (by more
    than a centimetre) or has levelled off."""
    out = []
    for m in dict.fromkeys(r["method"] for r in budget["points"]):
        rs = sorted((r for r in budget["points"] if r["method"] == m), key=lambda r: r["budget"])
        if len(rs) < 2:
            continue
        a, b = rs[-2], rs[-1]
        drop = a["avg_err"] - b["avg_err"]
        state = (f"still falling at {b['budget']} {b['unit']}" if drop > 0.01 else
                 f"levelled off by {b['budget']} {b['unit']}" if abs(drop) <= 0.01 else f"rising again at {b['budget']} {b['unit']}")
        out.append(f"{LABELS.get(m, m)}: {a['avg_err']:.3f} m at {a['budget']}, {b['avg_err']:.3f} m at {b['budget']} ({state})")
    return out


def _budget_section(budget: dict | None, table: bool) -> list[str]:
    """The budget curve's figure, with its table on RESULTS.md (``table``), or nothing when it has not run."""
    if not budget:
        return []
    methods = sorted({r["method"] for r in budget["points"]})
    lines = ["", ("## " if table else "#### ") + "Cost against quality: the budget curve", "",
             f"Each method at several budgets on {budget['points'][0]['cases']} cases (one per joint and density cell; "
             f"`{budget['command']}`, {budget['date']}, code version {budget['code_version']}): refinement iterations for "
             "the refining methods, DDIM steps for OmniControl-lite; warm-up a quarter of the iterations (at most 50), "
             f"then cosine decay. {len(budget['points'])} points of {len(methods)} methods; values are the single-joint "
             "cases' means with bootstrap 95 % intervals" + ("." if table else "; the table is in RESULTS.md."), "",
             f"![The budget curve](results/{budget['base_profile']}/budget.png)"]
    states = convergence(budget)
    if states:
        lines += ["", "Has the refinement converged? Average error at each method's two largest budgets: "
                  + "; ".join(states) + "."]
    return lines + (["", budget_table(budget)] if table else [])


def budget_note(results: dict, budget: dict | None) -> str:
    """A bold warning when the curve shows the refining methods still falling past the tables' iteration
    count, with each one's error there and at its largest budget, and the guided sampler's best; else ""."""
    if not budget:
        return ""
    steps = results["profile"]["refine"]["steps"]
    by = {}
    for r in budget["points"]:
        by.setdefault(r["method"], {})[r["budget"]] = r["avg_err"]
    falling = [(m, errs[steps], max(errs), errs[max(errs)]) for m, errs in by.items()
               if _unit(budget, m) == "iterations" and steps in errs and max(errs) > steps and errs[steps] - errs[max(errs)] > 0.01]
    if not falling:
        return ""
    guided = {b: e for m, errs in by.items() if _unit(budget, m) != "iterations" for b, e in errs.items()}
    parts = [f"{LABELS.get(m, m)} {a:.3f} m at {steps} and {b:.3f} m at {n}" for m, a, n, b in falling]
    best = (f"; OmniControl-lite's best is {min(guided.values()):.3f} m (DDIM-{min(guided, key=guided.get)})" if guided else "")
    return (f"**These tables stop the refinement at {steps} iterations, before it has converged.** On the budget "
            f"curve's cases: " + "; ".join(parts) + best + ". The claims about control below are judged at "
            f"{steps} iterations; the curve shows where the methods go with more.")


def _unit(budget: dict, method: str) -> str:
    return next(r["unit"] for r in budget["points"] if r["method"] == method)


def verdicts(results: dict) -> list[str]:
    """The claims grouped by their verdict, one markdown bullet per verdict, in the order they first appear."""
    groups: dict[str, list[str]] = {}
    for c in results["claims"]:
        groups.setdefault(c["verdict"], []).append(c["claim"])
    return [f"- **{v}** ({len(cs)}): " + "; ".join(cs) + "." for v, cs in groups.items()]


def readme_block(results: dict, budget: dict | None = None) -> str:
    """The README's results section: provenance, the verdicts on the paper's claims, the budget curve's
    figure (``budget``: :func:`~humous_lite.evaluation.budget.run_budget`'s summary) and the departures;
    the tables are in RESULTS.md (:func:`results_page`)."""
    notes = [n for n in (start_note(results), budget_note(results, budget)) if n]
    lines = [README_BEGIN, _provenance(results)] + [x for n in notes for x in ("", n)]
    lines += ["", f"The paper's {len(results['claims'])} claims, judged on \"All\" (the mean of the "
              f"{_single_joints(results)} single-joint rows) with paired bootstrap 95 % intervals (\"not significant\": "
              "this sample cannot tell):", "", *verdicts(results), "",
              "Tables 1 and 2, every joint, each claim's difference and what this sample could detect, and the plots: "
              "[RESULTS.md](RESULTS.md)."]
    lines += _budget_section(budget, table=False)
    full = markdown_tables(results)
    departures = full[full.index("Departures from the paper's protocol: "):].rstrip()
    rest = [v for v in package_departures().values() if v not in results["departures"]]
    if rest:  # the package's other departures, so that the README states every one of them
        departures += "\n\nElsewhere in the package (not the evaluation): " + "; ".join(rest) + "."
    lines += ["", departures, README_END]
    return "\n".join(lines)


def results_page(results: dict, budget: dict | None = None) -> str:
    """RESULTS.md: the provenance, every table (:func:`markdown_tables`), the budget curve and the plots."""
    where = f"results/{results['profile']['name']}"
    plots = (f"\n## Plots\n\n![Average error against keyframe density]({where}/error_vs_density.png)\n\n"
             f"![Foot skating against control error]({where}/skating_vs_error.png)\n"
             + (f"\n![The paper's claims: paired differences with 95 % intervals]({where}/claims_forest.png)\n"
                if results["claims"] else ""))
    return ("# Results\n\n<!-- generated by `humous reproduce --profile full --update-readme`; do not edit -->\n\n"
            + _provenance(results) + "".join("\n\n" + n for n in (start_note(results), budget_note(results, budget)) if n) + "\n\n"
            + markdown_tables(results) + "\n".join(_budget_section(budget, table=True)) + "\n" + plots)


def load_budget(folder) -> dict | None:
    """``folder/budget.json`` (the budget curve's summary), or None when the curve has not been run."""
    path = Path(folder) / "budget.json"
    if not path.is_file():
        return None
    budget = json.loads(path.read_text())
    if not isinstance(budget, dict) or not isinstance(budget.get("points"), list) or not budget["points"]:
        raise ValueError(f"{path}: expected the budget curve's summary (a 'points' list), got something else")
    return budget


def update_readme(results: dict, readme: str | os.PathLike = REPO / "README.md") -> Path:
    """Replace the generated block of ``readme`` (between the markers) with :func:`readme_block`, and write
    :func:`results_page` to RESULTS.md beside it."""
    path = Path(readme)
    text = path.read_text()
    if README_BEGIN not in text or README_END not in text:
        raise ValueError(f"readme: {path} has no generated block; add the two marker lines\n{README_BEGIN}\n{README_END}")
    if results["profile"]["name"] != "full":  # the block and RESULTS.md hold the full profile, whatever ran last
        raise ValueError(f"results: expected the full profile's results for {path}'s block and RESULTS.md, "
                         f"got the {results['profile']['name']!r} profile's")
    a, b = text.index(README_BEGIN), text.index(README_END) + len(README_END)
    budget = load_budget(REPO / "results" / "full")  # the package's stored curve, wherever the README is
    write_text(path.parent / "RESULTS.md", results_page(results, budget))
    write_text(path, text[:a] + readme_block(results, budget) + text[b:])
    return path
