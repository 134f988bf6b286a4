"""The harness shared by ``benchmarks/*.py``, so that each script holds its measurement alone.

A benchmark loads a model (:func:`add_model_argument`, :func:`model_from_args`), takes the first test
motions of the model's own data (:func:`test_batch`), measures, puts intervals on its means
(:func:`bootstrap_ci`, :func:`bootstrap_relative_gain`) and prints one JSON object (:func:`emit`). The
object carries the machine it ran on, with the matrix-multiply rate measured in the same process: a
figure in seconds means little without it, and a time read against that rate can be compared across
machines.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import shlex
import sys
from dataclasses import dataclass

import numpy as np
import torch

from . import zoo
from .data.humanml3d import HumanML3D, collate
from .data.spec import resolve_data
from .doctor import matmul_gflops
from .paths import REPO
from .representation import features_to_joints



@dataclass
class TestBatch:
    """The first test motions of a data spec, trimmed to the longest of them (``N`` frames)."""

    __test__ = False  # a class name pytest would otherwise collect

    captions: list[str]
    lengths: torch.Tensor   # (B,) real frames
    x0: torch.Tensor        # (B, N, 263) normalised features, zero past each length
    raw: torch.Tensor       # (B, N, 263) the same, denormalised
    joints: torch.Tensor    # (B, N, 22, 3) global joint positions of ``raw``
    mask: torch.Tensor      # (B, N) True on the real frames


def test_batch(spec: str, n: int) -> TestBatch:
    """The first ``n`` motions of the test split of ``spec`` (whole clips from their start, first caption)."""
    data = HumanML3D(resolve_data(spec), "test", random_crop=False)
    b = collate([data[i] for i in range(min(n, len(data)))])
    frames = int(b["length"].max())
    x0 = b["motion"][:, :frames]
    raw = data.normalizer.denormalize(x0)
    return TestBatch(b["caption"], b["length"], x0, raw, features_to_joints(raw), b["mask"][:, :frames])


test_batch.__test__ = False  # pytest would collect it where a test imports it by name


def add_model_argument(parser: argparse.ArgumentParser, default_name: str) -> None:
    """``--checkpoint PATH``; without it the benchmark runs the shipped ``default_name``."""
    parser.add_argument("--checkpoint", default=None, help=f"a checkpoint file (default: the shipped {default_name})")
    parser.set_defaults(default_model=default_name)


def model_from_args(args: argparse.Namespace):
    """The model :func:`add_model_argument` asked for."""
    return zoo.load(path=args.checkpoint) if args.checkpoint else zoo.load(args.default_model)


def model_label(args: argparse.Namespace) -> str:
    """How the JSON names that model: its path, or ``zoo:<name>``."""
    return args.checkpoint or f"zoo:{args.default_model}"


def _resamples(n: int, reps: int, seed: int) -> np.ndarray:
    # one index draw for both statistics, so that a seed gives the same resamples everywhere
    return np.random.default_rng(seed).integers(0, n, (reps, n))


def bootstrap_ci(x, reps: int = 2000, seed: int = 0) -> tuple[float, list[float]]:
    """The mean of the samples ``x`` and its percentile bootstrap 95 % interval ``[low, high]``."""
    x = np.asarray(x, dtype=float)
    means = x[_resamples(len(x), reps, seed)].mean(1)
    return float(x.mean()), [float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))]


def bootstrap_relative_gain(a, b, reps: int = 2000, seed: int = 0) -> tuple[float, list[float]]:
    """``1 - mean(b) / mean(a)`` (a: reference errors, b: new ones, on the same cases) with a paired
    bootstrap 95 % interval: each resample draws the same cases from both."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    idx = _resamples(len(a), reps, seed)
    gains = 1 - b[idx].mean(1) / a[idx].mean(1)
    return float(1 - b.mean() / a.mean()), [float(np.percentile(gains, 2.5)), float(np.percentile(gains, 97.5))]


def machine() -> dict:
    """Cores, torch and its threads, and the best float32 1024^2 matrix-product rate of five (GFLOP/s)."""
    # the cores this process may use (fewer than cpu_count under taskset, as on a shared machine)
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpu_count": os.cpu_count(), "cpus_usable": usable,
            "torch": torch.__version__, "torch_threads": torch.get_num_threads(),
            "matmul_gflops_per_s": round(matmul_gflops(repeat=5), 1)}


def emit(result: dict) -> None:
    """Print ``result`` as JSON with the command that made it, the date and a ``"machine"`` entry
    (:func:`machine`, measured now): saved under ``docs/records/``, it is a block of ``docs/experiments.md``
    (:mod:`~humous_lite.experiments_page`)."""
    command = "python " + shlex.join([os.path.relpath(sys.argv[0], REPO) if os.path.isabs(sys.argv[0]) else sys.argv[0]] + sys.argv[1:])
    print(json.dumps({"command": command, "date": datetime.date.today().isoformat(), **result, "machine": machine()}, indent=2))
