"""The paper's evaluation protocol (Sec. 4, Tables 1 and 2) on the synthetic test split, as one resumable run.

Protocol (OmniControl's, which the paper adopts): test motions with their own captions and real lengths;
a hint drawn from each motion's ground truth for one controlled-joint setting (pelvis, left foot, right
foot, head, left wrist, right wrist, or all six at once) and one keyframe density (1, 2, 5 keyframes, 25 %
or 100 % of the frames); every method generates from the same captions, lengths, hints and seeds (one
per case, :mod:`humous_lite.seeding`: a case's starting noise does not depend on its chunk). The
7 x 5 = 35 (joint, density) cells are filled by cycling through the cases, so each cell holds
``samples_per_cell`` motions. Figures per method and joint setting are means over the densities (the
paper: "we report the average performance over all density levels"), each with a bootstrap 95 % interval
(cases resampled within each density).

Metrics: control errors and foot skating from :mod:`humous_lite.metrics`; R-precision (top-3 unless said),
diversity, multimodal distance and FID from the shipped evaluator (:func:`humous_lite.zoo.load_evaluator`).
R-precision is computed per sample so that it can be split by setting and bootstrapped: each generated
motion is ranked against its caption together with 31 other motions of the same method's output, drawn
at random ``rp_draws`` times; its expectation is Guo et al.'s batch-of-32 R-precision (each batch there is
also one true motion and 31 others of the same set).

Profiles (:data:`PROFILES`): ``smoke`` (a handful of samples, tiny budgets, for the tests); ``full`` (the
README's tables: one motion per cell, test motions of at most 64 frames, 40 refinement iterations, under
60 minutes on 2 cores); ``paper`` (the paper's budget: every test motion once, cycling over the cells, real
lengths uncut, 400 iterations through DDIM-10). Partial results are written after every chunk of every
method (``<out>/partial/``), so an interrupted run resumes where it stopped.

Where the paper is unclear or inconsistent (recorded in :data:`PAPER_TABLES`):

- Table 1 has no head row although the protocol lists the head; this package reports it.
- Table 2 does not say which setting it uses. Its "Full" row equals Table 1's "Ours, All" row in five of
  six columns (foot skating differs: 0.0621 against 0.0561), so it reads as the all-joints setting; this
  package averages Table 2 over every setting (all 35 cells), which is the more informative figure here.
- Sec. 4.1 says the learning-part ablations use no refinement, but its "w/o cycle" row shares three of
  its six columns with Table 1's "Ours, Pelvis" row (R-precision 0.724, diversity 9.72, trajectory error
  0.0389; foot skating, location and average error differ), and "w/o spatial" shares three with
  "OmniControl, Pelvis" (0.691, 9.545, 0.0571). Both readings are reported: Table 2 with refinement, and the learning part
  alone (plain samples of the spatial models with and without the cycle loss, and of the text-only MDM).
- Some entries look like typing errors: DNO's three pelvis/foot rows are identical, its right-hand
  trajectory error 0.819 is ten times its neighbours, its "All" location error 0.0011 is ten times
  smaller. The claims below use only the "All" rows and Table 2, which have none of these.
"""
from __future__ import annotations

import csv
import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from .atomic import atomic_path, write_text
from .data.hints import DENSITIES, Hint, make_hints
from .metrics import control_errors, diversity, foot_skating_ratio, frechet_distance, multimodal_distance
from .refine import RefineConfig
from .seeding import sample_seeds

JOINT_SETTINGS = ("pelvis", "left_foot", "right_foot", "head", "left_wrist", "right_wrist", "all")
TABLE1_METHODS = ("ours", "ours_paper_loss", "omnicontrol_lite", "dno_lite")
TABLE2_METHODS = ("no_cycle", "no_spatial", "no_initialization", "no_regularization", "ours")
LEARNING_METHODS = ("unrefined_nocycle", "unrefined_spatial", "unrefined_text")
ALL_METHODS = TABLE1_METHODS + TABLE2_METHODS[:-1] + LEARNING_METHODS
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
    "full": Profile("full", samples_per_cell=1, max_frames=64, refine=RefineConfig(steps=40, warmup=10)),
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
)


# ---------------------------------------------------------------------------------------------- cases
def cells(profile: Profile) -> list[tuple[str, int]]:
    return [(j, d) for j in profile.joints for d in profile.densities]


def load_cases(profile: Profile, data: str) -> dict:
    """The test motions of the protocol: captions, lengths, ground-truth joints and one hint each.

    Returns a dict of ``caption`` (list), ``length (B,)``, ``joints (B, N, 22, 3)`` (ground truth, zero past
    each length), ``hint`` (:class:`Hint`), ``joint`` and ``density`` (the cell of each case) and ``name``.
    """
    from .data.humanml3d import HumanML3D
    from .representation import features_to_joints
    from .train import resolve_data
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


# ------------------------------------------------------------------------------------------ generation
#: the sources and files that decide what a method generates (hashed into every chunk's fingerprint)
GENERATING_CODE = ("refine.py", "baselines.py", "diffusion.py", "guidance.py", "representation.py", "zoo.py",
                   "text.py", "models/mdm.py", "models/controlnet.py", "data/hints.py", "checkpoints/manifest.json")


def code_version(root: Path | None = None) -> str:
    """sha256 (16 hex digits) of the package files in ``GENERATING_CODE``: a change to refinement, the
    samplers, the models or the shipped weights (their sha256 is in the manifest) changes it, so a resumed
    run regenerates its stored chunks instead of mixing motions of two code versions. An edit that
    changes no number (a docstring) regenerates them too: the safe side."""
    root = Path(__file__).resolve().parent if root is None else Path(root)
    h = hashlib.sha256()
    for name in GENERATING_CODE:
        h.update(name.encode() + b"\0" + (root / name).read_bytes())
    return h.hexdigest()[:16]


def _fingerprint(profile: Profile, method: str, idx: np.ndarray, data: str, code: str) -> str:
    """What decides a chunk's motions: the profile's generation settings, the method, the cases, the data
    and the code (``code``: :func:`code_version`, hashed once per run). The run's other methods and its
    metric settings do not, so adding a method or changing R-precision's draws reuses every stored chunk."""
    decisive = {k: v for k, v in profile.to_dict().items() if k not in ("name", "methods", "rp_batch", "rp_draws")}
    blob = json.dumps([decisive, method, idx.tolist(), data, code], sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def generate_all(profile: Profile, cases: dict, out: Path, data: str, progress: bool = True) -> dict:
    """Joints ``(B, N, 22, 3)`` of every method for every case, and seconds per method.

    Each (method, chunk) is generated once and stored under ``out/partial`` with a fingerprint of the
    profile, the method and the cases; a stored chunk with the right fingerprint is reused (resume)."""
    from .baselines import generate
    partial = out / "partial"
    partial.mkdir(parents=True, exist_ok=True)
    n = cases["joints"].shape[1]
    groups = chunks(cases, profile.chunk)
    code = code_version()  # once per run, not per chunk
    joints, seconds = {}, {}
    bar = tqdm(total=len(profile.methods) * len(groups), desc=f"evaluation ({profile.name})", disable=not progress)
    for method in profile.methods:
        joints[method] = torch.zeros(len(cases["caption"]), n, 22, 3)
        seconds[method] = 0.0
        for c, idx in enumerate(groups):
            bar.set_postfix(method=method, chunk=f"{c + 1}/{len(groups)}")
            path = partial / f"{method}-{c:03d}.npz"
            key = _fingerprint(profile, method, idx, data, code)
            stored = np.load(path) if path.is_file() else None
            if stored is None or str(stored["fingerprint"]) != key:
                lengths = cases["length"][idx]
                m = int(lengths.max())
                t0 = time.time()
                j = generate(method, [cases["caption"][i] for i in idx], lengths, cases["hint"][idx][:, :m],
                             profile.refine, seed=[cases["seed"][i] for i in idx])
                with atomic_path(path) as tmp:
                    np.savez_compressed(tmp, joints=j[:, :m].numpy().astype(np.float32), fingerprint=np.array(key),
                                        seconds=np.array(time.time() - t0))
                stored = np.load(path)  # read back: a fresh and a resumed run see the same float32 values
            m = int(stored["joints"].shape[1])
            joints[method][idx, :m] = torch.from_numpy(stored["joints"])
            seconds[method] += float(stored["seconds"])
            bar.update()
    bar.close()
    return {"joints": joints, "seconds": seconds}


# --------------------------------------------------------------------------------------------- metrics
def r_precision_per_sample(text_emb: np.ndarray, motion_emb: np.ndarray, batch_size: int = 32, top_k: int = 3,
                           draws: int = 20, seed: int = 0) -> np.ndarray:
    """``(B, top_k)`` hit rates: how often motion i is among the k motions nearest to caption i, when
    ranked with ``batch_size - 1`` other motions of the same set drawn at random (``draws`` times).

    The mean over samples has the expectation of Guo et al.'s R-precision (shuffled batches of 32 pairs)."""
    t, m = np.asarray(text_emb, dtype=np.float64), np.asarray(motion_emb, dtype=np.float64)
    b = len(t)
    if b < batch_size:
        raise ValueError(f"motion_emb: expected at least batch_size = {batch_size} motions, got {b}")
    rng = np.random.default_rng(seed)
    d = np.linalg.norm(t[:, None] - m[None], axis=-1)  # (captions, motions)
    hits = np.zeros((b, top_k))
    for i in range(b):
        others = np.delete(np.arange(b), i)
        for _ in range(draws):
            pick = rng.choice(others, batch_size - 1, replace=False)
            rank = (d[i, pick] < d[i, i]).sum()
            hits[i] += rank < np.arange(1, top_k + 1)
    return hits / draws


def per_sample_metrics(joints: torch.Tensor, cases: dict, evaluator, profile: Profile) -> dict:
    """Per-case arrays of every metric for one method's joints, plus its motion embeddings."""
    lengths = cases["length"]
    j = joints.numpy()
    e = control_errors(j, cases["hint"].positions.numpy(), cases["hint"].mask.numpy())["per_sample"]
    skate = np.array([foot_skating_ratio(j[i, :n]) for i, n in enumerate(lengths.tolist())])
    with torch.no_grad():
        emb = evaluator.embed_joints(joints, lengths).numpy()
    hits = r_precision_per_sample(cases["text_emb"], emb, profile.rp_batch, draws=profile.rp_draws, seed=profile.seed)
    return {"avg_err": e["avg_err"], "traj_err_50cm": e["traj_err_50cm"], "loc_err_50cm": e["loc_err_50cm"],
            "traj_err_20cm": e["traj_err_20cm"], "loc_err_20cm": e["loc_err_20cm"], "foot_skating": skate,
            "r_precision_top1": hits[:, 0], "r_precision_top2": hits[:, 1], "r_precision": hits[:, 2], "embedding": emb}


def _density_mean(values: np.ndarray, density: np.ndarray) -> float:
    """The paper's convention: the mean over densities of each density's mean."""
    return float(np.mean([values[density == d].mean() for d in np.unique(density)]))


def _statistic(metric: str, per: dict, rows: np.ndarray, density: np.ndarray) -> float:
    if metric == "diversity":
        return diversity(per["embedding"][rows], pairs=300, seed=0) if len(rows) > 1 else float("nan")
    return _density_mean(per[metric][rows], density[rows])


def _resample(rows: np.ndarray, density: np.ndarray, rng) -> np.ndarray:
    """Cases drawn with replacement within each density (the strata of the density average)."""
    return np.concatenate([rng.choice(rows[density[rows] == d], (density[rows] == d).sum())
                           for d in np.unique(density[rows])])


def summarize(per: dict, rows: np.ndarray, density: np.ndarray, boot: int = 1000, seed: int = 0) -> dict:
    """Every column for the cases ``rows``: value and bootstrap 95 % interval."""
    rng = np.random.default_rng(seed)
    draws = [_resample(rows, density, rng) for _ in range(boot)]
    out = {}
    for metric in COLUMNS + EXTRA:
        value = _statistic(metric, per, rows, density)
        samples = [_statistic(metric, per, r, density) for r in draws] if metric != "diversity" else \
            [_statistic(metric, per, np.unique(r), density) for r in draws]  # duplicates would shrink distances
        out[metric] = {"value": value, "ci95": [float(np.nanpercentile(samples, 2.5)), float(np.nanpercentile(samples, 97.5))]}
    out["n"] = int(len(rows))
    return out


def paired_difference(per_a: dict, per_b: dict, metric: str, rows: np.ndarray, density: np.ndarray,
                      boot: int = 2000, seed: int = 0) -> dict:
    """a - b on the same cases, with a paired bootstrap 95 % interval (cases resampled jointly)."""
    rng = np.random.default_rng(seed)
    diff = {metric: per_a[metric] - per_b[metric]}
    value = _density_mean(diff[metric][rows], density[rows])
    samples = [_density_mean(diff[metric][r], density[r]) for r in (_resample(rows, density, rng) for _ in range(boot))]
    return {"value": value, "ci95": [float(np.percentile(samples, 2.5)), float(np.percentile(samples, 97.5))]}


def verdict(diff: dict, lower_is_better: bool) -> str:
    """"holds", "holds (not significant)", "does not hold" or "reversed" for better - worse = ``diff``."""
    lo, hi = diff["ci95"]
    sign = -1 if lower_is_better else 1       # the claim: sign * (better - worse) > 0
    v, lo, hi = sign * diff["value"], min(sign * lo, sign * hi), max(sign * lo, sign * hi)
    if lo == hi == 0:
        return "tie (no difference)"
    if lo > 0:
        return "holds"
    if v > 0:
        return "holds (not significant)"
    return "reversed" if hi < 0 else "does not hold (not significant)"


def paper_holds(metric: str, rows) -> str:
    """Whether the paper's own figures show the claim: "yes (a vs b)", "no (a vs b)" or "not reported"."""
    if rows is None:
        return "not reported"
    table, better, worse = rows
    col = COLUMNS.index(metric)
    a, b = PAPER_TABLES[table][better][col], PAPER_TABLES[table][worse][col]
    ok = a < b if metric in LOWER_IS_BETTER else a > b
    return f"{'yes' if ok else 'no'} ({a:g} vs {b:g})"


# ---------------------------------------------------------------------------------------------- driver
REPO = Path(__file__).resolve().parents[1]
LABELS = {"ours": "Ours (HuMouS)", "ours_paper_loss": "Ours, paper's loss (no foot term)",
          "omnicontrol_lite": "OmniControl-lite", "dno_lite": "DNO-lite", "no_cycle": "w/o cycle",
          "no_spatial": "w/o spatial", "no_initialization": "w/o initialization",
          "no_regularization": "w/o regularization", "unrefined_nocycle": "no refinement, w/o cycle",
          "unrefined_spatial": "no refinement, with cycle", "unrefined_text": "no refinement, text-only MDM",
          "real": "Real motions"}


def departures(profile: Profile) -> list[str]:
    """Where ``profile`` departs from the paper's protocol (and from the ``paper`` profile)."""
    out = ["synthetic HumanML3D-format motions and captions, and models sized for a 2-core CPU (see the zoo's manifest)",
           "R-precision from this package's evaluator (see humous_lite.evaluator), ranked per sample against "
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
    out.append("'Ours' adds MDM's foot-contact term (weight 0.3) to the paper's loss; 'Ours, paper's loss' is Eq. 9 exactly")
    return out


def evaluate(profile: str | Profile = "full", out=None, data: str | None = None, progress: bool = True,
             device: str = "cpu") -> dict:
    """Run the protocol for ``profile`` and write its results under ``out`` (default ``results/<profile>``).

    ``data``: the split spec (default: the one the shipped evaluator and models were trained on).
    ``device``: only ``"cpu"`` for now (the samplers create their tensors on the CPU). Returns the
    results dict that is also written to ``results.json``."""
    from . import zoo
    if isinstance(profile, str):
        if profile not in PROFILES:
            raise ValueError(f"profile: expected one of {sorted(PROFILES)}, got {profile!r}")
        profile = PROFILES[profile]
    if device != "cpu":
        raise ValueError(f"device: only 'cpu' is supported (the samplers build their tensors on the CPU), got {device!r}")
    unknown = sorted(set(profile.methods) - set(ALL_METHODS))
    if unknown:
        raise ValueError(f"profile.methods: expected names from {list(ALL_METHODS)}, got {unknown}")
    t0 = time.time()
    out = Path(out) if out is not None else REPO / "results" / profile.name
    out.mkdir(parents=True, exist_ok=True)
    evaluator = zoo.load_evaluator()
    data = data or evaluator.meta["train_config"]["data"]
    cases = load_cases(profile, data)
    with torch.no_grad():
        cases["text_emb"] = evaluator.embed_text(cases["caption"]).numpy()
    gen = generate_all(profile, cases, out, data, progress)
    per = {m: per_sample_metrics(gen["joints"][m], cases, evaluator, profile) for m in profile.methods}
    per["real"] = per_sample_metrics(cases["joints"], cases, evaluator, profile)
    density, joint = np.array(cases["density"]), np.array(cases["joint"])
    rows = np.arange(len(density))
    where = lambda mask: np.nonzero(mask)[0]  # noqa: E731
    t1 = [m for m in TABLE1_METHODS if m in per] + ["real"]
    t2 = [m for m in TABLE2_METHODS + LEARNING_METHODS if m in per] + ["real"]
    results = {
        "profile": profile.to_dict(), "data": data, "cases": len(density), "machine": zoo._this_machine(),
        "threads": torch.get_num_threads(), "date": time.strftime("%Y-%m-%d"), "departures": departures(profile),
        "generation_seconds": {m: round(v, 1) for m, v in gen["seconds"].items()},
        "table1": {m: {s: summarize(per[m], where(joint == s), density) for s in profile.joints}
                   | {"average": summarize(per[m], rows, density)} for m in t1},
        "table2": {m: summarize(per[m], rows, density) for m in t2},
        "by_density": {m: {str(d): summarize(per[m], where(density == d), density) for d in profile.densities}
                       for m in list(profile.methods) + ["real"]},
        "embedding": {m: {"multimodal_distance": multimodal_distance(cases["text_emb"], per[m]["embedding"]),
                          "fid_vs_real": frechet_distance(per["real"]["embedding"], per[m]["embedding"])}
                      for m in profile.methods},
        "claims": [],
    }
    for cid, text, metric, better, worse, paper_rows in CLAIMS:
        if better not in per or worse not in per:
            continue
        diff = paired_difference(per[better], per[worse], metric, rows, density)
        sign = -1 if metric in LOWER_IS_BETTER else 1
        settings = [s for s in profile.joints if np.any(joint == s)]
        wins = sum(sign * _density_mean((per[better][metric] - per[worse][metric])[joint == s], density[joint == s]) > 0
                   for s in settings)
        results["claims"].append({"id": cid, "claim": text, "metric": metric, "better": better, "worse": worse,
                                  "difference": diff, "verdict": verdict(diff, metric in LOWER_IS_BETTER),
                                  "joint_settings_in_direction": f"{wins} of {len(settings)}",
                                  "paper": paper_holds(metric, paper_rows)})
    results["wall_seconds"] = round(time.time() - t0, 1)
    write_outputs(results, out)
    return results


# --------------------------------------------------------------------------------------------- outputs
def _fmt(cell: dict, digits: int = 3) -> str:
    v, (lo, hi) = cell["value"], cell["ci95"]
    if not np.isfinite(v):
        return "n/a"
    return f"{v:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def markdown_tables(results: dict) -> str:
    """Table 1, Table 2 and the paper-versus-package view as markdown (value [95 % interval])."""
    head = "| Method | Joint | R-precision (top 3) | Diversity | Foot skating | Traj. err. (50 cm) | Loc. err. (50 cm) | Avg. err. (m) |"
    lines = ["### Table 1 (this package)", "", head, "|" + "---|" * 8]
    for setting in next(iter(results["table1"].values())):
        for m, by in results["table1"].items():
            c = by[setting]
            lines.append(f"| {LABELS[m]} | {setting.replace('_', ' ')} | " + " | ".join(_fmt(c[k]) for k in COLUMNS) + " |")
    lines += ["", "### Table 2 (this package, every setting)", "",
              "| Variant | R-precision (top 3) | Diversity | Foot skating | Traj. err. (50 cm) | Loc. err. (50 cm) | Avg. err. (m) |",
              "|" + "---|" * 7]
    for m, c in results["table2"].items():
        lines.append(f"| {LABELS[m]} | " + " | ".join(_fmt(c[k]) for k in COLUMNS) + " |")
    lines += ["", "### The paper's claims, here", "",
              "| Claim | Metric | Paper's figures show it | Here: difference (better - worse) [95 %] | Joint settings in direction | Verdict here |",
              "|---|---|---|---|---|---|"]
    for c in results["claims"]:
        lines.append(f"| {c['claim']} | {c['metric']} | {c['paper']} | {_fmt(c['difference'], 4)} | "
                     f"{c['joint_settings_in_direction']} | **{c['verdict']}** |")
    lines += ["", "Departures from the paper's protocol: " + "; ".join(results["departures"]) + "."]
    return "\n".join(lines) + "\n"


def _csv(rows: list[list]) -> str:
    import io
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def write_outputs(results: dict, out: Path):
    """``results.json``, ``table1.csv``, ``table2.csv``, ``tables.md`` and two plots, each written atomically."""
    out = Path(out)
    write_text(out / "results.json", json.dumps(results, indent=1, default=float))
    cols = [x for k in COLUMNS for x in (k, f"{k}_lo", f"{k}_hi")]
    t1 = [["method", "joint"] + cols]
    for m, by in results["table1"].items():
        for s, c in by.items():
            t1.append([m, s] + [round(x, 5) for k in COLUMNS for x in (c[k]["value"], *c[k]["ci95"])])
    t2 = [["method"] + cols] + [[m] + [round(x, 5) for k in COLUMNS for x in (c[k]["value"], *c[k]["ci95"])]
                                for m, c in results["table2"].items()]
    write_text(out / "table1.csv", _csv(t1))
    write_text(out / "table2.csv", _csv(t2))
    write_text(out / "tables.md", markdown_tables(results))
    plot(results, out)


def _color(method: str):
    import matplotlib
    order = list(ALL_METHODS) + ["real"]
    return matplotlib.colormaps["tab20"](order.index(method) % 20)


def plot(results: dict, out: Path):
    """``error_vs_density.png`` (average error per density and method) and ``skating_vs_error.png``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    by = results["by_density"]
    fig, ax = plt.subplots(figsize=(6.4, 4), dpi=100)
    for m in [m for m in ALL_METHODS if m in by]:
        ds = list(by[m])
        v = [by[m][d]["avg_err"]["value"] * 100 for d in ds]
        lo = [by[m][d]["avg_err"]["ci95"][0] * 100 for d in ds]
        hi = [by[m][d]["avg_err"]["ci95"][1] * 100 for d in ds]
        style = "-" if m in TABLE1_METHODS else ":" if m.startswith("unrefined") else "--"
        ax.plot(range(len(ds)), v, style, marker="o", label=LABELS[m], color=_color(m))
        if m in TABLE1_METHODS:
            ax.fill_between(range(len(ds)), lo, hi, alpha=0.1, color=_color(m))
    ax.set_xticks(range(len(ds)), [f"{d} kf" if int(d) < 25 else f"{d} %" for d in ds])
    ax.set_yscale("log")
    ax.set_xlabel("keyframe density")
    ax.set_ylabel("average control error (cm, log)")
    ax.legend(fontsize=6, ncol=2)
    ax.set_title(f"Error against density ({results['profile']['name']} profile)", fontsize=9)
    fig.tight_layout()
    with atomic_path(out / "error_vs_density.png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5.6, 4), dpi=100)
    rows = {m: c for m, c in results["table2"].items()} | {m: by_s["average"] for m, by_s in results["table1"].items()}
    for m, c in rows.items():
        x, y = c["avg_err"], c["foot_skating"]
        ax.errorbar(x["value"] * 100, y["value"], xerr=[[x["value"] * 100 - x["ci95"][0] * 100], [x["ci95"][1] * 100 - x["value"] * 100]],
                    yerr=[[y["value"] - y["ci95"][0]], [y["ci95"][1] - y["value"]]], fmt="o", capsize=2, label=LABELS[m], color=_color(m))
    ax.set_xscale("symlog", linthresh=1)
    ax.set_xlabel("average control error (cm)")
    ax.set_ylabel("foot-skating ratio")
    ax.legend(fontsize=6)
    ax.set_title("Foot skating against control error (95 % intervals)", fontsize=9)
    fig.tight_layout()
    with atomic_path(out / "skating_vs_error.png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)


README_BEGIN = "<!-- results:full (generated by `humous reproduce --profile full --update-readme`; do not edit) -->"
README_END = "<!-- /results:full -->"


def _provenance(results: dict) -> str:
    p = results["profile"]
    return (f"Measured with `humous reproduce --profile {p['name']}` on {results['machine']}, {results['threads']} threads, "
            f"{results['date']}: {results['cases']} cases, {results['wall_seconds'] / 60:.0f} minutes. "
            f"Values are density averages with bootstrap 95 % intervals; plots in `results/{p['name']}/`.")


def readme_block(results: dict) -> str:
    """The README's results section: provenance, Table 1's "average" rows, the claims and the departures;
    the whole tables are in RESULTS.md (:func:`results_page`)."""
    head = "| Method | R-precision (top 3) | Diversity | Foot skating | Traj. err. (50 cm) | Loc. err. (50 cm) | Avg. err. (m) |"
    lines = [README_BEGIN, _provenance(results), "", "#### Table 1, averaged over the joint settings", "", head, "|" + "---|" * 7]
    for m, by in results["table1"].items():
        lines.append(f"| {LABELS[m]} | " + " | ".join(_fmt(by["average"][k]) for k in COLUMNS) + " |")
    full = markdown_tables(results)
    claims = full[full.index("### The paper's claims, here"):].replace("### ", "#### ")
    lines += ["", "Every joint, Table 2 and the plots: [RESULTS.md](RESULTS.md).", "", claims.rstrip(), README_END]
    return "\n".join(lines)


def results_page(results: dict) -> str:
    """RESULTS.md: the provenance and every table (:func:`markdown_tables`)."""
    return ("# Results\n\n<!-- generated by `humous reproduce --profile full --update-readme`; do not edit -->\n\n"
            + _provenance(results) + "\n\n" + markdown_tables(results))


def update_readme(results: dict, readme: str | os.PathLike = REPO / "README.md") -> Path:
    """Replace the generated block of ``readme`` (between the markers) with :func:`readme_block`, and write
    :func:`results_page` to RESULTS.md beside it."""
    path = Path(readme)
    text = path.read_text()
    if README_BEGIN not in text or README_END not in text:
        raise ValueError(f"readme: {path} has no generated block; add the two marker lines\n{README_BEGIN}\n{README_END}")
    a, b = text.index(README_BEGIN), text.index(README_END) + len(README_END)
    write_text(path.parent / "RESULTS.md", results_page(results))
    write_text(path, text[:a] + readme_block(results) + text[b:])
    return path
