"""How much of the noise a text-to-motion checkpoint copies into its x0 estimate, printed as JSON.

Transformer denoisers without an output filter jitter (``mdm_t2m_base``, bench_t2m_quality: 3.85 cm per
frame^2, the data 0.55) and their feet slide. This benchmark measures where that starts, in seconds
instead of a sampling benchmark's minutes, so that it can screen checkpoints during training (it is how
the shipped ``mdm_t2m``'s output filter was found: leak at t = 900 0.076 for ``mdm_t2m_base``, -0.001
with the filter; see models/mdm.py):

- ``one_step``: for the first test motions (their captions, CFG off) noised to x_t at several t, the
  x0 estimate's *flicker* (mean |second difference along time| of the leg joints' "ric" channels,
  normalised units, real frames only) and its *leak*: the least-squares coefficient of the estimate's
  second differences on those of the noise. ``leak_linear`` is that coefficient for the best *linear*
  estimator of a signal with the data's power at those frequencies (a P s / (a^2 P + 6 s^2), with
  a = sqrt(alpha_bar), s = sqrt(1 - alpha_bar), P the data's variance of second differences and 6 the
  noise's). At high noise it is near zero, because the data hardly changes from frame to frame; at low
  noise a network that knows the data can leak less than it.
- ``chain``: the flicker of the x0 estimate along a DDIM-50 chain with CFG 2.5 from seeded noise.

    python benchmarks/bench_noise_leak.py [--checkpoint PATH] [--n 32]
    python benchmarks/bench_noise_leak.py --checkpoint humous_lite/weights/checkpoints/mdm_t2m_base.pt   # stage 1
"""
import argparse
import time

import torch

from benchlib import add_model_argument, emit, model_from_args, model_label, test_batch
from humous_lite.diffusion import DDIMScheduler, ddim_sample, guided
from humous_lite.sampling.setup import CFG_SCALE

LEG_JOINTS = (4, 5, 7, 8, 10, 11)  # knees, ankles, toes
LEG_CHANNELS = [4 + (j - 1) * 3 + a for j in LEG_JOINTS for a in range(3)]  # their ric channels
ONE_STEP_T = (999, 950, 900, 800, 600, 400, 200, 50)


def second_difference(x: torch.Tensor) -> torch.Tensor:
    """``(B, N, 263)`` -> ``(B, N - 2, len(LEG_CHANNELS))``."""
    return (x[:, 2:] - 2 * x[:, 1:-1] + x[:, :-2])[..., LEG_CHANNELS]


def main():
    ap = argparse.ArgumentParser()
    add_model_argument(ap, "mdm_t2m")
    ap.add_argument("--n", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    t0 = time.perf_counter()
    model = model_from_args(args)
    b = test_batch(model.meta["train_config"]["data"], args.n)
    x0, mask = b.x0, b.mask
    keep = (mask[:, 2:] & mask[:, :-2])[..., None].float()

    def flicker(x):
        return float((second_difference(x).abs() * keep).sum() / (keep.sum() * len(LEG_CHANNELS)))

    text = model.encoder().encode(b.captions)
    power = float((second_difference(x0) ** 2 * keep).sum() / (keep.sum() * len(LEG_CHANNELS)))
    noise = torch.randn(x0.shape, generator=torch.Generator().manual_seed(args.seed))
    out = {"checkpoint": model_label(args), "motions": len(x0), "data_flicker": round(flicker(x0), 4),
           "one_step": []}
    abar = model.diffusion.alphas_cumprod
    with torch.no_grad():
        for t in ONE_STEP_T:
            tt = torch.full((len(x0),), t)
            pred = model.model(model.diffusion.q_sample(x0, tt, noise), tt, text, mask)
            e, p = second_difference(noise) * keep, second_difference(pred) * keep
            a, s = float(abar[t]) ** 0.5, (1 - float(abar[t])) ** 0.5
            out["one_step"].append({"t": t, "flicker": round(flicker(pred), 4),
                                    "leak": round(float((p * e).sum() / (e * e).sum()), 4),
                                    "leak_linear": round(a * power * s / (a * a * power + 6 * s * s), 5)})
        den = guided(model.denoiser(text, mask), CFG_SCALE)
        out["chain"] = []

        def recording(x, t):  # the library's DDIM loop, noting each step's x0 estimate
            x0_hat = den(x, t)
            out["chain"].append({"t": int(t[0]), "flicker": round(flicker(x0_hat), 4)})
            return x0_hat

        sch = DDIMScheduler(model.diffusion)
        sch.set_timesteps(50)
        ddim_sample(recording, torch.randn(x0.shape, generator=torch.Generator().manual_seed(args.seed + 1)), sch)
    out["chain"] = out["chain"][::5] + out["chain"][-1:]
    out["seconds"] = round(time.perf_counter() - t0, 1)
    emit(out)


if __name__ == "__main__":
    main()
