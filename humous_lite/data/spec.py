"""Data specs: a HumanML3D folder, or "synthetic:<num motions>:<seed>", which is generated once into ``data/``.

Each function takes ``name``, the argument the spec was given as ("data" from Python, "--data" on the
command line), so that a malformed spec is reported in the words the user typed.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

from ..atomic import BusyError, lock
from ..paths import REPO
from ..representation import FEATURE_DIM
from .humanml3d import DatasetFormatError, load_features, load_mean_std, read_split
from .synthetic import GENERATOR_VERSION, build_dataset

SYNTHETIC = re.compile(r"synthetic:(\d+):(\d+)")
FORM = "a HumanML3D folder or 'synthetic:<num motions >= 1>:<seed >= 0>', e.g. 'synthetic:2000:1'"
NEEDED = ("Mean.npy", "Std.npy", "new_joint_vecs", "texts")  # what a reader opens, besides <split>.txt


def _text(spec, name: str) -> str:
    if isinstance(spec, os.PathLike):
        return os.fspath(spec)
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"{name}: expected {FORM}, got {spec!r}")
    return spec


def parse_synthetic(spec, name: str = "data") -> tuple[int, int] | None:
    """``(num motions, seed)`` of a "synthetic:N:S" spec, None for a folder; a malformed one is refused."""
    spec = _text(spec, name)
    if not spec.startswith("synthetic:"):
        return None
    m = SYNTHETIC.fullmatch(spec)
    if m is None or int(m[1]) < 1:
        raise ValueError(f"{name}: expected {FORM}, got {spec!r}")
    return int(m[1]), int(m[2])


def check_data(spec, name: str = "data", split: str | None = None) -> str:
    """``spec`` unchanged if it names data that can be read: a well-formed synthetic spec, or an existing
    folder (with the HumanML3D layout and ``<split>.txt`` when ``split`` is given). Nothing is built."""
    text = _text(spec, name)
    if parse_synthetic(text, name) is not None:
        return spec
    root = Path(text).expanduser()
    if not root.is_dir():
        what = "a file" if root.exists() else "not there"
        raise FileNotFoundError(f"{name}: expected {FORM}, got {text!r}, which is {what}")
    if split is not None:
        lacking = [f for f in (*NEEDED, f"{split}.txt") if not (root / f).exists()]
        if lacking:
            raise FileNotFoundError(f"{name}: expected a HumanML3D folder with {', '.join(NEEDED)} and {split}.txt, "
                                    f"got {text!r}, which lacks {', '.join(lacking)}")
    return spec


def check_training_folder(spec, name: str = "data") -> Path | str:
    """``spec`` as data a model can be trained on: a well-formed synthetic spec (built on demand), or a
    HumanML3D folder with ``train.txt``, ``Mean.npy`` / ``Std.npy`` of the feature width (the statistics that
    normalise the motions) and clips of that width."""
    if parse_synthetic(spec, name) is not None:
        return _text(spec, name)
    check_data(spec, name, split="train")
    root = Path(_text(spec, name)).expanduser()
    try:
        load_mean_std(root)
        first = read_split(root, "train")[:1]
        if not first:
            raise DatasetFormatError(f"{root / 'train.txt'}: lists no clip")
        clip = load_features(root / "new_joint_vecs" / f"{first[0]}.npy")
    except DatasetFormatError as e:
        raise ValueError(f"{name}: expected a HumanML3D folder whose Mean.npy and Std.npy hold the motion statistics, "
                         f"got {_text(spec, name)!r}: {e}") from None
    if clip.ndim != 2 or clip.shape[1] != FEATURE_DIM:
        raise ValueError(f"{name}: expected a HumanML3D folder of {FEATURE_DIM}-wide features, got {_text(spec, name)!r}, "
                         f"whose new_joint_vecs/{first[0]}.npy has shape {clip.shape}")
    return root


#: how long a process waits for another one building the same synthetic dataset (minutes on a laptop)
BUILD_WAIT_SECONDS = 1800.0


def resolve_data(spec, cache_root: Path | None = None, name: str = "data") -> Path:
    """A HumanML3D folder for ``spec``; "synthetic:N:S" is generated once into ``data/`` of the checkout."""
    check_data(spec, name)
    synthetic = parse_synthetic(spec, name)
    if synthetic is not None:
        n, seed = synthetic
        root = (cache_root or REPO / "data") / f"synthetic-v{GENERATOR_VERSION}-n{n}-s{seed}"
        if not (root / "all.txt").is_file():
            # one builder at a time: a second process (another notebook, a test beside one) waits for the
            # first and then finds the folder built, instead of building it again or failing on its lock
            try:
                with lock(root.with_name(root.name + ".build"), name, wait=BUILD_WAIT_SECONDS):
                    if not (root / "all.txt").is_file():
                        build_dataset(root, n, seed=seed, overwrite=True)
            except BusyError:
                raise BusyError(f"{name}: {spec!r} is still being built into {root} by another process after "
                                f"{BUILD_WAIT_SECONDS / 60:.0f} minutes of waiting; run again when it has finished") from None
        return root
    return Path(_text(spec, name)).expanduser()
