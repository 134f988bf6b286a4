"""The inference API: a loaded model with its normaliser, schedule and text encoder, and ``sample``.

    model = zoo.load("mdm_t2m")                    # a TextToMotion
    x0, joints = model.sample(["a person walks forward"], [80], steps=10, seed=0)

``sample`` runs classifier-free guided DDIM (or DDPM) in the normalised feature space and returns the
features and the joints they decode to (with T, :func:`~humous_lite.representation.features_to_joints`).
Each caption draws its starting and step noise from ``(seed, its index)`` over its own frames
(:mod:`~humous_lite.seeding`), so a caption sampled alone gives the motion it gets inside a batch.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import torch

from ..checks import as_bool, as_captions, as_int, as_lengths, guidance_scale
from ..data.hints import Hint
from ..diffusion import GaussianDiffusion, check_eta, ddim_sample, ddpm_sample
from .foot_guidance import FootGuidance, with_foot_guidance
from ..models.controlnet import SpatialMDM
from ..models.mdm import MDM
from ..representation import Normalizer
from ..representation_abs import to_joints
from ..text import BagOfWordsEncoder, get_text_encoder
from ..checks import as_device
from .setup import CFG_SCALE, SAMPLERS, prepare


@dataclass
class TextToMotion:
    """A loaded text-to-motion model with everything needed to sample from it."""

    model: MDM | SpatialMDM
    normalizer: Normalizer
    diffusion: GaussianDiffusion
    text_encoder: str
    meta: dict
    text_state: dict | None = None

    def encoder(self):
        """The text encoder this model was trained with."""
        if self.text_encoder.startswith("bow"):
            enc = BagOfWordsEncoder(self.meta["text_vocab"], self.model.config.text_dim)
            enc.load_state_dict(self.text_state)
            return enc.to(self.device).eval()
        if self.text_encoder.startswith("all-MiniLM"):
            return get_text_encoder("minilm")
        return get_text_encoder("clip")

    @property
    def device(self) -> torch.device:
        """Where the model's weights are (and every tensor the samplers make)."""
        return next(self.model.parameters()).device

    def to(self, device) -> "TextToMotion":
        """Move the model (the MDM and its spatial branch) to ``device`` ("cpu", "cuda", "cuda:N", "mps",
        "meta"); returns self. The normaliser's statistics and a bag-of-words encoder follow the model
        when used; a frozen sentence encoder keeps its cache on the CPU and its embeddings are moved."""
        self.model.to(as_device(device))
        return self

    @property
    def representation(self) -> str:
        """What the model predicts: "humanml3d" (263 features) or "absolute" (22 x 3 positions, ``representation_abs``)."""
        return self.meta["train_config"].get("representation", "humanml3d")

    @property
    def spatial(self) -> bool:
        """True for a model with a spatial branch (it takes a hint)."""
        return isinstance(self.model, SpatialMDM)

    def denoiser(self, text: torch.Tensor, mask: torch.Tensor | None = None, hint: Hint | None = None):
        """``denoise(x_t, t, uncond) -> x0_hat`` for the diffusion loops, with this text batch (and hint).

        A spatial model's denoiser also takes ``hint_off``: the frozen MDM under the branch, with no branch
        at all (:func:`~humous_lite.diffusion.dual_guided`'s D(., 0)). That is not the same as an empty
        hint, which still runs the branch: its cross-attention then reads the condition token alone."""
        if not self.spatial:
            def f(x, t, uncond=False):
                return self.model(x, t, text, mask, uncond=uncond)
            return f
        if hint is None:
            raise ValueError("hint: this model has a spatial branch and needs a hint (positions, mask)")

        def g(x, t, uncond=False, hint_off=False):
            if hint_off:  # "no hint" is the frozen MDM itself: the branch enters only through its injections
                return self.model.base(x, t, text, mask, uncond=uncond)
            return self.model(x, t, text, mask, hint=hint, uncond=uncond)
        return g

    def _warn_no_hint(self):
        """A spatial model sampled without a hint runs with an empty one (text only): say so, once per model."""
        if not getattr(self, "_warned_no_hint", False):
            warnings.warn("hint: this model has a spatial branch but no hint was given; sampling with an empty hint "
                          "(no constrained joint), i.e. text only", stacklevel=4)
            self._warned_no_hint = True

    def check_weights(self) -> None:
        """Refuse a model whose weights or normaliser hold NaN or infinite values (a damaged checkpoint),
        naming the first such tensor, before any sampling: otherwise the NaN surfaces as bad features."""
        tensors = [(f"normalizer.{k}", torch.as_tensor(getattr(self.normalizer, k))) for k in ("mean", "std")]
        tensors += [(f"model.{k}", v) for k, v in self.model.state_dict().items() if v.is_floating_point()]
        for name, v in tensors:
            if v.device.type == "meta":
                continue  # a meta tensor holds no values to check
            if not torch.isfinite(v).all():
                raise ValueError(f"model: the checkpoint's {name} holds {int((~torch.isfinite(v)).sum())} NaN or infinite "
                                 f"values of {v.numel()} (checkpoint trained on {self.meta.get('data')!r}, step "
                                 f"{self.meta.get('step')}): it is damaged; load a good copy (zoo.load) or retrain it")

    @staticmethod
    def _check_sampling(steps, cfg_scale, eta, hint_cfg_scale=1.0, sampler="ddim", progress=False):
        as_int(steps, "steps", minimum=1)
        guidance_scale(cfg_scale, "cfg_scale")
        guidance_scale(hint_cfg_scale, "hint_cfg_scale")
        check_eta(eta)
        if sampler not in SAMPLERS:
            raise ValueError(f"sampler: expected 'ddim' or 'ddpm', got {sampler!r}")
        if sampler == "ddpm" and eta != 0:
            raise ValueError(f"eta: applies to sampler='ddim' only (DDPM's noise is fixed), got eta={eta!r} with sampler='ddpm'")
        as_bool(progress, "progress")

    @torch.no_grad()
    def sample(self, captions: list[str], lengths, steps: int = 50, cfg_scale: float = CFG_SCALE, seed: int | list[int] = 0,
               sampler: str = "ddim", eta: float = 0.0, progress: bool = False, x_T: torch.Tensor | None = None,
               hint: Hint | None = None, foot_guidance=None, hint_cfg_scale: float = 1.0):
        """Generate motions for ``captions`` with ``lengths`` (frames): returns normalised features
        ``(B, max_len, D)`` (D = 263, or 66 for an absolute model) and global joints ``(B, max_len, 22, 3)``
        (frames past a length are padding).

        ``foot_guidance``: a :class:`~humous_lite.sampling.foot_guidance.FootGuidance` plants the feet while
        sampling (the estimate of each step is corrected; the model is unchanged); None: plain sampling.

        ``cfg_scale``: the classifier-free guidance scale s (:func:`~humous_lite.diffusion.guided`).
        ``hint_cfg_scale`` (spatial models only): the hint's own guidance scale s_h beside the text's
        ``cfg_scale`` s_t (:func:`~humous_lite.diffusion.dual_guided`); 1 keeps the hint in the
        unconditional pass, as OmniControl does, so that only the text direction is amplified.

        ``hint`` (spatial models only): positions ``(B, N >= max_len, 22, 3)`` and mask, checked with
        :func:`~humous_lite.data.hints.validate_hint`; frames past ``max_len`` must be unconstrained. A spatial
        model given no hint samples with an empty one (text only) and warns once.

        ``seed``: an integer >= 0 or a 0-d integer tensor (caption i draws its noise from (seed, i), see
        :mod:`~humous_lite.seeding`: a caption's motion does not depend on the rest of the batch, with foot
        guidance too) or a list of one seed per caption.

        ``captions`` must be a list of strings (a single string, a dict or a set is refused), ``lengths``
        integers, ``steps`` >= 1, ``cfg_scale`` and ``hint_cfg_scale`` within +-100
        (:data:`~humous_lite.checks.MAX_GUIDANCE_SCALE`), ``eta`` in [0, 1] (DDIM only), ``x_T`` finite
        floats within +-1000 of shape ``(B, max_len, D)`` (float16, bfloat16 and float64 are taken as
        float32), hint positions within +-1000 m. Every check runs before any work."""
        captions, lengths = as_captions(captions), as_lengths(lengths)
        self._check_sampling(steps, cfg_scale, eta, hint_cfg_scale, sampler, progress)
        if hint_cfg_scale != 1.0 and not self.spatial:
            raise ValueError(f"hint_cfg_scale: expected 1.0 for a text-only model (it has no hint to guide with), got {hint_cfg_scale}")
        if foot_guidance is not None and not isinstance(foot_guidance, FootGuidance):
            raise ValueError(f"foot_guidance: expected a FootGuidance or None, got {type(foot_guidance).__name__}")
        if hint is not None and not self.spatial:
            raise ValueError("hint: this is a text-only model (no spatial branch); load a spatial_* checkpoint")
        s = prepare(self, captions, lengths, hint, steps=steps, cfg_scale=cfg_scale, hint_cfg_scale=hint_cfg_scale,
                    seed=seed, x_T=x_T, sampler=sampler)
        den = s.denoiser
        if foot_guidance is not None:
            den = with_foot_guidance(den, self.normalizer, s.mask, foot_guidance)
        if sampler == "ddim":
            x0 = ddim_sample(den, s.x_T, s.scheduler, eta=eta, generator=s.generators, progress=progress, lengths=s.lengths)
        else:
            x0 = ddpm_sample(den, s.x_T, s.scheduler, generator=s.generators, progress=progress, lengths=s.lengths)
        x0 = x0 * s.mask[..., None]
        joints = to_joints(self.representation)(self.normalizer.denormalize(x0))
        return x0, joints
