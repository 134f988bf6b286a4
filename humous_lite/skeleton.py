"""The 22-joint HumanML3D skeleton (the SMPL body joints, without hands).

Conventions (HumanML3D's): metres, y up; a body in its canonical frame faces +Z and its
left side is +X (so x = left, y = up, z = forward is right-handed).

Everything here is plain data. ``OFFSETS`` are HumanML3D's *raw offset directions* scaled by the
bone lengths of its target skeleton: motion ``000021`` frame 0, which HumanML3D retargets every
clip to (``t2m_tgt_skel_id``). The lengths below were read from that file (first 22 of its 52
SMPL-H joints) and are checked against it, and against the bone lengths inside real
``new_joints`` files, in ``tests/test_conformance.py``.

Note that the raw directions are only the rest directions that HumanML3D's inverse kinematics
measures rotations against; arms point down (an A-pose with straight arms) and the foot bone is
horizontal. They are not what a standing person looks like (see ``data.synthetic`` for that).
"""
from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
    "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)
NUM_JOINTS = 22
FPS = 20  # HumanML3D's frame rate (every clip is resampled to it)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}

#: parent of every joint, -1 for the root (pelvis)
PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)

#: HumanML3D's kinematic chains: right leg, left leg, spine, right arm, left arm
KINEMATIC_CHAINS: tuple[tuple[int, ...], ...] = (
    (0, 2, 5, 8, 11),
    (0, 1, 4, 7, 10),
    (0, 3, 6, 9, 12, 15),
    (9, 14, 17, 19, 21),
    (9, 13, 16, 18, 20),
)

#: HumanML3D's ``t2m_raw_offsets``: unit rest direction of each bone (child minus parent)
RAW_OFFSETS = np.array(
    [[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0], [0, 1, 0], [0, -1, 0],
     [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1],
     [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0]],
    dtype=np.float64,
)

#: bone length (metres) of joint j to its parent, read from 000021 frame 0; 0 for the root
BONE_LENGTHS = np.array(
    [0.0, 0.10310017706385351, 0.10986772134327503, 0.1316027238373604, 0.39358922205341546,
     0.39012611420690035, 0.14316382829810034, 0.43221494734861704, 0.425707549896926,
     0.05736213445404297, 0.1433810929548514, 0.14954088309974603, 0.21934939678274973,
     0.13745014303536707, 0.14336077358220595, 0.10310870563035504, 0.13155772644582045,
     0.12300327941920539, 0.2569246385619731, 0.26313227185671656, 0.26601048642827235,
     0.2697176351599231],
    dtype=np.float64,
)

#: offsets of the target skeleton, ``(22, 3)``: direction x length
OFFSETS = RAW_OFFSETS * BONE_LENGTHS[:, None]

#: left and right foot joints used for contacts, ``[ankle, foot]`` each (HumanML3D's fid_l / fid_r)
FOOT_LEFT: tuple[int, int] = (7, 10)
FOOT_RIGHT: tuple[int, int] = (8, 11)
#: order of the four contact channels 259..262 of the feature vector
CONTACT_JOINTS: tuple[int, int, int, int] = (7, 10, 8, 11)
#: toe joints used by the foot-skating metric (OmniControl / GMD)
TOE_JOINTS: tuple[int, int] = (10, 11)

#: HumanML3D's ``face_joint_indx``: right hip, left hip, right shoulder, left shoulder
FACE_JOINTS: tuple[int, int, int, int] = (2, 1, 17, 16)

#: the joints a user may constrain (OmniControl's evaluation protocol)
CONTROLLABLE_JOINTS: tuple[int, ...] = (0, 10, 11, 15, 20, 21)
CONTROLLABLE_NAMES: dict[int, str] = {
    0: "pelvis", 10: "left foot", 11: "right foot", 15: "head", 20: "left wrist", 21: "right wrist",
}

#: left/right pairs, for mirroring motions (HumanML3D swaps these chains and negates x)
LEFT_JOINTS: tuple[int, ...] = (1, 4, 7, 10, 13, 16, 18, 20)
RIGHT_JOINTS: tuple[int, ...] = (2, 5, 8, 11, 14, 17, 19, 21)


def mirror_permutation() -> np.ndarray:
    """Index array that swaps left and right joints, ``(22,)``."""
    perm = np.arange(NUM_JOINTS)
    perm[list(LEFT_JOINTS)] = RIGHT_JOINTS
    perm[list(RIGHT_JOINTS)] = LEFT_JOINTS
    return perm


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """Bone lengths of every frame, ``(..., 22, 3) -> (..., 22)``; 0 for the root."""
    joints = np.asarray(joints)
    parents = np.array(PARENTS)
    parents[0] = 0
    return np.linalg.norm(joints - joints[..., parents, :], axis=-1)


def children(joint: int) -> list[int]:
    """Direct children of ``joint``."""
    return [j for j, p in enumerate(PARENTS) if p == joint]


def retarget(joints: np.ndarray) -> np.ndarray:
    """Give joints ``(N, 22, 3)`` the target skeleton's bone lengths, keeping the root and every bone's
    direction (forward kinematics along the chains). HumanML3D retargets through IK and FK with the
    target offsets, which keeps the same directions; it also rescales the root path by the ratio of leg
    lengths, which is not needed here since the input's legs are the target's up to left/right."""
    j = np.asarray(joints, dtype=np.float64)
    out = np.empty_like(j)
    out[:, 0] = j[:, 0]
    for child in range(1, NUM_JOINTS):  # parents always come before their children
        parent = PARENTS[child]
        d = j[:, child] - j[:, parent]
        out[:, child] = out[:, parent] + BONE_LENGTHS[child] * d / np.linalg.norm(d, axis=-1, keepdims=True)
    return out
