"""MDM speed on this machine, printed as JSON: training samples per second, DDIM-10 / DDIM-50 sampling time
for 32 motions of 196 frames (with classifier-free guidance: two forward passes per step), and the FLOP
rate the model reaches as a fraction of the measured float32 matrix-multiply rate (same run)."""
import time

import torch

from benchlib import emit
from humous_lite.workshop.doctor import matmul_gflops
from humous_lite.diffusion import DDIMScheduler, GaussianDiffusion, ddim_sample, guided
from humous_lite.models.mdm import MDM, MDMConfig
from humous_lite.sampling.setup import CFG_SCALE


def _t(fn):
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main():
    torch.manual_seed(0)
    model = MDM(MDMConfig())
    d = GaussianDiffusion()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    out = {"threads": torch.get_num_threads(), "parameters": model.num_parameters()}
    rate = matmul_gflops() * 1e9
    out["matmul_gflops_per_s"] = round(rate / 1e9, 1)
    for frames in (196, 112):
        b = 32
        x, text = torch.randn(b, frames, 263), torch.randn(b, 384)
        mask = torch.ones(b, frames, dtype=torch.bool)

        def step():
            t = torch.randint(0, 1000, (b,))
            loss = (model(d.q_sample(x, t, torch.randn_like(x)), t, text, mask) - x).pow(2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        step()
        secs = min(_t(step) for _ in range(4))
        flops = 3 * model.flops_per_forward(frames) * b
        out[f"train_{frames}_frames"] = {"samples_per_s": round(b / secs, 1), "gflops_per_s": round(flops / secs / 1e9, 1),
                                        "fraction_of_matmul": round(flops / secs / rate, 3)}
    model.eval()
    x_T, text = torch.randn(32, 196, 263), torch.randn(32, 384)
    den = guided(lambda x, t, uncond: model(x, t, text, uncond=uncond), CFG_SCALE)
    for k in (10, 50):
        s = DDIMScheduler(d)
        s.set_timesteps(k)
        with torch.no_grad():
            secs = _t(lambda: ddim_sample(den, x_T, s, progress=False))
        flops = 2 * k * model.flops_per_forward(196) * 32
        out[f"ddim{k}_32x196_cfg"] = {"seconds": round(secs, 2), "fraction_of_matmul": round(flops / secs / rate, 3)}
    emit(out)


if __name__ == "__main__":
    main()
