"""What OmniControl's guidance scale per sample changes: OmniControl-lite on a profile's cases, batched as
the evaluation batches them, with the scale each sample's own keyframes give (OmniControl's, shipped)
against one scale per batch from the batch's most constrained sample.

    python benchmarks/bench_omnicontrol_scale.py --profile full

OmniControl scales its spatial guidance by 20 / (the keyframe count of the sample's most constrained joint).
Taking that count over the whole batch gives a 1-keyframe case beside a dense one a scale up to 100 times
too weak. Prints the average control error (m) per keyframe density over the single-joint cases, their
mean ("All") and the all-at-once cases, for both scales, from the same starting noise.
"""
from __future__ import annotations

import argparse

import numpy as np
import torch
from tqdm.auto import tqdm

from humous_lite.weights import zoo
from humous_lite.evaluation.methods import METHODS
from benchlib import emit
from humous_lite.evaluation.protocol import PROFILES, chunks, load_cases
from humous_lite.metrics import control_errors
from humous_lite.sampling.omnicontrol import guided_ddim_sample
from humous_lite.seeding import generators, randn_tensor


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--profile", default="full", choices=sorted(PROFILES))
    ap.add_argument("--data", default=None, help="default: the checkpoints' own data")
    args = ap.parse_args()
    profile = PROFILES[args.profile]
    model = zoo.load(METHODS["omnicontrol_lite"][0])
    cases = load_cases(profile, args.data or model.meta["train_config"]["data"])
    n = cases["joints"].shape[1]
    joints = {k: torch.zeros(len(cases["caption"]), n, 22, 3) for k in ("per_sample", "per_batch")}
    for idx in tqdm(chunks(cases, profile.chunk), desc="chunks"):
        captions, lengths = [cases["caption"][i] for i in idx], cases["length"][idx]
        m = int(lengths.max())
        hint = cases["hint"][idx][:, :m]
        batch_scale = 20.0 / float(hint.mask.sum(1).max().clamp_min(1))
        for key, scale in (("per_sample", None), ("per_batch", batch_scale)):
            x_T = randn_tensor((len(idx), m, model.model.config.feature_dim),
                               generators([cases["seed"][i] for i in idx], len(idx)), lengths)
            joints[key][idx, :m] = guided_ddim_sample(model, captions, lengths, hint, steps=profile.refine.ddim_steps,
                                                      cfg_scale=profile.refine.cfg_scale, x_T=x_T, scale=scale)[1][:, :m]
    density, single = np.array(cases["density"]), np.array(cases["joint"]) != "all"
    result = {"profile": profile.name, "cases": len(cases["caption"])}
    for key, j in joints.items():
        err = control_errors(j.numpy(), cases["hint"].positions.numpy(), cases["hint"].mask.numpy())["per_sample"]["avg_err"]
        result[key] = {"avg_err_by_density": {int(d): round(float(err[(density == d) & single].mean()), 4)
                                              for d in profile.densities},
                       "avg_err_all": round(float(err[single].mean()), 4),
                       "avg_err_all_at_once": round(float(err[~single].mean()), 4) if (~single).any() else None}
    emit(result)


if __name__ == "__main__":
    main()
