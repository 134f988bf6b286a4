"""Where the refinement starts: every start of the sweep on the same cases, before any Adam step.

    python benchmarks/bench_refine_start.py --profile full --cases 35

For x_T and DDIM inversion with {null condition, "", real caption} x {no guidance, the sampler's CFG} x
{10, 20, 50} inversion steps (:func:`humous_lite.sampling.refine_start.start_grid`), through Ours' model
(``spatial_cycle``) with the profile's refinement settings: the hint error of G(z_init), its distance to
the unrefined motion, L_reg (floor 4 ln 2 = 2.77), z_init's std and correlation with x_T, R-precision and
foot skating of G(z_init), and the first iteration's gradient norms and step cosine. The cases are the
profile's first ``--cases`` (the cells are filled in turn, so 35 is one per (joint, density) cell).
``--cache FILE`` keeps each finished start, so a stopped run resumes.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from humous_lite.weights import zoo
from humous_lite.evaluation.methods import METHODS
from benchlib import emit
from humous_lite.evaluation.budget import increasing
from humous_lite.evaluation.protocol import PROFILES, chunks, load_cases
from humous_lite.evaluation.statistics import per_sample_metrics
from humous_lite.sampling.refine_start import start_config, start_grid, start_stats
from humous_lite.seeding import generators, randn_tensor

FIGURES = ("hint_error", "distance_to_unrefined", "l_reg", "z_std", "z_corr_x_T", "grad_reward_norm", "grad_reg_norm",
           "grad_skate_norm", "step_cosine_reward")


def subset(cases: dict, idx: np.ndarray) -> dict:
    n = int(cases["length"][idx].max())
    out = {k: [v[i] for i in idx] for k, v in cases.items() if isinstance(v, list)}
    out.update(length=cases["length"][idx], joints=cases["joints"][idx, :n], hint=cases["hint"][idx][:, :n])
    return out


def positive_int(text: str) -> int:
    v = int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text}")
    return v


def increasing_steps(text: str) -> tuple[int, ...]:
    try:
        return increasing([int(v) for v in text.split(",")], "--inversion-steps")
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e).replace("--inversion-steps: ", "")) from None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="full", choices=sorted(PROFILES))
    ap.add_argument("--cases", type=positive_int, default=35, help="the profile's first N cases (35: one per cell)")
    ap.add_argument("--inversion-steps", type=increasing_steps, default=(10, 20, 50), help="K of the inversion, e.g. 10,20,50")
    ap.add_argument("--cache", type=Path, default=None, help="a JSON file keeping each finished start (resume)")
    ap.add_argument("--data", default=None, help="default: the checkpoints' own data")
    args = ap.parse_args()
    profile = PROFILES[args.profile]
    model = zoo.load(METHODS["ours"][0])
    all_cases = load_cases(profile, args.data or model.meta["train_config"]["data"])
    if args.cases > len(all_cases["caption"]):
        ap.error(f"--cases: expected at most the profile's {len(all_cases['caption'])} cases, got {args.cases}")
    cases = subset(all_cases, np.arange(args.cases))
    evaluator = zoo.load_evaluator()
    with torch.no_grad():
        cases["text_emb"] = evaluator.embed_text(cases["caption"]).numpy()
    rp_profile = profile if args.cases >= profile.rp_batch else PROFILES["smoke"]
    done = json.loads(args.cache.read_text()) if args.cache and args.cache.is_file() else {}
    grid = start_grid(args.inversion_steps)
    for label, overrides in tqdm(grid.items(), desc="starts"):
        if label in done:
            continue
        cfg = start_config(profile.refine, overrides)
        n = cases["joints"].shape[1]
        per = {k: torch.zeros(args.cases) for k in FIGURES}
        joints = torch.zeros(args.cases, n, 22, 3)
        for idx in chunks(cases, profile.chunk):
            lengths = cases["length"][idx]
            m = int(lengths.max())
            x_T = randn_tensor((len(idx), m, model.model.config.feature_dim),
                               generators([cases["seed"][i] for i in idx], len(idx)), lengths)
            s = start_stats(model, [cases["caption"][i] for i in idx], lengths, cases["hint"][idx][:, :m], cfg, x_T)
            for k in FIGURES:
                per[k][idx] = s[k].float()
            joints[idx, :m] = s["joints"]
        metrics = per_sample_metrics(joints, cases, evaluator, rp_profile)
        done[label] = {**{k: round(float(v.mean()), 4) for k, v in per.items()},
                       "r_precision": round(float(metrics["r_precision"].mean()), 4),
                       "foot_skating": round(float(metrics["foot_skating"].mean()), 4),
                       "overrides": overrides}
        if args.cache:
            args.cache.write_text(json.dumps(done, indent=1))
    emit({"profile": profile.name, "cases": args.cases, "model": METHODS["ours"][0],
          "refine": {k: getattr(profile.refine, k) for k in ("ddim_steps", "cfg_scale", "gamma", "skate_weight", "lr")},
          "starts": {k: done[k] for k in grid}})


if __name__ == "__main__":
    main()
