"""The paper's evaluation protocol (Sec. 4, Tables 1 and 2) on the synthetic test split, as one resumable run.

Protocol (OmniControl's, which the paper adopts): test motions with their own captions and real lengths;
a hint drawn from each motion's ground truth for one controlled-joint setting (pelvis, left foot, right
foot, head, left wrist, right wrist, or all six at once) and one keyframe density (1, 2, 5 keyframes, 25 %
or 100 % of the frames); every method generates from the same captions, lengths, hints and seeds (one
per case, :mod:`humous_lite.seeding`: a case's starting noise does not depend on its chunk). The
7 x 5 = 35 (joint, density) cells are filled by cycling through the cases, so each cell holds
``samples_per_cell`` motions. Figures per method and joint are means over the densities (the paper: "we
report the average performance over all density levels"); the "All" row is the mean of the six
single-joint rows, as OmniControl's "All" row is (its 0.0404 m is the mean of its per-joint rows). All six
joints at once is an extra row, beyond the paper. Every row has a bootstrap 95 % interval: its own cases
resampled within each stratum of its average (density; joint and density for "All"). The claims are
judged on "All", each with the smallest difference its sample could detect.

Metrics: control errors and foot skating from :mod:`humous_lite.metrics`; R-precision (top-3 unless said),
diversity, multimodal distance and FID from the shipped evaluator (:func:`humous_lite.weights.zoo.load_evaluator`).
R-precision is computed per sample so that it can be split by setting and bootstrapped: each generated
motion is ranked against its caption together with 31 other motions of the same method's output, drawn
at random ``rp_draws`` times; its expectation is Guo et al.'s batch-of-32 R-precision (each batch there is
also one true motion and 31 others of the same set).

Profiles (:data:`PROFILES`): ``smoke`` (a handful of samples, tiny budgets, for the tests); ``full`` (the
README's tables: five motions per cell, test motions of at most 96 frames, 40 refinement iterations); ``paper`` (the paper's budget: every test motion once, cycling over the cells, real
lengths uncut, 400 iterations through DDIM-10). Partial results are written after every chunk of every
method (``<out>/partial/``), so an interrupted run resumes where it stopped.

Where the paper is unclear or inconsistent (recorded in :data:`PAPER_TABLES`):

- Table 1 has no head row although the protocol lists the head; this package reports it.
- Table 2 does not say which setting it uses. Its "Full" row equals Table 1's "Ours, All" row in five of
  six columns (foot skating differs: 0.0621 against 0.0561), so it is read as the "All" protocol: the
  mean of the six single-joint rows, as here.
- Sec. 4.1 says that initialisation and regularisation "increase foot-skate and slightly degrade the
  quality of control". The paper's Table 2 agrees for the regulariser and contradicts it for the
  initialisation (without it: control 0.0384 against 0.0371, skating 0.0662 against 0.0621); all four
  statements are claims here.
- Sec. 4.1 says the learning-part ablations use no refinement, but its "w/o cycle" row shares three of
  its six columns with Table 1's "Ours, Pelvis" row (R-precision 0.724, diversity 9.72, trajectory error
  0.0389; foot skating, location and average error differ), and "w/o spatial" shares three with
  "OmniControl, Pelvis" (0.691, 9.545, 0.0571). Both readings are reported: Table 2 with refinement, and the learning part
  alone (plain samples of the spatial models with and without the cycle loss, and of the text-only MDM).
- Some entries look like typing errors: DNO's three pelvis/foot rows are identical, its right-hand
  trajectory error 0.819 is ten times its neighbours, its "All" location error 0.0011 is ten times
  smaller. The claims below use only the "All" rows and Table 2, which have none of these.

The parts: :mod:`.protocol` (profiles, cases, the paper's figures and claims, departures),
:mod:`.generation` (the cached generation of every method), :mod:`.statistics` (metrics, bootstrap
intervals, verdicts) and :mod:`.reports` (files, plots, the README block); :func:`evaluate` runs them.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from ..weights import zoo
from .methods import METHODS
from ..data.spec import check_data, resolve_data
from ..metrics import frechet_distance, multimodal_distance, r_precision_per_sample  # noqa: F401 (re-exported)
from .generation import GENERATING_CODE, PACKAGE, code_version, cost_estimate, generate_all, pending  # noqa: F401
from .protocol import (ALL_METHODS, CLAIMS, COLUMNS, DENSITIES, EXTRA, JOINT_SETTINGS, LEARNING,  # noqa: F401
                       LOWER_IS_BETTER, PAPER_TABLES, PROFILES, TABLE1, TABLE2, Profile, cells, chunks, departures,
                       load_cases)
from .reports import (LABELS, README_BEGIN, README_END, REPO, markdown_tables, plot, readme_block,  # noqa: F401
                      results_page, update_readme, write_outputs)
from .statistics import (DETECTABLE_SE, _density_mean, paired_difference, paper_holds, per_sample_metrics,  # noqa: F401
                         small_strata_factor, summarize, verdict)

__all__ = ["evaluate", "frechet_distance", "multimodal_distance", "r_precision_per_sample", "GENERATING_CODE", "PACKAGE",
           "code_version", "cost_estimate", "check_statistics", "generate_all", "ALL_METHODS", "CLAIMS", "COLUMNS", "DENSITIES", "EXTRA", "JOINT_SETTINGS",
           "LEARNING", "LOWER_IS_BETTER", "PAPER_TABLES", "PROFILES", "TABLE1", "TABLE2", "Profile", "cells", "chunks",
           "departures", "load_cases", "LABELS", "README_BEGIN", "README_END", "REPO", "markdown_tables", "plot",
           "readme_block", "results_page", "update_readme", "write_outputs", "paired_difference", "paper_holds",
           "per_sample_metrics", "summarize", "verdict", "DETECTABLE_SE", "small_strata_factor"]


def check_statistics(data: str, names=None) -> None:
    """Refuse a dataset whose Mean.npy / Std.npy are not the ones the checkpoints ``names`` (default: every
    checkpoint of the protocol's methods, and the evaluator) normalise with: their motions would be read on
    another scale (``data``: a spec or a HumanML3D folder)."""
    root = resolve_data(data)
    for f in ("Mean.npy", "Std.npy"):
        if not (root / f).is_file():
            raise FileNotFoundError(f"data: expected a HumanML3D folder with {f}, got {root} without one")
    mean, std = np.load(root / "Mean.npy"), np.load(root / "Std.npy")
    if names is None:
        names = sorted({METHODS[m][0] for m in ALL_METHODS}) + ["evaluator"]
    for name in names:
        norm = (zoo.load_evaluator() if name == "evaluator" else zoo.load(name)).normalizer
        ref_mean, ref_std = np.asarray(norm.mean, dtype=np.float64), np.asarray(norm.std, dtype=np.float64)
        for f, got, want in (("Mean.npy", mean, ref_mean), ("Std.npy", std, ref_std)):
            if got.shape != want.shape:
                raise ValueError(f"data: {root}'s {f} has shape {got.shape}; the checkpoint {name!r} expects {want.shape}")
        gap = max(float(np.abs(mean - ref_mean).max()), float(np.abs(std - ref_std).max()))
        if gap > 1e-4 * max(1.0, float(np.abs(ref_std).max())):
            raise ValueError(f"data: {root}'s Mean.npy / Std.npy differ from those the checkpoint {name!r} was trained with "
                             f"(largest difference {gap:.3g}): its motions are on another scale; evaluate on the "
                             "checkpoints' data, or retrain the checkpoints on this folder")


def _run_by(client) -> dict:
    """How the chunks were generated: here (serial), on a local cluster this run started, or on an existing
    one (its scheduler's address)."""
    if client is None:
        return {"kind": "serial", "workers": 0}
    from distributed import LocalCluster  # a client exists: the extra is installed
    workers = len(client.scheduler_info()["workers"])
    local = isinstance(getattr(client, "cluster", None), LocalCluster)  # a SLURMCluster's client is not local
    return {"kind": "local cluster" if local else "scheduler", "workers": workers,
            "scheduler": None if local else client.scheduler.address}


def evaluate(profile: str | Profile = "full", out=None, data: str | None = None, progress: bool = True,
             device: str = "cpu", client=None) -> dict:
    """Run the protocol for ``profile`` and write its results under ``out`` (default ``results/<profile>``).

    ``data``: a split spec such as ``"synthetic:2000:1"`` or a HumanML3D folder (default: the spec the shipped
    evaluator and models were trained on); a folder whose Mean/Std are not the checkpoints' is refused
    (:func:`check_statistics`).
    ``device``: only ``"cpu"`` for now (the samplers create their tensors on the CPU). ``client``: a
    Dask ``distributed.Client`` whose workers generate the chunks (:func:`generate_all`); the default runs
    them here, one after another. Returns the results dict that is also written to ``results.json``."""
    if isinstance(profile, str):
        if profile not in PROFILES:
            raise ValueError(f"profile: expected one of {sorted(PROFILES)}, got {profile!r}")
        profile = PROFILES[profile]
    if device != "cpu":
        raise ValueError(f"device: only 'cpu' is supported (the samplers build their tensors on the CPU), got {device!r}")
    if profile.refine.early_stop_tol > 0:  # it stops on the batch's mean reward: a case would depend on its chunk
        raise ValueError(f"profile.refine.early_stop_tol: expected 0 in an evaluation (per-sample stop_below "
                         f"keeps cases independent of their batch), got {profile.refine.early_stop_tol}")
    unknown = sorted(set(profile.methods) - set(ALL_METHODS))
    if unknown:
        raise ValueError(f"profile.methods: expected names from {list(ALL_METHODS)}, got {unknown}")
    if not [j for j in profile.joints if j != "all"]:  # "All" and the claims are means over single joints
        raise ValueError(f"profile.joints: expected at least one single joint besides 'all', got {profile.joints}")
    t0 = time.time()
    out = Path(out) if out is not None else REPO / "results" / profile.name
    evaluator = zoo.load_evaluator()
    if data is not None:
        check_data(data, "data", split="test")  # "" or a malformed spec is refused, never replaced by the default
    data = evaluator.meta["train_config"]["data"] if data is None else data
    check_statistics(data, sorted({METHODS[m][0] for m in profile.methods}) + ["evaluator"])
    out.mkdir(parents=True, exist_ok=True)  # only once the inputs are known good
    cases = load_cases(profile, data)
    with torch.no_grad():
        cases["text_emb"] = evaluator.embed_text(cases["caption"]).numpy()
    todo = pending(profile, cases, out, data)
    if progress and profile.name != "smoke":  # a long run says what it will cost before it starts
        workers = len(client.scheduler_info()["workers"]) if client is not None else 1
        c = cost_estimate(profile, cases, [t[:2] for t in todo], workers)
        print(f"profile {profile.name}: {c['cases']} cases x {c['refining_methods']} refining methods x {c['iterations']} "
              f"iterations; still to make: {len(todo)} chunks, {c['pending_sample_iterations']:,} sample-iterations at "
              f"{c['seconds_per_sample_iteration']} s each (about {c['frames']} frames): about {c['serial_minutes']:.0f} min "
              f"in one process here" + (f", {c['perfect_scaling_minutes']:.0f} min if {workers} workers scaled perfectly"
                                        if workers > 1 else "") +
              "; samples that meet their hint stop early, so expect less", flush=True)
    gen = generate_all(profile, cases, out, data, progress, client=client)
    per = {m: per_sample_metrics(gen["joints"][m], cases, evaluator, profile)
           for m in tqdm(profile.methods, desc="metrics", disable=not progress)}
    per["real"] = per_sample_metrics(cases["joints"], cases, evaluator, profile)
    density, joint = np.array(cases["density"]), np.array(cases["joint"])
    where = lambda mask: np.nonzero(mask)[0]  # noqa: E731
    single = [s for s in profile.joints if s != "all"]      # the paper's rows; "All" is their mean
    one = where(joint != "all")                              # the single-joint cases
    t1 = [m for m in TABLE1 if m in per] + ["real"]
    t2 = [m for m in TABLE2 + LEARNING if m in per] + ["real"]
    n_rows = (len(t1) * (len(single) + 1 + ("all" in profile.joints)) + len(t2)
              + (len(profile.methods) + 1) * len(profile.densities))
    bar = tqdm(total=n_rows, desc="bootstrap intervals", disable=not progress)

    def row(*a, **k):  # 109 rows of 1,000 resamples each in the full profile: a bar, row by row
        bar.update()
        return summarize(*a, **k)

    def table1_rows(p):
        out = {s: row(p, where(joint == s), density) for s in single}
        out["All"] = row(p, one, density, group=joint)
        if "all" in profile.joints:
            out["all_at_once"] = row(p, where(joint == "all"), density)
        return out
    results = {
        "profile": profile.to_dict(), "data": data, "cases": len(density), "code_version": code_version(),
        "machine": zoo._this_machine(),
        "threads": torch.get_num_threads(),
        "workers": len(client.scheduler_info()["workers"]) if client is not None else 0,   # 0: the serial run
        "run_by": _run_by(client),
        "date": time.strftime("%Y-%m-%d"), "departures": departures(profile),
        "generation_seconds": {m: round(v, 1) for m, v in gen["seconds"].items()},
        "chunks": {"total": len(profile.methods) * len(chunks(cases, profile.chunk)), "made_now": len(todo)},
        "table1": {m: table1_rows(per[m]) for m in t1},
        "table2": {m: row(per[m], one, density, group=joint) for m in t2},
        "by_density": {m: {str(d): row(per[m], where((density == d) & (joint != "all")), density, group=joint)
                           for d in profile.densities} for m in list(profile.methods) + ["real"]},
        "embedding": {m: {"multimodal_distance": multimodal_distance(cases["text_emb"], per[m]["embedding"]),
                          "fid_vs_real": frechet_distance(per["real"]["embedding"], per[m]["embedding"])}
                      for m in profile.methods},
        "claims": [],
    }
    bar.close()
    for cid, text, metric, better, worse, paper_rows in tqdm(CLAIMS, desc="claims", disable=not progress):
        if better not in per or worse not in per:
            continue
        diff = paired_difference(per[better], per[worse], metric, one, density, group=joint)  # on "All"
        sign = -1 if metric in LOWER_IS_BETTER else 1
        settings = [s for s in single if np.any(joint == s)]
        wins = sum(sign * _density_mean((per[better][metric] - per[worse][metric])[joint == s], density[joint == s]) > 0
                   for s in settings)
        results["claims"].append({"id": cid, "claim": text, "metric": metric, "better": better, "worse": worse,
                                  "difference": diff, "verdict": verdict(diff, metric in LOWER_IS_BETTER),
                                  "joint_settings_in_direction": f"{wins} of {len(settings)}",
                                  "paper": paper_holds(metric, paper_rows)})
    results["wall_seconds"] = round(time.time() - t0, 1)
    write_outputs(results, out)
    return results
