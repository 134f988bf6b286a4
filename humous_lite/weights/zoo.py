"""The shipped checkpoints: load one by name (sha256 checked against the manifest), or ship a new one.

    model = zoo.load("mdm_t2m")                 # the shipped text-to-motion model (EMA weights), a TextToMotion
    zoo.export("mdm_t2m", payload)              # ship a retrained payload (see ``recipes``)

Shipped files live in ``humous_lite/weights/checkpoints/`` next to ``manifest.json``, which records for each one
its recipe, data version, seed, final loss, where it was trained, and the file's sha256 (checked on
load). Weights are stored in float16 (inference only; training state is not shipped). The recipes and
the order to rebuild them in are in :mod:`~humous_lite.weights.recipes`.
"""
from __future__ import annotations

import json
import os
import platform
from pathlib import Path

import torch

from ..atomic import recover
from .io import inference_part, load_checkpoint, load_error, ship
from ..diffusion import GaussianDiffusion
from ..models.evaluator import load_evaluator as _load_evaluator
from ..models.controlnet import SpatialMDM
from ..models.mdm import MDM, MDMConfig
from ..sampling.pipeline import TextToMotion
from ..representation import Normalizer
from ..text import file_sha256 as sha256

CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"
MANIFEST = CHECKPOINTS / "manifest.json"


_MODEL_KEYS = ("model_config", "mean", "std", "diffusion", "text_encoder", "train_config", "step", "history", "data",
               "text_vocab")
_SPATIAL_KEYS = ("hint_mean", "hint_std", "injection")


def _check_model_payload(ckpt, arg: str, value) -> None:
    """A clear error naming ``arg`` (and its ``value``) unless ``ckpt`` has what a model checkpoint holds."""
    expected = "a model checkpoint (as zoo.export or training writes it: weights, model_config, mean, std, diffusion, ...)"
    if not isinstance(ckpt, dict):
        raise ValueError(f"{arg}: expected {expected}, got {value} holding a {type(ckpt).__name__}")
    if ckpt.get("kind") == "evaluator":
        raise ValueError(f"{arg}: expected {expected}, got the evaluator checkpoint {value}; "
                         "load it with zoo.load_evaluator(path=...)")
    missing = ([] if "weights" in ckpt or "ema" in ckpt else ["weights"]) + [
        k for k in _MODEL_KEYS + (_SPATIAL_KEYS if ckpt.get("kind") == "spatial" else ()) if k not in ckpt]
    if missing:
        raise ValueError(f"{arg}: expected {expected}, got {value} without {missing}")
    weights = ckpt["weights"] if "weights" in ckpt else ckpt["ema"]
    if not isinstance(weights, dict) or not all(isinstance(v, torch.Tensor) for v in weights.values()):
        raise ValueError(f"{arg}: expected the weights of {value} to be a dict of tensors, got {type(weights).__name__}")
    for key, form in (("model_config", "a dict of MDMConfig fields"), ("diffusion", "a dict with schedule and num_train_timesteps")):
        if not isinstance(ckpt[key], dict):
            raise ValueError(f"{arg}: expected the {key} of {value} to be {form}, got {type(ckpt[key]).__name__}")


def model_from_checkpoint(ckpt: dict, arg: str = "ckpt", value="the payload") -> TextToMotion:
    """The model (EMA weights, in eval mode) of a loaded payload: an exported one (``weights``, float16)
    or a full training checkpoint (``ema``). A payload that is not a model's is refused naming ``arg``."""
    _check_model_payload(ckpt, arg, value)
    weights = ckpt["weights"] if "weights" in ckpt else ckpt["ema"]
    try:
        model = MDM(MDMConfig(**ckpt["model_config"]))
        if ckpt.get("kind") == "spatial":
            model = SpatialMDM(model, ckpt["hint_mean"], ckpt["hint_std"], ckpt["injection"])
        model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in weights.items()})
        model.eval()
        diff = ckpt["diffusion"]
        return TextToMotion(model, Normalizer(ckpt["mean"], ckpt["std"], dim=model.config.feature_dim),
                            GaussianDiffusion(diff["schedule"], diff["num_train_timesteps"]), ckpt["text_encoder"],
                            {k: ckpt[k] for k in ("train_config", "step", "history", "data", "text_vocab")},
                            ckpt.get("text_encoder_state"))
    except (TypeError, ValueError, KeyError, RuntimeError, IndexError) as e:
        raise ValueError(f"{arg}: expected {value} to describe a loadable model, got weights or settings that do not fit "
                         f"({load_error(e)})") from None


def load_model(path, sha256: str | None = None) -> TextToMotion:
    """:func:`~humous_lite.weights.io.load_checkpoint` then :func:`model_from_checkpoint`."""
    return model_from_checkpoint(load_checkpoint(path, sha256=sha256), "path", path)


def export(name: str, payload: dict, where: str | None = None) -> Path:
    """Write the inference part of a training payload (float16 EMA weights) and update the manifest."""
    slim = inference_part(payload)

    def entry(manifest: dict) -> dict:
        return {
            "recipe": payload["train_config"], "model_config": payload["model_config"], "data": payload["data"],
            "seed": payload["train_config"]["seed"], "steps": payload["step"],
            "final_loss": payload["history"][-1]["loss"] if payload["history"] else None,
            "text_encoder": payload["text_encoder"],
            **({"final_cycle_loss": payload["history"][-1]["cycle_loss"]} if payload["history"] and "cycle_loss" in payload["history"][-1] else {}),
            **({"base": payload["train_config"]["base"], "base_sha256": manifest.get(payload["train_config"]["base"], {}).get("sha256")}
               if payload.get("kind") == "spatial" else {}),
            # a fine-tune is only valid on the shipped weights it started from (as a branch on its base)
            **({"init_sha256": manifest[payload["train_config"]["init"]]["sha256"]}
               if payload["train_config"].get("init") in manifest else {}),
            "trained_on": where or _this_machine(),
        }
    return _ship(name, slim, entry)


def _ship(name: str, payload: dict, entry) -> Path:
    """``checkpoints/<name>.pt`` and its manifest entry, as one atomic step (:func:`~humous_lite.weights.io.ship`)."""
    return ship(CHECKPOINTS / f"{name}.pt", MANIFEST, name, payload, entry)


def _this_machine() -> str:
    return f"{platform.machine()} CPU ({os.cpu_count()} cores), torch {torch.__version__}"


def manifest() -> dict:
    recover(CHECKPOINTS, on_foreign="warn")  # a read: a journal of another state folder is named, not fatal
    if not MANIFEST.is_file():
        raise FileNotFoundError(f"{MANIFEST} not found: no shipped checkpoints in this installation")
    return json.loads(MANIFEST.read_text())


def _shipped(name: str) -> tuple[Path, str]:
    """The file of shipped checkpoint ``name`` and its sha256 in the manifest."""
    entries = manifest()
    if name not in entries:
        raise KeyError(f"name: expected one of the shipped checkpoints {sorted(entries)}, got {name!r}")
    path = CHECKPOINTS / entries[name]["file"]
    if sha256(path) != entries[name]["sha256"]:
        raise ValueError(f"{path}: sha256 differs from the manifest (a corrupted or replaced file); "
                         f"rebuild it with `humous zoo-train {name} --profile full --export`")
    return path, entries[name]["sha256"]


def load(name: str = "mdm_t2m", path: str | os.PathLike | None = None, sha256: str | None = None) -> TextToMotion:
    """The shipped checkpoint ``name`` (sha256 checked against the manifest), or any exported file ``path``
    (sha256 checked against ``sha256``, else the one recorded beside it; see ``checkpoints``)."""
    if path is None:
        path, sha256 = _shipped(name)
    return load_model(path, sha256=sha256)


def load_spec(spec: str) -> TextToMotion:
    """A shipped name or a checkpoint file (a ``.pt`` name or an existing file), as recipes and benchmarks name models."""
    if Path(spec).suffix == ".pt" or Path(spec).is_file():
        return load(path=spec)
    return load(spec)


def export_evaluator(payload: dict, where: str | None = None) -> Path:
    """Ship an evaluator payload as ``checkpoints/evaluator.pt`` and record it in the manifest (one atomic step)."""
    def entry(manifest: dict) -> dict:
        return {
            "recipe": payload["train_config"], "model_config": payload["model_config"], "data": payload["train_config"]["data"],
            "seed": payload["train_config"]["seed"], "steps": payload["train_config"]["steps"],
            "final_loss": payload["history"][-1]["loss"], "text_encoder": "minilm", "train_seconds": payload["seconds"],
            "trained_on": where or _this_machine(),
        }
    return _ship("evaluator", payload, entry)


def load_evaluator(path: str | os.PathLike | None = None, sha256: str | None = None):
    """The shipped evaluator (sha256 checked against the manifest), or an evaluator file ``path`` (sha256
    checked against ``sha256``, else the one recorded beside it)."""
    if path is None:
        if "evaluator" not in manifest():
            raise KeyError("evaluator: not shipped in this installation; train it with "
                           "`humous zoo-train evaluator --profile full --export`")
        path, sha256 = _shipped("evaluator")
    return _load_evaluator(path, sha256=sha256)
