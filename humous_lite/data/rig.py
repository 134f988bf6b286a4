"""A procedural body rig: per-frame controls in, 22 global joints with exact bone lengths out.

Every joint is placed as ``parent + bone_length * unit_direction``, so bone lengths equal the
HumanML3D target skeleton's (``skeleton.BONE_LENGTHS``) to floating-point precision whatever the
controls ask for. Legs and arms are solved with analytic two-bone IK; when a target is out of reach
the limb stretches straight towards it (and the foot misses its target, which the generator avoids
by lowering the pelvis, see ``synthetic``).

Body frame: x = left, y = up, z = forward (HumanML3D's canonical frame, facing +Z).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import skeleton as sk
from ..rotations import yaw_matrix

L = sk.BONE_LENGTHS


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# rest directions of a standing person, body frame (read off real HumanML3D poses, symmetrised)
HIP_DIR = {1: _unit(np.array([0.62, -0.78, 0.02])), 2: _unit(np.array([-0.62, -0.78, 0.02]))}
SPINE_DIR = {3: _unit(np.array([0.0, 0.94, -0.30])), 6: _unit(np.array([0.0, 0.93, 0.25])),
             9: _unit(np.array([0.0, 0.60, 0.80])), 12: _unit(np.array([0.0, 0.95, 0.28])),
             15: _unit(np.array([0.0, 0.85, 0.52]))}
SPINE_LEAN_SHARE = {3: 0.3, 6: 0.65, 9: 1.0, 12: 1.0, 15: 0.6}  # how much of the lean each bone takes
COLLAR_DIR = {13: _unit(np.array([0.45, 0.88, 0.12])), 14: _unit(np.array([-0.45, 0.88, 0.12]))}
SHOULDER_DIR = {16: _unit(np.array([0.95, -0.10, 0.25])), 17: _unit(np.array([-0.95, -0.10, 0.25]))}

LEG_IDS = {0: (1, 4, 7, 10), 1: (2, 5, 8, 11)}       # side 0 = left, 1 = right: hip, knee, ankle, foot
ARM_IDS = {0: (16, 18, 20), 1: (17, 19, 21)}          # shoulder, elbow, wrist
LEG_REACH = {s: L[LEG_IDS[s][1]] + L[LEG_IDS[s][2]] for s in (0, 1)}
ARM_REACH = {s: L[ARM_IDS[s][1]] + L[ARM_IDS[s][2]] for s in (0, 1)}


def rot_x(a: np.ndarray) -> np.ndarray:
    """Rotation about +x by ``a`` (positive tips +y towards +z, i.e. a forward lean), ``(N,) -> (N, 3, 3)``."""
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_z(a: np.ndarray) -> np.ndarray:
    """Rotation about +z by ``a`` (positive tips +y towards -x, a bend to the body's right)."""
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def two_bone_ik(start: np.ndarray, target: np.ndarray, l1: float, l2: float, pole: np.ndarray):
    """Analytic two-bone IK, vectorised over frames.

    Args:
        start: ``(N, 3)`` root of the limb (hip or shoulder); target: ``(N, 3)`` wanted end (ankle, wrist).
        l1, l2: bone lengths; pole: ``(N, 3)`` direction the middle joint (knee, elbow) should bend towards.
    Returns:
        ``(mid, end)``, each ``(N, 3)``, with ``|mid - start| = l1`` and ``|end - mid| = l2`` exactly.
        ``end`` equals ``target`` whenever the target is within reach.
    """
    d_vec = target - start
    d = np.linalg.norm(d_vec, axis=-1, keepdims=True)
    u = d_vec / np.maximum(d, 1e-9)
    d = np.clip(d, abs(l1 - l2) + 1e-6, l1 + l2 - 1e-9)
    n = pole - (pole * u).sum(-1, keepdims=True) * u
    n_norm = np.linalg.norm(n, axis=-1, keepdims=True)
    # a pole parallel to the limb gives no bending plane: fall back to any perpendicular direction
    fallback = _unit(np.cross(u, np.array([1.0, 0.0, 0.0])) + 1e-6)
    n = np.where(n_norm > 1e-6, n / np.maximum(n_norm, 1e-12), fallback)
    a = (l1 ** 2 - l2 ** 2 + d ** 2) / (2 * d)
    h = np.sqrt(np.maximum(l1 ** 2 - a ** 2, 0.0))
    mid = start + a * u + h * n
    end = mid + l2 * _unit(start + d * u - mid)
    return mid, end


@dataclass
class RigControls:
    """Per-frame controls of the rig (N frames). Angles in radians, positions in metres (global).

    root: ``(N, 3)`` pelvis position; yaw: ``(N,)`` body heading (0 faces +Z); lean, side_bend,
    twist: ``(N,)`` upper-body forward lean, sideways bend, and yaw relative to the pelvis;
    ankle: ``(N, 2, 3)`` ankle targets (left, right); foot_yaw, foot_pitch: ``(N, 2)`` direction of the
    foot bone (pitch > 0 points the toe down); wrist_rel: ``(N, 2, 3)`` wrist targets relative to the
    shoulder in the upper body's heading frame; wrist_world: ``(N, 2, 3)`` global wrist targets mixed in
    with weight ``world_weight (N, 2)``; elbow_pole: ``(N, 2, 3)`` elbow bend direction, body frame.
    """

    root: np.ndarray
    yaw: np.ndarray
    lean: np.ndarray
    side_bend: np.ndarray
    twist: np.ndarray
    ankle: np.ndarray
    foot_yaw: np.ndarray
    foot_pitch: np.ndarray
    wrist_rel: np.ndarray
    wrist_world: np.ndarray
    world_weight: np.ndarray
    elbow_pole: np.ndarray


def hip_positions(root: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Hip joint positions ``(N, 2, 3)`` (left, right) for a pelvis at ``root`` facing ``yaw``."""
    r = yaw_matrix(yaw)
    return np.stack([root + L[j] * (r @ HIP_DIR[j]) for j in (1, 2)], axis=1)


def pose(c: RigControls) -> np.ndarray:
    """Global joints ``(N, 22, 3)`` of the controls."""
    n = c.root.shape[0]
    joints = np.zeros((n, sk.NUM_JOINTS, 3))
    joints[:, 0] = c.root
    r_upper = yaw_matrix(c.yaw + c.twist) @ rot_z(c.side_bend)
    hips = hip_positions(c.root, c.yaw)
    joints[:, 1], joints[:, 2] = hips[:, 0], hips[:, 1]

    # spine: each bone takes a share of the lean (and of the twist and side bend)
    for j in (3, 6, 9, 12, 15):
        share = SPINE_LEAN_SHARE[j]
        r = yaw_matrix(c.yaw + share * c.twist) @ rot_z(share * c.side_bend) @ rot_x(share * c.lean)
        joints[:, j] = joints[:, sk.PARENTS[j]] + L[j] * (r @ SPINE_DIR[j])
    r_chest = r_upper @ rot_x(c.lean)
    for j in (13, 14):
        joints[:, j] = joints[:, 9] + L[j] * (r_chest @ COLLAR_DIR[j])
    for j in (16, 17):
        joints[:, j] = joints[:, sk.PARENTS[j]] + L[j] * (r_chest @ SHOULDER_DIR[j])

    # arms: two-bone IK towards a mix of a body-relative and a global wrist target
    r_arm = yaw_matrix(c.yaw + c.twist)
    for side, (sh, el, wr) in ARM_IDS.items():
        rel = joints[:, sh] + np.einsum("nij,nj->ni", r_arm, c.wrist_rel[:, side])
        w = c.world_weight[:, side, None]
        target = (1 - w) * rel + w * c.wrist_world[:, side]
        pole = np.einsum("nij,nj->ni", r_arm, c.elbow_pole[:, side])
        joints[:, el], joints[:, wr] = two_bone_ik(joints[:, sh], target, L[el], L[wr], pole)

    # legs: knees bend towards where the foot points
    for side, (hip, knee, ankle, foot) in LEG_IDS.items():
        fy, fp = c.foot_yaw[:, side], c.foot_pitch[:, side]
        fwd = np.stack([np.sin(fy), np.zeros_like(fy), np.cos(fy)], -1)
        joints[:, knee], joints[:, ankle] = two_bone_ik(joints[:, hip], c.ankle[:, side], L[knee], L[ankle], fwd)
        toe_dir = np.stack([np.sin(fy) * np.cos(fp), -np.sin(fp), np.cos(fy) * np.cos(fp)], -1)
        joints[:, foot] = joints[:, ankle] + L[foot] * toe_dir
    return joints
