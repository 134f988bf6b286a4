"""Motion export: global joints to a BVH file that Blender, MotionBuilder or any BVH reader plays.

    joints (N, 22, 3) --IK (rotations from bone directions)--> root position + 22 local rotations per frame
                      --Euler ZXY, degrees--> BVH (HIERARCHY from the skeleton, MOTION at 20 fps)

The hierarchy is HumanML3D's 22-joint tree (``skeleton.PARENTS``) in its rest pose (``skeleton.RAW_OFFSETS``
directions, and below the pelvis and spine3 the clip's own geometry; see :func:`rest_offsets`). Each bone's
length is the clip's own median, so that forward kinematics of the file gives back the input positions
exactly where the clip's skeleton is rigid (the data and the real HumanML3D files), and to within the clip's
own bone-length wobble otherwise (a generated motion's bones stretch a little).

Rotations from positions (the inverse kinematics): a joint with several children (pelvis, spine3) takes the
rotation that best maps its children's rest directions onto their current ones (Kabsch, scipy's
``Rotation.align_vectors``); a joint with one child takes the smallest rotation that turns the bone, as its
parent has oriented it, onto the current bone (a bone's twist about itself is not in the positions, so none
is invented). Leaves (head, toes, wrists) carry no rotation. HumanML3D's own rotation channels are not used:
they come from an IK whose chains mix frames (``representation.local_rotations``) and do not give back the
positions through a BVH hierarchy.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from . import skeleton as sk
from .atomic import write_text

EULER_ORDER = "ZXY"   # the most common BVH channel order (CMU, Mixamo), intrinsic


def _children() -> list[list[int]]:
    return [sk.children(j) for j in range(sk.NUM_JOINTS)]


def _check(joints) -> np.ndarray:
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (sk.NUM_JOINTS, 3) or len(j) < 1:
        raise ValueError(f"joints: expected global positions (N >= 1, {sk.NUM_JOINTS}, 3) in metres, got shape {np.shape(joints)}")
    if not np.isfinite(j).all():
        raise ValueError("joints: contains NaN or infinite values")
    bones = np.linalg.norm(j[:, 1:] - j[:, list(sk.PARENTS[1:])], axis=-1)
    if (bones < 1e-6).any():
        raise ValueError("joints: a bone has zero length (a joint sits on its parent): no rotation can be read from it")
    return j


def rest_offsets(joints: np.ndarray, rotations: list[Rotation]) -> np.ndarray:
    """The rest pose of the clip ``(22, 3)``: each bone's offset in its parent's frame.

    Below a joint with one child, HumanML3D's rest direction times the clip's median bone length (the IK
    turns that direction onto the bone exactly). Below a joint with several children (pelvis, spine3), the
    median of the bone in the parent's frame: the children of one rigid body (hips and spine on the pelvis)
    do not sit exactly on HumanML3D's idealised axes, and no single rotation could put all of them there."""
    j, kids = _check(joints), _children()
    offsets = np.zeros((sk.NUM_JOINTS, 3))
    for joint in range(1, sk.NUM_JOINTS):
        parent = sk.PARENTS[joint]
        bone = j[:, joint] - j[:, parent]
        if len(kids[parent]) == 1:
            offsets[joint] = sk.RAW_OFFSETS[joint] * np.median(np.linalg.norm(bone, axis=-1))
        else:
            offsets[joint] = np.median(rotations[parent].inv().apply(bone), axis=0)
    return offsets


def global_rotations(joints: np.ndarray) -> list[Rotation]:
    """Per joint, the rotations ``(N,)`` that orient its child bones in each frame (see the module docstring)."""
    j = _check(joints)
    kids, n = _children(), len(j)
    rot: list[Rotation | None] = [None] * sk.NUM_JOINTS
    for joint in range(sk.NUM_JOINTS):            # parents come before their children
        parent = sk.PARENTS[joint]
        base = rot[parent] if parent >= 0 else Rotation.identity(n)
        if not kids[joint]:
            rot[joint] = base
        elif len(kids[joint]) == 1:
            c = kids[joint][0]
            bone = j[:, c] - j[:, joint]
            turned = base.apply(np.tile(sk.RAW_OFFSETS[c], (n, 1)))
            rot[joint] = _smallest_rotation(turned, bone) * base
        else:
            rest = sk.RAW_OFFSETS[kids[joint]]
            rot[joint] = Rotation.concatenate([
                Rotation.align_vectors(_unit(j[f, kids[joint]] - j[f, joint]), rest)[0] for f in range(n)])
    return rot


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _smallest_rotation(a: np.ndarray, b: np.ndarray) -> Rotation:
    """The rotations ``(N,)`` of least angle taking directions ``a`` onto ``b`` (both ``(N, 3)``)."""
    a, b = _unit(a), _unit(b)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis, axis=-1), (a * b).sum(-1)
    angle = np.arctan2(s, c)
    # opposite directions: any axis perpendicular to a
    fallback = np.cross(a, np.where(np.abs(a[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    axis = np.where((s < 1e-12)[:, None], fallback, axis)
    return Rotation.from_rotvec(_unit(axis) * angle[:, None])


def forward_kinematics(root: np.ndarray, rotations: list[Rotation], offsets: np.ndarray) -> np.ndarray:
    """Global joints ``(N, 22, 3)`` of a hierarchy: root positions ``(N, 3)``, per-joint global rotations, rest offsets."""
    out = np.zeros((len(root), sk.NUM_JOINTS, 3))
    out[:, 0] = root
    for joint in range(1, sk.NUM_JOINTS):
        parent = sk.PARENTS[joint]
        out[:, joint] = out[:, parent] + rotations[parent].apply(np.tile(offsets[joint], (len(root), 1)))
    return out


def to_bvh(joints, fps: int = sk.FPS, scale: float = 100.0) -> str:
    """The text of a BVH file for global joints ``(N, 22, 3)`` in metres (``scale`` 100: centimetres in the file)."""
    j = _check(joints)
    if not scale > 0 or not np.isfinite(scale):
        raise ValueError(f"scale: expected a positive number (file units per metre), got {scale!r}")
    if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or fps < 1:
        raise ValueError(f"fps: expected a positive integer (frames per second), got {fps!r}")
    rot = global_rotations(j)
    offsets = rest_offsets(j, rot) * scale
    kids = _children()
    lines = ["HIERARCHY"]

    def joint_block(joint: int, depth: int):
        pad = "  " * depth
        head = "ROOT" if joint == 0 else "JOINT"
        channels = "6 Xposition Yposition Zposition" if joint == 0 else "3"
        lines.append(f"{pad}{head} {sk.JOINT_NAMES[joint]}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {' '.join(f'{v:.6f}' for v in offsets[joint])}")
        lines.append(f"{pad}  CHANNELS {channels} Zrotation Xrotation Yrotation")
        for c in kids[joint]:
            joint_block(c, depth + 1)
        if not kids[joint]:   # an end site along the last bone, a tenth of its length
            tip = 0.1 * offsets[joint]
            lines.append(f"{pad}  End Site")
            lines.append(pad + "  {")
            lines.append(f"{pad}    OFFSET {' '.join(f'{v:.6f}' for v in tip)}")
            lines.append(pad + "  }")
        lines.append(pad + "}")

    joint_block(0, 0)
    order = _depth_first(kids)
    local = [rot[0]] + [rot[sk.PARENTS[k]].inv() * rot[k] for k in range(1, sk.NUM_JOINTS)]
    euler = np.stack([local[k].as_euler(EULER_ORDER, degrees=True) for k in order], 1)   # (N, 22, 3)
    frames = np.concatenate([j[:, 0] * scale, euler.reshape(len(j), -1)], 1)
    lines += ["MOTION", f"Frames: {len(j)}", f"Frame Time: {1.0 / fps:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in frames]
    return "\n".join(lines) + "\n"


def _depth_first(kids: list[list[int]]) -> list[int]:
    """The joints in the order a BVH file lists them (depth first from the root)."""
    order, stack = [], [0]
    while stack:
        joint = stack.pop()
        order.append(joint)
        stack.extend(reversed(kids[joint]))
    return order


def save_bvh(joints, path, fps: int = sk.FPS, scale: float = 100.0) -> Path:
    """Write :func:`to_bvh` to ``path`` (through a temporary file and a rename); returns the path."""
    path = Path(path)
    if path.suffix.lower() != ".bvh":
        raise ValueError(f"path: expected a file name ending in .bvh, got {str(path)!r}")
    return write_text(path, to_bvh(joints, fps=fps, scale=scale))
