"""Where a spatial model loses its hint along the sampling chain (``benchmarks/bench_branch_chain.py``).

Shapes: ``B`` motions of ``N`` frames; features ``(B, N, 263)`` (normalised unless named ``raw``),
lengths ``(B,)``, frame masks ``(B, N)`` and a :class:`~humous_lite.data.hints.Hint` of ``(B, N, 22, 3)``
positions. Errors are in metres at the hinted entries (:func:`humous_lite.metrics.control_errors`).
"""
from __future__ import annotations

import numpy as np
import torch

from humous_lite.data.hints import Hint
from humous_lite.diffusion import ddim_sample, guided
from humous_lite.metrics import control_errors
from humous_lite.representation import FEATURE_BLOCKS, features_to_joints
from humous_lite.sampling.setup import prepare

ONE_STEP_T = (999, 800, 600, 400, 200)
MOVING_SPEED = 0.01  # m per frame: slower roots are "standing"
MOVING_FRAMES = 10   # a motion "moves" when its root is faster than MOVING_SPEED on this many frames
ROOT_XZ = FEATURE_BLOCKS["root_xz_velocity"]


def hint_error(model, x0_hat: torch.Tensor, hint: Hint, mask: torch.Tensor) -> float:
    """Mean error (m) of the normalised features ``x0_hat`` ``(B, N, 263)``, real frames ``mask`` ``(B, N)``
    only, against ``hint``."""
    joints = features_to_joints(model.normalizer.denormalize(x0_hat * mask[..., None]))
    return float(control_errors(joints.numpy(), hint.positions.numpy(), hint.mask.numpy())["avg_err"])


def speed_share(model, x0_hat: torch.Tensor, raw_gt: torch.Tensor, lengths: torch.Tensor) -> float | None:
    """Median over the moving test motions of (mean local root speed of ``x0_hat``) / (the test motion's).

    ``x0_hat`` normalised and ``raw_gt`` raw features ``(B, N, 263)``; the local root speed is the norm of
    the root_xz_velocity channels. ``None`` when no motion moves (see MOVING_SPEED, MOVING_FRAMES)."""
    est = model.normalizer.denormalize(x0_hat)
    shares = []
    for i, n in enumerate(lengths.tolist()):
        v_gt = raw_gt[i, :n, ROOT_XZ].norm(dim=-1)
        if int((v_gt > MOVING_SPEED).sum()) < MOVING_FRAMES:
            continue
        shares.append(float(est[i, :n, ROOT_XZ].norm(dim=-1).mean() / v_gt.mean()))
    return round(float(np.median(shares)), 4) if shares else None


def measure(model, captions, lengths, x0, raw_gt, hint: Hint, steps: int, cfg_scale: float, seed: int) -> dict:
    """The one-step, chain and final measures of ``model`` on the test motions ``x0`` / ``raw_gt``.

    ``one_step``: error of the x0 estimate from ``x0`` noised to each t of ONE_STEP_T (noise of ``seed``),
    and with an empty hint for a spatial model; ``chain``: each DDIM-``steps`` step's estimate from the noise
    of ``seed + 1`` (error, speed share); ``final``: the sample's error, also with its root velocity
    (channels 1-2) or yaw rate (channel 0) replaced by the test motion's, and its speed share. A text-only
    model gets no hint."""
    # the noise of seed + 1 is one draw for the batch (not per caption), as this measure has always drawn it
    x_T = torch.randn(x0.shape, generator=torch.Generator().manual_seed(seed + 1))
    s = prepare(model, captions, lengths, hint if model.spatial else None, steps=steps, cfg_scale=cfg_scale, x_T=x_T)
    mask, den, sched = s.mask, s.denoiser, s.scheduler
    empty = Hint(torch.zeros_like(hint.positions), torch.zeros_like(hint.mask))

    def denoiser(hint):  # the batch's hint, or the empty one
        return guided(model.denoiser(s.text, mask, hint), cfg_scale)

    out = {"one_step": {}, "one_step_empty_hint": {}, "chain": [], "final": {}}
    noise = torch.randn(x0.shape, generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        for t in ONE_STEP_T:
            tt = torch.full((len(x0),), t, dtype=torch.long)
            xt = model.diffusion.q_sample(x0, tt, noise) * mask[..., None]
            out["one_step"][str(t)] = round(hint_error(model, den(xt, tt), hint, mask), 4)
            if model.spatial:
                out["one_step_empty_hint"][str(t)] = round(hint_error(model, denoiser(empty)(xt, tt), hint, mask), 4)

        def recorded(x, tt):  # the chain TextToMotion.sample runs, with each step's estimate measured
            est = den(x, tt)
            out["chain"].append({"t": int(tt[0]), "err": round(hint_error(model, est, hint, mask), 4),
                                 "speed_share": speed_share(model, est * mask[..., None], raw_gt, lengths)})
            return est

        x = ddim_sample(recorded, s.x_T, sched, progress=False) * mask[..., None]
        raw = model.normalizer.denormalize(x)
        out["final"]["err"] = round(hint_error(model, x, hint, mask), 4)
        for name, channels in (("with_true_root_velocity", ROOT_XZ), ("with_true_yaw_rate", FEATURE_BLOCKS["root_yaw_velocity"])):
            swapped = raw.clone()
            swapped[..., channels] = raw_gt[..., channels]
            out["final"][name] = round(hint_error(model, model.normalizer.normalize(swapped), hint, mask), 4)
    out["final"]["speed_share"] = speed_share(model, x, raw_gt, lengths)
    return out
