"""The absolute-coordinate twin of HumanML3D's representation: a frame is the 22 joints' global positions.

    x_t (N, 66) = (p_t^0, p_t^1, ..., p_t^21), each (x, y, z) in metres, flattened joint by joint

in the clip's canonical frame (frame 0's root at the xz origin facing +Z, exactly the output of T on the
clip's features), then z-normalised per channel. The lifting function is the identity, so a spatial hint
"joint j at frame t" *is* the three channels ``3j .. 3j + 2`` of row t: there is no integral between what
the model predicts and what the hint constrains. This is the representation of ACMDM (absolute joint
coordinates, Meng et al. 2025); paper Sec. 3.1 argues for the relative one, and notebook 07 measures both.

What this representation leaves out, against the 263 features: joint rotations (a rig needs IK), the
explicit root velocity (it is a difference of two rows), the foot contacts, and any guarantee that bones
keep their length.
"""
from __future__ import annotations

import numpy as np
import torch

from . import skeleton as sk
from .data.hints import Hint
from .representation import FEATURE_DIM, Normalizer, features_to_joints

ABS_DIM = sk.NUM_JOINTS * 3

#: the two representations a model can be trained on (``TrainConfig.representation``): channels per frame
REPRESENTATIONS = {"humanml3d": FEATURE_DIM, "absolute": ABS_DIM}


def joints_to_abs(joints: torch.Tensor) -> torch.Tensor:
    """Global joints ``(..., N, 22, 3)`` to absolute features ``(..., N, 66)`` (not normalised)."""
    if joints.shape[-2:] != (sk.NUM_JOINTS, 3):
        raise ValueError(f"joints: expected shape (..., N, {sk.NUM_JOINTS}, 3), got {tuple(joints.shape)}")
    return joints.flatten(-2)


def abs_to_joints(x: torch.Tensor) -> torch.Tensor:
    """T for the absolute representation, the identity up to a reshape: ``(..., N, 66) -> (..., N, 22, 3)``."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"x: expected a torch.Tensor, got {type(x).__name__}")
    if x.shape[-1] != ABS_DIM:
        raise ValueError(f"x: expected absolute features (..., N, {ABS_DIM}), got {tuple(x.shape)}")
    return x.unflatten(-1, (sk.NUM_JOINTS, 3))


def hint_channels(hint: Hint) -> tuple[torch.Tensor, torch.Tensor]:
    """A hint as targets on the absolute representation's own channels: ``(target (B, N, 66), mask (B, N, 66))``.

    Joint j's (x, y, z) at frame t are channels ``3j .. 3j + 2`` of row t, so the hint's mask is repeated
    three times along the channels. (In the 263 features no such map exists: the pelvis xz at frame t is
    an integral of the root channels of every earlier frame.)"""
    return joints_to_abs(hint.positions), hint.mask.repeat_interleave(3, dim=-1)


def to_joints(representation: str):
    """The lifting function T of ``representation`` (denormalised features -> global joints)."""
    if representation not in REPRESENTATIONS:
        raise ValueError(f"representation: expected one of {tuple(REPRESENTATIONS)}, got {representation!r}")
    return features_to_joints if representation == "humanml3d" else abs_to_joints


def abs_mean_std(joints: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel mean and std ``(66,)`` of the absolute features of clips ``[(N_i, 22, 3)]``.

    Per channel, not pooled per block as HumanML3D does: every channel here is a position in metres, but
    the root's x and z wander metres over a walk while a hand's height varies by centimetres, and the
    diffusion's unit-variance noise should be equally loud on both."""
    data = np.concatenate([np.asarray(j, dtype=np.float64).reshape(len(j), ABS_DIM) for j in joints], 0)
    return data.mean(0).astype(np.float32), np.maximum(data.std(0), 1e-3).astype(np.float32)


def abs_normalizer(joints: list[np.ndarray]) -> Normalizer:
    """A :class:`~humous_lite.representation.Normalizer` over the 66 absolute channels of these clips."""
    return Normalizer(*abs_mean_std(joints), dim=ABS_DIM)


@torch.no_grad()
def joints_batch_to_abs(joints: torch.Tensor, mask: torch.Tensor, absolute: Normalizer) -> torch.Tensor:
    """Global joints ``(B, N, 22, 3)`` to normalised absolute features ``(B, N, 66)``; padding frames stay zero."""
    return absolute.normalize(joints_to_abs(joints)) * mask[..., None].to(joints.dtype)


@torch.no_grad()
def features_batch_to_abs(x0: torch.Tensor, mask: torch.Tensor, features: Normalizer, absolute: Normalizer) -> torch.Tensor:
    """A normalised batch of HumanML3D features ``(B, N, 263)`` to normalised absolute features ``(B, N, 66)``.

    Each clip is lifted with T from its own first frame (a random crop starts at the origin facing +Z,
    like the hints that the evaluation draws), and padding frames stay zero."""
    return joints_batch_to_abs(features_to_joints(features.denormalize(x0)), mask, absolute)
