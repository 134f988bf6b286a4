"""Spatial control signals c_s: global joint positions at chosen frames, with a mask (paper Sec. 3.2).

A hint is ``positions (B, N, 22, 3)`` in metres, in the motion's canonical frame (frame 0's pelvis at the
xz origin, facing +Z, as T returns it), plus ``mask (B, N, 22)``, True where a joint is constrained.
Positions are zero off the mask (OmniControl's convention), which is what makes Eq. 4, comparing
``m_s * T(x)`` with an unmasked ``c_s``, consistent.
Where the paper is loose (c_s "aligned with" the 263-d features, yet global 3-D coordinates): we follow
OmniControl; the network sees 22 x 3 = 66 numbers per frame, normalised per joint-axis on the training set
(:class:`HintNormalizer`), and the 22 mask bits.
Sampling (OmniControl's protocol): joints pelvis 0, left foot 10, right foot 11, head 15, left wrist 20,
right wrist 21, or ``"all"`` six at the same keyframes; ``density`` 1, 2 or 5 keyframes, or 25 / 100
percent of the real length L (``int(L * density / 100)``), drawn without replacement, never in padding;
training hints: one random controllable joint per sample with K uniform on 1..L-1 keyframes.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import torch

from ..checks import as_int, as_lengths
from ..skeleton import CONTROLLABLE_JOINTS, FPS, JOINT_NAMES, NUM_JOINTS

DENSITIES = (1, 2, 5, 25, 100)   # 1, 2, 5 keyframes; 25 % and 100 % of the frames


@dataclass
class Hint:
    """``positions (B, N, 22, 3)`` metres (zero off the mask) and ``mask (B, N, 22)`` bool."""

    positions: torch.Tensor
    mask: torch.Tensor

    @property
    def frame_mask(self) -> torch.Tensor:
        """``(B, N)``: frames with at least one constrained joint."""
        return self.mask.any(-1)

    def __len__(self):
        return self.positions.shape[0]

    def to(self, device) -> "Hint":
        return Hint(self.positions.to(device), self.mask.to(device))

    def __getitem__(self, index) -> "Hint":
        return Hint(self.positions[index], self.mask[index])

    def __repr__(self) -> str:
        """Shapes, the constrained joints and each sample's keyframe count, not the tensors' values."""
        if self.mask.dim() != 3:
            return f"Hint(positions {tuple(self.positions.shape)}, mask {tuple(self.mask.shape)})"
        joints = [JOINT_NAMES[j] for j in self.mask.any(1).any(0).nonzero().flatten().tolist()]
        keyframes = self.mask.any(-1).sum(1).tolist()
        shown = keyframes if len(keyframes) <= 8 else keyframes[:8] + ["..."]
        return (f"Hint({len(self)} samples x {self.positions.shape[1]} frames; joints {joints or 'none'}; "
                f"keyframes per sample {shown})")


def num_keyframes(length: int, density: int) -> int:
    """OmniControl's rule: ``density`` keyframes for 1, 2, 5; ``int(L * density / 100)`` for 25 and 100."""
    if density in (1, 2, 5):
        return min(density, length)
    if density in (25, 100):
        return max(int(length * density / 100), 1)
    raise ValueError(f"density: expected one of {DENSITIES} (25 and 100 are percent), got {density!r}")


def _joint_list(joint) -> list[int]:
    if isinstance(joint, str):
        if joint == "all":
            return list(CONTROLLABLE_JOINTS)
        if joint in JOINT_NAMES:
            joint = JOINT_NAMES.index(joint)
        else:
            raise ValueError(f"joint: expected a controllable joint index {CONTROLLABLE_JOINTS}, one of their names "
                             f"or 'all', got {joint!r}")
    joint = as_int(joint, "joint")  # 0.9 is not the pelvis
    if joint not in CONTROLLABLE_JOINTS:
        raise ValueError(f"joint: expected a controllable joint {CONTROLLABLE_JOINTS} "
                         f"({', '.join(JOINT_NAMES[j] for j in CONTROLLABLE_JOINTS)}) or 'all', got {joint!r}")
    return [joint]


def joint_index(joint) -> int:
    """The index of one controllable joint given by index or name ("pelvis", "right_wrist", ...)."""
    if joint == "all":
        raise ValueError("joint: expected one controllable joint, got 'all'")
    return _joint_list(joint)[0]


def _lengths(lengths, b: int, n: int) -> torch.Tensor:
    lengths = as_lengths(lengths)
    if len(lengths) != b or (lengths > n).any():
        raise ValueError(f"lengths: expected {b} lengths in 1..{n} (one per motion), got {lengths.tolist()}")
    return lengths


def make_hints(joints: torch.Tensor, lengths, joint=0, density: int = 5,
               generator: torch.Generator | None = None) -> Hint:
    """Hints from ground-truth global joints ``(B, N, 22, 3)`` for one evaluation setting.

    ``joint``: a controllable joint (index or name) or "all"; ``density``: see :data:`DENSITIES`.
    """
    joints = _check_joints(joints)
    b, n = joints.shape[:2]
    lengths = _lengths(lengths, b, n)
    cols = _joint_list(joint)
    mask = torch.zeros(b, n, NUM_JOINTS, dtype=torch.bool)
    for i, length in enumerate(lengths.tolist()):
        k = num_keyframes(length, density)
        frames = torch.randperm(length, generator=generator)[:k]
        mask[i, frames[:, None], torch.tensor(cols)[None]] = True
    return Hint(joints * mask[..., None], mask)


def training_hints(joints: torch.Tensor, lengths, generator: torch.Generator | None = None) -> Hint:
    """OmniControl's training hints: per sample one random controllable joint, K ~ U{1..L-1} keyframes."""
    joints = _check_joints(joints)
    b, n = joints.shape[:2]
    lengths = _lengths(lengths, b, n)
    mask = torch.zeros(b, n, NUM_JOINTS, dtype=torch.bool)
    for i, length in enumerate(lengths.tolist()):
        j = CONTROLLABLE_JOINTS[int(torch.randint(len(CONTROLLABLE_JOINTS), (1,), generator=generator))]
        k = int(torch.randint(1, max(length - 1, 1) + 1, (1,), generator=generator))
        mask[i, torch.randperm(length, generator=generator)[:k], j] = True
    return Hint(joints * mask[..., None], mask)


def protocol_hints(joints: torch.Tensor, lengths, generator: torch.Generator | None = None) -> Hint:
    """Training hints at the evaluation's densities: per sample a density from :data:`DENSITIES` and, with
    probability 1/2, one random controllable joint, else a random non-empty subset of the six (each joint
    in with probability 1/2, so all six in 1 of 63 subsets), the subset's joints sharing the keyframes as
    in :func:`make_hints`. The evaluation itself holds one joint or all six; the subsets between are
    there so that the branch learns to read several joints at once.

    Why: :func:`training_hints` draws K ~ U{1..L-1} keyframes of one joint, so half of its hints hold
    more than half of the frames and none holds several joints, while three of the five evaluation
    densities hold at most five keyframes and one setting holds all six joints."""
    joints = _check_joints(joints)
    b, n = joints.shape[:2]
    lengths = _lengths(lengths, b, n)
    mask = torch.zeros(b, n, NUM_JOINTS, dtype=torch.bool)
    six = torch.tensor(CONTROLLABLE_JOINTS)
    for i, length in enumerate(lengths.tolist()):
        density = DENSITIES[int(torch.randint(len(DENSITIES), (1,), generator=generator))]
        if torch.rand((), generator=generator) < 0.5:
            cols = six[torch.randint(len(six), (1,), generator=generator)]
        else:
            pick = torch.zeros(len(six), dtype=torch.bool)
            while not pick.any():
                pick = torch.rand(len(six), generator=generator) < 0.5
            cols = six[pick]
        frames = torch.randperm(length, generator=generator)[:num_keyframes(length, density)]
        mask[i, frames[:, None], cols[None]] = True
    return Hint(joints * mask[..., None], mask)


def validate_hint(hint: Hint, lengths=None, controllable: tuple[int, ...] | None = CONTROLLABLE_JOINTS,
                  max_speed: float = 6.0, max_limb_speed: float = 12.0) -> Hint:
    """Check a user's hint; returns it (float64 positions as float32, else unchanged). Raises ``ValueError``.

    Errors: shapes that do not match, integer positions, NaN or infinite positions anywhere (an entry off
    the mask is multiplied by 0, which keeps a NaN), a batch or a frame count that does not fit ``lengths``, a constrained
    joint outside ``controllable`` (None allows every joint), a keyframe at or past a motion's length.
    Warning: two keyframes of one joint (or the first keyframe and the start at the origin, for the
    pelvis) further apart than ``max_speed`` m/s could cover (``max_limb_speed`` for the wrists,
    elbows, feet and ankles, which a kick or a throw moves far faster than the body: the synthetic
    kicks reach 10 m/s at the toe), which no human motion does.
    """
    if not isinstance(hint, Hint):
        raise ValueError(f"hint: expected a Hint(positions, mask), got {type(hint).__name__}")
    pos, mask = hint.positions, hint.mask
    if not isinstance(pos, torch.Tensor) or not isinstance(mask, torch.Tensor):
        raise TypeError(f"hint: expected torch tensors, got {type(pos).__name__} and {type(mask).__name__}")
    if pos.ndim != 4 or pos.shape[2:] != (NUM_JOINTS, 3):
        raise ValueError(f"hint.positions: expected shape (B, N, 22, 3) in metres, got {tuple(pos.shape)}")
    if mask.shape != pos.shape[:3] or mask.dtype != torch.bool:
        raise ValueError(f"hint.mask: expected a bool tensor of shape {tuple(pos.shape[:3])} (B, N, 22), "
                         f"got {mask.dtype} {tuple(mask.shape)}")
    if not pos.is_floating_point():
        raise ValueError(f"hint.positions: expected a float tensor (metres), got dtype {pos.dtype}")
    bad = ~torch.isfinite(pos).all(-1)
    if (bad & mask).any():
        b, f, j = (int(v) for v in (bad & mask).nonzero()[0])
        raise ValueError(f"hint.positions: NaN or infinite value at constrained entry (motion {b}, frame {f}, "
                         f"joint {j} {JOINT_NAMES[j]}); {int((bad & mask).sum())} such entries")
    if bad.any():  # off the mask a position is multiplied by 0, which keeps a NaN
        b, f, j = (int(v) for v in bad.nonzero()[0])
        raise ValueError(f"hint.positions: expected finite values off the mask too (set them to 0), got NaN or infinite "
                         f"values at {int(bad.sum())} unconstrained entries (first: motion {b}, frame {f}, joint {j} {JOINT_NAMES[j]})")
    if pos.dtype == torch.float64:  # the models compute in float32
        hint = Hint(pos.float(), mask)
        pos = hint.positions
    if not mask.any():
        warnings.warn("hint.mask has no constrained entry: the model runs as a text-only model", stacklevel=2)
    if controllable is not None:
        off = mask.clone()
        off[..., list(controllable)] = False
        if off.any():
            j = sorted({int(v) for v in off.nonzero()[:, 2]})
            raise ValueError(f"hint.mask: joints {j} ({', '.join(JOINT_NAMES[i] for i in j)}) are constrained, but this "
                             f"model supports only {list(controllable)} "
                             f"({', '.join(JOINT_NAMES[i] for i in controllable)})")
    if lengths is not None:
        lengths = as_lengths(lengths)
        if len(lengths) != pos.shape[0]:
            raise ValueError(f"hint: expected one motion per length ({len(lengths)} lengths), got a batch of {pos.shape[0]}")
        if int(lengths.max()) > pos.shape[1]:
            raise ValueError(f"hint.positions: expected at least {int(lengths.max())} frames (the longest length), "
                             f"got {pos.shape[1]}")
        frames = torch.arange(pos.shape[1])[None]
        past = mask.any(-1) & (frames >= lengths[:, None])
        if past.any():
            b, f = (int(v) for v in past.nonzero()[0])
            raise ValueError(f"hint.mask: keyframe {f} of motion {b} is past its length {int(lengths[b])} "
                             f"(frames 0..{int(lengths[b]) - 1})")
    _warn_implausible(pos, mask, max_speed, max_limb_speed)
    return hint


LIMB_JOINTS = (7, 8, 10, 11, 18, 19, 20, 21)


def _warn_implausible(pos, mask, max_speed, max_limb_speed):
    for b in range(pos.shape[0]):
        for j in mask[b].any(0).nonzero()[:, 0].tolist():
            frames = mask[b, :, j].nonzero()[:, 0]
            p = pos[b, frames, j]
            if j == 0 and frames[0] > 0:  # the pelvis starts at the xz origin
                frames = torch.cat([torch.zeros(1, dtype=frames.dtype), frames])
                p = torch.cat([torch.zeros(1, 3, dtype=p.dtype), p])
                p[0, 1] = p[1, 1]
            gap = torch.diff(frames).clamp(min=1).double() / FPS
            speed = torch.linalg.norm(torch.diff(p[:, [0, 2]], dim=0), dim=-1).double() / gap
            limit = max_limb_speed if j in LIMB_JOINTS else max_speed
            if len(speed) and speed.max() > limit:
                i = int(speed.argmax())
                warnings.warn(f"hint: {JOINT_NAMES[j]} of motion {b} must move {float(speed[i]):.1f} m/s between frames "
                              f"{int(frames[i])} and {int(frames[i + 1])} (above {limit} m/s): is it in metres, "
                              "in the motion's canonical frame?", stacklevel=3)


def hint_statistics(joints: list[np.ndarray] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per joint-axis mean and std ``(22, 3)`` of global positions over all frames of all clips.

    The counterpart of OmniControl's ``Mean_raw`` / ``Std_raw`` (66 values each, the same numbers
    flattened joint-major).
    """
    frames = np.concatenate([np.asarray(j, dtype=np.float64).reshape(-1, NUM_JOINTS, 3) for j in joints], 0)
    return frames.mean(0).astype(np.float32), frames.std(0).astype(np.float32)


class HintNormalizer(torch.nn.Module):
    """``(positions - mean) / std`` per joint and axis, zeroed off the mask: ``(B, N, 22, 3) -> (B, N, 66)``."""

    def __init__(self, mean, std):
        super().__init__()
        self.register_buffer("mean", torch.as_tensor(np.asarray(mean), dtype=torch.float32).reshape(NUM_JOINTS, 3))
        self.register_buffer("std", torch.as_tensor(np.asarray(std), dtype=torch.float32).reshape(NUM_JOINTS, 3))

    def forward(self, hint: Hint) -> torch.Tensor:
        z = (hint.positions - self.mean) / self.std * hint.mask[..., None]
        return z.flatten(-2)


def _check_joints(joints) -> torch.Tensor:
    if isinstance(joints, torch.Tensor) and not joints.is_floating_point():
        raise ValueError(f"joints: expected a float tensor (B, N, 22, 3) in metres, got dtype {joints.dtype}")
    joints = torch.as_tensor(joints, dtype=torch.float32)
    if joints.ndim != 4 or joints.shape[2:] != (NUM_JOINTS, 3):
        raise ValueError(f"joints: expected global joints (B, N, 22, 3) in metres, got {tuple(joints.shape)}")
    if not torch.isfinite(joints).all():
        raise ValueError(f"joints: expected finite values, got {int((~torch.isfinite(joints)).sum())} NaN or infinite")
    return joints
