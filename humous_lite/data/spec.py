"""Data specs: a HumanML3D folder, or "synthetic:<num motions>:<seed>", which is generated once into ``data/``."""
from __future__ import annotations

from pathlib import Path

from ..paths import REPO
from .synthetic import GENERATOR_VERSION, build_dataset


def resolve_data(spec: str, cache_root: Path | None = None) -> Path:
    """A HumanML3D folder for ``spec``; "synthetic:N:S" is generated once into ``data/`` of the checkout."""
    if spec.startswith("synthetic:"):
        _, n, seed = spec.split(":")
        root = (cache_root or REPO / "data") / f"synthetic-v{GENERATOR_VERSION}-n{n}-s{seed}"
        if not (root / "all.txt").is_file():
            build_dataset(root, int(n), seed=int(seed), overwrite=True)
        return root
    root = Path(spec)
    if not root.is_dir():
        raise FileNotFoundError(f"data: {spec!r} is neither a folder nor 'synthetic:<num>:<seed>'")
    return root
