"""Where this package departs from the paper: one list, each entry an id and one sentence.

The notebooks, the README and the evaluation's reports render these sentences rather than word the
departures themselves, so each is stated the same way everywhere and follows the shipped checkpoints
and the library's defaults (a retrained branch with another ``t_thre`` changes the sentence).
Departures of one evaluation profile (sample size, clip length, iterations) are in
:func:`humous_lite.evaluation.departures`, which starts from this list.
"""
from __future__ import annotations

from ..weights import zoo
from ..sampling.refine import RefineConfig


#: how each reading of "the text-off diffusion model" (Sec. 3.4) is said
INIT_READING = {"null": "the model's null condition (the unconditional model of classifier-free training, unguided)",
                "empty": "the caption \"\" under the sampler's guidance (motion DNO's choice)",
                "caption": "the real caption"}


def departures() -> dict[str, str]:
    """id -> sentence, for the package as shipped."""
    t_thre = zoo.manifest()["spatial_cycle"]["recipe"]["t_thre"]
    cycle_weight = zoo.manifest()["spatial_cycle"]["recipe"]["cycle_weight"]
    defaults = RefineConfig()
    gate = ("Eq. 6's gate is off and the cycle loss acts at every noise level (paper: only where t <= t_thre)"
            if t_thre >= 1000 else f"the cycle loss acts only where t <= {t_thre}, as in Eq. 6")
    return {
        "data": "synthetic HumanML3D-format motions and captions, and models sized for a 2-core CPU (see the zoo's manifest)",
        "t_thre": f"the shipped cycle branch was trained with t_thre = {t_thre}: {gate}",
        "inversion_start": f"the inversion that starts the refinement runs from the sampling chain's state at t_1, not from "
                           f"the clean motion (inversion_first_step={defaults.inversion_first_step!r}; the paper does not say "
                           "where it starts, and an x0 model's first inversion step is ill-conditioned)",
        "foot_term": f"'Ours' adds MDM's foot-contact term (weight {defaults.skate_weight:g}) to the paper's loss (Eq. 9); "
                     "'Ours, paper's loss' is Eq. 9 exactly",
        "junction_target": "chaining (Eq. 10): the junction's dense target is the 22 joint positions (the paper targets SMPL "
                           "parameters); the spatial branch reads the six controllable joints it was trained on",
        "stop_below": f"a sample leaves the optimisation once its reward is under {defaults.stop_below * 1000:g} mm "
                      "(paper: every sample runs every iteration)",
        "init_text": f"the paper's 'text-off diffusion model' of the inversion is read as {INIT_READING[defaults.init_text]} "
                     f"(init_text={defaults.init_text!r}), chosen by benchmarks/bench_refine_start.py (docs/experiments.md, "
                     "'Where the refinement starts'); the other readings are options",
        "guidance": f"G and the sampler use classifier-free guidance at scale {defaults.cfg_scale:g} (MDM's and OmniControl's); "
                    "the paper gives no scale",
        "inversion_steps": "the inversion runs as many DDIM steps as G (K = "
                           f"{defaults.inversion_steps or defaults.ddim_steps}; the paper gives K only for G, motion DNO inverts with 100)",
        "optimizer": f"Adam at lr {defaults.lr:g} with a {defaults.warmup}-iteration warm-up and cosine decay, each sample's "
                     "gradient scaled to unit norm (motion DNO's recipe at twice its 5e-2; the paper's 1e-5 would move a "
                     "unit-variance noise by at most 4e-3 in 400 steps)",
        "reward": "L_reward (Eq. 7) is each sample's mean Euclidean distance (m) over its constrained entries, not the "
                  "norm of the whole masked difference, so sparse and dense hints weigh alike",
        "gamma": f"gamma of Eq. 9 is {defaults.gamma:g} (the paper gives no value)",
        "omnicontrol_sampler": "OmniControl-lite guides inside DDIM-10 (OmniControl: DDPM-1000); the budget curve runs "
                               "it at more steps",
        "dno_start": "DNO-lite starts from x_T, the noise of the text-only model's own sample, and keeps the real caption "
                     "(motion DNO: random or inverted noise, the empty prompt)",
        "text_encoder": "the text encoder is all-MiniLM-L6-v2, frozen (the paper's MDM: CLIP ViT-B/32)",
        "frozen_base": "the spatial branch is trained on a frozen text-to-motion MDM, ControlNet-style (the paper does not "
                       "say whether its base is fine-tuned)",
        "cycle_loss": f"L in Eq. 4-6 is the per-sample mean Euclidean distance (m) over the hint's entries, with lambda = "
                      f"{cycle_weight:g} (the paper gives neither)",
    }
