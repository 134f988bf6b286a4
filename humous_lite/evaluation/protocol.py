"""The protocol: its profiles, the (joint, density) cells and their test cases, the paper's figures and
claims, and where a profile departs from the paper. See :mod:`humous_lite.evaluation` for the whole."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from .methods import LEARNING, TABLE1, TABLE2
from .departures import departures as package_departures
from ..data.hints import DENSITIES, Hint, make_hints
from ..data.humanml3d import HumanML3D
from ..data.spec import resolve_data
from ..sampling.refine import RefineConfig
from ..representation import features_to_joints
from ..seeding import sample_seeds

JOINT_SETTINGS = ("pelvis", "left_foot", "right_foot", "head", "left_wrist", "right_wrist", "all")
ALL_METHODS = TABLE1 + TABLE2[:-1] + LEARNING
#: the columns of both tables (Table 1's order) and the extra figures kept in the JSON
COLUMNS = ("r_precision", "diversity", "foot_skating", "traj_err_50cm", "loc_err_50cm", "avg_err")
EXTRA = ("r_precision_top1", "r_precision_top2", "traj_err_20cm", "loc_err_20cm")
LOWER_IS_BETTER = {"foot_skating", "traj_err_50cm", "loc_err_50cm", "avg_err", "traj_err_20cm", "loc_err_20cm"}


@dataclass(frozen=True)
class Profile:
    """One way to run the protocol. ``samples_per_cell=None``: every eligible test motion once."""
    name: str
    samples_per_cell: int | None
    max_frames: int | None            # only test motions this short (real lengths kept); None: all
    refine: RefineConfig
    joints: tuple = JOINT_SETTINGS
    densities: tuple = DENSITIES
    methods: tuple = ALL_METHODS
    chunk: int = 12                   # motions per generation batch (and per partial-result file)
    rp_batch: int = 32                # R-precision: 1 true + 31 other motions
    rp_draws: int = 20
    seed: int = 0

    def to_dict(self):
        d = asdict(self)
        d["refine"] = self.refine.to_dict()
        return d


PROFILES = {
    "smoke": Profile("smoke", samples_per_cell=1, max_frames=48, joints=("pelvis", "all"), densities=(1, 100),
                     refine=RefineConfig(steps=3, warmup=1, ddim_steps=4), rp_batch=4, chunk=4),
    "full": Profile("full", samples_per_cell=5, max_frames=96, refine=RefineConfig(steps=40, warmup=10)),
    "paper": Profile("paper", samples_per_cell=None, max_frames=None, refine=RefineConfig(steps=400, warmup=50), chunk=32),
}

#: the paper's figures (R-precision, diversity, foot skating, trajectory, location, average error)
PAPER_TABLES = {
    "table1_all": {"ours": (0.723, 9.233, 0.0561, 0.0597, 0.0092, 0.0371),
                   "omnicontrol": (0.693, 9.016, 0.0608, 0.0617, 0.0107, 0.0404),
                   "dno": (0.630, 8.930, 0.0793, 0.0795, 0.0011, 0.0416)},
    "table2": {"no_cycle": (0.724, 9.721, 0.0603, 0.0389, 0.0099, 0.0399),
               "no_spatial": (0.691, 9.545, 0.0571, 0.0502, 0.0125, 0.0467),
               "no_initialization": (0.599, 9.733, 0.0662, 0.0598, 0.0094, 0.0384),
               "no_regularization": (0.644, 8.542, 0.0601, 0.0594, 0.0088, 0.0364),
               "full": (0.723, 9.233, 0.0621, 0.0597, 0.0092, 0.0371)},
}
#: the paper's claims: (id, statement, metric, better method, worse method, the paper's rows or None)
CLAIMS = (
    ("control_vs_omnicontrol", "Ours controls the joints more accurately than OmniControl", "avg_err",
     "ours", "omnicontrol_lite", ("table1_all", "ours", "omnicontrol")),
    ("control_vs_dno", "Ours controls the joints more accurately than DNO", "avg_err", "ours", "dno_lite",
     ("table1_all", "ours", "dno")),
    ("skating_vs_omnicontrol", "Ours skates less than OmniControl (lowest foot skating)", "foot_skating",
     "ours", "omnicontrol_lite", ("table1_all", "ours", "omnicontrol")),
    ("skating_vs_dno", "Ours skates less than DNO (lowest foot skating)", "foot_skating", "ours", "dno_lite",
     ("table1_all", "ours", "dno")),
    ("text_vs_omnicontrol", "Ours follows the text better than OmniControl (R-precision)", "r_precision",
     "ours", "omnicontrol_lite", ("table1_all", "ours", "omnicontrol")),
    ("text_vs_dno", "Ours follows the text better than DNO (R-precision)", "r_precision", "ours", "dno_lite",
     ("table1_all", "ours", "dno")),
    ("paper_loss_control_vs_omnicontrol", "The paper's loss exactly (no foot term) controls more accurately than OmniControl",
     "avg_err", "ours_paper_loss", "omnicontrol_lite", ("table1_all", "ours", "omnicontrol")),
    ("paper_loss_skating_vs_omnicontrol", "The paper's loss exactly (no foot term) skates less than OmniControl",
     "foot_skating", "ours_paper_loss", "omnicontrol_lite", ("table1_all", "ours", "omnicontrol")),
    ("cycle_helps_control", "The cycle loss improves control (with refinement)", "avg_err", "ours", "no_cycle",
     ("table2", "full", "no_cycle")),
    ("cycle_helps_control_unrefined", "The cycle loss improves control (learning part alone, no refinement)",
     "avg_err", "unrefined_spatial", "unrefined_nocycle", None),
    ("spatial_helps_control", "The spatial branch improves control", "avg_err", "ours", "no_spatial",
     ("table2", "full", "no_spatial")),
    ("initialization_helps_text", "Inversion initialisation improves text fidelity", "r_precision", "ours",
     "no_initialization", ("table2", "full", "no_initialization")),
    ("regularizer_helps_text", "The regulariser improves text fidelity", "r_precision", "ours",
     "no_regularization", ("table2", "full", "no_regularization")),
    ("regularizer_costs_control", "The regulariser slightly degrades control (Sec. 4.1)", "avg_err",
     "no_regularization", "ours", ("table2", "no_regularization", "full")),
    ("regularizer_costs_skating", "The regulariser increases foot skating (Sec. 4.1)", "foot_skating",
     "no_regularization", "ours", ("table2", "no_regularization", "full")),
    ("initialization_costs_control", "Inversion initialisation slightly degrades control (Sec. 4.1)", "avg_err",
     "no_initialization", "ours", ("table2", "no_initialization", "full")),
    ("initialization_costs_skating", "Inversion initialisation increases foot skating (Sec. 4.1)", "foot_skating",
     "no_initialization", "ours", ("table2", "no_initialization", "full")),
)


def cells(profile: Profile) -> list[tuple[str, int]]:
    return [(j, d) for j in profile.joints for d in profile.densities]


def load_cases(profile: Profile, data: str) -> dict:
    """The test motions of the protocol: captions, lengths, ground-truth joints and one hint each.

    Returns a dict of ``caption`` (list), ``length (B,)``, ``joints (B, N, 22, 3)`` (ground truth, zero past
    each length), ``hint`` (:class:`Hint`), ``joint`` and ``density`` (the cell of each case) and ``name``.
    """
    ds = HumanML3D(resolve_data(data), "test", normalize=False, random_crop=False)
    items = [ds[i] for i in range(len(ds))]
    eligible = [i for i, it in enumerate(items) if profile.max_frames is None or it["length"] <= profile.max_frames]
    grid = cells(profile)
    want = len(eligible) if profile.samples_per_cell is None else profile.samples_per_cell * len(grid)
    if want > len(eligible):
        raise ValueError(f"profile {profile.name!r}: needs {want} test motions of at most {profile.max_frames} frames, "
                         f"the split {data!r} has {len(eligible)}")
    order = np.random.default_rng(profile.seed).permutation(eligible)[:want]
    lengths = torch.tensor([items[i]["length"] for i in order])
    n = int(lengths.max())
    gt = torch.zeros(len(order), n, 22, 3)
    for k, i in enumerate(order):
        gt[k, :lengths[k]] = features_to_joints(items[i]["motion"][:lengths[k]])
    pos, mask, joint, density = [], [], [], []
    for k in range(len(order)):
        j, d = grid[k % len(grid)]
        h = make_hints(gt[k:k + 1], lengths[k:k + 1], joint=j, density=d,
                       generator=torch.Generator().manual_seed(profile.seed * 100003 + k))
        pos.append(h.positions)
        mask.append(h.mask)
        joint.append(j)
        density.append(d)
    return {"caption": [items[i]["caption"] for i in order], "length": lengths, "joints": gt,
            "hint": Hint(torch.cat(pos), torch.cat(mask)), "joint": joint, "density": density,
            "name": [items[i]["name"] for i in order], "seed": sample_seeds(profile.seed, len(order))}


def chunks(cases: dict, size: int) -> list[np.ndarray]:
    """Case indices in generation batches of similar length (less padding), in a fixed order."""
    order = np.argsort(cases["length"].numpy(), kind="stable")
    return [order[i:i + size] for i in range(0, len(order), size)]


def departures(profile: Profile) -> list[str]:
    """Where ``profile`` departs from the paper's protocol: the package's departures
    (:func:`humous_lite.evaluation.departures.departures`) with this profile's sample size, lengths and budget."""
    d = package_departures()
    out = [d["data"], "R-precision from this package's evaluator (see humous_lite.models.evaluator), ranked per sample against "
           f"{profile.rp_batch - 1} other motions of the same method"]
    if profile.samples_per_cell is None:
        out.append("every eligible test motion once, the cells taken in turn (paper: HumanML3D's test set)")
    else:
        out.append(f"{profile.samples_per_cell} test motion(s) per (joint, density) cell, "
                   f"{profile.samples_per_cell * len(profile.joints) * len(profile.densities)} in all (paper: the whole test set)")
        if profile.samples_per_cell < 5:
            out.append("at this sample size a verdict marked 'not significant' is no evidence either way (runs that "
                       "differ only in random draws can flip it)")
    if profile.max_frames is not None:
        out.append(f"only test motions of at most {profile.max_frames} frames, at their real lengths (paper: 196-frame generation)")
    else:
        out.append("real test lengths uncut (at most 196 frames, as in the paper; padding is not scored)")
    if profile.refine.steps != 400:
        out.append(f"{profile.refine.steps} refinement iterations (paper: 400), warm-up {profile.refine.warmup}")
    if profile.refine.stop_below > 0:
        out.append(f"a sample leaves the optimisation once its reward is under {profile.refine.stop_below * 1000:g} mm "
                   "(paper: every sample runs every iteration)")
    if profile.refine.ddim_steps != 10:
        out.append(f"DDIM-{profile.refine.ddim_steps} (paper: DDIM-10)")
    if profile.joints != JOINT_SETTINGS or profile.densities != DENSITIES:
        out.append(f"joint settings {list(profile.joints)} and densities {list(profile.densities)} only")
    out += [d["foot_term"], d["t_thre"], d["inversion_start"]]
    return out
