"""OmniControl's spatial guidance (Xie et al. 2024), for the OmniControl-lite baseline of Table 1.

Inside every denoising step, the sample is pulled toward the hint by gradient steps on

    G(mu) = sum over constrained (frame, joint) entries of ||T(denormalise(mu)) - hint||_2   (not squared)

    mu <- mu - s * sigma^2 * grad G(mu),   the gradient of frame 0 zeroed (every motion starts at the origin)

with sigma^2 the step's posterior variance floored at 0.01, s = 20 / (the largest number of keyframes of
any joint of that sample: a scale per sample, as OmniControl computes it), K_g = 10 iterations per step and 500 once the sample is nearly clean (t < 10). OmniControl runs
this inside DDPM's 1000 steps; the lite baseline runs it inside DDIM (eta = 0), where the "posterior
variance" of the jump from t to t_prev is DDPM's formula for that jump, (1 - abar_prev) / (1 - abar_t) *
(1 - abar_t / abar_prev), which is 0 on the last step (to abar = 1) and so takes the floor there.
It is :func:`humous_lite.sampling.guidance.with_guidance` around one DDIM step.
"""
from __future__ import annotations

import torch
from tqdm.auto import tqdm

from ..checks import as_bool, as_captions, as_int, as_lengths, finite_number, guidance_scale
from ..data.hints import Hint
from .guidance import gradient_steps, with_guidance
from ..losses import safe_sqrt
from .pipeline import TextToMotion
from ..representation import features_to_joints
from .setup import CFG_SCALE, prepare

#: the largest guidance ``scale`` accepted: OmniControl's is 20 / keyframes, at most 20
MAX_SCALE = 1e3
#: the most guidance iterations per step accepted: OmniControl's are 10 and 500
MAX_ITERATIONS = 10_000


def guidance_objective(mu: torch.Tensor, hint: Hint, normalizer) -> torch.Tensor:
    """G(mu) per sample ``(B,)``: the sum of per-entry Euclidean distances (m) at the hint's entries."""
    joints = features_to_joints(normalizer.denormalize(mu))
    d = safe_sqrt(((joints - hint.positions) ** 2).sum(-1))
    return (d * hint.mask.to(d.dtype)).flatten(1).sum(1)


def _keep_frame0(g: torch.Tensor) -> torch.Tensor:
    """The step's direction: the gradient with frame 0 zeroed (every motion starts at the origin)."""
    g[:, 0] = 0.0
    return g


def guidance_step(mu: torch.Tensor, hint: Hint, normalizer, step_size, iterations: int) -> torch.Tensor:
    """``iterations`` gradient steps of size ``step_size`` (a number, or ``(B, 1, 1)`` per sample) on G,
    frame 0 left alone."""
    return gradient_steps(mu, lambda y: guidance_objective(y, hint, normalizer), iterations,
                          lambda v, g, d: step_size, _keep_frame0)


@torch.no_grad()
def guided_ddim_sample(model, captions, lengths, hint: Hint, steps: int = 10, cfg_scale: float = CFG_SCALE,
                       iterations: tuple[int, int] = (10, 500), scale: float | None = None, floor: float = 0.01,
                       x_T: torch.Tensor | None = None, seed: int | list[int] = 0, progress: bool = False):
    """DDIM sampling of ``model`` (a spatial model: the hint also goes through its branch, as in
    OmniControl) with spatial guidance after every step. Returns features ``(B, N, 263)`` and joints.

    ``scale``: None gives each sample OmniControl's 20 / (its largest keyframe count of one joint), else a
    number in (0, 1000]. ``iterations``: (K_g, K_g near the end), integers in 0..10000; ``floor``: the variance
    floor, in [0, 1]; ``x_T``: finite floats within +-1000 of shape ``(B, max_len, D)``; ``cfg_scale``
    within +-100. ``seed``: per-sample noise as in :meth:`~humous_lite.sampling.pipeline.TextToMotion.sample`.
    Every argument is checked before any work."""
    if not isinstance(model, TextToMotion):
        raise ValueError(f"model: expected a TextToMotion (zoo.load('spatial_cycle')), got {type(model).__name__}")
    captions, lengths = as_captions(captions), as_lengths(lengths)
    if len(lengths) != len(captions):
        raise ValueError(f"lengths: expected one length per caption ({len(captions)}), got {lengths.tolist()}")
    as_int(steps, "steps", minimum=1)
    guidance_scale(cfg_scale, "cfg_scale")
    if isinstance(iterations, (str, bytes)) or not hasattr(iterations, "__len__") or len(iterations) != 2:
        raise ValueError(f"iterations: expected two counts (per step, and near the end), got {iterations!r}")
    iterations = tuple(as_int(k, f"iterations[{i}]", minimum=0) for i, k in enumerate(iterations))
    if max(iterations) > MAX_ITERATIONS:
        raise ValueError(f"iterations: expected at most {MAX_ITERATIONS} per step (OmniControl's: 10 and 500), got {iterations}")
    if scale is not None and not 0 < finite_number(scale, "scale") <= MAX_SCALE:
        raise ValueError(f"scale: expected a step scale in (0, {MAX_SCALE:g}] or None (OmniControl's 20 / keyframes), got {scale!r}")
    if not 0 <= finite_number(floor, "floor") <= 1:
        raise ValueError(f"floor: expected a variance floor in [0, 1], got {floor!r}")
    as_bool(progress, "progress")
    s = prepare(model, captions, lengths, hint, steps=steps, cfg_scale=cfg_scale, seed=seed, x_T=x_T)
    hint, sched = s.hint, s.scheduler
    if scale is None:
        per_joint = hint.mask.sum(1).amax(1).clamp_min(1)  # (B,): each sample's most constrained joint
        scale = (20.0 / per_joint.float())[:, None, None]
    den = s.denoiser
    ac = model.diffusion.alphas_cumprod  # on the CPU: the schedule's constants are Python numbers in the loop
    x_T = s.x_T
    frame_mask = s.mask[..., None].to(x_T.dtype)

    def ddim_step(x, tt):  # x_t -> mu = x_{t-1}: the guidance acts on the step's output, as in OmniControl
        return sched.step(den(x, tt), t, x).prev_sample * frame_mask

    def variance(t):  # DDPM's posterior variance of the jump t -> t_prev, floored
        prev = sched.previous_timestep(t)
        ab, ab_prev = ac[t].item(), (ac[prev].item() if prev >= 0 else 1.0)
        return max((1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev), floor)

    step = with_guidance(ddim_step, lambda y: guidance_objective(y, hint, model.normalizer),
                         step_size=lambda tt, v, g, d: scale * variance(t),
                         iterations=lambda tt: iterations[1] if sched.previous_timestep(t) < 10 else iterations[0],
                         direction=_keep_frame0)
    x = x_T
    # t, a Python int, is the step's timestep in the closures above: nothing is read back from the device
    for t in tqdm(sched.timesteps.tolist(), desc="guided DDIM", disable=not progress, leave=False):
        x = step(x, torch.full((len(x),), t, dtype=torch.long, device=x.device)) * frame_mask
    return x, features_to_joints(model.normalizer.denormalize(x))
