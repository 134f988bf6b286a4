"""Control error of the text-only and the spatial models on the synthetic test split, printed as JSON.

For every controlled-joint setting (the six controllable joints and "all") and density (1, 2, 5
keyframes, 25 % and 100 % of the frames), hints are taken from the ground-truth test motions and every
model generates the same captions, lengths and starting noise (DDIM with classifier-free guidance). The
text-only model gets no hint: its error shows how far the text alone lands from the hint. Reported per
setting, per joint averaged over the densities (the paper's convention), and overall, with the foot-skating
ratio; then the relative improvement of the cycle-loss model over the no-cycle model with a paired
bootstrap 95 % interval, and the per-step training-time overhead of the cycle loss.

    python benchmarks/bench_control.py [--models mdm_t2m spatial_nocycle spatial_cycle] [--samples 32] [--steps 20]

``--spatial-guidance`` samples every model with OmniControl's spatial guidance
(:func:`humous_lite.sampling.omnicontrol.guided_ddim_sample`), the text-only model included (the hint then reaches it
through the guidance only), which says how much of a guided model's accuracy is the branch's.
"""
import argparse
import dataclasses
import time

import numpy as np
import torch
from tqdm.auto import tqdm

from humous_lite.weights import zoo
from benchlib import bootstrap_relative_gain, emit, test_batch
from humous_lite.data.hints import DENSITIES, make_hints
from humous_lite.data.humanml3d import HumanML3D, collate
from humous_lite.sampling.foot_guidance import FootGuidance
from humous_lite.sampling.omnicontrol import guided_ddim_sample
from humous_lite.sampling.setup import CFG_SCALE
from humous_lite.metrics import control_errors, foot_skating_ratio
from humous_lite.representation import features_to_joints
from humous_lite.skeleton import CONTROLLABLE_JOINTS, JOINT_NAMES
from humous_lite.data.spec import resolve_data

SETTINGS = [JOINT_NAMES[j] for j in CONTROLLABLE_JOINTS] + ["all"]


def cycle_overhead(reps: int = 8) -> dict:
    """Seconds per training step (batch 32) of the spatial branch without and with the cycle loss."""
    from humous_lite.data.hints import training_hints
    from humous_lite.models.controlnet import SpatialMDM
    from humous_lite.train import cycle_loss
    base = zoo.load("mdm_t2m")
    data = HumanML3D(resolve_data("synthetic:2000:1"), "train")
    b = collate([data[i] for i in range(32)])
    n = int(b["length"].max())
    x0, mask, lengths = b["motion"][:, :n], b["mask"][:, :n], b["length"]
    gt = features_to_joints(data.normalizer.denormalize(x0))
    g = torch.Generator().manual_seed(0)
    hint = training_hints(gt, lengths, generator=g)
    model = SpatialMDM(base.model, np.zeros((22, 3)), np.ones((22, 3))).train()
    opt = torch.optim.AdamW(model.trainable_parameters(), lr=1e-5)
    text = torch.randn(32, 384, generator=g)
    t = torch.randint(0, 1000, (32,), generator=g)
    xt = base.diffusion.q_sample(x0, t, torch.randn(x0.shape, generator=g))
    out = {}
    for name, weight in (("no_cycle", 0.0), ("cycle", 1.0)):
        times = []
        for r in range(reps + 1):
            t0 = time.perf_counter()
            pred = model(xt, t, text, mask, hint=hint)
            loss = ((pred - x0) ** 2 * mask[..., None]).mean()
            if weight:
                loss = loss + weight * cycle_loss(pred, hint, data.normalizer, t)
            opt.zero_grad()
            loss.backward()
            opt.step()
            if r:
                times.append(time.perf_counter() - t0)
        out[f"{name}_s_per_step"] = round(float(np.median(times)), 4)
    out["cycle_overhead"] = round(out["cycle_s_per_step"] / out["no_cycle_s_per_step"] - 1, 3)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", nargs="+", default=["mdm_t2m", "spatial_nocycle", "spatial_cycle"],
                    help="zoo names or checkpoint files; text-only models are evaluated without a hint")
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--cfg-scale", type=float, default=CFG_SCALE)
    ap.add_argument("--spatial-cfg-scale", type=float, default=None,
                    help="the spatial models' text scale (default: --cfg-scale, the text-only model's)")
    ap.add_argument("--hint-cfg-scale", type=float, default=1.0,
                    help="the spatial models' hint scale beside the text scale (humous_lite.diffusion.dual_guided)")
    ap.add_argument("--settings", nargs="+", default=SETTINGS)
    ap.add_argument("--densities", nargs="+", type=int, default=list(DENSITIES))
    ap.add_argument("--seed", type=int, default=10)
    ap.add_argument("--no-overhead", action="store_true")
    ap.add_argument("--foot-guidance", default=None, metavar="K=V,...",
                    help="sample with humous_lite.sampling.foot_guidance.FootGuidance ('default' or e.g. strength=0.3,t_max=400)")
    ap.add_argument("--spatial-guidance", action="store_true",
                    help="sample with OmniControl's spatial guidance (every model, the text-only one too)")
    args = ap.parse_args()
    if args.spatial_guidance and args.foot_guidance:
        ap.error("--spatial-guidance and --foot-guidance: choose one (the guided sampler has no foot guidance)")
    fg = FootGuidance.from_spec(args.foot_guidance) if args.foot_guidance else None
    models = {m: zoo.load_spec(m) for m in args.models}
    batch = test_batch(next(iter(models.values())).meta["train_config"]["data"], args.samples)  # the first model's data
    captions, lengths, gt = batch.captions, batch.lengths, batch.joints
    per_setting, per_sample, skate = {}, {m: [] for m in models}, {m: [] for m in models}
    t0 = time.time()
    bar = tqdm(total=len(args.settings) * len(args.densities) * len(models), desc="settings x densities x models")
    for si, setting in enumerate(args.settings):
        joint = setting if setting == "all" else JOINT_NAMES.index(setting)
        for density in args.densities:
            hint = make_hints(gt, lengths, joint=joint, density=density,
                              generator=torch.Generator().manual_seed(args.seed * 1000 + si * 10 + density))
            row = {}
            for name, model in models.items():
                if args.spatial_guidance:
                    _, joints = guided_ddim_sample(model, captions, lengths, hint, steps=args.steps,
                                                   cfg_scale=args.cfg_scale, seed=args.seed)
                else:
                    cfg = args.cfg_scale if not model.spatial or args.spatial_cfg_scale is None else args.spatial_cfg_scale
                    _, joints = model.sample(captions, lengths, steps=args.steps, cfg_scale=cfg, seed=args.seed,
                                             hint=hint if model.spatial else None, foot_guidance=fg,
                                             hint_cfg_scale=args.hint_cfg_scale if model.spatial else 1.0)
                e = control_errors(joints.numpy(), hint.positions.numpy(), hint.mask.numpy())
                sk = foot_skating_ratio(joints.numpy(), lengths.tolist())
                row[name] = {k: round(v, 4) for k, v in e.items() if k != "per_sample"} | {"foot_skating": round(sk, 4)}
                per_sample[name].append(e["per_sample"]["avg_err"])
                skate[name].append(sk)
                bar.update(1)
            per_setting[f"{setting}@{density}"] = row
    bar.close()
    summary = {}
    for name in models:
        rows = [per_setting[k][name] for k in per_setting]
        summary[name] = {k: round(float(np.mean([r[k] for r in rows])), 4) for k in rows[0]}
        summary[name]["per_joint_avg_err"] = {
            s: round(float(np.mean([per_setting[f"{s}@{d}"][name]["avg_err"] for d in args.densities])), 4) for s in args.settings}
    out = {"samples_per_setting": len(captions), "sampler": f"DDIM-{args.steps}", "cfg_scale": args.cfg_scale, "spatial_cfg_scale": args.spatial_cfg_scale, "hint_cfg_scale": args.hint_cfg_scale,
           "foot_guidance": None if fg is None else dataclasses.asdict(fg), "spatial_guidance": args.spatial_guidance,
           "settings": args.settings, "densities": args.densities, "summary": summary}
    names = list(models)
    text_only = [m for m in names if not models[m].spatial]
    spatial = [m for m in names if models[m].spatial]
    for m in spatial:
        for ref in text_only:
            gain, ci = bootstrap_relative_gain(np.concatenate(per_sample[ref]), np.concatenate(per_sample[m]))
            out[f"{m}_vs_{ref}_avg_err_reduction"] = {"gain": round(gain, 4), "ci95": [round(c, 4) for c in ci]}
    if "spatial_nocycle" in models and "spatial_cycle" in models:
        gain, ci = bootstrap_relative_gain(np.concatenate(per_sample["spatial_nocycle"]), np.concatenate(per_sample["spatial_cycle"]))
        out["cycle_vs_nocycle_avg_err_reduction"] = {"gain": round(gain, 4), "ci95": [round(c, 4) for c in ci]}
    out["per_setting"] = per_setting
    out["seconds"] = round(time.time() - t0, 1)
    if not args.no_overhead:
        out["training_step"] = cycle_overhead()
    emit(out)


if __name__ == "__main__":
    main()
