"""Generation with its cache: every (method, chunk) is generated once and stored with a fingerprint of
what decides it, so that an interrupted run resumes and a changed setting regenerates only what it changes."""
from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from ..atomic import atomic_path
from ..baselines import generate
from ..paths import PACKAGE
from .protocol import Profile, chunks

#: the sources and files that decide what a method generates (hashed into every chunk's fingerprint)
GENERATING_CODE = ("refine.py", "baselines.py", "diffusion.py", "guidance.py", "omnicontrol.py", "representation.py", "pipeline.py", "checkpoints.py", "zoo.py", "losses.py", "skeleton.py",
                   "seeding.py", "text.py", "models/mdm.py", "models/controlnet.py", "data/hints.py", "evaluation/protocol.py",
                   "evaluation/generation.py", "checkpoints/manifest.json")


def code_version(root: Path | None = None) -> str:
    """sha256 (16 hex digits) of the package files in ``GENERATING_CODE``: a change to refinement, the
    samplers, the models or the shipped weights (their sha256 is in the manifest) changes it, so a resumed
    run regenerates its stored chunks instead of mixing motions of two code versions. An edit that
    changes no number (a docstring) regenerates them too: the safe side."""
    root = PACKAGE if root is None else Path(root)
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
