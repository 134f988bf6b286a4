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

A text-only model gets no hint (its errors say how far the text alone lands). The measures are
`benchmarks/branch_chain_diagnostics.py` (tested in tests/test_bench_branch_chain.py). About 30 s on one CPU
thread for two models at 32 motions and DDIM-10 (CFG 1; CFG 2.5 doubles the passes).

    python benchmarks/bench_branch_chain.py [--models mdm_t2m spatial_cycle] [--n 32] [--steps 10]
        [--cfg-scale 1.0] [--joint 0] [--density 100]
"""
import argparse
import time

import torch

from humous_lite.weights import zoo
from benchlib import emit, test_batch
from humous_lite.data.hints import make_hints
from branch_chain_diagnostics import measure


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", nargs="+", default=["mdm_t2m", "spatial_cycle"],
                    help="zoo names or checkpoint files (.pt)")
    ap.add_argument("--n", type=int, default=32, help="test motions")
    ap.add_argument("--steps", type=int, default=10, help="DDIM steps of the chain")
    ap.add_argument("--cfg-scale", type=float, default=1.0, help="classifier-free guidance scale")
    ap.add_argument("--joint", default="0", help="a joint index or 'all'")
    ap.add_argument("--density", type=int, default=100, help="1, 2, 5 keyframes or 25, 100 percent of the frames")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    joint = args.joint if args.joint == "all" else int(args.joint)
    models = {m: zoo.load_spec(m) for m in args.models}
    b = test_batch(next(iter(models.values())).meta["train_config"]["data"], args.n)  # the first model's data
    hint = make_hints(b.joints, b.lengths, joint=joint, density=args.density,
                      generator=torch.Generator().manual_seed(args.seed))
    t0 = time.time()
    res = {name: measure(m, b.captions, b.lengths, b.x0, b.raw, hint, args.steps, args.cfg_scale, args.seed)
           for name, m in models.items()}
    emit({"motions": len(b.captions), "joint": args.joint, "density": args.density,
          "sampler": f"DDIM-{args.steps}", "cfg_scale": args.cfg_scale, "models": res,
          "seconds": round(time.time() - t0, 1)})


if __name__ == "__main__":
    main()
