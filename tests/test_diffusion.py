"""Diffusion maths against diffusers' schedulers, and an analytic check with a Gaussian data set."""
import numpy as np
import pytest
import torch

from humous_lite.diffusion import (
    DDIMInverseScheduler, DDIMScheduler, DDPMScheduler, GaussianDiffusion, ddim_invert, ddim_sample, dual_guided, guided,
)

diffusers = pytest.importorskip("diffusers")


def _theirs(cls, diffusion, **kw):
    s = cls(num_train_timesteps=1000, trained_betas=diffusion.betas.numpy(), prediction_type="sample",
            clip_sample=False, **kw)
    # same betas *and* the same float64 products (diffusers keeps float32 ones)
    s.alphas_cumprod = diffusion.alphas_cumprod.clone()
    return s


@pytest.mark.parametrize("schedule", ["cosine", "linear"])
def test_schedules(schedule):
    d = GaussianDiffusion(schedule)
    s = diffusers.DDPMScheduler(num_train_timesteps=1000, beta_schedule="squaredcos_cap_v2" if schedule == "cosine" else "linear",
                                beta_start=1e-4, beta_end=0.02)
    np.testing.assert_allclose(d.betas.numpy(), s.betas.numpy(), rtol=1e-5, atol=1e-7)
    assert d.alphas_cumprod[-1] < 1e-3 and d.alphas_cumprod[0] > 0.999


@pytest.mark.parametrize("k", [1000, 50, 10])
def test_ddpm_step_matches_diffusers(k):
    d = GaussianDiffusion("cosine")
    ours, theirs = DDPMScheduler(d), _theirs(diffusers.DDPMScheduler, d, variance_type="fixed_small")
    ours.set_timesteps(k)
    theirs.set_timesteps(k)
    assert ours.timesteps.tolist() == theirs.timesteps.tolist()
    g = torch.Generator().manual_seed(0)
    for t in [ours.timesteps[0].item(), ours.timesteps[len(ours.timesteps) // 2].item(), ours.timesteps[-1].item()]:
        x, x0 = torch.randn(2, 7, 5, generator=g, dtype=torch.float64), torch.randn(2, 7, 5, generator=g, dtype=torch.float64)
        a = ours.step(x0, t, x, generator=torch.Generator().manual_seed(t)).prev_sample
        b = theirs.step(x0, t, x, generator=torch.Generator().manual_seed(t)).prev_sample
        torch.testing.assert_close(a, b, atol=1e-6, rtol=0)


@pytest.mark.parametrize("spacing", ["leading", "trailing"])
@pytest.mark.parametrize("eta", [0.0, 0.7])
def test_ddim_step_matches_diffusers(spacing, eta):
    d = GaussianDiffusion("cosine")
    ours = DDIMScheduler(d, timestep_spacing=spacing)
    theirs = _theirs(diffusers.DDIMScheduler, d, timestep_spacing=spacing, set_alpha_to_one=True)
    for k in (10, 50):
        ours.set_timesteps(k)
        theirs.set_timesteps(k)
        assert ours.timesteps.tolist() == theirs.timesteps.tolist()
        g = torch.Generator().manual_seed(k)
        for t in ours.timesteps.tolist():
            x, x0, z = (torch.randn(2, 7, 5, generator=g, dtype=torch.float64) for _ in range(3))
            a = ours.step(x0, t, x, eta=eta, variance_noise=z)
            b = theirs.step(x0, t, x, eta=eta, variance_noise=z)
            torch.testing.assert_close(a.prev_sample, b.prev_sample, atol=1e-6, rtol=0)
            torch.testing.assert_close(a.pred_original_sample, b.pred_original_sample)


@pytest.mark.parametrize("spacing", ["leading", "trailing"])
def test_ddim_inverse_step_matches_diffusers(spacing):
    d = GaussianDiffusion("cosine")
    ours = DDIMInverseScheduler(d, timestep_spacing=spacing)
    theirs = _theirs(diffusers.DDIMInverseScheduler, d, timestep_spacing=spacing, set_alpha_to_one=False)
    theirs.initial_alpha_cumprod = d.alphas_cumprod[0]
    for k in (10, 50):
        ours.set_timesteps(k)
        theirs.set_timesteps(k)
        assert ours.timesteps.tolist() == theirs.timesteps.tolist()
        g = torch.Generator().manual_seed(k)
        for t in ours.timesteps.tolist():
            x, x0 = torch.randn(2, 7, 5, generator=g, dtype=torch.float64), torch.randn(2, 7, 5, generator=g, dtype=torch.float64)
            torch.testing.assert_close(ours.step(x0, t, x).prev_sample, theirs.step(x0, t, x).prev_sample, atol=1e-6, rtol=0)


def test_posterior_and_loss():
    d = GaussianDiffusion("cosine")
    x0, xt = torch.randn(3, 4, 2, dtype=torch.float64), torch.randn(3, 4, 2, dtype=torch.float64)
    t = torch.tensor([1, 500, 999])
    mean, var = d.posterior_mean_variance(x0, xt, t)
    # the DDPM step with the full grid is the posterior mean plus its standard deviation times the noise
    s = DDPMScheduler(d)
    out = s.step(x0[1:2], 500, xt[1:2], generator=torch.Generator().manual_seed(0)).prev_sample
    z = torch.randn(xt[1:2].shape, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    torch.testing.assert_close(out, mean[1:2] + var[1:2].sqrt() * z)
    mask = torch.tensor([[True, True, False, False]] * 3)
    pred = x0.clone()
    pred[:, 2:] += 100.0  # errors on padded frames are ignored
    assert GaussianDiffusion.x0_loss(pred, x0, mask) == 0
    pred[:, 0] += 1.0
    assert GaussianDiffusion.x0_loss(pred, x0, mask).item() == pytest.approx(0.5)


def test_bad_steps():
    d = GaussianDiffusion()
    with pytest.raises(ValueError, match="num_inference_steps: expected an integer in 1..1000"):
        DDIMScheduler(d).set_timesteps(2000)
    with pytest.raises(ValueError, match="schedule: expected"):
        GaussianDiffusion("sigmoid")


# ------------------------------------------------------------------ analytic Gaussian data
MU, SIGMA = 0.6, 0.35


def _optimal_denoiser(d):
    """E[x0 | x_t] for x0 ~ N(MU, SIGMA^2) per dimension: the best possible x0 predictor."""
    def f(x, t, uncond=False):
        ab = d.alphas_cumprod[t].to(x.dtype).reshape(-1, *([1] * (x.ndim - 1)))
        gain = ab.sqrt() * SIGMA ** 2 / (ab * SIGMA ** 2 + 1 - ab)
        return MU + gain * (x - ab.sqrt() * MU)
    return f


def test_ddim_with_the_optimal_denoiser_samples_the_data_distribution():
    d = GaussianDiffusion("cosine")
    x_T = torch.randn(4000, 16, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    std_err = {}
    for k in (10, 50, 200):
        s = DDIMScheduler(d)
        s.set_timesteps(k)
        x0 = ddim_sample(_optimal_denoiser(d), x_T, s, progress=False)
        assert abs(x0.mean().item() - MU) < 0.01
        std_err[k] = abs(x0.std().item() - SIGMA)
    print("DDIM sample std error by K:", std_err)  # measured: 10: 0.064, 50: 0.013, 200: 0.0024
    assert std_err[50] < 0.02 and std_err[200] < std_err[50] < std_err[10]


def test_inversion_round_trip_improves_with_k():
    d = GaussianDiffusion("cosine")
    den = _optimal_denoiser(d)
    x = MU + SIGMA * torch.randn(256, 16, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    errors = {}
    for k in (5, 10, 20, 50, 200):
        inv, fwd = DDIMInverseScheduler(d), DDIMScheduler(d)
        inv.set_timesteps(k)
        fwd.set_timesteps(k)
        z = ddim_invert(den, x, inv, progress=False)
        errors[k] = (ddim_sample(den, z, fwd, progress=False) - x).abs().max().item()
    print("inversion round-trip max error by K:", errors)
    ks = sorted(errors)
    assert all(errors[a] > errors[b] for a, b in zip(ks[:-1], ks[1:])), errors
    assert errors[200] < 0.05  # measured max |error|: 0.74, 0.43, 0.24, 0.10, 0.026 for K = 5 .. 200


def test_guidance():
    f = lambda x, t, uncond: x * (0.0 if uncond else 1.0) + 1.0
    x = torch.ones(2, 3)
    torch.testing.assert_close(guided(f, 1.0)(x, None), x + 1)
    torch.testing.assert_close(guided(f, 2.5)(x, None), 1 + 2.5 * x)


def test_dual_guidance_formula_and_passes():
    """InstructPix2Pix's two-scale form on x0; scale pairs that collapse evaluate only two passes."""
    calls = []

    def f(x, t, uncond, hint_off):
        calls.append((uncond, hint_off))
        return x * 0 + {(False, False): 5.0, (True, False): 3.0, (True, True): 2.0}[(uncond, hint_off)]
    x = torch.ones(2, 3)
    out = dual_guided(f, 2.5, 4.0)(x, None)
    torch.testing.assert_close(out, torch.full_like(x, 2.0 + 4.0 * (3.0 - 2.0) + 2.5 * (5.0 - 3.0)))
    assert len(calls) == 3
    calls.clear()
    torch.testing.assert_close(dual_guided(f, 2.5, 1.0)(x, None), torch.full_like(x, 3.0 + 2.5 * 2.0))
    assert (True, True) not in calls and len(calls) == 2
    calls.clear()
    torch.testing.assert_close(dual_guided(f, 2.0, 2.0)(x, None), torch.full_like(x, 2.0 + 2.0 * 3.0))
    assert (True, False) not in calls and len(calls) == 2
