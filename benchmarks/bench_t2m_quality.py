"""Text adherence of a text-to-motion checkpoint, printed as JSON.

Held-out test captions of single-action synthetic motions (the test split of the data the checkpoint was
trained on), generated at their real lengths with DDIM-50 and classifier-free guidance; each sample is
checked with its action family's physical probe (``humous_lite.evaluation.probes``). The same probes on the real test
motions show what the probes themselves let through. Also: the foot-skating ratio of generated locomotion,
and the jitter of the samples against the real motions (mean |second difference| of the joint positions,
cm per frame^2): residual noise can pass a probe by itself (a jittering pelvis "rises" 8 cm), so a pass
rate only counts next to a jitter close to the data's. For the same reason the probes are run a second time
on the samples (and the real motions) low-pass filtered along time (a Gaussian of SMOOTH_SIGMA frames,
which removes frame-to-frame shaking but keeps a jump's 7-10 frame flight): a pass that survives the filter
is not noise. Foot skating is given for the samples, the filtered samples (what is left is sliding, not
shaking) and the real motions.

    python benchmarks/bench_t2m_quality.py [--checkpoint PATH] [--steps 50] [--cfg-scale 2.5] [--limit 160]
                                           [--seed 0] [--foot-guidance default | key=value,...]
"""
import argparse
import dataclasses
import time
from collections import defaultdict

import numpy as np

from benchlib import add_model_argument, emit, model_from_args, model_label
from humous_lite.sampling.foot_guidance import FootGuidance
from humous_lite.metrics import foot_skating_ratio
from humous_lite.evaluation.probes import probe, probe_cases
from humous_lite.sampling.setup import CFG_SCALE

# frames at 20 fps: the filter's gain is 0 for a 2-frame period, 0.06 for 4 frames, 0.5 for 8, 0.9 for 20
SMOOTH_SIGMA = 1.5


def smooth(joints: np.ndarray) -> np.ndarray:
    """``(N, 22, 3)`` joints low-pass filtered along time (see SMOOTH_SIGMA)."""
    from scipy.ndimage import gaussian_filter1d
    return gaussian_filter1d(joints, SMOOTH_SIGMA, axis=0, mode="nearest")


def main():
    ap = argparse.ArgumentParser()
    add_model_argument(ap, "mdm_t2m")
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--cfg-scale", type=float, default=CFG_SCALE)
    ap.add_argument("--limit", type=int, default=160)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--foot-guidance", default=None, metavar="K=V,...",
                    help="sample with humous_lite.sampling.foot_guidance.FootGuidance ('default' or e.g. strength=0.3,iterations=10)")
    args = ap.parse_args()
    fg = FootGuidance.from_spec(args.foot_guidance) if args.foot_guidance else None
    model = model_from_args(args)
    # every probe-able single-action test motion at its real length: no multiple of 4, and no cut below
    # the longest clip the model samples (196 frames; the synthetic clips are shorter)
    cases = probe_cases(model.meta["train_config"]["data"], "test", limit=args.limit, max_frames=196, multiple=1)
    results = defaultdict(lambda: {"n": 0, "pass": 0, "gt_pass": 0, "pass_smoothed": 0, "gt_pass_smoothed": 0})
    skate, jitter, gt_jitter, t0 = defaultdict(list), [], [], time.time()
    d2 = lambda j: float(np.abs(np.diff(j, 2, axis=0)).mean() * 100)
    for i in range(0, len(cases), args.batch):
        chunk = cases[i:i + args.batch]
        lengths = [c["length"] for c in chunk]
        _, joints = model.sample([c["caption"] for c in chunk], lengths, steps=args.steps, cfg_scale=args.cfg_scale,
                                 seed=args.seed + i, foot_guidance=fg)
        for c, j in zip(chunk, joints.numpy()):
            fam, labels, n_frames, gt = c["family"], c["labels"], c["length"], c["joints"]
            r = results[fam]
            r["n"] += 1
            sample = j[:n_frames]
            for key, motion in (("pass", sample), ("gt_pass", gt), ("pass_smoothed", smooth(sample)),
                                ("gt_pass_smoothed", smooth(gt))):
                r[key] += probe(fam, motion, labels)
            jitter.append(d2(sample))
            gt_jitter.append(d2(gt))
            if fam in ("walk", "run"):
                for key, motion in (("sample", sample), ("sample_smoothed", smooth(sample)), ("ground_truth", gt)):
                    skate[key].append(foot_skating_ratio(motion))
    total = sum(r["n"] for r in results.values())
    rate = lambda key: round(sum(r[key] for r in results.values()) / max(total, 1), 3)
    out = {
        "checkpoint": model_label(args), "sampler": f"DDIM-{args.steps}", "cfg_scale": args.cfg_scale,
        "foot_guidance": None if fg is None else dataclasses.asdict(fg),
        "samples": total, "pass_rate": rate("pass"), "ground_truth_pass_rate": rate("gt_pass"),
        "smoothing_sigma_frames": SMOOTH_SIGMA,
        "pass_rate_smoothed": rate("pass_smoothed"), "ground_truth_pass_rate_smoothed": rate("gt_pass_smoothed"),
        "per_family": {f: {**r, "rate": round(r["pass"] / r["n"], 3)} for f, r in sorted(results.items())},
        **({"locomotion_foot_skating": round(float(np.mean(skate["sample"])), 4),
            "locomotion_foot_skating_smoothed": round(float(np.mean(skate["sample_smoothed"])), 4),
            "ground_truth_locomotion_foot_skating": round(float(np.mean(skate["ground_truth"])), 4)} if skate else {}),
        "jitter_cm": round(float(np.mean(jitter)), 3), "ground_truth_jitter_cm": round(float(np.mean(gt_jitter)), 3),
        "seconds": round(time.time() - t0, 1),
    }
    emit(out)


if __name__ == "__main__":
    main()
