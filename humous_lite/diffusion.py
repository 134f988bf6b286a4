"""Diffusion maths: noise schedules, the forward process, the posterior (Eq. 1-2), the x0 loss (Eq. 3),
and the DDPM, DDIM and DDIM-inversion samplers, with classifier-free guidance.

The model predicts the clean motion x0 (as MDM and the paper do), so every scheduler's ``step`` takes
``model_output = x0_hat``. The names and the arithmetic follow diffusers' schedulers with
``prediction_type="sample"`` and ``clip_sample=False`` (``set_timesteps``, ``timesteps``, ``step``,
``prev_sample``, ``pred_original_sample``), and ``tests/test_diffusion.py`` checks them against diffusers
to 1e-6. With an epsilon-predicting model you would convert first: ``x0 = (x_t - sqrt(1 - abar_t) eps)
/ sqrt(abar_t)``.

Conventions: ``abar_t = prod_{s<=t} (1 - beta_s)`` (the paper's alpha-bar; the paper writes the forward
process with alpha_t where it means abar_t), t in 0 .. T-1 with T = 1000.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tqdm.auto import tqdm

from .checks import as_bool, as_lengths, finite_number, float_tensor, guidance_scale
from .seeding import randn_tensor

NUM_TRAIN_TIMESTEPS = 1000


def make_betas(schedule: str = "cosine", num_train_timesteps: int = NUM_TRAIN_TIMESTEPS) -> torch.Tensor:
    """Noise schedule ``(T,)`` float64.

    "cosine": Nichol & Dhariwal (2021), abar(t) = cos^2(((t/T) + 0.008) / 1.008 * pi/2), betas capped at
    0.999, as MDM uses (diffusers calls it "squaredcos_cap_v2"). "linear": Ho et al. (2020), 1e-4 to 0.02
    for T = 1000 (scaled by 1000 / T for other T, as improved DDPM does).
    """
    if schedule == "cosine":
        f = lambda t: math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2
        betas = [min(1 - f((i + 1) / num_train_timesteps) / f(i / num_train_timesteps), 0.999) for i in range(num_train_timesteps)]
        return torch.tensor(betas, dtype=torch.float64)
    if schedule == "linear":
        scale = 1000 / num_train_timesteps
        return torch.linspace(scale * 1e-4, scale * 0.02, num_train_timesteps, dtype=torch.float64)
    raise ValueError(f"schedule: expected 'cosine' or 'linear', got {schedule!r}")


def _at(values: torch.Tensor, t, like: torch.Tensor) -> torch.Tensor:
    """``values[t]`` shaped to broadcast against ``like`` (batch first), in ``like``'s dtype."""
    t = torch.as_tensor(t, device=values.device)
    out = values[t].to(like.dtype).to(like.device)
    return out.reshape(out.shape + (1,) * (like.ndim - out.ndim))


class GaussianDiffusion:
    """The forward process and what training needs (Eq. 1-3)."""

    def __init__(self, schedule: str = "cosine", num_train_timesteps: int = NUM_TRAIN_TIMESTEPS):
        self.schedule = schedule
        self.num_train_timesteps = num_train_timesteps
        self.betas = make_betas(schedule, num_train_timesteps)
        self.alphas = 1.0 - self.betas
        self.alphas_cumprod = torch.cumprod(self.alphas, 0)
        self.alphas_cumprod_prev = torch.cat([torch.ones(1, dtype=torch.float64), self.alphas_cumprod[:-1]])

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """Forward process q(x_t | x0) = N(sqrt(abar_t) x0, (1 - abar_t) I): one draw, ``(B, N, D)``."""
        ab = _at(self.alphas_cumprod, t, x0)
        return ab.sqrt() * x0 + (1 - ab).sqrt() * noise

    def posterior_mean_variance(self, x0: torch.Tensor, xt: torch.Tensor, t: torch.Tensor):
        """Mean and variance of q(x_{t-1} | x_t, x0), Eq. 2:

        mu_t = sqrt(abar_{t-1}) beta_t / (1 - abar_t) x0 + sqrt(alpha_t) (1 - abar_{t-1}) / (1 - abar_t) x_t,
        var_t = (1 - abar_{t-1}) / (1 - abar_t) beta_t.

        The paper prints sqrt(abar_t) in the second coefficient; the posterior has sqrt(alpha_t) (the
        one-step factor, as in Ho et al. 2020, Eq. 7), which is what is computed here.
        """
        ab, ab_prev = _at(self.alphas_cumprod, t, x0), _at(self.alphas_cumprod_prev, t, x0)
        beta, alpha = _at(self.betas, t, x0), _at(self.alphas, t, x0)
        mean = ab_prev.sqrt() * beta / (1 - ab) * x0 + alpha.sqrt() * (1 - ab_prev) / (1 - ab) * xt
        var = (1 - ab_prev) / (1 - ab) * beta
        return mean, var

    def eps_from_x0(self, xt, t, x0):
        ab = _at(self.alphas_cumprod, t, xt)
        return (xt - ab.sqrt() * x0) / (1 - ab).sqrt()

    @staticmethod
    def x0_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Eq. 3, ||x0_hat - x0||^2, averaged over valid frames and channels only.

        ``mask (B, N)`` is True on real frames; padded frames contribute nothing (MDM's masked MSE).
        """
        err = (pred - target) ** 2
        if mask is None:
            return err.mean()
        m = mask[..., None].to(err.dtype)
        return (err * m).sum() / (m.sum() * err.shape[-1]).clamp_min(1.0)


@dataclass
class SchedulerOutput:
    prev_sample: torch.Tensor
    pred_original_sample: torch.Tensor


class DDPMScheduler:
    """Ancestral sampling (Ho et al. 2020) with the posterior variance ("fixed_small"), x0-prediction.

    ``set_timesteps(K)`` with K < T skips levels with diffusers' "leading" spacing; then beta_t is
    replaced by ``1 - abar_t / abar_prev`` so that each jump is still a proper posterior.
    """

    def __init__(self, diffusion: GaussianDiffusion):
        self.diffusion = diffusion
        self.set_timesteps(diffusion.num_train_timesteps)

    def set_timesteps(self, num_inference_steps: int):
        T = self.diffusion.num_train_timesteps
        _check_steps(num_inference_steps, T)
        self.num_inference_steps = num_inference_steps
        ratio = T // num_inference_steps
        self.timesteps = torch.arange(0, num_inference_steps).flip(0) * ratio

    def previous_timestep(self, t: int) -> int:
        return t - self.diffusion.num_train_timesteps // self.num_inference_steps

    def step(self, model_output, timestep: int, sample, generator=None,
             variance_noise: torch.Tensor | None = None) -> SchedulerOutput:
        ac = self.diffusion.alphas_cumprod
        t, prev = int(timestep), self.previous_timestep(int(timestep))
        ab = ac[t].item()
        ab_prev = ac[prev].item() if prev >= 0 else 1.0
        beta_t = 1 - ab / ab_prev
        x0 = model_output
        mean = (ab_prev ** 0.5 * beta_t / (1 - ab)) * x0 + ((1 - beta_t) ** 0.5 * (1 - ab_prev) / (1 - ab)) * sample
        if t > 0:
            var = max((1 - ab_prev) / (1 - ab) * beta_t, 1e-20)
            noise = variance_noise if variance_noise is not None else \
                randn_tensor(sample.shape, generator, dtype=sample.dtype, device=sample.device)
            mean = mean + var ** 0.5 * noise
        return SchedulerOutput(mean, x0)


class DDIMScheduler:
    """DDIM (Song et al. 2021, Eq. 12) on a grid of K timesteps; ``eta = 0`` is deterministic.

    x_prev = sqrt(abar_prev) x0_hat + sqrt(1 - abar_prev - sigma^2) eps_hat + sigma z, with
    eps_hat = (x_t - sqrt(abar_t) x0_hat) / sqrt(1 - abar_t) and
    sigma = eta sqrt((1 - abar_prev) / (1 - abar_t)) sqrt(1 - abar_t / abar_prev).

    ``timestep_spacing``: "trailing" (default here) gives 999, 899, ..., 99 for K = 10, so sampling starts
    at the noisiest level the model was trained on (Lin et al. 2024); "leading" (diffusers' default) gives
    900, ..., 0. The last step goes to abar = 1 (``set_alpha_to_one``), i.e. it returns x0_hat.
    """

    def __init__(self, diffusion: GaussianDiffusion, timestep_spacing: str = "trailing", set_alpha_to_one: bool = True):
        if timestep_spacing not in ("leading", "trailing"):
            raise ValueError(f"timestep_spacing: expected 'leading' or 'trailing', got {timestep_spacing!r}")
        self.diffusion = diffusion
        self.timestep_spacing = timestep_spacing
        ac = diffusion.alphas_cumprod
        self.final_alpha_cumprod = 1.0 if set_alpha_to_one else ac[0].item()
        self.set_timesteps(50)

    def set_timesteps(self, num_inference_steps: int):
        T = self.diffusion.num_train_timesteps
        _check_steps(num_inference_steps, T)
        self.num_inference_steps = num_inference_steps
        self.timesteps = _grid(num_inference_steps, T, self.timestep_spacing).flip(0)

    def previous_timestep(self, t: int) -> int:
        return t - self.diffusion.num_train_timesteps // self.num_inference_steps

    def step(self, model_output, timestep: int, sample, eta: float = 0.0, generator=None,
             variance_noise: torch.Tensor | None = None) -> SchedulerOutput:
        check_eta(eta)
        ac = self.diffusion.alphas_cumprod
        t, prev = int(timestep), self.previous_timestep(int(timestep))
        ab = ac[t].item()
        ab_prev = ac[prev].item() if prev >= 0 else self.final_alpha_cumprod
        x0 = model_output
        eps = (sample - ab ** 0.5 * x0) / (1 - ab) ** 0.5
        sigma = eta * (((1 - ab_prev) / (1 - ab)) * (1 - ab / ab_prev)) ** 0.5
        prev_sample = ab_prev ** 0.5 * x0 + (1 - ab_prev - sigma ** 2) ** 0.5 * eps
        if eta > 0:
            if variance_noise is None:
                variance_noise = randn_tensor(sample.shape, generator, dtype=sample.dtype, device=sample.device)
            prev_sample = prev_sample + sigma * variance_noise
        return SchedulerOutput(prev_sample, x0)


class DDIMInverseScheduler:
    """DDIM inversion: the deterministic DDIM update run upwards, from a clean motion to its noise.

    ``step(x0_hat, timestep, sample)`` takes ``sample`` at the level before ``timestep`` on the grid (the
    clean level ``abar = abar_0`` for the first one) to the level of ``timestep``, with diffusers'
    arithmetic. ``initial_alpha_cumprod = abar_0`` rather than 1 (diffusers' ``set_alpha_to_one=False``)
    so that eps_hat is defined on the first step. Which timestep the *model* is evaluated at is the
    caller's choice: :func:`ddim_invert` evaluates it at the sample's current level (as MDM's
    ``ddim_reverse_sample`` does), whereas diffusers' pipelines use the target timestep.
    """

    def __init__(self, diffusion: GaussianDiffusion, timestep_spacing: str = "trailing"):
        if timestep_spacing not in ("leading", "trailing"):
            raise ValueError(f"timestep_spacing: expected 'leading' or 'trailing', got {timestep_spacing!r}")
        self.diffusion = diffusion
        self.timestep_spacing = timestep_spacing
        self.initial_alpha_cumprod = diffusion.alphas_cumprod[0].item()
        self.set_timesteps(50)

    def set_timesteps(self, num_inference_steps: int):
        T = self.diffusion.num_train_timesteps
        _check_steps(num_inference_steps, T)
        self.num_inference_steps = num_inference_steps
        self.timesteps = _grid(num_inference_steps, T, self.timestep_spacing)

    def current_timestep(self, t: int) -> int:
        """The level the sample is at before the step to ``t`` (-1 = clean)."""
        T = self.diffusion.num_train_timesteps
        return min(t - T // self.num_inference_steps, T - 1)

    def step(self, model_output, timestep: int, sample) -> SchedulerOutput:
        ac = self.diffusion.alphas_cumprod
        cur = self.current_timestep(int(timestep))
        ab = ac[cur].item() if cur >= 0 else self.initial_alpha_cumprod
        ab_next = ac[int(timestep)].item()
        x0 = model_output
        eps = (sample - ab ** 0.5 * x0) / (1 - ab) ** 0.5
        return SchedulerOutput(ab_next ** 0.5 * x0 + (1 - ab_next) ** 0.5 * eps, x0)


def check_eta(eta, name: str = "eta") -> float:
    """DDIM's eta: a finite number in [0, 1]. Above 1 the noise's variance exceeds what the step leaves
    (1 - abar_prev - sigma^2 < 0) and the update has no real value."""
    finite_number(eta, name)
    if not 0 <= eta <= 1:
        raise ValueError(f"{name}: expected a number >= 0 and <= 1 (0: deterministic DDIM, 1: DDPM's variance), got {eta!r}")
    return eta


def _check_loop(x_T, lengths, progress, name: str = "x_T"):
    """The arguments the sampling loops share: the starting state (any float dtype), ``lengths`` and ``progress``."""
    x_T = float_tensor(x_T, name, "(B, N, ...) (the starting state)", keep_dtype=True)
    if lengths is not None:
        lengths = as_lengths(lengths)
        if len(lengths) != len(x_T) or (lengths > x_T.shape[1]).any():
            raise ValueError(f"lengths: expected {len(x_T)} lengths in 1..{x_T.shape[1]} (one per sample of x_T), "
                             f"got {lengths.tolist()}")
    as_bool(progress, "progress")
    return x_T, lengths


def _check_steps(k, T):
    if not isinstance(k, int) or not 1 <= k <= T:
        raise ValueError(f"num_inference_steps: expected an integer in 1..{T} (the training steps), got {k!r}")


def _grid(k: int, T: int, spacing: str) -> torch.Tensor:
    """Ascending grid of k timesteps (diffusers' "leading" or "trailing" spacing)."""
    if spacing == "leading":
        return torch.arange(0, k) * (T // k)
    return torch.round(torch.arange(T, 0, -T / k, dtype=torch.float64)).flip(0).long() - 1


# ------------------------------------------------------------------------------------------ loops
def guided(denoise, scale: float):
    """Classifier-free guidance on x0 predictions: x0 = x0_uncond + s (x0_cond - x0_uncond).

    ``denoise(x, t, uncond: bool)`` evaluates the model with the text condition or with the null
    condition; scale 1 is the conditional model alone, 0 the unconditional one. The two calls stay
    separate: one call on the batch stacked twice ran slower on a 2-core CPU (a refinement
    iteration at batch 32: 26.2 s against 22.9 s).
    """
    guidance_scale(scale, "scale")
    if scale == 1.0:
        return lambda x, t: denoise(x, t, False)

    def f(x, t):
        cond, uncond = denoise(x, t, False), denoise(x, t, True)
        return uncond + scale * (cond - uncond)
    return f


def dual_guided(denoise, text_scale: float, hint_scale: float):
    """Classifier-free guidance with separate text and hint scales (InstructPix2Pix's Eq. 3, on x0):

        x0 = D(0, 0) + s_h (D(0, h) - D(0, 0)) + s_t (D(c, h) - D(0, h))

    ``denoise(x, t, uncond: bool, hint_off: bool) -> x0_hat`` evaluates the model on ``x (B, N, 263)``
    and ``t (B,)`` with or without the text and with or without the hint; the result has x's shape.
    ``hint_scale`` 1 is :func:`guided` (the hint kept in the unconditional pass, OmniControl's choice),
    so D(0, 0) is not evaluated; equal scales collapse to one guidance direction,
    D(0, 0) + s (D(c, h) - D(0, 0)), so D(0, h) is not evaluated either. Both cost two passes (one at
    scales 1 and 1), any other pair three. The weights sum to 1, so on x0 this equals the same guidance on
    the predicted noise.
    """
    guidance_scale(text_scale, "text_scale")
    guidance_scale(hint_scale, "hint_scale")
    if hint_scale == 1.0:
        return guided(lambda x, t, uncond: denoise(x, t, uncond, False), text_scale)
    if hint_scale == text_scale:
        def joint(x, t):
            cond, null = denoise(x, t, False, False), denoise(x, t, True, True)
            return null + text_scale * (cond - null)
        return joint

    def f(x, t):
        cond, hint_only, null = denoise(x, t, False, False), denoise(x, t, True, False), denoise(x, t, True, True)
        return null + hint_scale * (hint_only - null) + text_scale * (cond - hint_only)
    return f


def _step_noise(x, generator, lengths):
    """A stochastic step's noise, drawn per sample over its own frames when ``generator`` is a list."""
    return randn_tensor(x.shape, generator, lengths, dtype=x.dtype, device=x.device)


def ddim_sample(denoise, x_T: torch.Tensor, scheduler: DDIMScheduler, eta: float = 0.0,
                generator=None, progress: bool = True, return_states: bool = False, lengths=None):
    """Run DDIM from ``x_T`` down the scheduler's grid; ``denoise(x_t, t (B,)) -> x0_hat``.

    ``generator``: one generator, or a list with one per sample (:mod:`humous_lite.seeding`; with
    ``lengths``, each sample's step noise covers its own frames only). ``return_states``: also return
    the list of K + 1 states, x_T first and the clean sample last. ``eta`` in [0, 1] (:func:`check_eta`)."""
    check_eta(eta)
    x_T, lengths = _check_loop(x_T, lengths, progress)
    x, states = x_T, [x_T]
    for t in tqdm(scheduler.timesteps.tolist(), desc=f"DDIM-{scheduler.num_inference_steps}", disable=not progress, leave=False):
        tt = torch.full((x.shape[0],), t, dtype=torch.long, device=x.device)
        noise = _step_noise(x, generator, lengths) if eta > 0 else None
        x = scheduler.step(denoise(x, tt), t, x, eta=eta, variance_noise=noise).prev_sample
        states.append(x)
    return (x, states) if return_states else x


def ddpm_sample(denoise, x_T: torch.Tensor, scheduler: DDPMScheduler, generator=None,
                progress: bool = True, lengths=None) -> torch.Tensor:
    """Ancestral sampling down every level of the scheduler (1000 model calls by default);
    ``generator`` and ``lengths`` as in :func:`ddim_sample`."""
    x_T, lengths = _check_loop(x_T, lengths, progress)
    x = x_T
    for t in tqdm(scheduler.timesteps.tolist(), desc="DDPM", disable=not progress, leave=False):
        tt = torch.full((x.shape[0],), t, dtype=torch.long, device=x.device)
        noise = _step_noise(x, generator, lengths) if t > 0 else None
        x = scheduler.step(denoise(x, tt), t, x, variance_noise=noise).prev_sample
    return x


def ddim_invert(denoise, x0: torch.Tensor, scheduler: DDIMInverseScheduler, progress: bool = True,
                first_step: str = "model") -> torch.Tensor:
    """DDIM inversion of a clean motion to the noise that DDIM would decode back into it.

    The model is evaluated at the level the sample is at. The first step, from the clean motion, is
    special: the DDIM ODE is singular at the clean end, and an x0-predicting model gives eps there only as
    its residual divided by sqrt(1 - abar_0) (about 0.006 for the cosine schedule), which multiplies the
    model's error at t = 0 by about 150. ``first_step="model"`` (default) is the textbook update (MDM's
    ``ddim_reverse_sample``): exact for an exact denoiser (see the analytic test), but with the small
    shipped model it inflates the noise (std 1.5 instead of 1 at K = 50) and the round trip misses by
    decimetres. ``first_step="zero_eps"`` takes eps = 0 on that step (x_{t_1} = sqrt(abar_{t_1}) x0):
    the round trip is then within centimetres, but the "noise" it returns is far too small (std 0.1 to
    0.2): it is the motion scaled down, not a plausible Gaussian draw. Notebook 01 shows both.
    ``first_step="skip"``: ``x0`` is not clean but the sampler's own state at the first grid level t_1
    (``ddim_sample(..., return_states=True)[-2]``); the singular step is avoided altogether, because the
    sample's noise at t_1 is known. This is what the refinement's initialisation uses: the returned noise
    has unit std and correlates 0.99 with the x_T the sample came from (notebook 04 computes it).
    """
    if first_step not in ("zero_eps", "model", "skip"):
        raise ValueError(f"first_step: expected 'zero_eps', 'model' or 'skip', got {first_step!r}")
    x0, _ = _check_loop(x0, None, progress, "x0")
    x = x0
    for i, t in enumerate(tqdm(scheduler.timesteps.tolist(), desc=f"DDIM inversion-{scheduler.num_inference_steps}",
                               disable=not progress, leave=False)):
        if i == 0 and first_step == "zero_eps":
            x = scheduler.diffusion.alphas_cumprod[t].to(x.dtype).sqrt() * x
            continue
        if i == 0 and first_step == "skip":
            continue
        cur = max(scheduler.current_timestep(t), 0)
        tt = torch.full((x.shape[0],), cur, dtype=torch.long, device=x.device)
        x = scheduler.step(denoise(x, tt), t, x).prev_sample
    return x
