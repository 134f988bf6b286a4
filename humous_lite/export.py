"""Motion export: global joints to a BVH file or an animated glTF skeleton that Blender or three.js plays.

    joints (N, 22, 3) --IK (rotations from bone directions)--> root position + 23 local rotations per frame
                      --Euler ZXY, degrees--> BVH (HIERARCHY from the skeleton, MOTION at 20 fps)
                      --quaternions--> glTF 2.0 binary (.glb): one node per joint, a line mesh per bone

The hierarchy is HumanML3D's tree (``skeleton.PARENTS``) plus a helper joint ``spine_base`` on the pelvis
(:func:`rest_offsets`). Each bone's length is the clip's own median, so forward kinematics of the file gives
back the input where the clip's skeleton is rigid, and within its bone-length wobble otherwise.
IK: a joint with several children (pelvis, spine3) takes the rotation that best maps their rest directions
onto the current ones (Kabsch, scipy's ``Rotation.align_vectors``); a joint with one child the smallest
rotation that turns its bone onto the current one (a bone's twist is not in the positions, so none is
invented); leaves carry none. HumanML3D's own rotation channels are not used: their IK mixes frames
(``representation.local_rotations``) and does not give back the positions through a BVH hierarchy.
"""
from __future__ import annotations

import numbers
import os
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from . import skeleton as sk
from .atomic import atomic_path, write_text
from .checks import as_int
from .representation import facing_direction

EULER_ORDER = "ZXY"   # the most common BVH channel order (CMU, Mixamo), intrinsic

#: the file's joints: HumanML3D's 22, and "spine_base" at the pelvis between it and spine1 (see rest_offsets)
NAMES: tuple[str, ...] = sk.JOINT_NAMES + ("spine_base",)
SPINE_BASE = len(sk.JOINT_NAMES)
PARENTS: tuple[int, ...] = tuple(SPINE_BASE if j == 3 else p for j, p in enumerate(sk.PARENTS)) + (0,)
_REST_DIRECTIONS = np.concatenate([sk.RAW_OFFSETS, np.zeros((1, 3))])

#: the largest coordinate (metres) a motion, a hint or a path may have: 10 km, beyond any scene
MAX_METRES = 1e4
MAX_SCALE = 1e6     # file units per metre (1e3: millimetres)
MAX_FPS = 1000
_KINDS = {"c": "complex numbers", "b": "booleans", "U": "text", "S": "bytes", "O": "objects", "M": "dates", "m": "time spans"}


def short_repr(value, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def real_array(x, name: str, expected: str) -> np.ndarray:
    """``x`` as a float64 array; complex, boolean, text and object values are refused (a cast would drop or invent)."""
    if x is None:
        raise ValueError(f"{name}: expected {expected}, got None")
    if hasattr(x, "detach"):  # a torch tensor, on any device, with or without grad
        x = x.detach().cpu()
        x = x.numpy() if x.is_complex() or not x.is_floating_point() else x.double().numpy()
    try:
        a = np.asarray(x)
    except (ValueError, TypeError):
        raise ValueError(f"{name}: expected {expected}, got {short_repr(x)}") from None
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{name}: expected {expected} as real numbers, got {_KINDS.get(a.dtype.kind, 'values')} "
                         f"(dtype {a.dtype})")
    return a.astype(np.float64)


def check_metres(a: np.ndarray, name: str) -> np.ndarray:
    """``a`` when every value is finite and within :data:`MAX_METRES` of the origin."""
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: contains NaN or infinite values")
    if a.size and np.abs(a).max() > MAX_METRES:
        raise ValueError(f"{name}: expected positions in metres within {MAX_METRES:g} m of the origin, got a "
                         f"coordinate of {np.abs(a).max():.3g} (centimetres or millimetres? divide first)")
    return a


def output_path(path, suffixes: tuple[str, ...], name: str = "path") -> Path:
    """``path`` as a ``Path`` a file can be written to: one of ``suffixes``, not a folder, no file above it."""
    want = " or ".join(suffixes)
    if not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"{name}: expected a file name ending in {want}, got {type(path).__name__} {short_repr(path)}")
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise ValueError(f"{name}: expected a file name ending in {want}, got {str(p)!r}")
    if p.is_dir():
        raise ValueError(f"{name}: expected a file name ending in {want}, got {str(p)!r}, which is a folder")
    for parent in p.parents:
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise ValueError(f"{name}: expected a file in a folder, got {str(p)!r}, whose parent {str(parent)!r} "
                                 f"is a file")
            break
    return p


def _children() -> list[list[int]]:
    return [[c for c, p in enumerate(PARENTS) if p == j] for j in range(len(NAMES))]


def _check(joints) -> np.ndarray:
    j = real_array(joints, "joints", f"global positions (N >= 1, {sk.NUM_JOINTS}, 3) in metres")
    if j.ndim != 3 or j.shape[1:] != (sk.NUM_JOINTS, 3) or len(j) < 1:
        raise ValueError(f"joints: expected global positions (N >= 1, {sk.NUM_JOINTS}, 3) in metres, got shape {j.shape}")
    check_metres(j, "joints")
    bones = np.linalg.norm(j[:, 1:] - j[:, list(sk.PARENTS[1:])], axis=-1)
    if (bones < 1e-6).any():
        raise ValueError("joints: a bone has zero length (a joint sits on its parent): no rotation can be read from it")
    return np.concatenate([j, j[:, :1]], 1)      # spine_base sits on the pelvis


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


def _pelvis(j: np.ndarray) -> Rotation:
    """The pelvis from its two hips alone, with the clip's frame 0 as the rest pose, turned to face the way
    frame 0 faces (for a canonical clip, +Z: then frame 0's pelvis rotation is the identity)."""
    fwd = facing_direction(j[0, : sk.NUM_JOINTS])
    start = Rotation.from_rotvec([0.0, np.arctan2(fwd[0], fwd[2]), 0.0])
    hips = j[:, 1:3] - j[:, :1]
    rest = start.inv().apply(hips[0])
    return Rotation.concatenate([Rotation.align_vectors(hips[f], rest)[0] for f in range(len(j))])


def global_rotations(joints: np.ndarray) -> list[Rotation]:
    """Per joint of :data:`NAMES`, the rotations ``(N,)`` that orient its child bones in each frame."""
    return _global_rotations(_check(joints))


def _global_rotations(j: np.ndarray) -> list[Rotation]:
    kids, n = _children(), len(j)
    rot: list[Rotation | None] = [None] * len(NAMES)
    rot[0] = _pelvis(j)
    for joint in _depth_first(kids)[1:]:             # parents before children
        base = rot[PARENTS[joint]]
        if not kids[joint]:
            rot[joint] = base
        elif len(kids[joint]) == 1:
            c = kids[joint][0]
            turned = base.apply(np.tile(_REST_DIRECTIONS[c], (n, 1)))
            rot[joint] = _smallest_rotation(turned, j[:, c] - j[:, joint]) * base
        else:
            rest = _REST_DIRECTIONS[kids[joint]]
            rot[joint] = Rotation.concatenate([
                Rotation.align_vectors(_unit(j[f, kids[joint]] - j[f, joint]), rest)[0] for f in range(n)])
    return rot


def rest_offsets(joints: np.ndarray, rotations: list[Rotation]) -> np.ndarray:
    """The rest pose of the clip ``(23, 3)``: each joint's offset in its parent's frame.

    Below a joint with one child, HumanML3D's rest direction times the clip's median bone length (the IK
    turns that direction onto the bone exactly). Below a joint with several children (the hips below the
    pelvis, neck and collars below spine3), the median of the bone in the parent's frame: the children of
    one rigid body do not sit on HumanML3D's idealised axes. ``spine_base`` sits on the pelvis and turns the
    spine on its own, because a motion's spine may turn apart from its hips (the synthetic generator's
    does), which no single pelvis rotation could follow."""
    return _rest_offsets(_check(joints), rotations)


def _rest_offsets(j: np.ndarray, rotations: list[Rotation]) -> np.ndarray:
    kids = _children()
    offsets = np.zeros((len(NAMES), 3))
    for joint in range(1, len(NAMES)):
        parent = PARENTS[joint]
        bone = j[:, joint] - j[:, parent]
        if joint == SPINE_BASE:
            continue
        if len(kids[parent]) == 1:
            offsets[joint] = _REST_DIRECTIONS[joint] * np.median(np.linalg.norm(bone, axis=-1))
        else:
            offsets[joint] = np.median(rotations[parent].inv().apply(bone), axis=0)
    return offsets


def forward_kinematics(root: np.ndarray, rotations: list[Rotation], offsets: np.ndarray) -> np.ndarray:
    """Global joints ``(N, 23, 3)`` of the file's hierarchy: root positions ``(N, 3)``, per-joint global
    rotations, rest offsets ``(23, 3)``. The first 22 are HumanML3D's joints."""
    out = np.zeros((len(root), len(NAMES), 3))
    out[:, 0] = root
    for joint in _depth_first(_children())[1:]:
        parent = PARENTS[joint]
        out[:, joint] = out[:, parent] + rotations[parent].apply(np.tile(offsets[joint], (len(root), 1)))
    return out


def _solve(joints) -> tuple[np.ndarray, np.ndarray, list[Rotation]]:
    """Validated joints ``(N, 23, 3)``, the rest offsets ``(23, 3)`` and each joint's local rotations ``(N,)``."""
    j = _check(joints)
    rot = _global_rotations(j)
    local = [rot[0]] + [rot[PARENTS[k]].inv() * rot[k] for k in range(1, len(NAMES))]
    return j, _rest_offsets(j, rot), local


def to_bvh(joints, fps: int = sk.FPS, scale: float = 100.0) -> str:
    """The text of a BVH file for global joints ``(N, 22, 3)`` in metres (``scale`` 100: centimetres in the file)."""
    _check_scale(scale)
    fps = _check_fps(fps)
    j, offsets, local = _solve(joints)
    offsets = offsets * scale
    kids = _children()
    lines = ["HIERARCHY"]

    def joint_block(joint: int, depth: int):
        pad = "  " * depth
        head = "ROOT" if joint == 0 else "JOINT"
        channels = "6 Xposition Yposition Zposition" if joint == 0 else "3"
        lines.append(f"{pad}{head} {NAMES[joint]}")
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
    euler = np.stack([local[k].as_euler(EULER_ORDER, degrees=True) for k in order], 1)   # (N, 23, 3)
    frames = np.concatenate([j[:, 0] * scale, euler.reshape(len(j), -1)], 1)
    lines += ["MOTION", f"Frames: {len(j)}", f"Frame Time: {1.0 / fps:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in frames]
    return "\n".join(lines) + "\n"


def _check_scale(scale):
    if isinstance(scale, (bool, np.bool_)) or not isinstance(scale, numbers.Real) or not 0 < scale <= MAX_SCALE:
        raise ValueError(f"scale: expected a positive number (file units per metre) of at most {MAX_SCALE:g}, "
                         f"got {short_repr(scale)}")


def _check_fps(fps) -> int:
    fps = as_int(fps, "fps", minimum=1)
    if fps > MAX_FPS:
        raise ValueError(f"fps: expected at most {MAX_FPS} frames per second, got {fps}")
    return fps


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
    path = output_path(path, (".bvh",))
    return write_text(path, to_bvh(joints, fps=fps, scale=scale))


def save_glb(joints, path, fps: int = sk.FPS) -> Path:
    """Write global joints ``(N, 22, 3)`` (metres) as an animated skeleton in glTF 2.0 binary (``.glb``).

    One node per joint of :data:`NAMES`, translated by its rest offset; each node carries a line mesh of its
    bones (so the skeleton is visible in any glTF viewer) and an animation channel of its rotation, the root
    one of its translation too, sampled at ``fps`` with linear interpolation."""
    import pygltflib as g  # optional: glTF export only

    path = output_path(path, (".glb",))
    fps = _check_fps(fps)
    j, offsets, local = _solve(joints)
    kids, n = _children(), len(j)
    blob, views, accessors = bytearray(), [], []

    def add(array: np.ndarray, kind: str, target=None, minmax: bool = False) -> int:
        data = np.ascontiguousarray(array, dtype=np.float32 if array.dtype.kind == "f" else np.uint16)
        while len(blob) % 4:
            blob.append(0)
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=data.nbytes, target=target))
        blob.extend(data.tobytes())
        ctype = g.FLOAT if data.dtype == np.float32 else g.UNSIGNED_SHORT
        extra = dict(min=np.atleast_1d(data.min(0)).tolist(), max=np.atleast_1d(data.max(0)).tolist()) if minmax else {}
        accessors.append(g.Accessor(bufferView=len(views) - 1, componentType=ctype, count=len(data), type=kind, **extra))
        return len(accessors) - 1

    nodes, meshes = [], []
    for joint in range(len(NAMES)):
        node = g.Node(name=NAMES[joint], children=kids[joint], translation=offsets[joint].tolist(),
                      rotation=local[joint][0].as_quat().tolist())
        if kids[joint]:
            ends = np.concatenate([np.zeros((1, 3)), offsets[kids[joint]]])
            pairs = np.array([[0, k + 1] for k in range(len(kids[joint]))], dtype=np.uint16).reshape(-1)
            pos = add(ends, g.VEC3, g.ARRAY_BUFFER, minmax=True)
            idx = add(pairs, g.SCALAR, g.ELEMENT_ARRAY_BUFFER)
            meshes.append(g.Mesh(primitives=[g.Primitive(attributes=g.Attributes(POSITION=pos), indices=idx, mode=g.LINES)]))
            node.mesh = len(meshes) - 1
        nodes.append(node)
    nodes[0].translation = j[0, 0].tolist()
    times = add(np.arange(n, dtype=np.float64) / fps, g.SCALAR, minmax=True)
    samplers, channels = [], []
    for joint in range(len(NAMES)):
        samplers.append(g.AnimationSampler(input=times, output=add(local[joint].as_quat(), g.VEC4), interpolation="LINEAR"))
        channels.append(g.AnimationChannel(sampler=len(samplers) - 1, target=g.AnimationChannelTarget(node=joint, path="rotation")))
    samplers.append(g.AnimationSampler(input=times, output=add(j[:, 0], g.VEC3), interpolation="LINEAR"))
    channels.append(g.AnimationChannel(sampler=len(samplers) - 1, target=g.AnimationChannelTarget(node=0, path="translation")))
    gltf = g.GLTF2(asset=g.Asset(generator="humous_lite.export"), scene=0, scenes=[g.Scene(nodes=[0])], nodes=nodes,
                   meshes=meshes, accessors=accessors, bufferViews=views, buffers=[g.Buffer(byteLength=len(blob))],
                   animations=[g.Animation(name="motion", samplers=samplers, channels=channels)])
    gltf.set_binary_blob(bytes(blob))
    with atomic_path(path) as tmp:
        gltf.save_binary(str(tmp))
    return path
