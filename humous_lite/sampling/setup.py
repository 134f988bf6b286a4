"""The sampling set-up shared by every sampler: one place for the defaults they share."""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import torch

from ..checks import (MAX_NOISE, as_captions, as_device, as_int, as_lengths, check_hint_range, float_tensor, guidance_scale)
from ..data.hints import Hint, validate_hint
from ..diffusion import DDIMScheduler, DDPMScheduler, dual_guided, guided
from ..seeding import generators, randn_tensor

CFG_SCALE = 2.5  # classifier-free guidance scale of every sampler (MDM's and OmniControl's default)
SAMPLERS = ("ddim", "ddpm")


def model_denoiser(model, text: torch.Tensor, mask: torch.Tensor, hint: Hint | None, branch: bool):
    """``denoise(x_t, t, uncond[, hint_off]) -> x0_hat`` of ``model`` (a TextToMotion): the hint through
    the spatial branch (``branch``), or text only (a spatial model with its branch unused is its frozen MDM)."""
    if branch or not model.spatial:
        return model.denoiser(text, mask, hint if branch else None)

    def base(x, t, uncond=False):
        return model.model.base(x, t, text, mask, uncond=uncond)
    return base


@dataclass
class Sampling:
    """What every sampler builds before its loop, for a batch of B captions of at most N frames:
    ``mask (B, N)`` real frames, ``hint`` checked and sliced to N frames (None: none), ``scheduler``, and
    (made on first use) ``text (B, text_dim)``, the guided ``denoiser(x_t, t) -> x0_hat`` and ``x_T (B, N, D)``,
    each caption's noise drawn from its own CPU generator (:mod:`humous_lite.seeding`) and moved to the device."""

    model: object
    captions: list[str]
    lengths: torch.Tensor              # (B,) on the CPU: the frames each caption draws its noise over
    mask: torch.Tensor                 # (B, N) bool, on the model's device
    hint: Hint | None                  # (B, N, 22, 3) positions and (B, N, 22) mask, on the model's device
    scheduler: DDIMScheduler | DDPMScheduler
    generators: list[torch.Generator]  # one per caption, on the CPU; the step noise of a stochastic sampler too
    cfg_scale: float
    hint_cfg_scale: float
    branch: bool                       # the hint goes through the spatial branch
    given_x_T: torch.Tensor | None = None

    @property
    def device(self) -> torch.device:
        return self.mask.device

    @property
    def shape(self) -> tuple[int, int, int]:
        return (len(self.captions), self.mask.shape[1], self.model.model.config.feature_dim)

    @cached_property
    def text(self) -> torch.Tensor:
        return self.model.encoder().encode(list(self.captions)).to(self.device)

    @cached_property
    def x_T(self) -> torch.Tensor:
        if self.given_x_T is not None:
            return self.given_x_T
        return randn_tensor(self.shape, self.generators, self.lengths, device=self.device)

    @cached_property
    def denoiser(self):
        return self.guided_denoiser()

    def raw_denoiser(self, text: torch.Tensor | None = None, rows=None):
        """The unguided ``denoise(x_t, t, uncond[, hint_off])`` (``text``: another text batch; ``rows``: a subset)."""
        text = self.text if text is None else text
        if rows is None:
            return model_denoiser(self.model, text, self.mask, self.hint, self.branch)
        return model_denoiser(self.model, text[rows], self.mask[rows], self.hint[rows] if self.hint is not None else None,
                              self.branch)

    def guided_denoiser(self, rows=None, cfg_scale: float | None = None):
        """``denoise(x_t, t) -> x0_hat`` with classifier-free guidance (``rows``: a subset of the batch)."""
        raw = self.raw_denoiser(rows=rows)
        scale = self.cfg_scale if cfg_scale is None else cfg_scale
        return dual_guided(raw, scale, self.hint_cfg_scale) if self.branch and self.model.spatial else guided(raw, scale)


def prepare(model, captions, lengths, hint: Hint | None = None, *, steps: int = 50, cfg_scale: float = CFG_SCALE,
            hint_cfg_scale: float = 1.0, seed=0, x_T: torch.Tensor | None = None, spatial: bool = True,
            sampler: str = "ddim") -> Sampling:
    """Check a batch and build its :class:`Sampling` on ``model.device``; every check runs before any work.

    ``hint``: positions ``(B, >= N, 22, 3)`` and mask, checked (:func:`~humous_lite.data.hints.validate_hint`) on
    the CPU and sliced to N = max(lengths); it goes through the spatial branch when the model has one and
    ``spatial`` is True. A spatial model given none samples with an empty hint (text only) and warns once.
    ``x_T``: finite floats within +-1000 of shape ``(B, N, D)``; None draws it from ``seed`` per caption."""
    captions, lengths = as_captions(captions), as_lengths(lengths).cpu()  # frame counts are the host's bookkeeping
    if len(lengths) != len(captions):
        raise ValueError(f"lengths: expected one length per caption ({len(captions)}), got {lengths.tolist()}")
    max_frames = model.model.config.max_frames
    if (lengths < 1).any() or (lengths > max_frames).any():
        raise ValueError(f"lengths: expected frames in 1..{max_frames}, got {lengths.tolist()}")
    as_int(steps, "steps", minimum=1)
    guidance_scale(cfg_scale, "cfg_scale")
    guidance_scale(hint_cfg_scale, "hint_cfg_scale")
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler: expected 'ddim' or 'ddpm', got {sampler!r}")
    gens = generators(seed, len(captions))
    n = int(lengths.max())
    shape = (len(captions), n, model.model.config.feature_dim)
    device = model.device
    if x_T is not None:
        x_T = float_tensor(x_T, "x_T", f"{shape} (the starting noise)", bound=MAX_NOISE)
        if tuple(x_T.shape) != shape:
            raise ValueError(f"x_T: expected shape {shape} (captions, longest length, features), got {tuple(x_T.shape)}")
        x_T = x_T.to(device)
    branch = model.spatial and spatial
    if hint is not None:
        hint = validate_hint(hint.to("cpu") if isinstance(hint, Hint) else hint, lengths)[:, :n]
        check_hint_range(hint)
        hint = hint.to(device)
    elif branch:
        model._warn_no_hint()
        hint = Hint(torch.zeros(len(captions), n, 22, 3, device=device),
                    torch.zeros(len(captions), n, 22, dtype=torch.bool, device=device))
    scheduler = (DDIMScheduler if sampler == "ddim" else DDPMScheduler)(model.diffusion)
    scheduler.set_timesteps(steps)  # raises for K outside 1..num_train_timesteps
    model.check_weights()
    mask = torch.arange(n, device=device)[None] < lengths.to(device)[:, None]
    return Sampling(model, captions, lengths, mask, hint, scheduler, gens, cfg_scale, hint_cfg_scale, branch, x_T)
