"""Foot-contact guidance: planting the feet while sampling. A sampler option; the model is unchanged.

Inside every denoising step with t <= ``t_max`` the x0 estimate is corrected before the sampler uses it
(an instance of :func:`humous_lite.sampling.guidance.with_guidance`), with MDM's foot-contact term
(Tevet et al. 2023, L_foot) as the objective and the estimate's own contact labels as weights:

    S(x) = mean over real frame pairs (t, t+1), feet 7, 10, 8, 11 of  c_t * ||p_{t+1} - p_t||^2 * 20^2
    c_t = contact channels 259..262 clamped to [0, 1], detached;  p = T(denormalise(x)), horizontal only

``iterations`` steps x <- x - eta g~ + 0.8 (x - x_prev): g~ the gradient low-passed along time (``sigma``
frames) with the root channels 0..3 zeroed, eta = ``strength`` * S / <grad S, g~> (Polyak's step) capped
at 1 / lambda (lambda: the largest curvature, :func:`~humous_lite.sampling.guidance.largest_curvature`),
plus heavy-ball momentum. Each choice, and why the walks slide at all: docs/experiments.md,
"Foot-contact guidance". Every quantity is per sample, and the low-pass holds a clip's last real frame
into its padding, so a caption gets the same correction alone as in any batch.
"""
from __future__ import annotations

import ast
import math
import numbers
from dataclasses import dataclass

import numpy as np
import torch

from ..checks import float_tensor
from .guidance import gradient_steps, with_guidance
from ..losses import foot_contact_loss, planted_labels
from ..representation import FEATURE_BLOCKS, features_to_joints

# yaw velocity, ground velocity (2), height: the first three blocks of the features
ROOT_CHANNELS = slice(FEATURE_BLOCKS["root_yaw_velocity"].start, FEATURE_BLOCKS["root_height"].stop)
# bounds of the settings: beyond 1000 iterations a denoising step takes minutes; a low-pass wider than
# 100 frames (half the longest clip) makes the correction one constant
MAX_ITERATIONS, MAX_SIGMA = 1000, 100.0
# power iterations for the step's cap (guidance.largest_curvature): on the shipped model's walks 10 came
# within 3 % of 20's estimate
STABLE_ITERATIONS = 10
# heavy-ball momentum of the capped steps (stable for any value below 1)
MOMENTUM = 0.8


@dataclass(frozen=True)
class FootGuidance:
    """Settings of :func:`plant_feet` (see the module docstring for what each one does and why)."""
    strength: float = 0.3      # Polyak factor: each iteration aims to remove this fraction of S
    iterations: int = 20       # gradient steps per denoising step
    sigma: float = 2.0         # frames: the low-pass of the correction along time
    t_max: int = 400           # applied at the denoising steps with t <= t_max
    move_root: bool = False    # True: the root channels are corrected too (the body then stops instead)

    def __post_init__(self):
        real = lambda v: isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) and math.isfinite(v)
        count = lambda v: isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_))
        if not (real(self.strength) and 0.0 < self.strength <= 1.0):
            raise ValueError(f"strength: expected a fraction in (0, 1], got {self.strength!r}")
        if not (count(self.iterations) and 1 <= self.iterations <= MAX_ITERATIONS):
            raise ValueError(f"iterations: expected an integer in 1..{MAX_ITERATIONS}, got {self.iterations!r}")
        if not (real(self.sigma) and 0.0 <= self.sigma <= MAX_SIGMA):
            raise ValueError(f"sigma: expected frames in [0, {MAX_SIGMA:g}] (0: no low-pass), got {self.sigma!r}")
        if not (count(self.t_max) and 0 <= self.t_max):
            raise ValueError(f"t_max: expected an integer timestep >= 0, got {self.t_max!r}")
        if not isinstance(self.move_root, (bool, np.bool_)):
            raise ValueError(f"move_root: expected True or False, got {self.move_root!r}")

    @classmethod
    def from_spec(cls, spec: str) -> "FootGuidance":
        """From a command-line string: "default", or "key=value,..." (e.g. "strength=0.5,t_max=400")."""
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
    adds 0. It is the refinement's foot term squared (:func:`~humous_lite.losses.foot_contact_loss`)."""
    return foot_contact_loss(joints, planted_labels(features), mask.sum(1), squared=True)


def _objective(normalizer, mask):
    def s(x):
        feats = normalizer.denormalize(x)
        return foot_sliding(feats, features_to_joints(feats), mask)
    return s


def gaussian_nearest(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """scipy's ``gaussian_filter1d(x, sigma, axis=1, mode="nearest")`` (truncated at 4 sigma) for ``x (B, N, C)``,
    on x's device, summed in float64; it agrees with scipy to float32 round-off."""
    radius = int(4.0 * sigma + 0.5)
    offsets = torch.arange(-radius, radius + 1, dtype=torch.float64, device=x.device)
    weights = torch.exp(-0.5 * offsets ** 2 / sigma ** 2)
    b, n, c = x.shape
    rows = torch.nn.functional.pad(x.transpose(1, 2).reshape(b * c, 1, n).double(), (radius, radius), mode="replicate")
    out = torch.nn.functional.conv1d(rows, (weights / weights.sum())[None, None])
    return out.reshape(b, c, n).transpose(1, 2).to(x.dtype)


def _direction(mask: torch.Tensor, config: FootGuidance):
    """The gradient low-passed along time over each sample's own frames (scipy's Gaussian, the clip's edges
    held: unfiltered, the fix makes the feet shake), zero on padding and, unless ``move_root``, on the root
    channels. The padding is filled with the clip's last real frame before filtering, so the filter sees
    at a clip's end what it sees when the clip is sampled alone, whatever the batch's longest length."""
    from scipy.ndimage import gaussian_filter1d  # scipy is imported only when foot guidance is used
    last = (mask.sum(1) - 1).clamp_min(0)                                   # (B,) last real frame
    held = torch.minimum(torch.arange(mask.shape[1], device=mask.device)[None], last[:, None])   # (B, N) frame to read
    def d(g):
        gs = g
        if config.sigma > 0 and g.device.type != "cpu":  # on an accelerator: the same filter, on the device
            gs = gaussian_nearest(g.gather(1, held[..., None].expand(-1, -1, g.shape[-1])), config.sigma)
        elif config.sigma > 0:  # only the channels with a gradient (a dozen of 263) are filtered, each on its own
            live = (g != 0).flatten(0, 1).any(0).nonzero().flatten()
            edge = g[..., live].gather(1, held.to(g.device)[..., None].expand(-1, -1, len(live)))
            gs = torch.zeros_like(g)
            gs[..., live] = torch.as_tensor(gaussian_filter1d(edge.cpu().numpy(), config.sigma, axis=1, mode="nearest"),
                                            dtype=g.dtype, device=g.device)
        gs = gs * mask[..., None].to(g.dtype)
        if not config.move_root:
            gs[..., ROOT_CHANNELS] = 0.0
        return gs
    return d


def _polyak(strength: float):
    """Polyak's step for the linearised objective: remove ``strength`` of S along d (0 where d is no descent)."""
    def eta(s, g, d):
        slope = (g * d).flatten(1).sum(1)
        e = torch.where(slope > 0, strength * s / slope.clamp_min(1e-12), torch.zeros_like(slope))
        return e[:, None, None]
    return eta


def _check(mask, config, x0=None):
    """The arguments of :func:`plant_feet` and :func:`with_foot_guidance`, checked before any work."""
    if not isinstance(config, FootGuidance):
        raise ValueError(f"config: expected a FootGuidance, got {type(config).__name__}")
    if not isinstance(mask, torch.Tensor) or mask.dtype != torch.bool or mask.ndim != 2:
        what = f"{mask.dtype} {tuple(mask.shape)}" if isinstance(mask, torch.Tensor) else type(mask).__name__
        raise ValueError(f"mask: expected a bool tensor (B, N) of real frames, got {what}")
    if (mask[:, 1:] & ~mask[:, :-1]).any():
        raise ValueError("mask: expected each sample's real frames first (True, ..., True, False, ...), got a gap")
    if x0 is not None:
        float_tensor(x0, "x0", "(B, N, 263) normalised features", keep_dtype=True)
        if x0.ndim != 3 or x0.shape[:2] != mask.shape:
            raise ValueError(f"x0: expected shape ({mask.shape[0]}, {mask.shape[1]}, 263) like mask, got {tuple(x0.shape)}")


def plant_feet(x0: torch.Tensor, normalizer, mask: torch.Tensor, config: FootGuidance = FootGuidance()) -> torch.Tensor:
    """The corrected estimate: ``x0 (B, N, 263)`` normalised features, ``mask (B, N)`` real frames (first)."""
    _check(mask, config, x0)
    return gradient_steps(x0, _objective(normalizer, mask), config.iterations, _polyak(config.strength),
                          _direction(mask, config), stable=STABLE_ITERATIONS, momentum=MOMENTUM)


def with_foot_guidance(denoise, normalizer, mask: torch.Tensor, config: FootGuidance = FootGuidance()):
    """Wrap ``denoise(x_t, t (B,)) -> x0_hat`` (after classifier-free guidance) so that its estimate is
    corrected by :func:`plant_feet` at the steps with t <= ``config.t_max``: :func:`~humous_lite.sampling.guidance.with_guidance`
    with S, the low-passed direction and Polyak's step, capped."""
    _check(mask, config)
    step = _polyak(config.strength)
    return with_guidance(denoise, _objective(normalizer, mask), lambda t, s, g, d: step(s, g, d),
                         iterations=config.iterations, direction=_direction(mask, config),
                         active=lambda t: int(t.max()) <= config.t_max, stable=STABLE_ITERATIONS, momentum=MOMENTUM)
