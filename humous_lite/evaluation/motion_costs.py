"""What a motion costs beside control, and what a model costs to sample it (notebook 07's comparison).

    joint sets [(B, N, 22, 3) m, ...], lengths (B,) --CostMeter--> {"foot skating", "bone wobble (cm)",
        "start offset (cm)", "start heading (deg)", "R-precision top 3"}, each the mean over the sets

- foot skating: OmniControl's ratio (:func:`humous_lite.metrics.foot_skating_ratio`);
- bone wobble: the std of each bone's length over a clip's real frames, mean over bones and clips (a rigid
  skeleton gives 0; neither representation stores the rotations that would enforce it);
- start offset and heading: frame 0's root distance from the xz origin and its heading away from +Z, the
  canonical start every training clip has;
- R-precision (top 3) of the captions against the motions in batches of 32 (Guo et al.), in the shipped
  evaluator's embedding space;
- :func:`seconds_per_motion`: one untimed warm-up call, then the best of three, so every model is timed alike.
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np
import torch

from ..metrics import foot_skating_ratio, r_precision
from ..representation import facing_direction
from ..skeleton import bone_lengths

RP_BATCH = 32  # Guo et al.'s R-precision batch


def bone_wobble(joints: np.ndarray, lengths) -> float:
    """Mean over clips and bones of the std of each bone's length over the clip's real frames, in cm."""
    return float(np.mean([bone_lengths(joints[b, :n])[:, 1:].std(0).mean() for b, n in enumerate(lengths)]) * 100)


def start_offset(joints: np.ndarray) -> tuple[float, float]:
    """Mean distance of frame 0's root from the xz origin (cm), and mean heading error at frame 0 (degrees)."""
    off = float(np.linalg.norm(joints[:, 0, 0, [0, 2]], axis=-1).mean() * 100)
    fwd = facing_direction(joints[:, 0])
    return off, float(np.degrees(np.abs(np.arctan2(fwd[:, 0], fwd[:, 2]))).mean())


class CostMeter:
    """The costs of motions generated for ``captions`` at ``lengths``, with ``evaluator``'s embeddings
    (``embed_text(captions)``, ``embed_joints(joints, lengths)``); R-precision in batches of :attr:`batch`."""

    def __init__(self, evaluator, captions: list[str], lengths: torch.Tensor):
        self.evaluator, self.lengths = evaluator, lengths
        self.batch = min(len(captions), RP_BATCH)
        with torch.no_grad():
            self.text = evaluator.embed_text(captions).numpy()

    @torch.no_grad()
    def r_precision_top3(self, joints: np.ndarray) -> float:
        motion = self.evaluator.embed_joints(torch.as_tensor(joints), self.lengths).numpy()
        return float(r_precision(self.text, motion, self.batch)[2])

    def __call__(self, joint_sets: list[np.ndarray]) -> dict[str, float]:
        lengths = self.lengths.tolist()
        starts = np.mean([start_offset(j) for j in joint_sets], 0)
        return {"foot skating": float(np.mean([foot_skating_ratio(j, lengths) for j in joint_sets])),
                "bone wobble (cm)": float(np.mean([bone_wobble(j, lengths) for j in joint_sets])),
                "start offset (cm)": float(starts[0]), "start heading (deg)": float(starts[1]),
                "R-precision top 3": float(np.mean([self.r_precision_top3(j) for j in joint_sets]))}


def seconds_per_motion(run: Callable[[], object], motions: int, repeats: int = 3) -> float:
    """Seconds per motion of ``run()`` (one sampling call of ``motions`` motions): the best of ``repeats``
    timed calls after one untimed warm-up call."""
    if not isinstance(motions, int) or motions < 1:
        raise ValueError(f"motions: expected a positive int (the motions one call samples), got {motions!r}")
    if not isinstance(repeats, int) or repeats < 1:
        raise ValueError(f"repeats: expected a positive int, got {repeats!r}")
    run()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - t0)
    return best / motions
