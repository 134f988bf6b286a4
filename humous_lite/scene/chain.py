"""Chained synthesis (paper Sec. 3.5, Eq. 10): generate every segment with F, then refine the junctions.

1. *Separate synthesis.* Every segment of a :class:`~humous_lite.scene.plan.ChainPlan` is generated with
   F (:func:`humous_lite.sampling.refine.refine`) in its canonical frame, all segments in one batched
   optimisation, and placed back into the scene.
2. *Chained synthesis* (Eq. 10). For the junction of segments j and j+1, the last Q frames of s^j and the
   first Q frames of s^{j+1} become a dense target on all 22 joints of an N = 2Q + J frame transition
   whose middle J frames are free; F refines it (all junctions in one batch). The transition is
   generated in the canonical frame of its first frame (root at the origin, facing +Z), which the model
   needs because its motions always start there. The paper targets SMPL parameters; we have joints, so
   the dense target is the 22 joint positions: the reward measures all of them, while the spatial branch
   is shown only the six controllable joints it was trained on (``refine(..., target=...)``).
3. *Splice.* The result is s^1[:-Q], transition 1, s^2[Q:-Q], transition 2, ... Over each Q-frame overlap
   the transition is cross-faded linearly with the segment it replaces, so that where the refinement misses
   its dense target a frame jumps by about 1/(Q+1) of the miss, on top of the motion's own step.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ..checks import as_int
from ..data.hints import Hint
from ..skeleton import CONTROLLABLE_JOINTS
from ..metrics import foot_skating_ratio
from ..sampling.refine import RefineConfig, refine
from ..representation import facing_direction
from .plan import ChainPlan, to_canonical, to_scene


@dataclass
class ChainResult:
    joints: np.ndarray              # (M, 22, 3) the whole motion in scene coordinates
    segments: list                  # per segment: dict(caption, start, end (frames in joints), joints (scene))
    transitions: list               # per junction: dict(start, end, before (raw splice), after (refined), target)
    seconds: dict = field(default_factory=dict)

    def report(self, plan: ChainPlan) -> dict:
        """The chain's checks: obstacle-free root, action points reached, no pops, foot skating."""
        root_xz = self.joints[:, 0, [0, 2]]
        inside = ~plan.occupancy.is_free(root_xz)
        reach = []
        for seg, info in zip(plan.segments, self.segments):
            if seg.action is not None:  # the closest the named joint comes to the point while it is held
                frames = np.nonzero(seg.mask[:, seg.action.joint_index])[0]
                got = info["joints"][frames, seg.action.joint_index]
                reach.append(float(np.linalg.norm(got - np.asarray(seg.action.position), axis=-1).min()))
        def steps(j):  # largest joint displacement of each frame pair, (M-1,)
            return np.linalg.norm(np.diff(j, axis=0), axis=-1).max(-1)
        disp = steps(self.joints)
        pops = []
        for k, tr in enumerate(self.transitions):
            # the junction (the spliced transition and its two seams) against the two segments as generated:
            # a walk segment of 2Q + 1 frames keeps a single frame in the splice, so its own steps are the reference
            inside_max = max(steps(self.segments[k]["joints"]).max(), steps(self.segments[k + 1]["joints"]).max())
            at = disp[max(tr["start"] - 1, 0):tr["end"]].max()
            pops.append(float(at / max(inside_max, 1e-9)))
        return {"frames": len(self.joints), "root_frames_in_obstacles": int(inside.sum()),
                "action_reach_m": reach, "junction_step_ratio": pops,
                "foot_skating": foot_skating_ratio(self.joints), "seconds": self.seconds}


def _yaw_of(frame_joints: np.ndarray) -> float:
    f = facing_direction(frame_joints[None])[0]
    return math.atan2(f[0], f[2])


def _batch_hints(hints: list[Hint], lengths: list[int]) -> Hint:
    n = max(lengths)
    pos = torch.zeros(len(hints), n, 22, 3)
    mask = torch.zeros(len(hints), n, 22, dtype=torch.bool)
    for i, h in enumerate(hints):
        pos[i, :lengths[i]] = h.positions[0]
        mask[i, :lengths[i]] = h.mask[0]
    return Hint(pos, mask)


def _check_plan(plan, config):
    if not isinstance(plan, ChainPlan):
        raise ValueError(f"plan: expected a ChainPlan (plan_chain(...)), got {type(plan).__name__}")
    if not isinstance(config, RefineConfig):
        raise ValueError(f"config: expected a RefineConfig, got {type(config).__name__}")


def synthesize_segments(model, plan: ChainPlan, config: RefineConfig, progress: bool = True):
    """F for every segment at once; returns the segments' joints in scene coordinates and the refine result."""
    _check_plan(plan, config)
    segs = plan.segments
    lengths = [s.length for s in segs]
    hint = _batch_hints([s.canonical_hint() for s in segs], lengths)
    res = refine(model, [s.caption for s in segs], lengths, hint, config, progress=progress)
    out = [to_scene(res.joints[i, :s.length].numpy(), s.origin_xz, s.yaw) for i, s in enumerate(segs)]
    return out, res


def chain(model, plan: ChainPlan, config: RefineConfig = RefineConfig(steps=100, warmup=25), q: int = 20, j: int = 40,
          transition_config: RefineConfig | None = None, transition_caption: str = "a person walks forward",
          progress: bool = True) -> ChainResult:
    """The whole Sec. 3.5: segments with F, then every junction refined with Eq. 10, spliced into one motion."""
    _check_plan(plan, config)
    q, j = as_int(q, "q", minimum=1), as_int(j, "j", minimum=0)
    if transition_config is not None and not isinstance(transition_config, RefineConfig):
        raise ValueError(f"transition_config: expected a RefineConfig or None, got {type(transition_config).__name__}")
    if not isinstance(transition_caption, str) or not transition_caption.strip():
        raise ValueError(f"transition_caption: expected a caption such as 'a person walks forward', got {transition_caption!r:.60}")
    short = [k for k, s in enumerate(plan.segments) if s.length < 2 * q + 1]
    if short:
        raise ValueError(f"q: segments {short} are shorter than 2q + 1 = {2 * q + 1} frames; use a smaller q")
    t0 = time.perf_counter()
    seg_joints, _ = synthesize_segments(model, plan, config, progress)
    t1 = time.perf_counter()
    n = 2 * q + j
    frames_of = []
    hints, targets, raw = [], [], []
    for a, b in zip(seg_joints[:-1], seg_joints[1:]):
        target = np.concatenate([a[-q:], np.zeros((j, 22, 3)), b[:q]])
        origin, yaw = a[-q, 0, [0, 2]], _yaw_of(a[-q])
        mask = np.zeros((n, 22), dtype=bool)
        mask[:q] = mask[n - q:] = True
        canon = torch.as_tensor(to_canonical(target, origin, yaw) * mask[..., None], dtype=torch.float32)[None]
        targets.append(Hint(canon, torch.as_tensor(mask)[None]))
        branch = torch.zeros_like(targets[-1].mask)
        branch[..., list(CONTROLLABLE_JOINTS)] = targets[-1].mask[..., list(CONTROLLABLE_JOINTS)]
        hints.append(Hint(canon * branch[..., None], branch))   # the branch reads the controllable joints only
        frames_of.append((origin, yaw, target, mask))
        raw.append(np.concatenate([a[-q:], np.repeat(a[-1:], j, 0), b[:q]]))
    transitions = []
    if hints:
        cfg = transition_config or config
        res = refine(model, [transition_caption] * len(hints), [n] * len(hints), _batch_hints(hints, [n] * len(hints)),
                     cfg, progress=progress, target=_batch_hints(targets, [n] * len(hints)))
        for k, (origin, yaw, target, mask) in enumerate(frames_of):
            transitions.append({"after": to_scene(res.joints[k].numpy(), origin, yaw), "before": raw[k], "target": target})
    t2 = time.perf_counter()
    # splice with cross-fades over the Q-frame overlaps
    w = (np.arange(q) + 1) / (q + 1)
    pieces, info, cursor = [], [], 0
    for k, s in enumerate(seg_joints):
        lo = q if k > 0 else 0
        hi = len(s) - q if k < len(seg_joints) - 1 else len(s)
        body = s[lo:hi]
        start = cursor
        pieces.append(body)
        cursor += len(body)
        info.append({"caption": plan.segments[k].caption, "start": start, "end": cursor, "joints": s})
        if k < len(transitions):
            tr = transitions[k]["after"].copy()
            nxt = seg_joints[k + 1]
            tr[:q] = (1 - w)[:, None, None] * s[-q:] + w[:, None, None] * tr[:q]
            tr[n - q:] = (1 - w)[:, None, None] * tr[n - q:] + w[:, None, None] * nxt[:q]
            transitions[k].update(start=cursor, end=cursor + n)
            pieces.append(tr)
            cursor += n
    joints = np.concatenate(pieces)
    return ChainResult(joints, info, transitions, {"segments": round(t1 - t0, 1), "transitions": round(t2 - t1, 1),
                                                   "total": round(t2 - t0, 1)})
