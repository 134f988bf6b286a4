"""Checkpoint files: save, verify, load and ship; no code runs on load, and a changed byte
is caught before anything is read.

* Loading uses ``torch.load(weights_only=True)``: the unpickler builds tensors, plain containers and
  numbers only, so a crafted file cannot call ``os.system``. Files written before this rule hold numpy
  arrays (the feature and hint statistics); exactly the three numpy names an array needs are allowed,
  for the duration of the load only, and the arrays come back as tensors, as new files store them.
* Every file written by :func:`save_checkpoint` has its sha256 beside it (``<file>.sha256``), written in
  the same atomic step as the file. :func:`load_checkpoint` checks it (or a sha256 given by the caller,
  such as the manifest's) before unpickling anything.
"""
from __future__ import annotations

import json
import pickle
import re
from pathlib import Path

import numpy as np
import torch

from ..atomic import atomic_paths, read_small, recover
from ..text import file_sha256

# what one pickled ndarray refers to: its reconstructor, its class and its dtype (nothing that runs code)
_reconstruct = np.zeros(1).__reduce__()[0]
NUMPY_ARRAY_GLOBALS = [_reconstruct, np.ndarray, np.dtype, type(np.dtype(np.float32))]


class CheckpointError(ValueError):
    """A checkpoint file that cannot be trusted: no recorded sha256, a different one, or unsafe content."""


def sidecar(path) -> Path:
    """Where the sha256 of checkpoint ``path`` is recorded."""
    path = Path(path)
    return path.with_name(path.name + ".sha256")


def to_plain(obj):
    """``obj`` with numpy arrays as tensors and numpy scalars as Python numbers (what weights_only reads)."""
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(obj))
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_plain(v) for v in obj)
    return obj


def save_checkpoint(path, payload: dict) -> Path:
    """``payload`` (plain types, see :func:`to_plain`) and its sha256, as one atomic write."""
    path = Path(path)
    with atomic_paths(path, sidecar(path)) as (tmp, tmp_sha):
        torch.save(to_plain(payload), tmp)
        tmp_sha.write_text(f"{file_sha256(tmp)}  {path.name}\n")
    return path


def _sha256_form(text) -> str | None:
    """``text`` as a lower-case sha256 (64 hex digits, either case), or None."""
    return text.lower() if isinstance(text, str) and re.fullmatch(r"[0-9a-fA-F]{64}", text) else None


def recorded_sha256(path) -> str:
    """The sha256 recorded beside ``path``, or a :class:`CheckpointError` that says how to get one."""
    side = sidecar(path)
    if not side.is_file():
        raise CheckpointError(f"path: expected a checkpoint with its sha256 beside it ({side.name}, written by "
                              f"save_checkpoint), got {path} without one; pass sha256= if you know the file's checksum")
    words = read_small(side, limit=4096).decode("utf-8", "replace").split()  # no link followed, no FIFO waited for
    digest = _sha256_form(words[0]) if words else None
    if digest is None:
        got = repr(words[0][:80]) if words else "an empty file"
        raise CheckpointError(f"path: expected {side} to hold '<64 hex digits>  {Path(path).name}' (as save_checkpoint "
                              f"writes it), got {got}; pass sha256= if you know the file's checksum")
    return digest


def load_checkpoint(path, sha256: str | None = None) -> dict:
    """The payload of ``path`` after its sha256 (``sha256``, else the recorded one) is checked.

    A commit journal beside it is replayed only if this package signed it there (see ``atomic``)."""
    path = Path(path)
    if sha256 is not None and _sha256_form(sha256) is None:
        raise CheckpointError(f"sha256: expected 64 hex digits, got {str(sha256)[:80]!r}")
    recover(path.parent, on_foreign="warn")  # a save killed between the checkpoint's and its checksum's rename is finished first
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint: {path} not found")
    expected = _sha256_form(sha256) or recorded_sha256(path)
    if file_sha256(path) != expected:
        raise CheckpointError(f"path: {path} has a sha256 that differs from the recorded one ({expected[:12]}...): "
                              "a corrupted or replaced file; refusing to load it")
    try:
        with torch.serialization.safe_globals(NUMPY_ARRAY_GLOBALS):
            payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:  # the weights-only unpickler names a refused global
        refused = [line.strip() for line in str(e).splitlines() if "GLOBAL" in line]
        if refused:
            raise CheckpointError(f"path: {path} holds more than weights and plain values; refusing to load it "
                                  f"({refused[0][:200]})") from None
        raise CheckpointError(f"path: {path} is truncated or corrupt (not a complete torch checkpoint: "
                              f"{_last_line(e)}); refusing to load it") from None
    except Exception as e:  # a zip reader, struct or EOF error: the file ends early or is not torch's
        raise CheckpointError(f"path: {path} is truncated or corrupt (not a complete torch checkpoint: "
                              f"{_last_line(e)}); refusing to load it") from None
    return to_plain(payload)


def _last_line(e: Exception) -> str:
    lines = [line.strip() for line in str(e).splitlines() if line.strip() and "Check the documentation" not in line]
    return lines[0].split(". ")[0][:160] if lines else type(e).__name__


def load_error(e: Exception) -> str:
    """The line of a loading error that says what is wrong (torch's state-dict report starts with a header)."""
    lines = [line.strip() for line in str(e).splitlines() if line.strip()]
    said = [line for line in lines if line.startswith(("size mismatch", "Missing key", "Unexpected key"))]
    return ((said or lines or [type(e).__name__])[0])[:240]


def inference_part(payload: dict) -> dict:
    """What a shipped file keeps of a training payload: float16 EMA weights, configs, statistics, history
    (no optimiser state: inference only)."""
    return {
        "weights": {k: v.half() if v.is_floating_point() else v for k, v in payload["ema"].items()},
        **{k: payload[k] for k in ("kind", "injection", "hint_mean", "hint_std", "base_step") if k in payload},
        **{k: payload[k] for k in ("model_config", "train_config", "mean", "std", "text_encoder", "text_encoder_state",
                                   "text_vocab", "diffusion", "data", "step", "history")},
    }


def ship(path, manifest_path, name: str, payload: dict, entry) -> Path:
    """``path`` and its entry ``name`` in the JSON manifest (``entry(manifest)`` plus file, sha256 and bytes)
    as one atomic step: both are staged in full, then committed together (:mod:`~humous_lite.atomic`)."""
    path, manifest_path = Path(path), Path(manifest_path)
    recover(path.parent)  # an export killed mid-commit is finished before its manifest is read
    manifest = json.loads(manifest_path.read_text()) if manifest_path.is_file() else {}
    with atomic_paths(path, manifest_path) as (tmp, tmp_manifest):
        torch.save(to_plain(payload), tmp)
        manifest[name] = {"file": path.name, "sha256": file_sha256(tmp), "bytes": tmp.stat().st_size, **entry(manifest)}
        tmp_manifest.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return path
