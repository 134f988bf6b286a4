"""What a profile of the evaluation costs, and where the time goes: each method on a sample of its cases.

    python benchmarks/bench_profile_cost.py --profile full --sample 7

Takes ``--sample`` cases spread over the profile's (joint, density) cells and lengths (every k-th case in
length order), generates them with every method of the profile as one batch, and scales each method's
seconds per case to the profile's number of cases. Early stopping makes a refined case's cost depend on
how hard it is, so the spread of the sample matters more than its size; read the estimate as +-30 %.
"""
from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
import torch

from humous_lite.weights import zoo
from humous_lite.evaluation.methods import generate
from benchlib import emit
from humous_lite.evaluation.protocol import PROFILES, load_cases


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--profile", default="full", choices=sorted(PROFILES))
    ap.add_argument("--sample", type=int, default=7)
    ap.add_argument("--methods", nargs="*", default=None)
    ap.add_argument("--max-frames", type=int, default=None, help="override the profile's clip-length cap")
    ap.add_argument("--iterations", type=int, default=None, help="override the profile's refinement iterations")
    args = ap.parse_args()
    profile = PROFILES[args.profile]
    if args.max_frames is not None:
        profile = dataclasses.replace(profile, max_frames=args.max_frames)
    if args.iterations is not None:
        profile = dataclasses.replace(profile, refine=dataclasses.replace(profile.refine, steps=args.iterations))
    data = zoo.load_evaluator().meta["train_config"]["data"]
    cases = load_cases(profile, data)
    n = len(cases["caption"])
    order = np.argsort(cases["length"].numpy(), kind="stable")
    pick = order[np.linspace(0, n - 1, min(args.sample, n)).round().astype(int)]
    lengths = cases["length"][pick]
    m = int(lengths.max())
    per_method = {}
    for method in args.methods or profile.methods:
        t0 = time.perf_counter()
        generate(method, [cases["caption"][i] for i in pick], lengths, cases["hint"][pick][:, :m], profile.refine,
                 seed=[int(cases["seed"][i]) for i in pick])
        s = time.perf_counter() - t0
        per_method[method] = {"seconds": round(s, 1), "seconds_per_case": round(s / len(pick), 2),
                              "profile_minutes": round(s / len(pick) * n / 60, 1)}
        print(method, per_method[method], flush=True)
    total = sum(v["profile_minutes"] for v in per_method.values())
    emit({"profile": args.profile, "max_frames": profile.max_frames, "iterations": profile.refine.steps, "cases": n, "sampled": [{"joint": cases["joint"][i], "density": int(cases["density"][i]),
                                                            "length": int(cases["length"][i])} for i in pick],
          "threads": torch.get_num_threads(), "methods": per_method, "estimated_minutes": round(total, 1)})


if __name__ == "__main__":
    main()
