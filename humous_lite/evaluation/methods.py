"""The methods of the paper's tables, each one call from a hint to motions (``evaluation`` runs them).

Table 1 (Sec. 4), in lite form on the same data and model sizes:

- ``ours``: HuMouS. The cross-attention spatial branch trained with the cycle loss (``spatial_cycle``),
  refined with F: inversion with the text off (``RefineConfig.init_text``), the probability regulariser, and this package's foot-contact term
  (``ours_paper_loss`` drops the foot term: the paper's loss exactly).
- ``omnicontrol_lite``: OmniControl. The additive (zero-linear) branch without cycle loss
  (``spatial_additive``) with OmniControl's spatial guidance inside DDIM (:mod:`humous_lite.sampling.omnicontrol`).
- ``dno_lite``: motion DNO as the paper adapted it. The text-only MDM (``mdm_t2m``), its noise refined
  from its own sample (random start, the noise that sample came from), with motion DNO's settings: L1
  reward, decorrelation regulariser with weight 1000, no foot term, no spatial branch. It keeps the real
  caption (motion DNO optimises with ""), because the tables measure text adherence.

Table 2 (Sec. 4.1), every row the full method with one part removed: ``no_cycle`` (``spatial_nocycle``),
``no_spatial`` (the text-only MDM refined with F from the same inversion), ``no_initialization`` (random
start), ``no_regularization`` (gamma = 0); ``full`` is ``ours``. ``unrefined_*`` are the models' plain
DDIM-10 samples (``unrefined_spatial`` with the cycle loss, ``unrefined_nocycle`` without: the learning
part alone, as Sec. 4.1 describes its first ablations).
"""
from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import torch

from ..weights import zoo
from ..checks import as_captions, as_lengths
from ..data.hints import Hint
from ..sampling.omnicontrol import guided_ddim_sample
from ..sampling.refine import RefineConfig, initial_noise, refine
from ..seeding import generators, randn_tensor

#: name -> (checkpoint, how: "refine" | "guidance" | "sample", RefineConfig overrides, spatial path)
METHODS = {
    "ours": ("spatial_cycle", "refine", {}, True),
    "ours_paper_loss": ("spatial_cycle", "refine", {"skate_weight": 0.0}, True),
    "omnicontrol_lite": ("spatial_additive", "guidance", {}, True),
    "dno_lite": ("mdm_t2m", "refine", {"init": "random", "regularizer": "decorrelation", "gamma": 1000.0,
                                       "reward": "l1", "skate_weight": 0.0}, False),
    "no_cycle": ("spatial_nocycle", "refine", {}, True),
    "no_spatial": ("mdm_t2m", "refine", {}, False),
    "no_initialization": ("spatial_cycle", "refine", {"init": "random"}, True),
    "no_regularization": ("spatial_cycle", "refine", {"gamma": 0.0}, True),
    "unrefined_spatial": ("spatial_cycle", "sample", {}, True),
    "unrefined_nocycle": ("spatial_nocycle", "sample", {}, True),
    "unrefined_text": ("mdm_t2m", "sample", {}, False),
}
#: the rows of Table 1 (``ours_paper_loss`` beside ``ours``: the paper's loss exactly), of Table 2 (``ours`` is
#: its "full" row), and the learning-only rows shown under Table 2
TABLE1 = ("ours", "ours_paper_loss", "omnicontrol_lite", "dno_lite")
TABLE2 = ("no_cycle", "no_spatial", "no_initialization", "no_regularization", "ours")
LEARNING = ("unrefined_nocycle", "unrefined_spatial", "unrefined_text")


@lru_cache(maxsize=None)
def _model(name: str):
    return zoo.load(name)


def generate(method: str, captions, lengths, hint: Hint, config: RefineConfig = RefineConfig(),
             seed: int | list[int] = 0, progress: bool = False) -> torch.Tensor:
    """Joints ``(B, N, 22, 3)`` of ``method`` for the captions, lengths and hint.

    ``config``: the refinement budget (steps, DDIM steps, ...) shared by every refining method; each
    method's own settings (its initialisation, regulariser) are applied on top of it; ``config.seed``
    seeds the regularisers' random draws. ``seed``: the starting noise, per sample
    (:mod:`~humous_lite.seeding`): every method starts a case from the same x_T.
    """
    if method not in METHODS:
        raise ValueError(f"method: expected one of {sorted(METHODS)}, got {method!r}")
    checkpoint, how, overrides, spatial = METHODS[method]
    model = _model(checkpoint)
    captions, lengths = as_captions(captions), as_lengths(lengths)
    n = int(lengths.max())
    x_T = randn_tensor((len(captions), n, model.model.config.feature_dim), generators(seed, len(captions)), lengths)
    if how == "sample":
        return model.sample(list(captions), lengths, steps=config.ddim_steps, cfg_scale=config.cfg_scale, x_T=x_T,
                            hint=hint if spatial else None)[1]
    if how == "guidance":
        return guided_ddim_sample(model, captions, lengths, hint, steps=config.ddim_steps, cfg_scale=config.cfg_scale,
                                  x_T=x_T, progress=progress)[1]
    cfg = replace(config, **overrides)
    z_init = initial_noise(model, captions, lengths, hint, cfg, spatial, x_T=x_T)  # "random": x_T itself
    return refine(model, captions, lengths, hint, cfg, spatial=spatial, z_init=z_init, progress=progress).joints
