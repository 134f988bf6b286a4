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

from humous_lite.weights import zoo
from humous_lite.data.humanml3d import HumanML3D, collate
from humous_lite.data.spec import resolve_data
from humous_lite.evaluation.statistics import bootstrap_ci, bootstrap_relative_gain  # noqa: F401 (the benchmarks import them from here)
from humous_lite.machine import machine
from humous_lite.paths import REPO
from humous_lite.representation import features_to_joints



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



def emit(result: dict) -> None:
    """Print ``result`` as JSON with the command that made it, the date and a ``"machine"`` entry
    (:func:`machine`, measured now): saved under ``docs/records/``, it is a block of ``docs/experiments.md``
    (:mod:`~humous_lite.workshop.experiments_page`)."""
    command = "python " + shlex.join([os.path.relpath(sys.argv[0], REPO) if os.path.isabs(sys.argv[0]) else sys.argv[0]] + sys.argv[1:])
    print(json.dumps({"command": command, "date": datetime.date.today().isoformat(), **result, "machine": machine()}, indent=2))
