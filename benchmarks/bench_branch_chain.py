"""Where a spatial model loses its hint along the sampling chain, printed as JSON.

The spatial branch of the shipped ``spatial_cycle`` follows a dense pelvis hint well in one step from a
noised test motion, yet its samples end about as far from the hint as the text-only model's
(``bench_control.py``; ``models/controlnet.py`` lists what was tried). This benchmark measures the three
things that say where the hint goes, for each model, on the first test motions with one hint (default:
the pelvis at every frame):

- ``one_step``: the error (m, at the hinted entries) of the x0 estimate from the test motion noised to
  x_t at each t (the same noise for every model), and with an empty hint (what the branch adds).
- ``chain``: along DDIM from seeded noise, at every step, the error of that step's x0 estimate and the
  root's *speed share*: for each moving test motion (the root's local speed, channels 1-2, above
  1 cm per frame on at least 10 frames), the mean local root speed of the estimate over the test
  motion's, median over the moving motions. A share under 1 is a body that walks too slowly for its hint.
- ``final``: the sample's error, and the error once its root velocity channels (1, 2: ground speed and
  direction in the body's frame) or its yaw rate (channel 0) are replaced by the test motion's, so the
  remaining error can be put on the channels that hold it.

A text-only model gets no hint (its errors say how far the text alone lands). About 30 s on one CPU
thread for two models at 32 motions and DDIM-10 (CFG 1; CFG 2.5 doubles the passes).

    python benchmarks/bench_branch_chain.py [--models mdm_t2m spatial_cycle] [--n 32] [--steps 10]
        [--guidance 1.0] [--joint 0] [--density 100]
"""
import argparse
import json
import time

import numpy as np
import torch

from humous_lite import zoo
from humous_lite.data.hints import Hint, make_hints
from humous_lite.data.humanml3d import HumanML3D, collate
from humous_lite.diffusion import DDIMScheduler, ddim_sample, guided
from humous_lite.metrics import control_errors
from humous_lite.representation import features_to_joints
from humous_lite.train import resolve_data

ONE_STEP_T = (999, 800, 600, 400, 200)
MOVING_SPEED = 0.01  # m per frame: slower roots are "standing"
MOVING_FRAMES = 10


def test_motions(spec: str, n: int):
    """The first ``n`` test motions: captions, lengths, normalised features ``(B, N, 263)``, raw features, joints."""
    data = HumanML3D(resolve_data(spec), "test", random_crop=False)
    b = collate([data[i] for i in range(min(n, len(data)))])
    frames = int(b["length"].max())
    x0 = b["motion"][:, :frames]
    raw = data.normalizer.denormalize(x0)
    return b["caption"], b["length"], x0, raw, features_to_joints(raw)


def hint_error(model, x0_hat: torch.Tensor, hint: Hint, mask: torch.Tensor) -> float:
    joints = features_to_joints(model.normalizer.denormalize(x0_hat * mask[..., None]))
    return float(control_errors(joints.numpy(), hint.positions.numpy(), hint.mask.numpy())["avg_err"])


def speed_share(model, x0_hat: torch.Tensor, raw_gt: torch.Tensor, lengths: torch.Tensor) -> float | None:
    """Median over moving test motions of (mean local root speed of the estimate) / (the test motion's)."""
    est = model.normalizer.denormalize(x0_hat)
    shares = []
    for i, n in enumerate(lengths.tolist()):
        v_gt = raw_gt[i, :n, 1:3].norm(dim=-1)
        if int((v_gt > MOVING_SPEED).sum()) < MOVING_FRAMES:
            continue
        shares.append(float(est[i, :n, 1:3].norm(dim=-1).mean() / v_gt.mean()))
    return round(float(np.median(shares)), 4) if shares else None


def measure(model, captions, lengths, x0, raw_gt, hint: Hint, steps: int, guidance: float, seed: int) -> dict:
    n = x0.shape[1]
    mask = torch.arange(n)[None] < lengths[:, None]
    text = model.encoder().encode(list(captions))
    empty = Hint(torch.zeros_like(hint.positions), torch.zeros_like(hint.mask))

    def denoiser(h):
        return guided(model.denoiser(text, mask, h if model.spatial else None), guidance)

    den = denoiser(hint)
    out = {"one_step": {}, "one_step_empty_hint": {}, "chain": [], "final": {}}
    noise = torch.randn(x0.shape, generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        for t in ONE_STEP_T:
            tt = torch.full((len(x0),), t, dtype=torch.long)
            xt = model.diffusion.q_sample(x0, tt, noise) * mask[..., None]
            out["one_step"][str(t)] = round(hint_error(model, den(xt, tt), hint, mask), 4)
            if model.spatial:
                out["one_step_empty_hint"][str(t)] = round(hint_error(model, denoiser(empty)(xt, tt), hint, mask), 4)
        sched = DDIMScheduler(model.diffusion)
        sched.set_timesteps(steps)

        def recorded(x, tt):  # the chain TextToMotion.sample runs, with each step's estimate measured
            est = den(x, tt)
            out["chain"].append({"t": int(tt[0]), "err": round(hint_error(model, est, hint, mask), 4),
                                 "speed_share": speed_share(model, est * mask[..., None], raw_gt, lengths)})
            return est

        x_T = torch.randn(x0.shape, generator=torch.Generator().manual_seed(seed + 1))
        x = ddim_sample(recorded, x_T, sched, progress=False) * mask[..., None]
        raw = model.normalizer.denormalize(x)
        out["final"]["err"] = round(hint_error(model, x, hint, mask), 4)
        for name, channels in (("with_true_root_velocity", slice(1, 3)), ("with_true_yaw_rate", slice(0, 1))):
            swapped = raw.clone()
            swapped[..., channels] = raw_gt[..., channels]
            out["final"][name] = round(hint_error(model, model.normalizer.normalize(swapped), hint, mask), 4)
    out["final"]["speed_share"] = speed_share(model, x, raw_gt, lengths)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", nargs="+", default=["mdm_t2m", "spatial_cycle"],
                    help="zoo names or checkpoint files (.pt)")
    ap.add_argument("--n", type=int, default=32, help="test motions")
    ap.add_argument("--steps", type=int, default=10, help="DDIM steps of the chain")
    ap.add_argument("--guidance", type=float, default=1.0, help="classifier-free guidance scale")
    ap.add_argument("--joint", default="0", help="a joint index or 'all'")
    ap.add_argument("--density", type=int, default=100, help="1, 2, 5 keyframes or 25, 100 percent of the frames")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    joint = args.joint if args.joint == "all" else int(args.joint)
    models = {m: (zoo.load(path=m) if m.endswith(".pt") else zoo.load(m)) for m in args.models}
    spec = next(iter(models.values())).meta["train_config"]["data"]
    captions, lengths, x0, raw_gt, gt = test_motions(spec, args.n)
    hint = make_hints(gt, lengths, joint=joint, density=args.density,
                      generator=torch.Generator().manual_seed(args.seed))
    t0 = time.time()
    res = {name: measure(m, captions, lengths, x0, raw_gt, hint, args.steps, args.guidance, args.seed)
           for name, m in models.items()}
    print(json.dumps({"motions": len(captions), "joint": args.joint, "density": args.density,
                      "sampler": f"DDIM-{args.steps}", "guidance": args.guidance, "models": res,
                      "seconds": round(time.time() - t0, 1)}, indent=2))


if __name__ == "__main__":
    main()
