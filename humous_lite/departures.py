"""Where this package departs from the paper: one list, each entry an id and one sentence.

The notebooks, the README and the evaluation's reports render these sentences rather than word the
departures themselves, so each is stated the same way everywhere and follows the shipped checkpoints
and the library's defaults (a retrained branch with another ``t_thre`` changes the sentence).
Departures of one evaluation profile (sample size, clip length, iterations) are in
:func:`humous_lite.evaluation.departures`, which starts from this list.
"""
from __future__ import annotations

from . import zoo
from .refine import RefineConfig


def departures() -> dict[str, str]:
    """id -> sentence, for the package as shipped."""
    t_thre = zoo.manifest()["spatial_cycle"]["recipe"]["t_thre"]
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
    }
