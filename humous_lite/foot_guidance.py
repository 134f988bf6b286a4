"""Foot-contact guidance: planting the feet while sampling. A sampler option; the model is unchanged.

Why. The shipped text-to-motion model's walks slide: with DDIM-50 and CFG 2.5 their foot-skating ratio is
0.35 (real motions 0.0). The sliding is not the denoiser's local skill: one step from a *real* walk noised
to t <= 600 gives an x0 estimate that skates 0.03-0.05. It is made by the chain: the first estimates (t >=
900) are the posterior mean of a walk whose gait phase is still unknown, and in that mean the feet stay
under the body and so travel with the root (x0 estimate at t = 999: skating 0.36); every later step takes
that layout as signal and keeps it (0.45 at t = 899, 0.37 at the end; measured on 24 test walks,
2026-12-16). Other samplers do not undo it (DDIM-10 0.32, eta = 1 0.32, DDPM-100 0.32, restart sampling
0.31, CFG 1.5 0.34).

What. Inside every denoising step with t <= ``t_max`` the x0 estimate is corrected before the sampler
uses it, as OmniControl's spatial guidance corrects toward a hint (``humous_lite.guidance``), but with
MDM's foot-contact term (Tevet et al. 2023, L_foot) as the objective and the model's *own* contact
labels as the weights, since there is no ground truth at sampling time:

    S(x) = mean over real frame pairs (t, t+1) and the foot joints 7, 10, 8, 11 of
           c_t * ||p_{t+1} - p_t||^2 * 20^2              (m/s)^2, p = T(denormalise(x)), horizontal only

    c_t = the estimate's contact channels 259..262 clamped to [0, 1] and held constant (detached: otherwise
          the cheapest way down is to switch the labels off).

``iterations`` gradient steps x <- x - eta * g~, where g~ is the gradient low-passed along time (Gaussian,
``sigma`` frames) with the root channels 0..3 zeroed, and eta is Polyak's step for the linearised
objective, eta = ``strength`` * S / <grad S, g~>: each iteration aims to remove that fraction of what is
left, whatever the scale of the gradient. The three choices are measured (24 test walks, DDIM-50):
- a fixed-length (normalised) step overshoots: skating 0.09 at one step length, 0.66 at twice that;
- without the low-pass the correction makes the feet shake instead (raw skating 0.83, 0.17 low-passed);
- with the root free, the cheapest way to stop a sliding foot is to stop the body: root speed 0.58 ->
  0.30 m/s. With the root held, only the legs move relative to the body and the root speed stays
  (0.52 against 0.58).

With CFG 3.0, which by itself passes as many probes as 2.5 (0.825 at seed 0) and skates as much, the
default guidance keeps the probes and cuts the skating sevenfold: the setting that meets both of the
text-to-motion targets (probes >= 0.80, locomotion skating < 0.08) on all three sampling seeds is
``t2m.sample(captions, lengths, guidance=3.0, foot_guidance=FootGuidance())``. Without the guidance the
model alone does not meet the skating target.

Measured with ``benchmarks/bench_t2m_quality.py --foot-guidance ...`` (160 held-out captions, DDIM-50,
CFG 2.5 unless given; strength 0.3, sigma 2, and 10 iterations unless given; 2026-12-16, shipped ``mdm_t2m``):

| sampling | seed | probe pass | walk | locomotion skating (low-passed) | jitter cm/f^2 | s (1 thread) |
|---|---|---|---|---|---|---|
| plain | 0 / 1000 / 2000 | 0.831 / 0.806 / 0.831 | 60/77 (seed 0) | 0.352 / 0.355 / 0.374 | 0.43 | 142 |
| plain, CFG 3.0 | 0 | 0.825 | 61 | 0.376 (0.367) | 0.43 | 138 |
| **default** (t_max 400, 20 iterations), **CFG 3.0** | 0 / 1000 / 2000 | **0.825 / 0.831 / 0.850** | 60 / 59 / 64 | **0.048 / 0.052 / 0.064** (0.066-0.086) | 0.35 | 187-202 |
| default (t_max 400, 20 iterations) | 0 / 1000 / 2000 | 0.800 / 0.794 / 0.806 | 55 / 54 / 58 | 0.041 / 0.040 / 0.051 (0.061-0.078) | 0.35 | 193-198 |
| t_max 600 | 0 / 1000 / 2000 | 0.794 / 0.794 / 0.806 | 53 / 54 / 58 | 0.078 / 0.089 / 0.089 (0.10-0.11) | 0.35 | 175-185 |
| t_max 999 | 0 | 0.781 | 52 | 0.071 (0.092) | 0.34 | 202 |
| t_max 400 | 0 / 1000 | 0.800 / 0.787 | 55 / 53 | 0.085 / 0.091 (0.111 / 0.121) | 0.36 | 162-167 |
| t_max 400, strength 0.5 | 0 | 0.800 | 55 | 0.092 (0.109) | 0.36 | 160 |
| t_max 999, 6 iterations | 0 | 0.781 | 52 | 0.107 (0.126) | 0.36 | 178 |
| t_max 600, strength 0.5, 5 iterations | 0 | 0.794 | 54 | 0.135 (0.149) | 0.36 | 156 |
| t_max 600, CFG 3.0 | 0 | 0.825 | 60 | 0.094 (0.113) | 0.35 | 187 |
| t_max 999, CFG 3.0 | 0 | 0.794 | 54 | 0.085 (0.102) | 0.35 | 211 |
| hold_path, t_max 600 | 0 | 0.875 | 64 | 0.182 (0.212) | 0.39 | 177 |
| hold_path, t_max 600, 20 iterations, strength 0.5 | 0 | 0.875 | 64 | 0.143 (0.157) | 0.37 | 220 |
| hold_path, t_max 400 | 0 | 0.850 | 60 | 0.168 (0.197) | 0.38 | 165 |
| hold_path, t_max 600, released below t = 400 | 0 | 0.794 | 53 | 0.084 (0.105) | 0.35 | 184 |
| hold_path, t_max 600, released below t = 200 | 0 | 0.806 | 55 | 0.083 (0.105) | 0.35 | 180 |

(Times on one thread with another benchmark beside it; the same for the plain row.)

So the guidance cuts the sliding four- to ninefold at a cost of 2-4 probe points at CFG 2.5, almost all of
them walks that the later steps slow below the probe's 0.25 m/s (the root is held during the correction, but the
model re-predicts it at the next step from legs that now step in place). With t_max 600 and 10 iterations,
what is left is about half sliding in contact and half swings that do not lift the toe above 5 cm (the model's own contact label is
off there, so the term does not act; 24 test walks, 41 % of the remaining skating frames in contact).
"hold_path" tested that reading (an option written, measured and removed again): after the first guided
step the estimate's root channels were replaced by that step's, so later steps could not slow the body.
The walks are then kept (64 of 77, more than plain sampling's 60: the plain chain itself slows walks, root
speed 0.78 m/s at t = 599 and 0.61 at the end), but the feet, planted against the faster body, slide twice
as much as with t_max 600. Released below t = 200, the last steps slow the walks again (55 of 77) and the
sliding returns to t_max 600's:
planted feet and the walking speed trade against each other at every setting tried. Part of the reason
is measured: the plain samples' strides are 11 % shorter than the data's at the same speed (toe forward
excursion relative to the root 0.75 against 0.86 m at 0.95 m/s; 17 moving test walks), which planted feet
can only match with a slower body; the share of contact frames agrees (0.76 against 0.75).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .refine import foot_contact_loss
from .representation import features_to_joints

ROOT_CHANNELS = slice(0, 4)    # yaw velocity, ground velocity (2), height


@dataclass(frozen=True)
class FootGuidance:
    """Settings of :func:`plant_feet` (see the module docstring for what each one does and why)."""
    strength: float = 0.3      # Polyak factor: each iteration aims to remove this fraction of S
    iterations: int = 20       # gradient steps per denoising step
    sigma: float = 2.0         # frames: the low-pass of the correction along time
    t_max: int = 400           # applied at the denoising steps with t <= t_max
    move_root: bool = False    # True: the root channels are corrected too (the body then stops instead)

    def __post_init__(self):
        if not 0.0 < self.strength <= 1.0:
            raise ValueError(f"strength: expected a fraction in (0, 1], got {self.strength!r}")
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise ValueError(f"iterations: expected an integer >= 1, got {self.iterations!r}")
        if not self.sigma >= 0.0:
            raise ValueError(f"sigma: expected frames >= 0 (0: no low-pass), got {self.sigma!r}")
        if not (isinstance(self.t_max, int) and 0 <= self.t_max):
            raise ValueError(f"t_max: expected an integer timestep >= 0, got {self.t_max!r}")

    @classmethod
    def from_spec(cls, spec: str) -> "FootGuidance":
        """From a command-line string: "default", or "key=value,..." (e.g. "strength=0.5,t_max=400")."""
        import ast
        if spec == "default":
            return cls()
        try:
            kw = {k.strip(): ast.literal_eval(v.strip()) for k, v in (kv.split("=") for kv in spec.split(","))}
        except (ValueError, SyntaxError) as err:
            raise ValueError(f"foot guidance: expected 'default' or 'key=value,...', got {spec!r}") from err
        fields = set(cls.__dataclass_fields__)
        if set(kw) - fields:
            raise ValueError(f"foot guidance: unknown setting(s) {sorted(set(kw) - fields)} in {spec!r}; expected some of {sorted(fields)}")
        return cls(**kw)


def foot_sliding(features: torch.Tensor, joints: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """S per sample ``(B,)`` in (m/s)^2: *denormalised* features ``(B, N, 263)``, their joints
    ``(B, N, 22, 3)`` = T(features) and the real-frame mask ``(B, N)`` (real frames first). A planted foot
    adds 0. It is the refinement's foot term squared (``refine.foot_contact_loss(..., squared=True)``)."""
    return foot_contact_loss(features, joints, mask.sum(1), squared=True)


def plant_feet(x0: torch.Tensor, normalizer, mask: torch.Tensor, config: FootGuidance = FootGuidance()) -> torch.Tensor:
    """The corrected estimate: ``x0 (B, N, 263)`` normalised features, ``mask (B, N)`` real frames."""
    from scipy.ndimage import gaussian_filter1d
    keep = mask[..., None].to(x0.dtype)
    x = x0.detach()
    with torch.enable_grad():
        for _ in range(config.iterations):
            x = x.detach().requires_grad_(True)
            feats = normalizer.denormalize(x)
            s = foot_sliding(feats, features_to_joints(feats), mask)
            g, = torch.autograd.grad(s.sum(), x)
            gs = g
            if config.sigma > 0:  # the low-pass (scipy's Gaussian, edges held) keeps the fix from shaking
                gs = torch.as_tensor(gaussian_filter1d(g.cpu().numpy(), config.sigma, axis=1, mode="nearest"),
                                     dtype=g.dtype, device=g.device)
            gs = gs * keep
            if not config.move_root:
                gs[..., ROOT_CHANNELS] = 0.0
            slope = (g * gs).flatten(1).sum(1)
            eta = torch.where(slope > 0, config.strength * s.detach() / slope.clamp_min(1e-12), torch.zeros_like(slope))
            x = x.detach() - eta[:, None, None] * gs
    return x.detach()


def with_foot_guidance(denoise, normalizer, mask: torch.Tensor, config: FootGuidance = FootGuidance()):
    """Wrap ``denoise(x_t, t (B,)) -> x0_hat`` (after classifier-free guidance) so that its estimate is
    corrected by :func:`plant_feet` at the steps with t <= ``config.t_max``; works with any sampler loop."""
    def f(x, t):
        x0 = denoise(x, t)
        return plant_feet(x0, normalizer, mask, config) if int(t.max()) <= config.t_max else x0
    return f
