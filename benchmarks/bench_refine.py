"""Runtime refinement: control error, text adherence and foot skating before and after, and its speed (JSON).

Quality (``--mode quality``): single-action test motions of the synthetic split (so that the action probes
of ``humous_lite.evaluation.probes`` can judge text adherence), each with a hint from its ground truth for one of the
30 (joint, density) settings of the protocol (six controllable joints x densities 1, 2, 5, 25 %, 100 %),
all refined in one batch; the unrefined spatial sample against refinement variants (``variants``):
``ours`` (the library's defaults), ``random_noreg`` (the naive refinement), ``paper`` (400 iterations)...
Every mean comes with a bootstrap 95 % interval over the motions.

Speed (``--mode speed``): seconds per refinement iteration and per sample for batch sizes 1, 8 and 32 of
196-frame clips through DDIM-10 with guidance, the FLOP rate against the measured matrix-multiply rate,
and peak resident memory with and without gradient checkpointing (each case in a fresh process).

    python benchmarks/bench_refine.py --mode quality [--samples 30] [--steps 400] [--variants ours random_noreg paper]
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

from humous_lite.weights import zoo
from benchlib import bootstrap_ci, emit
from humous_lite.data.hints import Hint, make_hints
from humous_lite.workshop.doctor import matmul_gflops
from humous_lite.metrics import control_errors, foot_skating_ratio
from humous_lite.evaluation.probes import probe
from humous_lite.evaluation.probes import probe_cases as library_probe_cases
from humous_lite.sampling.refine import PAPER, RefineConfig, refine
from humous_lite.sampling.setup import CFG_SCALE


def probe_cases(spec: str, limit: int, max_frames: int):
    """(family, caption, labels, length, joints) tuples of :func:`humous_lite.evaluation.probes.probe_cases`."""
    return [(c["family"], c["caption"], c["labels"], c["length"], torch.as_tensor(c["joints"], dtype=torch.float32))
            for c in library_probe_cases(spec, "test", limit, max_frames)]


JOINTS = ["pelvis", "left_foot", "right_foot", "head", "left_wrist", "right_wrist"]
DENSITIES = [1, 2, 5, 25, 100]


def variants(args) -> dict:
    """The refinement variants compared (fast defaults unless --steps says otherwise)."""
    base = dict(steps=args.steps, warmup=min(RefineConfig().warmup, max(args.steps // 4, 1)))
    return {
        "ours": RefineConfig(**base),                                            # the library's defaults
        "ours_no_skate_term": RefineConfig(**base, skate_weight=0.0),            # the paper's loss exactly
        "random_noreg": RefineConfig(**base, init="random", gamma=0.0),          # the naive refinement
        "random_reg": RefineConfig(**base, init="random"),
        "inversion_noreg": RefineConfig(**base, gamma=0.0),
        "ours_no_stop": RefineConfig(**base, stop_below=0.0),                    # every sample runs every iteration
        "ours_dno_lr": RefineConfig(**base, lr=5e-2),                            # motion DNO's learning rate
        "paper": PAPER,                                                          # 400 iterations, DDIM-10
        "paper_with_skate_term": RefineConfig(steps=400, warmup=50),
    }


def mixed_hint(gt, lengths, seed=0):
    """One (joint, density) setting per motion, cycling through the 30 settings of the protocol."""
    hints, settings = [], []
    for i in range(len(gt)):
        joint, density = JOINTS[i % 6], DENSITIES[(i // 6) % 5]
        h = make_hints(gt[i:i + 1], lengths[i:i + 1], joint=joint, density=density,
                       generator=torch.Generator().manual_seed(seed + i))
        hints.append(h)
        settings.append((joint, density))
    return Hint(torch.cat([h.positions for h in hints]), torch.cat([h.mask for h in hints])), settings


def evaluate(joints, hint, cases, lengths, settings=None):
    e = control_errors(joints.numpy(), hint.positions.numpy(), hint.mask.numpy())
    passed = np.array([probe(f, j[:n].numpy(), lab) for (f, _, lab, n, _), j in zip(cases, joints)], dtype=float)
    skate = np.array([foot_skating_ratio(j[:n].numpy()) for j, n in zip(joints, lengths.tolist())])
    out = {"avg_err": e["avg_err"], "avg_err_ci95": ci95(e["per_sample"]["avg_err"]),
           "traj_err_50cm": e["traj_err_50cm"], "loc_err_50cm": e["loc_err_50cm"],
           "probe_pass": float(passed.mean()), "probe_pass_ci95": ci95(passed),
           "foot_skating": float(skate.mean()), "foot_skating_ci95": ci95(skate)}
    if settings is not None:
        per = e["per_sample"]["avg_err"]
        out["avg_err_by_joint"] = {jn: round(float(np.mean([p for p, s in zip(per, settings) if s[0] == jn])), 4) for jn in JOINTS}
        out["avg_err_by_density"] = {str(d): round(float(np.mean([p for p, s in zip(per, settings) if s[1] == d])), 4) for d in DENSITIES}
    return out


def ci95(x) -> list[float]:
    """The bootstrap 95 % interval of the mean of ``x``, as the JSON shows it."""
    return [round(c, 4) for c in bootstrap_ci(x)[1]]


def quality(args):
    torch.set_num_threads(args.threads) if args.threads else None
    model = zoo.load_spec(args.model)
    cases = probe_cases(model.meta["train_config"]["data"], args.samples, args.max_frames)
    lengths = torch.tensor([c[3] for c in cases])
    n = int(lengths.max())
    gt = torch.zeros(len(cases), n, 22, 3)
    for i, c in enumerate(cases):
        gt[i, :c[3]] = c[4]
    captions = [c[1] for c in cases]
    hint, settings = mixed_hint(gt, lengths)
    x_T = torch.randn(len(cases), n, 263, generator=torch.Generator().manual_seed(0))
    _, j0 = model.sample(captions, lengths, steps=10, x_T=x_T, hint=hint)
    out = {"model": args.model, "samples": len(cases), "frames_max": n, "frames_mean": float(lengths.float().mean()),
           "families": sorted({c[0] for c in cases}), "threads": torch.get_num_threads(),
           "settings": "one (joint, density) per motion, cycling over 6 joints x 5 densities",
           "results": {"unrefined": evaluate(j0, hint, cases, lengths, settings)}}
    table = variants(args)
    for name in args.variants:
        cfg = table[name]
        t0 = time.time()
        res = refine(model, captions, lengths, hint, cfg, progress=args.progress)
        curve = [float(np.mean(h["reward"])) for h in res.history]
        out["results"][name] = evaluate(res.joints, hint, cases, lengths, settings) | {
            "iterations": len(res.history), "seconds": round(time.time() - t0, 1),
            "sample_iterations": int(sum(h["active"] for h in res.history)),
            "s_per_iteration": round(float(np.median([h["seconds"] for h in res.history])), 3),
            "z_std": round(float(np.mean(res.history[-1]["z_std"])), 4),
            "reward_at": {str(k): round(curve[k - 1], 4) for k in (10, 20, 30, 40, 60, 100, 200, 400) if k <= len(curve)},
            "config": cfg.to_dict()}
        print(json.dumps({name: out["results"][name]}), file=sys.stderr, flush=True)
    emit(out)


def speed_worker(batch: int, checkpointing: bool, iters: int, model_name: str):
    torch.manual_seed(0)
    model = zoo.load_spec(model_name)
    n = 196
    lengths = torch.full((batch,), n)
    pos, mask = torch.zeros(batch, n, 22, 3), torch.zeros(batch, n, 22, dtype=torch.bool)
    mask[:, ::40, 0] = True
    pos[:, :, 0, 1] = 0.9
    pos = pos * mask[..., None]
    hint = Hint(pos, mask)
    z = torch.randn(batch, n, 263, generator=torch.Generator().manual_seed(0))
    cfg = RefineConfig(steps=iters, init="random", checkpointing=checkpointing, stop_below=0.0)
    res = refine(model, ["a person walks forward"] * batch, lengths, hint, cfg, z_init=z, progress=False)
    secs = float(np.median([h["seconds"] for h in res.history[1:]]))
    # forward and backward through K steps with guidance (2 model calls per step), backward ~ 2x forward
    # the cross-attention reads the condition token and the hinted frames only (SpatialMDM.key_tokens)
    keys = 1 + int(hint.frame_mask[0].sum())
    flops = 3 * 2 * cfg.ddim_steps * model.model.flops_per_forward(n, n_keys=keys) * batch
    rate = matmul_gflops(1024, repeat=5) * 1e9  # in this worker, beside the refinement it is compared with
    ceiling = kernel_ceiling(model.model.config, batch, n + 1)
    print(json.dumps({"batch": batch, "checkpointing": checkpointing, "s_per_iteration": round(secs, 3),
                      "s_per_iteration_per_sample": round(secs / batch, 4),
                      "gflops_per_s": round(flops / secs / 1e9, 1), "matmul_gflops_per_s": round(rate / 1e9, 1),
                      "fraction_of_matmul": round(flops / secs / rate, 3),
                      "kernel_ceiling_gflops_per_s": round(ceiling["gflops_per_s"], 1),
                      "kernel_rates_gflops_per_s": ceiling["rates"],
                      "fraction_of_kernel_ceiling": round(flops / secs / ceiling["gflops_per_s"] / 1e9, 3),
                      "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}))


def kernel_ceiling(config, batch: int, tokens: int) -> dict:
    """The FLOP rate this machine reaches on the model's own kernels, one transformer layer's mix.

    Each layer of width d multiplies (batch * tokens, d) activations by d x 3d (query, key, value),
    d x d (attention output), d x ff and ff x d (feed-forward) weights, and runs attention with head
    dimension d / heads. Each kernel is timed alone (forward; the backward's transposed products are
    assumed to run at the same rate), and the ceiling is their FLOP-weighted harmonic mean: the rate
    of a chain that did nothing but these kernels. Far below the 1024^2 rate for d = 128.
    """
    d, ff, h = config.d_model, config.ff_size, config.num_heads
    m = batch * tokens
    x, y = torch.randn(m, d), torch.randn(m, ff)
    weights = {"qkv": torch.randn(d, 3 * d), "attn_out": torch.randn(d, d), "ff_in": torch.randn(d, ff)}
    kernels = {name: (lambda w=w: x @ w, 2 * m * w.shape[0] * w.shape[1]) for name, w in weights.items()}
    w_out = torch.randn(ff, d)
    kernels["ff_out"] = (lambda: y @ w_out, 2 * m * ff * d)
    q = torch.randn(batch, h, tokens, d // h)
    kernels["attention"] = (lambda: torch.nn.functional.scaled_dot_product_attention(q, q, q), 4 * batch * tokens * tokens * d)
    rates, seconds, total = {}, 0.0, 0
    for name, (fn, flop) in kernels.items():
        fn()
        t = min(_timed(fn) for _ in range(5))
        rates[name] = round(flop / t / 1e9, 1)
        seconds, total = seconds + t, total + flop
    return {"gflops_per_s": total / seconds / 1e9, "rates": rates}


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
    emit({"model": args.model, "frames": 196, "ddim_steps": 10, "cfg_scale": CFG_SCALE, "cases": out})


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        batch, ckpt, iters, name = int(sys.argv[2]), bool(int(sys.argv[3])), int(sys.argv[4]), sys.argv[5]
        speed_worker(batch, ckpt, iters, name)
        return
    ap = argparse.ArgumentParser()
    ap.add_argument("--mode", choices=["quality", "speed"], default="quality")
    ap.add_argument("--model", default="spatial_cycle")
    ap.add_argument("--samples", type=int, default=30)
    ap.add_argument("--max-frames", type=int, default=120)
    ap.add_argument("--steps", type=int, default=RefineConfig().steps)
    ap.add_argument("--variants", nargs="+", default=["ours", "random_noreg"])
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--batches", nargs="+", type=int, default=[1, 8, 32])
    ap.add_argument("--iters", type=int, default=3)
    args = ap.parse_args()
    quality(args) if args.mode == "quality" else speed(args)


if __name__ == "__main__":
    main()
