"""Runtime refinement: control error, text adherence and foot skating before and after, and its speed (JSON).

Quality (``--mode quality``): single-action test motions of the synthetic split (so that the action probes
of ``humous_lite.probes`` can judge text adherence), hints from their ground truth for the chosen joints
and densities; the unrefined spatial sample against refinement variants: ``ours`` (inversion from "",
probability regulariser), ``random_noreg`` (random start, no regulariser) and ``paper`` (400 iterations).

Speed (``--mode speed``): seconds per refinement iteration and per sample for batch sizes 1, 8 and 32 of
196-frame clips through DDIM-10 with guidance, the FLOP rate against the measured matrix-multiply rate,
and peak resident memory with and without gradient checkpointing (each case in a fresh process).

    python benchmarks/bench_refine.py --mode quality [--model spatial_cycle] [--samples 8] [--steps 60]
    python benchmarks/bench_refine.py --mode speed
"""
import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np
import torch

from humous_lite import zoo
from humous_lite.data.hints import make_hints
from humous_lite.data.humanml3d import load_entries
from humous_lite.data.synthetic import generate_motion
from humous_lite.metrics import control_errors, foot_skating_ratio
from humous_lite.probes import family_of, probe
from humous_lite.refine import RefineConfig, refine
from humous_lite.train import resolve_data


def probe_cases(spec: str, limit: int, max_frames: int):
    _, _, seed = spec.split(":")
    root = resolve_data(spec)
    cases = []
    for e in load_entries(root, "test"):
        if e.name != e.source:
            continue
        m = generate_motion(int(seed), int(e.name))
        fam = family_of(m.labels, m.program)
        if fam is None:
            continue
        n = min(len(m.joints) - 1, max_frames) // 4 * 4
        cases.append((fam, [c for c in m.captions if c.start == 0 and c.end == 0][0].text, m.labels, n,
                      torch.as_tensor(m.joints[:n], dtype=torch.float32)))
        if len(cases) == limit:
            break
    return cases


def evaluate(joints, hint, cases, lengths):
    e = control_errors(joints.numpy(), hint.positions.numpy(), hint.mask.numpy())
    passed = [probe(f, j[:n].numpy(), lab) for (f, _, lab, n, _), j in zip(cases, joints)]
    return {"avg_err": e["avg_err"], "traj_err_50cm": e["traj_err_50cm"], "probe_pass": float(np.mean(passed)),
            "foot_skating": foot_skating_ratio(joints.numpy(), lengths.tolist())}


def quality(args):
    model = zoo.load(args.model)
    cases = probe_cases(model.meta["train_config"]["data"], args.samples, args.max_frames)
    lengths = torch.tensor([c[3] for c in cases])
    n = int(lengths.max())
    gt = torch.zeros(len(cases), n, 22, 3)
    for i, c in enumerate(cases):
        gt[i, :c[3]] = c[4]
    captions = [c[1] for c in cases]
    variants = {
        "ours": RefineConfig(steps=args.steps, init="inversion_empty", gamma=args.gamma, lr=args.lr),
        "random_noreg": RefineConfig(steps=args.steps, init="random", gamma=0.0, lr=args.lr),
        "ours_inv50_zero_eps": RefineConfig(steps=args.steps, init="inversion_empty", gamma=args.gamma, lr=args.lr,
                                            inversion_steps=50, inversion_first_step="zero_eps"),
    }
    if args.paper:
        variants["paper"] = RefineConfig()
    for lr in args.sweep_lr:
        variants[f"ours_lr{lr:g}"] = RefineConfig(steps=args.steps, init="inversion_empty", gamma=args.gamma, lr=lr)
    for gamma in args.sweep_gamma:
        variants[f"ours_gamma{gamma:g}"] = RefineConfig(steps=args.steps, init="inversion_empty", gamma=gamma, lr=args.lr)
    rows = {}
    for joint in args.joints:
        for density in args.densities:
            hint = make_hints(gt, lengths, joint=joint, density=density, generator=torch.Generator().manual_seed(density))
            x_T = torch.randn(len(cases), n, 263, generator=torch.Generator().manual_seed(0))
            _, j0 = model.sample(captions, lengths, steps=10, x_T=x_T, hint=hint)
            row = {"unrefined": evaluate(j0, hint, cases, lengths)}
            for name, cfg in variants.items():
                t0 = time.time()
                res = refine(model, captions, lengths, hint, cfg, progress=False)
                row[name] = evaluate(res.joints, hint, cases, lengths) | {
                    "iterations": len(res.history), "seconds": round(time.time() - t0, 1),
                    "z_std": float(np.mean(res.history[-1]["z_std"]))}
            rows[f"{joint}@{density}"] = row
    names = ["unrefined", *variants]
    summary = {m: {k: round(float(np.mean([rows[s][m][k] for s in rows])), 4) for k in rows[next(iter(rows))][m]} for m in names}
    print(json.dumps({"model": args.model, "samples": len(cases), "families": sorted({c[0] for c in cases}),
                      "refine_steps": args.steps, "summary": summary, "per_setting": rows}, indent=2))


def speed_worker(batch: int, checkpointing: bool, iters: int, model_name: str):
    torch.manual_seed(0)
    model = zoo.load(model_name)
    n = 196
    lengths = torch.full((batch,), n)
    pos, mask = torch.zeros(batch, n, 22, 3), torch.zeros(batch, n, 22, dtype=torch.bool)
    mask[:, ::40, 0] = True
    pos[:, :, 0, 1] = 0.9
    pos = pos * mask[..., None]
    from humous_lite.data.hints import Hint
    hint = Hint(pos, mask)
    z = torch.randn(batch, n, 263, generator=torch.Generator().manual_seed(0))
    cfg = RefineConfig(steps=iters, init="random", checkpointing=checkpointing)
    res = refine(model, ["a person walks forward"] * batch, lengths, hint, cfg, z_init=z, progress=False)
    secs = float(np.median([h["seconds"] for h in res.history[1:]]))
    # forward and backward through K steps with guidance (2 model calls per step), backward ~ 2x forward
    flops = 3 * 2 * cfg.ddim_steps * model.model.flops_per_forward(n) * batch
    a = torch.randn(1024, 1024)
    a @ a
    best = min(_timed(lambda: a @ a) for _ in range(5))
    rate = 2 * 1024 ** 3 / best
    print(json.dumps({"batch": batch, "checkpointing": checkpointing, "s_per_iteration": round(secs, 3),
                      "s_per_iteration_per_sample": round(secs / batch, 4),
                      "gflops_per_s": round(flops / secs / 1e9, 1), "matmul_gflops_per_s": round(rate / 1e9, 1),
                      "fraction_of_matmul": round(flops / secs / rate, 3),
                      "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}))


def _timed(fn):
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def speed(args):
    out = []
    for batch in args.batches:
        for ckpt in (False, True):
            cmd = [sys.executable, __file__, "--worker", str(batch), str(int(ckpt)), str(args.iters), args.model]
            res = subprocess.run(cmd, capture_output=True, text=True, check=True)
            out.append(json.loads(res.stdout.strip().splitlines()[-1]))
    print(json.dumps({"model": args.model, "frames": 196, "ddim_steps": 10, "guidance": 2.5, "cases": out}, indent=2))


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        batch, ckpt, iters, name = int(sys.argv[2]), bool(int(sys.argv[3])), int(sys.argv[4]), sys.argv[5]
        speed_worker(batch, ckpt, iters, name)
        return
    ap = argparse.ArgumentParser()
    ap.add_argument("--mode", choices=["quality", "speed"], default="quality")
    ap.add_argument("--model", default="spatial_cycle")
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--max-frames", type=int, default=120)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--lr", type=float, default=5e-2)
    ap.add_argument("--gamma", type=float, default=0.01)
    ap.add_argument("--joints", nargs="+", default=["pelvis", "right_wrist"])
    ap.add_argument("--densities", nargs="+", type=int, default=[1, 5, 100])
    ap.add_argument("--sweep-lr", nargs="*", type=float, default=[])
    ap.add_argument("--sweep-gamma", nargs="*", type=float, default=[])
    ap.add_argument("--paper", action="store_true", help="also run the paper's 400 iterations")
    ap.add_argument("--batches", nargs="+", type=int, default=[1, 8, 32])
    ap.add_argument("--iters", type=int, default=3)
    args = ap.parse_args()
    quality(args) if args.mode == "quality" else speed(args)


if __name__ == "__main__":
    main()
