"""Pretrained tiny checkpoints: load the shipped ones, or retrain them with their recorded recipe.

    model = zoo.load("mdm_t2m")                 # the shipped text-to-motion model (EMA weights)
    payload = zoo.train("mdm_t2m", "smoke")     # retrain with the recorded recipe ("smoke" or "full")

Shipped files live in ``humous_lite/checkpoints/`` next to ``manifest.json``, which records for each one
its recipe, data version, seed, final loss, where it was trained, and the file's sha256 (checked on
load). Weights are stored in float16 (inference only; training state is not shipped). Rebuild every
shipped checkpoint with ``humous zoo-train NAME --profile full --export`` in this order: ``mdm_t2m_base``
(the text-to-motion transformer), ``mdm_t2m`` (the same plus its output filter, fine-tuned from
``mdm_t2m_base``), then the spatial branches ``spatial_nocycle``, ``spatial_cycle`` and ``spatial_additive``
(trained on top of the frozen ``mdm_t2m``).
"""
from __future__ import annotations

import json
import os
import platform
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import torch

from .atomic import atomic_paths, recover
from .checks import as_captions, as_int, as_lengths, finite_number, float_tensor
from .checkpoint_io import to_plain
from .diffusion import GaussianDiffusion
from .data.hints import Hint, validate_hint
from .models.controlnet import SpatialMDM
from .models.mdm import MDM, MDMConfig
from .representation import Normalizer
from .seeding import generators, randn_tensor
from .text import file_sha256 as sha256
from .train import TrainConfig, load_checkpoint
from .train import train as _train_loop

CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"
MANIFEST = CHECKPOINTS / "manifest.json"

_T2M = MDMConfig(frame_condition=True, text_norm=True)
_T2M_FILTERED = replace(_T2M, output_filter=5)
RECIPES: dict[str, dict[str, tuple[TrainConfig, MDMConfig]]] = {
    # stage 1 of the text-to-motion model: 2,000 synthetic motions, MiniLM text, cosine schedule; the
    # condition on every frame, the text layer-normalised, lr 1e-3 (with 3e-4 and the token-only condition:
    # 0.506 of the probes, no jumps; see models/mdm.py)
    "mdm_t2m_base": {
        "full": (TrainConfig(data="synthetic:2000:1", steps=4000, batch_size=64, lr=1e-3, warmup=100,
                             ema_decay=0.995, seed=0), _T2M),
        # for tests and workshops: seconds on the committed data stub
        "smoke": (TrainConfig(data="stub", steps=30, batch_size=16, lr=3e-4, warmup=5, ema_decay=0.9,
                              log_every=5, seed=0), _T2M),
    },
    # stage 2, the shipped text-to-motion model: stage 1 plus the noise-gated output filter, fine-tuned
    # together from stage 1's weights (the x0 estimate stops copying the noise; see models/mdm.py, OutputFilter)
    "mdm_t2m": {
        "full": (TrainConfig(data="synthetic:2000:1", steps=1000, batch_size=64, lr=3e-4, warmup=50,
                             ema_decay=0.995, seed=0, init="mdm_t2m_base"), _T2M_FILTERED),
        "smoke": (TrainConfig(data="stub", steps=30, batch_size=16, lr=3e-4, warmup=5, ema_decay=0.9,
                              log_every=5, seed=0, init="mdm_t2m_base"), _T2M_FILTERED),
    },
}


def _spatial_recipes(injection: str, cycle_weight: float, t_thre: int = 200) -> dict:
    """The spatial branches on the frozen shipped ``mdm_t2m``: one budget for every variant (a fair comparison).

    The new (zero-initialised) layers learn at 10x the rate of the branch's copied layers (see
    ``TrainConfig.new_layer_lr_scale``).
    """
    common = dict(base="mdm_t2m", injection=injection, cycle_weight=cycle_weight, t_thre=t_thre, seed=0,
                  new_layer_lr_scale=10.0)
    return {
        "full": (TrainConfig(data="synthetic:2000:1", steps=SPATIAL_STEPS, batch_size=32, lr=2e-4, warmup=100,
                             ema_decay=0.995, log_every=25, **common), MDMConfig()),
        "smoke": (TrainConfig(data="stub", steps=20, batch_size=8, lr=2e-4, warmup=5, ema_decay=0.9,
                              log_every=5, **common), MDMConfig()),
    }


SPATIAL_STEPS = 2400
RECIPES["spatial_nocycle"] = _spatial_recipes("cross_attention", 0.0)   # Sec. 3.2 without the cycle loss
# Sec. 3.2 + 3.3, the paper's model. t_thre = 1000 (every noise level), not ControlNet++'s 200: with 200,
# 300 steps of the branch gave no gain over the text-only model (the one-step hint error stayed at the
# base model's), with 1000 it fell at every level (see cycle_loss).
RECIPES["spatial_cycle"] = _spatial_recipes("cross_attention", 1.0, t_thre=1000)
RECIPES["spatial_additive"] = _spatial_recipes("additive", 0.0)         # OmniControl-style injection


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
        from .text import BagOfWordsEncoder, get_text_encoder
        if self.text_encoder.startswith("bow"):
            enc = BagOfWordsEncoder(self.meta["text_vocab"], self.model.config.text_dim)
            enc.load_state_dict(self.text_state)
            return enc.eval()
        if self.text_encoder.startswith("all-MiniLM"):
            return get_text_encoder("minilm")
        return get_text_encoder("clip")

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
                          "(no constrained joint), i.e. text only", stacklevel=3)
            self._warned_no_hint = True

    @staticmethod
    def _check_sampling(steps, guidance, eta, hint_guidance=1.0):
        as_int(steps, "steps", minimum=1)
        finite_number(guidance, "guidance")
        finite_number(hint_guidance, "hint_guidance")
        if finite_number(eta, "eta") < 0:
            raise ValueError(f"eta: expected a number >= 0 (0: deterministic DDIM), got {eta}")

    @torch.no_grad()
    def sample(self, captions: list[str], lengths, steps: int = 50, guidance: float = 2.5, seed: int | list[int] = 0,
               sampler: str = "ddim", eta: float = 0.0, progress: bool = False, x_T: torch.Tensor | None = None,
               hint: Hint | None = None, foot_guidance=None, hint_guidance: float = 1.0):
        """Generate motions for ``captions`` with ``lengths`` (frames): returns normalised features
        ``(B, max_len, D)`` (D = 263, or 66 for an absolute model) and global joints ``(B, max_len, 22, 3)``
        (frames past a length are padding).

        ``foot_guidance``: a :class:`~humous_lite.foot_guidance.FootGuidance` plants the feet while
        sampling (the estimate of each step is corrected; the model is unchanged); None: plain sampling.

        ``hint_guidance`` (spatial models only): the hint's own guidance scale s_h beside the text's
        ``guidance`` s_t (:func:`~humous_lite.diffusion.dual_guided`); 1 keeps the hint in the
        unconditional pass, as OmniControl does, so that only the text direction is amplified.

        ``hint`` (spatial models only): positions ``(B, N >= max_len, 22, 3)`` and mask, checked with
        :func:`~humous_lite.data.hints.validate_hint`; frames past ``max_len`` must be unconstrained. A spatial
        model given no hint samples with an empty one (text only) and warns once.

        ``seed``: an integer >= 0 (caption i draws its noise from (seed, i), see :mod:`~humous_lite.seeding`:
        a caption's motion does not depend on the rest of the batch) or a list of one seed per caption.

        ``captions`` must be a list (a single string is refused), ``lengths`` integers, ``steps`` >= 1,
        ``guidance`` and ``eta`` finite, ``x_T`` finite floats of shape ``(B, max_len, 263)``."""
        from .diffusion import DDIMScheduler, DDPMScheduler, ddim_sample, ddpm_sample, dual_guided, guided
        from .representation_abs import to_joints
        captions, lengths = as_captions(captions), as_lengths(lengths)
        self._check_sampling(steps, guidance, eta, hint_guidance)
        g = generators(seed, len(captions))
        if hint_guidance != 1.0 and not self.spatial:
            raise ValueError(f"hint_guidance: expected 1.0 for a text-only model (it has no hint to guide with), got {hint_guidance}")
        if len(lengths) != len(captions):
            raise ValueError(f"lengths: expected one length per caption ({len(captions)}), got {lengths.tolist()}")
        if (lengths < 1).any() or (lengths > self.model.config.max_frames).any():
            raise ValueError(f"lengths: expected frames in 1..{self.model.config.max_frames}, got {lengths.tolist()}")
        n = int(lengths.max())
        mask = torch.arange(n)[None] < lengths[:, None]
        if hint is not None:
            if not self.spatial:
                raise ValueError("hint: this is a text-only model (no spatial branch); load a spatial_* checkpoint")
            hint = validate_hint(hint, lengths)
            hint = hint[:, :n] if hint.positions.shape[1] >= n else hint
            if hint.positions.shape[:2] != (len(captions), n):
                raise ValueError(f"hint.positions: expected ({len(captions)}, >= {n}, 22, 3), got {tuple(hint.positions.shape)}")
        elif self.spatial:
            self._warn_no_hint()
            hint = Hint(torch.zeros(len(captions), n, 22, 3), torch.zeros(len(captions), n, 22, dtype=torch.bool))
        text = self.encoder().encode(list(captions))
        shape = (len(captions), n, self.model.config.feature_dim)
        if x_T is None:
            x_T = randn_tensor(shape, g, lengths)
        x_T = float_tensor(x_T, "x_T", f"{shape} (the starting noise)")
        if tuple(x_T.shape) != shape:
            raise ValueError(f"x_T: expected shape {shape} (captions, longest length, features), got {tuple(x_T.shape)}")
        den = dual_guided(self.denoiser(text, mask, hint), guidance, hint_guidance) if self.spatial \
            else guided(self.denoiser(text, mask, hint), guidance)
        if foot_guidance is not None:
            from .foot_guidance import FootGuidance, with_foot_guidance
            if not isinstance(foot_guidance, FootGuidance):
                raise ValueError(f"foot_guidance: expected a FootGuidance or None, got {type(foot_guidance).__name__}")
            den = with_foot_guidance(den, self.normalizer, mask, foot_guidance)
        if sampler == "ddim":
            sch = DDIMScheduler(self.diffusion)
            sch.set_timesteps(steps)
            x0 = ddim_sample(den, x_T, sch, eta=eta, generator=g, progress=progress, lengths=lengths)
        elif sampler == "ddpm":
            sch = DDPMScheduler(self.diffusion)
            sch.set_timesteps(steps)
            x0 = ddpm_sample(den, x_T, sch, generator=g, progress=progress, lengths=lengths)
        else:
            raise ValueError(f"sampler: expected 'ddim' or 'ddpm', got {sampler!r}")
        x0 = x0 * mask[..., None]
        joints = to_joints(self.representation)(self.normalizer.denormalize(x0))
        return x0, joints


def _recipe(name: str, profile: str) -> tuple[TrainConfig, MDMConfig]:
    if name not in RECIPES:
        raise KeyError(f"name: expected one of {sorted(RECIPES)}, got {name!r}")
    if profile not in RECIPES[name]:
        raise KeyError(f"profile: expected one of {sorted(RECIPES[name])}, got {profile!r}")
    cfg, mcfg = RECIPES[name][profile]
    if cfg.data == "stub":
        from .data import stub_path
        cfg = TrainConfig(**{**cfg.to_dict(), "data": str(stub_path())})
    return cfg, mcfg


def train_recipe(name: str, profile: str = "smoke", out=None, progress: bool = True, **kwargs) -> dict:
    """Retrain checkpoint ``name`` with its recorded recipe (``profile`` "smoke" or "full")."""
    cfg, mcfg = _recipe(name, profile)
    return _train_loop(cfg, mcfg, out=out, progress=progress, **kwargs)


train = train_recipe  # zoo.train(name, profile)


def export(name: str, payload: dict, where: str | None = None) -> Path:
    """Write the inference part of a training payload (float16 EMA weights) and update the manifest."""
    slim = {
        "weights": {k: v.half() if v.is_floating_point() else v for k, v in payload["ema"].items()},
        **{k: payload[k] for k in ("kind", "injection", "hint_mean", "hint_std", "base_step") if k in payload},
        **{k: payload[k] for k in ("model_config", "train_config", "mean", "std", "text_encoder", "text_encoder_state",
                                   "text_vocab", "diffusion", "data", "step", "history")},
    }

    def entry(manifest: dict) -> dict:
        return {
            "recipe": payload["train_config"], "model_config": payload["model_config"], "data": payload["data"],
            "seed": payload["train_config"]["seed"], "steps": payload["step"],
            "final_loss": payload["history"][-1]["loss"] if payload["history"] else None,
            "text_encoder": payload["text_encoder"],
            **({"final_cycle_loss": payload["history"][-1]["cycle_loss"]} if payload["history"] and "cycle_loss" in payload["history"][-1] else {}),
            **({"base": payload["train_config"]["base"], "base_sha256": manifest.get(payload["train_config"]["base"], {}).get("sha256")}
               if payload.get("kind") == "spatial" else {}),
            "trained_on": where or _this_machine(),
        }
    return _ship(name, slim, entry)


def _ship(name: str, payload: dict, entry) -> Path:
    """``checkpoints/<name>.pt`` and its manifest entry (``entry(manifest)`` plus file, sha256 and bytes) as
    one atomic step: both are staged in full, then committed together (:mod:`~humous_lite.atomic`)."""
    path = CHECKPOINTS / f"{name}.pt"
    recover(CHECKPOINTS)  # an export killed mid-commit is finished before its manifest is read
    manifest = json.loads(MANIFEST.read_text()) if MANIFEST.is_file() else {}
    with atomic_paths(path, MANIFEST) as (tmp, tmp_manifest):
        torch.save(to_plain(payload), tmp)
        manifest[name] = {"file": path.name, "sha256": sha256(tmp), "bytes": tmp.stat().st_size, **entry(manifest)}
        tmp_manifest.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return path


def _this_machine() -> str:
    return f"{platform.machine()} CPU ({os.cpu_count()} cores), torch {torch.__version__}"


def manifest() -> dict:
    recover(CHECKPOINTS)
    if not MANIFEST.is_file():
        raise FileNotFoundError(f"{MANIFEST} not found: no shipped checkpoints in this installation")
    return json.loads(MANIFEST.read_text())


def _shipped(name: str) -> tuple[Path, str]:
    """The file of shipped checkpoint ``name`` and its sha256 in the manifest."""
    entries = manifest()
    if name not in entries:
        raise KeyError(f"name: expected one of the shipped checkpoints {sorted(entries)}, got {name!r}")
    path = CHECKPOINTS / entries[name]["file"]
    if sha256(path) != entries[name]["sha256"]:
        raise ValueError(f"{path}: sha256 differs from the manifest (a corrupted or replaced file); "
                         f"rebuild it with `humous zoo-train {name} --profile full --export`")
    return path, entries[name]["sha256"]


def load(name: str = "mdm_t2m", path: str | os.PathLike | None = None, sha256: str | None = None) -> TextToMotion:
    """The shipped checkpoint ``name`` (sha256 checked against the manifest), or any exported file ``path``
    (sha256 checked against ``sha256``, else the one recorded beside it; see ``checkpoint_io``)."""
    if path is None:
        path, sha256 = _shipped(name)
    ckpt = load_checkpoint(path, sha256=sha256)
    if "weights" not in ckpt:  # a full training checkpoint
        ckpt = {**ckpt, "weights": ckpt["ema"]}
    model = MDM(MDMConfig(**ckpt["model_config"]))
    if ckpt.get("kind") == "spatial":
        model = SpatialMDM(model, ckpt["hint_mean"], ckpt["hint_std"], ckpt["injection"])
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ckpt["weights"].items()})
    model.eval()
    diff = ckpt["diffusion"]
    return TextToMotion(model, Normalizer(ckpt["mean"], ckpt["std"], dim=model.config.feature_dim), GaussianDiffusion(diff["schedule"], diff["num_train_timesteps"]),
                        ckpt["text_encoder"], {k: ckpt[k] for k in ("train_config", "step", "history", "data", "text_vocab")},
                        ckpt.get("text_encoder_state"))


# ----------------------------------------------------------------------------------- the evaluator
def _evaluator_recipes():
    from .evaluator import EvaluatorTrainConfig
    return {"full": EvaluatorTrainConfig(data="synthetic:2000:1", steps=1500, batch_size=64, lr=5e-4, warmup=100, seed=0),
            "smoke": EvaluatorTrainConfig(data="stub", steps=20, batch_size=16, lr=5e-4, warmup=5, seed=0)}


def train_evaluator(profile: str = "smoke", progress: bool = True):
    """Retrain the metrics' evaluator (``humous_lite.evaluator``) with its recorded recipe; ``(model, payload)``."""
    from .evaluator import EvaluatorTrainConfig, train_evaluator as _train
    recipes = _evaluator_recipes()
    if profile not in recipes:
        raise KeyError(f"profile: expected one of {sorted(recipes)}, got {profile!r}")
    cfg = recipes[profile]
    if cfg.data == "stub":
        from .data import stub_path
        cfg = EvaluatorTrainConfig(**{**cfg.to_dict(), "data": str(stub_path())})
    return _train(cfg, progress=progress)


def export_evaluator(payload: dict, where: str | None = None) -> Path:
    """Ship an evaluator payload as ``checkpoints/evaluator.pt`` and record it in the manifest (one atomic step)."""
    def entry(manifest: dict) -> dict:
        return {
            "recipe": payload["train_config"], "model_config": payload["model_config"], "data": payload["train_config"]["data"],
            "seed": payload["train_config"]["seed"], "steps": payload["train_config"]["steps"],
            "final_loss": payload["history"][-1]["loss"], "text_encoder": "minilm", "train_seconds": payload["seconds"],
            "trained_on": where or _this_machine(),
        }
    return _ship("evaluator", payload, entry)


def load_evaluator(path: str | os.PathLike | None = None, sha256: str | None = None):
    """The shipped evaluator (sha256 checked against the manifest), or an evaluator file ``path`` (sha256
    checked against ``sha256``, else the one recorded beside it)."""
    from .evaluator import load_evaluator as _load
    if path is None:
        if "evaluator" not in manifest():
            raise KeyError("evaluator: not shipped in this installation; train it with "
                           "`humous zoo-train evaluator --profile full --export`")
        path, sha256 = _shipped("evaluator")
    return _load(path, sha256=sha256)
