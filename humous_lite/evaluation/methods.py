"""The methods of the paper's tables, each one call from a hint to motions (``evaluation`` runs them).

Table 1 (Sec. 4), in lite form on the same data and model sizes:
- ``ours``: HuMouS: the cross-attention branch with the cycle loss (``spatial_cycle``), refined with F
  (inversion with the text off, the probability regulariser, this package's foot term; ``ours_paper_loss``
  drops the foot term: the paper's loss exactly);
- ``omnicontrol_lite``: the additive branch without cycle loss (``spatial_additive``) with OmniControl's
  spatial guidance inside DDIM (:mod:`humous_lite.sampling.omnicontrol`);
- ``dno_lite``: motion DNO as the paper adapted it: the text-only ``mdm_t2m``, its noise refined from its
  own sample with DNO's L1 reward and decorrelation regulariser (weight 1000), no foot term; it keeps the
  real caption (DNO optimises with ""), because the tables measure text adherence.
Table 2 (Sec. 4.1), the full method (``full`` = ``ours``) with one part removed: ``no_cycle``,
``no_spatial`` (the text-only MDM refined with F), ``no_initialization`` (random start),
``no_regularization`` (gamma = 0). ``unrefined_spatial`` / ``unrefined_nocycle`` are plain DDIM-10 samples
with and without the cycle loss: the learning part alone, as Sec. 4.1 describes its first ablations.
"""
from __future__ import annotations

import hashlib
import tempfile
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import torch

from ..atomic import UnsafeFileError, read_small
from ..weights import zoo
from ..weights.io import load_checkpoint, recorded_sha256, sidecar
from ..models.evaluator import load_evaluator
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


#: the checkpoints the methods load; a user's file may stand in for any of them, and for the metrics' evaluator
CHECKPOINT_NAMES = tuple(sorted({c for c, *_ in METHODS.values()}))
USER_NAMES = CHECKPOINT_NAMES + ("evaluator",)
MAX_CHECKPOINT_BYTES = 4 << 30  # a paper-size MDM with its optimiser state is a few hundred MB


@dataclass(frozen=True)
class UserCheckpoint:
    """A file the user gave in place of the shipped checkpoint ``name``: its bytes, read once, and their
    sha256. The bytes travel (to a Dask worker too), never the path, which is read only."""
    name: str
    path: str
    sha256: str
    data: bytes = field(repr=False)


def read_checkpoints(spec, names=USER_NAMES) -> dict[str, UserCheckpoint]:
    """``spec``: a folder holding ``<name>.pt`` for some of ``names``, or ``"NAME=PATH,..."`` (or a dict
    of them). Each file is read once (nothing in its folder is written, moved or deleted); one that has a
    ``.sha256`` beside it must match it."""
    expected = (f"a folder holding some of {', '.join(n + '.pt' for n in names)}, or NAME=PATH,... with NAME "
                f"from {', '.join(names)}")
    if isinstance(spec, dict):
        pairs = [(str(k), str(v)) for k, v in spec.items()]
    elif isinstance(spec, (str, Path)) and str(spec).strip() and "=" not in str(spec):
        folder = Path(spec).expanduser()
        if not folder.is_dir():
            raise FileNotFoundError(f"checkpoints: expected {expected}, got {str(spec)!r}, which is "
                                    f"{'a file' if folder.exists() else 'not there'}")
        unknown = sorted(p.name for p in folder.glob("*.pt") if p.stem not in names)
        if unknown:  # a misspelled name would otherwise leave the shipped file in its place
            raise ValueError(f"checkpoints: expected only {', '.join(n + '.pt' for n in names)} in {str(spec)!r}, got "
                             f"{', '.join(unknown[:8])}: rename them, or give NAME=PATH pairs")
        pairs = [(n, str(folder / f"{n}.pt")) for n in names if (folder / f"{n}.pt").is_file()]
        if not pairs:
            held = sorted(p.name for p in folder.glob("*.pt"))[:8]
            raise FileNotFoundError(f"checkpoints: expected {expected}, got {str(spec)!r}, which holds "
                                    f"{'only ' + ', '.join(held) if held else 'no .pt file'}")
    elif isinstance(spec, str) and spec.strip():
        pairs = [tuple(part.split("=", 1)) for part in spec.split(",")]
        if any(len(p) != 2 or not p[0].strip() or not p[1].strip() for p in pairs):
            raise ValueError(f"checkpoints: expected {expected}, got {spec!r}")
        pairs = [(k.strip(), v.strip()) for k, v in pairs]
    else:
        raise ValueError(f"checkpoints: expected {expected}, got {spec!r}")
    out = {}
    for name, path in pairs:
        if name not in names:
            raise ValueError(f"checkpoints: expected names from {', '.join(names)}, got {name!r} (for {path})")
        if name in out:
            raise ValueError(f"checkpoints: expected each name once, got {name!r} twice")
        file = Path(path).expanduser()
        if not file.is_file():  # a folder, a FIFO or a device is never opened
            raise FileNotFoundError(f"checkpoints: expected a checkpoint file for {name}, got {path!r}, which is "
                                    f"{'not a regular file' if file.exists() else 'not there'}")
        try:  # no link followed, no FIFO waited for, a bounded size
            data = read_small(file, limit=MAX_CHECKPOINT_BYTES)
        except UnsafeFileError as e:
            raise ValueError(f"checkpoints: expected a plain checkpoint file of at most {MAX_CHECKPOINT_BYTES >> 30} GiB "
                             f"for {name}, got {path!r}: {e}") from None
        digest = hashlib.sha256(data).hexdigest()
        if sidecar(file).is_file() and recorded_sha256(file) != digest:
            raise ValueError(f"checkpoints: {path} has a sha256 ({digest[:12]}...) that differs from the one "
                             f"recorded beside it in {sidecar(file).name}: a corrupted or replaced file")
        out[name] = UserCheckpoint(name, str(path), digest, data)
    return out


def _from_bytes(ckpt: UserCheckpoint, load):
    """``load(file, sha256)`` of a private copy of ``ckpt``'s bytes (the user's folder is never touched);
    an error names ``checkpoints`` and the user's file, not the copy."""
    with tempfile.TemporaryDirectory(prefix="humous-checkpoint-") as tmp:
        copy = Path(tmp) / f"{ckpt.name}.pt"
        copy.write_bytes(ckpt.data)
        try:
            return load(copy, ckpt.sha256)
        except ValueError as e:
            text = str(e).replace(str(copy), ckpt.path)
            for prefix in ("path: ", "checkpoints: "):
                text = text[len(prefix):] if text.startswith(prefix) else text
            raise ValueError(f"checkpoints: {text}" if ckpt.path in text else f"checkpoints: {ckpt.path}: {text}") from None


def user_model(ckpt: UserCheckpoint):
    """The model (or, for ``evaluator``, the evaluator) in ``ckpt``'s bytes, refused naming the file unless
    it is the kind of model its name's methods call (a spatial branch or none, 263 HumanML3D features)."""
    if ckpt.name == "evaluator":
        return _from_bytes(ckpt, lambda f, sha: load_evaluator(f, sha256=sha))
    model = _from_bytes(ckpt, lambda f, sha: zoo.model_from_checkpoint(load_checkpoint(f, sha256=sha), "checkpoints", ckpt.path))
    spatial = any(s for c, _, _, s in METHODS.values() if c == ckpt.name)
    if model.spatial != spatial or model.representation != "humanml3d":
        want = "a spatial model (with a branch)" if spatial else "a text-only model"
        got = f"{'a spatial' if model.spatial else 'a text-only'} model of {model.representation!r} features"
        raise ValueError(f"checkpoints: expected {want} of 'humanml3d' features for {ckpt.name}, got {ckpt.path}, {got}")
    return model


@lru_cache(maxsize=None)
def _model(name: str, device="cpu", checkpoint: UserCheckpoint | None = None, compile: bool = False):
    """The model the methods call ``name``: the shipped checkpoint or the user's, on ``device``, loaded once
    per process (a Dask worker keeps its copy)."""
    model = zoo.load(name) if checkpoint is None else user_model(checkpoint)
    if str(device) != "cpu":  # the CPU path is the shipped one, untouched
        model = model.to(device)
    if compile:
        model.model.compile()
    return model


def generate(method: str, captions, lengths, hint: Hint, config: RefineConfig = RefineConfig(),
             seed: int | list[int] = 0, progress: bool = False, device="cpu",
             checkpoint: UserCheckpoint | None = None, compile: bool = False) -> torch.Tensor:
    """Joints ``(B, N, 22, 3)`` of ``method`` for the captions, lengths and hint, on ``device``.

    ``config``: the refinement budget (steps, DDIM steps, ...) shared by every refining method; each
    method's own settings (its initialisation, regulariser) are applied on top of it; ``config.seed``
    seeds the regularisers' random draws. ``seed``: the starting noise, per sample
    (:mod:`~humous_lite.seeding`): every method starts a case from the same x_T, drawn on the CPU whatever
    the ``device``, so that a seed gives the same noise on every device.
    ``checkpoint``: a user's file in place of the method's shipped checkpoint (:func:`read_checkpoints`).
    ``compile``: the model's forward through ``torch.compile`` (see ``benchmarks/bench_evaluation_speed.py``).
    """
    if method not in METHODS:
        raise ValueError(f"method: expected one of {sorted(METHODS)}, got {method!r}")
    checkpoint_name, how, overrides, spatial = METHODS[method]
    if checkpoint is not None and checkpoint.name != checkpoint_name:
        raise ValueError(f"checkpoint: expected a file for {checkpoint_name!r} (the checkpoint of {method}), "
                         f"got one for {checkpoint.name!r}")
    model = _model(checkpoint_name, str(device), checkpoint, compile)
    captions, lengths = as_captions(captions), as_lengths(lengths)
    n = int(lengths.max())
    # x_T, the lengths and the hint stay on the CPU: the samplers check them there and move them to the model's device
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
