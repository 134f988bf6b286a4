"""The recorded recipe of every shipped checkpoint, and retraining from it.

    payload = recipes.train_recipe("mdm_t2m", "smoke")        # seconds, on the committed data stub
    payload = recipes.train_recipe("mdm_t2m", "full")         # the shipped recipe (see docs/checkpoints.md)
    zoo.export("mdm_t2m", payload)                           # ship it: weights and manifest in one step

Rebuild the shipped checkpoints with ``humous zoo-train NAME --profile full --export`` in this order:
``mdm_t2m_base`` (the text-to-motion transformer), ``mdm_t2m`` (the same plus its output filter,
fine-tuned from ``mdm_t2m_base``), then the spatial branches ``spatial_nocycle``, ``spatial_cycle`` and
``spatial_additive`` (trained on top of the frozen ``mdm_t2m``), and the metrics' ``evaluator``; the
absolute-coordinate twin: ``abs_t2m``, then ``abs_spatial``; ``mdm_t2m_wide`` (``mdm_t2m`` fine-tuned with
noise on the sentence embedding, for prompts worded unlike the templates) after ``mdm_t2m``.
"""
from __future__ import annotations

import os
from dataclasses import replace

from ..checks import as_int
from ..data import stub_path
from ..data.spec import check_training_folder
from ..models.evaluator import EvaluatorTrainConfig
from ..models.evaluator import train_evaluator as _train_evaluator
from ..models.mdm import MDMConfig
from ..representation_abs import ABS_DIM
from ..train import TrainConfig
from ..train import train as _train_loop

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


# the text-to-motion model for prompts worded unlike the caption templates: mdm_t2m's recipe, 500 steps on
# from mdm_t2m with Gaussian noise on the frozen sentence embedding, so that nearby wordings land on the same
# action. Its own checkpoint rather than mdm_t2m's next stage, because it pays for this on template captions
# (fewer walks pass, and branches trained on it followed hints less closely: docs/checkpoints.md)
_WIDE = {"full": dict(steps=500), "smoke": dict(steps=10, warmup=2)}
RECIPES["mdm_t2m_wide"] = {p: (replace(c, init="mdm_t2m", text_noise=0.1, **_WIDE[p]), m)
                           for p, (c, m) in RECIPES["mdm_t2m"].items()}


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

# The absolute-coordinate twin (notebook 07, ``representation_abs``): the data, model size and budget of
# mdm_t2m (its two stages' 4,000 + 1,000 steps of 64, here one run of 5,000 steps with the output filter
# from the start, so that no stage-1 file is shipped) and spatial_nocycle's branch recipe; only what the
# model predicts changes. No cycle loss: with T the identity, Eq. 5 measures the hinted channels
# themselves, which the x0 loss already fits (as a distance, not a square).
_ABS = dict(representation="absolute")
RECIPES["abs_t2m"] = {
    "full": (TrainConfig(data="synthetic:2000:1", steps=5000, batch_size=64, lr=1e-3, warmup=100,
                         ema_decay=0.995, seed=0, **_ABS), replace(_T2M_FILTERED, feature_dim=ABS_DIM)),
    "smoke": (TrainConfig(data="stub", steps=30, batch_size=16, lr=3e-4, warmup=5, ema_decay=0.9,
                          log_every=5, seed=0, **_ABS), replace(_T2M_FILTERED, feature_dim=ABS_DIM)),
}
RECIPES["abs_spatial"] = {p: (TrainConfig(**{**c.to_dict(), **_ABS, "base": "abs_t2m"}), m)
                          for p, (c, m) in _spatial_recipes("cross_attention", 0.0).items()}

# The paper's scale: each recipe with the model size and budget of MDM (Tevet et al. 2023) and OmniControl
# (Xie et al. 2024), trained on the real HumanML3D folder given as ``data`` (``humous zoo-train NAME --profile
# paper --data PATH``). Sources: MDM = GuyTevet/motion-diffusion-model, OC = neu-vi/OmniControl.
PAPER_DATA = "humanml3d"  # no default folder: recipe() asks for one
PAPER_MDM = replace(
    _T2M,
    d_model=512,          # MDM utils/parser_util.py --latent_dim 512 (OC utils/parser_util.py: the same)
    num_layers=8,         # MDM utils/parser_util.py --layers 8 (OC: the same)
    num_heads=4,          # MDM utils/model_util.py num_heads 4 (OC utils/model_util.py: the same)
    ff_size=1024,         # MDM utils/model_util.py ff_size 1024 (OC: the same)
    dropout=0.1,          # MDM utils/model_util.py dropout 0.1 (OC: the same)
    cond_drop_prob=0.1)   # MDM utils/parser_util.py --cond_mask_prob 0.1 (OC: the same)
PAPER_T2M = dict(
    steps=600_000,        # MDM utils/parser_util.py --num_steps 600_000
    batch_size=64,        # MDM utils/parser_util.py --batch_size 64
    lr=1e-4,              # MDM utils/parser_util.py --lr 1e-4
    weight_decay=0.0,     # MDM utils/parser_util.py --weight_decay 0.0
    ema_decay=0.9999,     # MDM utils/parser_util.py --avg_model_beta 0.9999
    schedule="cosine",    # MDM utils/parser_util.py --noise_schedule cosine
    warmup=1000, log_every=1000)  # ours: MDM keeps the rate constant (--lr_anneal_steps 0); MDM logs every 1,000
PAPER_SPATIAL = dict(
    steps=400_000,        # OC README.md, "Train your own OmniControl": --num_steps 400000
    batch_size=64,        # OC README.md: --batch_size 64
    lr=1e-5,              # OC README.md: --lr 1e-5
    weight_decay=0.0,     # OC utils/parser_util.py --weight_decay 0.0
    warmup=1000, log_every=1000)  # ours, as for the text-to-motion models
# The second stages have no counterpart in either paper: they keep the shares of stage 1 that the full
# profile gives them (mdm_t2m 1,000 of 4,000 steps, mdm_t2m_wide 500 of 4,000).
PAPER_STAGE_STEPS = {"mdm_t2m": 150_000, "mdm_t2m_wide": 75_000}


def _paper(name: str) -> tuple[TrainConfig, MDMConfig]:
    cfg, mcfg = RECIPES[name]["full"]
    budget = PAPER_SPATIAL if cfg.base else {**PAPER_T2M, **({"steps": PAPER_STAGE_STEPS[name]} if name in PAPER_STAGE_STEPS else {})}
    size = replace(PAPER_MDM, output_filter=mcfg.output_filter, feature_dim=mcfg.feature_dim)
    return replace(cfg, data=PAPER_DATA, **budget), size


for _name in list(RECIPES):
    RECIPES[_name]["paper"] = _paper(_name)


def recipe(name: str, profile: str, data=None, steps: int | None = None, base=None) -> tuple[TrainConfig, MDMConfig]:
    """The training and model configs of checkpoint ``name`` in ``profile`` ("smoke": on the data stub;
    "paper": the papers' scale, on the HumanML3D folder ``data``). ``data`` trains on another folder (its
    Mean.npy / Std.npy normalise the motions), ``steps`` shortens or lengthens the run, ``base`` (a zoo name or
    a checkpoint file) replaces the model the recipe builds on (its ``init`` or ``base``)."""
    if name not in RECIPES:
        raise KeyError(f"name: expected one of {sorted(RECIPES)}, got {name!r}")
    if profile not in RECIPES[name]:
        raise KeyError(f"profile: expected one of {sorted(RECIPES[name])}, got {profile!r}")
    cfg, mcfg = RECIPES[name][profile]
    if data is not None:
        cfg = replace(cfg, data=os.fspath(check_training_folder(data, "data")))
    elif cfg.data == PAPER_DATA:
        raise ValueError(f"data: expected the HumanML3D folder to train {name!r} on at the papers' scale "
                         "(the paper profile has no default data), got none")
    if steps is not None:
        cfg = replace(cfg, steps=as_int(steps, "steps", minimum=1))
    if base is not None:
        if not (cfg.init or cfg.base):
            raise ValueError(f"base: expected nothing for {name!r}, which trains from scratch, got {str(base)!r}")
        cfg = replace(cfg, **{"init" if cfg.init else "base": os.fspath(base)})
    if cfg.data == "stub":
        cfg = TrainConfig(**{**cfg.to_dict(), "data": str(stub_path())})
    return cfg, mcfg


def train_recipe(name: str, profile: str = "smoke", out=None, progress: bool = True, data=None,
                 steps: int | None = None, base=None, **kwargs) -> dict:
    """Retrain checkpoint ``name`` with its recorded recipe (``profile`` "smoke", "full" or "paper"; ``data``
    and ``steps`` as in :func:`recipe`; the rest, such as ``device`` and ``resume``, go to ``train``)."""
    cfg, mcfg = recipe(name, profile, data=data, steps=steps, base=base)
    return _train_loop(cfg, mcfg, out=out, progress=progress, **kwargs)


def _evaluator_recipes():
    return {"full": EvaluatorTrainConfig(data="synthetic:2000:1", steps=1500, batch_size=64, lr=5e-4, warmup=100, seed=0),
            "smoke": EvaluatorTrainConfig(data="stub", steps=20, batch_size=16, lr=5e-4, warmup=5, seed=0)}


def train_evaluator(profile: str = "smoke", progress: bool = True):
    """Retrain the metrics' evaluator (``humous_lite.models.evaluator``) with its recorded recipe; ``(model, payload)``."""
    recipes = _evaluator_recipes()
    if profile not in recipes:
        raise KeyError(f"profile: expected one of {sorted(recipes)}, got {profile!r}")
    cfg = recipes[profile]
    if cfg.data == "stub":
        cfg = EvaluatorTrainConfig(**{**cfg.to_dict(), "data": str(stub_path())})
    return _train_evaluator(cfg, progress=progress)
