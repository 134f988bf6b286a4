"""The paper's evaluation protocol (Sec. 4, Tables 1 and 2) on the synthetic test split, as one resumable run.

    cases (caption, length, hint for one (joint, density) cell, seed) --every method--> motions (cached)
          --metrics, shipped evaluator--> per-case rows --bootstrap within strata--> Table 1, Table 2, verdicts

Cells: 7 joint settings (six joints and all six at once) x 5 densities (1, 2, 5 keyframes, 25 %, 100 %);
a figure is the mean over densities, "All" the mean of the six single-joint rows (OmniControl's reading).
Each case has its own seed (:mod:`humous_lite.seeding`), so its noise does not depend on its chunk.
R-precision is per sample (ranked against 31 other motions of the same method, ``rp_draws`` times), so it
can be split by cell and bootstrapped; its expectation is Guo et al.'s batch-of-32 figure.
Profiles (:data:`PROFILES`): ``smoke`` (tests), ``full`` (the README's tables), ``paper`` (the paper's budget).
Where the paper is unclear (:data:`PAPER_TABLES`) and the full protocol: docs/protocol.md.

The parts: :mod:`.protocol` (profiles, cases, the paper's figures and claims), :mod:`.generation` (the
cached generation), :mod:`.statistics` (metrics, intervals, verdicts), :mod:`.reports` (files, README block).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from ..weights import zoo
from .cluster import check_device
from .methods import METHODS, read_checkpoints, user_model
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


def check_statistics(data: str, names=None, checkpoints: dict | None = None) -> None:
    """Refuse a dataset whose Mean.npy / Std.npy are not the ones the checkpoints ``names`` (default: every
    checkpoint of the protocol's methods, and the evaluator) normalise with: their motions would be read on
    another scale (``data``: a spec or a HumanML3D folder). ``checkpoints``: the user's files that stand in
    for some of them (:func:`~humous_lite.evaluation.methods.read_checkpoints`); a mismatch names the file."""
    root = resolve_data(data)
    for f in ("Mean.npy", "Std.npy"):
        if not (root / f).is_file():
            raise FileNotFoundError(f"data: expected a HumanML3D folder with {f}, got {root} without one")
    mean, std = np.load(root / "Mean.npy"), np.load(root / "Std.npy")
    if names is None:
        names = sorted({METHODS[m][0] for m in ALL_METHODS}) + ["evaluator"]
    checkpoints = checkpoints or {}
    for name in names:
        user = checkpoints.get(name)
        if user is not None:
            norm = user_model(user).normalizer
        else:
            norm = (zoo.load_evaluator() if name == "evaluator" else zoo.load(name)).normalizer
        ref_mean, ref_std = np.asarray(norm.mean, dtype=np.float64), np.asarray(norm.std, dtype=np.float64)
        who = f"checkpoints: {user.path} (for {name})" if user is not None else f"data: {root}: the checkpoint {name!r}"
        for f, got, want in (("Mean.npy", mean, ref_mean), ("Std.npy", std, ref_std)):
            if got.shape != want.shape:
                raise ValueError(f"{who} expects statistics of shape {want.shape}; {root}'s {f} has shape {got.shape}")
        gap = max(float(np.abs(mean - ref_mean).max()), float(np.abs(std - ref_std).max()))
        if gap > 1e-4 * max(1.0, float(np.abs(ref_std).max())):
            if user is not None:
                raise ValueError(f"{who} was trained with a Mean / Std that differ from {root}'s Mean.npy / Std.npy "
                                 f"(largest difference {gap:.3g}): it was trained on other data; evaluate on the data "
                                 "it was trained on, or retrain it on this one")
            raise ValueError(f"data: {root}'s Mean.npy / Std.npy differ from those the checkpoint {name!r} was trained with "
                             f"(largest difference {gap:.3g}): its motions are on another scale; evaluate on the "
                             "checkpoints' data, or retrain the checkpoints on this folder"
                             + (f" and give it as {name}.pt in --checkpoints" if checkpoints else ""))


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


def _outside(out: Path, spec, user: dict) -> None:
    """Refuse an ``out`` that would write into the user's checkpoint folder (a folder given as ``checkpoints``,
    or one holding a file given by name): that folder is read, never written."""
    where = out.expanduser().resolve()
    if isinstance(spec, (str, Path)) and user and "=" not in str(spec):
        folder = Path(spec).expanduser().resolve()
        if where == folder or folder in where.parents:
            raise ValueError(f"out: expected a folder outside checkpoints {str(spec)!r} (it is read only), got {str(out)!r}")
    for c in user.values():
        if where == Path(c.path).expanduser().resolve().parent:
            raise ValueError(f"out: expected a folder other than the one holding checkpoints {c.path!r} (read only), "
                             f"got {str(out)!r}")


def _provenance(names, checkpoints: dict) -> dict:
    """Which file each checkpoint of the run came from, with its sha256 (the shipped ones' from the manifest)."""
    shipped = zoo.manifest()
    return {n: {"file": checkpoints[n].path, "sha256": checkpoints[n].sha256} if n in checkpoints
            else {"file": "shipped", "sha256": shipped[n]["sha256"]} for n in names}


def evaluate(profile: str | Profile = "full", out=None, data: str | None = None, progress: bool = True,
             device: str = "cpu", client=None, checkpoints=None, compile: bool = False) -> dict:
    """Run the protocol for ``profile`` and write its results under ``out`` (default ``results/<profile>``).

    ``data``: a split spec such as ``"synthetic:2000:1"`` or a HumanML3D folder (default: the spec the shipped
    evaluator and models were trained on); a folder whose Mean/Std are not the checkpoints' is refused
    (:func:`check_statistics`).
    ``device``: where the methods generate (``"cpu"``, ``"cuda"``, ``"cuda:N"``, ``"mps"``; checked before any
    work); the metrics run on the CPU. ``checkpoints``: a folder of ``<name>.pt`` or ``"NAME=PATH,..."``, the
    user's models in place of the shipped ones (read once, never written; their statistics must match the
    data's; their sha256 go into ``results["checkpoints"]``). ``compile``: the models through
    ``torch.compile`` (off by default: ``benchmarks/bench_evaluation_speed.py --compile``). ``client``: a
    Dask ``distributed.Client`` whose workers generate the chunks (:func:`generate_all`); the default runs
    them here, one after another. Returns the results dict that is also written to ``results.json``."""
    if isinstance(profile, str):
        if profile not in PROFILES:
            raise ValueError(f"profile: expected one of {sorted(PROFILES)}, got {profile!r}")
        profile = PROFILES[profile]
    device = check_device(device)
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
    names = sorted({METHODS[m][0] for m in profile.methods}) + ["evaluator"]
    user = {} if checkpoints is None else read_checkpoints(checkpoints, tuple(names))  # read once; never written
    _outside(out, checkpoints, user)
    evaluator = user_model(user["evaluator"]) if "evaluator" in user else zoo.load_evaluator()
    if data is not None:
        check_data(data, "data", split="test")  # "" or a malformed spec is refused, never replaced by the default
    data = evaluator.meta["train_config"]["data"] if data is None else data
    check_statistics(data, names, user)
    out.mkdir(parents=True, exist_ok=True)  # only once the inputs are known good
    cases = load_cases(profile, data)
    with torch.no_grad():
        cases["text_emb"] = evaluator.embed_text(cases["caption"]).numpy()
    todo = pending(profile, cases, out, data, user, device, compile)
    if progress and profile.name != "smoke":  # a long run says what it will cost before it starts
        workers = len(client.scheduler_info()["workers"]) if client is not None else 1
        c = cost_estimate(profile, cases, [t[:2] for t in todo], workers, device, user)
        print(f"profile {profile.name}: {c['cases']} cases x {c['refining_methods']} refining methods x {c['iterations']} "
              f"iterations; still to make: {len(todo)} chunks, {c['pending_sample_iterations']:,} sample-iterations at "
              f"{c['seconds_per_sample_iteration']} s each (about {c['frames']} frames): about {c['serial_minutes']:.0f} min "
              f"in one process here" + (f", {c['perfect_scaling_minutes']:.0f} min if {workers} workers scaled perfectly"
                                        if workers > 1 else "") +
              "; samples that meet their hint stop early, so expect less", flush=True)
    gen = generate_all(profile, cases, out, data, progress, client=client, device=device, checkpoints=user,
                       compile=compile)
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
        "device": device, "compile": compile, "checkpoints": _provenance(names, user),
        "date": time.strftime("%Y-%m-%d"), "departures": departures(profile),
        "generation_seconds": {m: round(v, 1) for m, v in gen["seconds"].items()}, "clock": gen["clock"],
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
