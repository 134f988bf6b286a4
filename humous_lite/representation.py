"""HumanML3D's 263-d motion representation, and the paper's lifting function T.

Feature layout of one frame t (``FEATURE_BLOCKS``; R_t is the heading rotation, world -> body,
about +y; p_t^j is joint j in global coordinates):

=========  ====  ==========================================================================
slice      dims  content
=========  ====  ==========================================================================
0          1     root yaw velocity, the *half* angle: asin of the y part of r_{t+1} r_t^-1
1:3        2     root xz velocity R_{t+1} (p_{t+1}^0 - p_t^0)  (the next frame's heading)
3          1     root height y
4:67       63    "ric": joints 1..21 as R_t (p_t^j - (p_t^0.x, 0, p_t^0.z)); y stays absolute
67:193     126   joints 1..21 local rotations from HumanML3D's IK, 6-D (first two matrix columns)
193:259    66    joints 0..21 velocities R_t (p_{t+1}^j - p_t^j)  (the current frame's heading)
259:263    4     foot contacts of joints 7, 10, 8, 11: |p_{t+1} - p_t|^2 < 0.002 m^2
=========  ====  ==========================================================================

A clip of N frames of joints gives N - 1 rows of features (row t needs frame t + 1).

Choices where HumanML3D (or the paper) is ambiguous, all made to reproduce HumanML3D's files:

* **Canonical frame.** Before features are computed the clip is put on the floor (the minimum y
  over all frames and joints becomes 0), its frame-0 root is moved to the xz origin and the whole
  clip is turned so that frame 0 faces +Z. The facing direction there is the cross product of +y with
  ``(p_rhip - p_lhip) + (p_rshoulder - p_lshoulder)``.
* **Heading of the features.** HumanML3D's IK unpacks its facing joints in another order, so the
  heading used for every feature is computed from ``(p_lhip - p_rhip) + (p_rshoulder - p_lshoulder)``
  (the shoulder term dominates, so forward still points the right way on normal poses), smoothed
  with a Gaussian of sigma = 20 frames along time (``mode='nearest'``) and with frame 0 forced to
  the identity. This is a known bug of HumanML3D that the published data keeps; we keep it too so
  that our features are in distribution with real ones (``heading_quirk=False`` gives the intended
  formula; ``smooth_sigma=0`` switches the smoothing off).
* **Retargeting.** HumanML3D retargets every clip to its target skeleton before this step. We do
  not: joints are expected to have the target skeleton's bone lengths already (the synthetic data
  does by construction).
* **Heading sign.** HumanML3D leaves the sign of its heading quaternions free, which corrupts the
  yaw velocity of the frame where a clip's heading passes +-180 degrees relative to its start; we
  fix the sign (``humanml3d_sign_bug=True`` restores the original behaviour).
* **Contacts.** HumanML3D's foot detector takes a height threshold too, but never uses it; the
  velocity threshold 0.002 m^2/frame^2 is the whole rule.

T (``features_to_joints``, Sec. 3.3 of the paper) reads only channels 0..66: it integrates the
root yaw and velocity and rotates the ric positions back to global coordinates. The paper does not
spell T out; it is HumanML3D's ``recover_from_ric``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d

from . import skeleton as sk
from .checks import float_tensor
from .rotations import qbetween, qinv, qmul, qrot, quat_to_cont6d, yaw_matrix, yaw_quat

FEATURE_DIM = 263
FEATURE_BLOCKS: dict[str, slice] = {
    "root_yaw_velocity": slice(0, 1),
    "root_xz_velocity": slice(1, 3),
    "root_height": slice(3, 4),
    "ric_positions": slice(4, 67),
    "rot6d": slice(67, 193),
    "local_velocities": slice(193, 259),
    "foot_contacts": slice(259, 263),
}
CONTACT_THRESHOLD = 0.002  # m^2 per frame^2, i.e. about 0.89 m/s at 20 fps
FPS = sk.FPS


# --------------------------------------------------------------------------- canonical frame
def facing_direction(joints: np.ndarray, quirk: bool = False) -> np.ndarray:
    """Unit horizontal forward direction of each frame from hips and shoulders, ``(..., 22, 3) -> (..., 3)``.

    ``quirk=True`` reproduces the swapped-hip formula HumanML3D's IK uses (see the module docstring).
    """
    r_hip, l_hip, r_sh, l_sh = sk.FACE_JOINTS
    hips = joints[..., r_hip, :] - joints[..., l_hip, :]
    if quirk:
        hips = -hips
    across = hips + (joints[..., r_sh, :] - joints[..., l_sh, :])
    length = np.linalg.norm(across, axis=-1, keepdims=True)
    flat = np.linalg.norm(across[..., [0, 2]], axis=-1)
    if not np.all(flat > 1e-9):  # hips and shoulders coincide or line up vertically: no facing to speak of
        frame = int(np.argwhere(~(flat > 1e-9).reshape(-1))[0][0])
        raise ValueError(f"joints: expected a pose whose hips and shoulders span a horizontal direction, got a "
                         f"degenerate pose (frame {frame}: hips and shoulders at one point, or one above the other)")
    across = across / length
    forward = np.cross(np.array([0.0, 1.0, 0.0]), across)
    return forward / np.linalg.norm(forward, axis=-1, keepdims=True)


@dataclass(frozen=True)
class CanonicalTransform:
    """How a clip was moved into the canonical frame: ``canonical = R_y(-yaw) (p - origin)``.

    ``origin`` is (x, floor_y, z): the frame-0 root position on the floor; ``yaw`` is the frame-0
    heading (radians, 0 = facing +Z). :meth:`apply_inverse` maps canonical joints back.
    """

    yaw: float
    origin: tuple[float, float, float]

    def apply(self, joints: np.ndarray) -> np.ndarray:
        return (np.asarray(joints, dtype=np.float64) - np.array(self.origin)) @ yaw_matrix(self.yaw)

    def apply_inverse(self, joints: np.ndarray) -> np.ndarray:
        return np.asarray(joints, dtype=np.float64) @ yaw_matrix(self.yaw).T + np.array(self.origin)


def canonicalize(joints: np.ndarray, floor: bool = True) -> tuple[np.ndarray, CanonicalTransform]:
    """Put a clip in HumanML3D's canonical frame, ``(N, 22, 3) -> (N, 22, 3)``, and return the transform.

    The lowest joint of the whole clip lands on y = 0 (``floor=True``), the frame-0 root on the xz
    origin, and frame 0 faces +Z.
    """
    joints = _check_joints(joints, "joints")
    floor_y = joints[..., 1].min() if floor else 0.0
    fwd = facing_direction(joints[0])
    yaw = float(np.arctan2(fwd[0], fwd[2]))
    t = CanonicalTransform(yaw=yaw, origin=(float(joints[0, 0, 0]), float(floor_y), float(joints[0, 0, 2])))
    return t.apply(joints), t


# --------------------------------------------------------------------------- joints -> features
def heading_quaternions(joints: np.ndarray, smooth_sigma: float = 20.0, quirk: bool = True) -> np.ndarray:
    """HumanML3D's per-frame heading rotation (world -> body, about +y), ``(N, 22, 3) -> (N, 4)``."""
    forward = facing_direction(joints, quirk=quirk)
    if smooth_sigma > 0:
        forward = gaussian_filter1d(forward, smooth_sigma, axis=0, mode="nearest")
        forward = forward / np.linalg.norm(forward, axis=-1, keepdims=True)
    target = np.broadcast_to(np.array([0.0, 0.0, 1.0]), forward.shape)
    quat = qbetween(forward, target)
    quat[0] = np.array([1.0, 0.0, 0.0, 0.0])  # HumanML3D forces frame 0 to the identity
    return quat


def local_rotations(joints: np.ndarray, root_quat: np.ndarray) -> np.ndarray:
    """HumanML3D's inverse kinematics: per-joint rotation quaternions ``(N, 22, 4)``.

    Each joint's rotation is the swing (no twist) that takes its raw rest direction onto the bone's
    direction, relative to the rotation accumulated along its chain. As in HumanML3D, every chain
    starts from the root rotation, including the two arm chains that branch at spine3 (a quirk), and
    the accumulated rotations mix the world->body root rotation with body->world swings; these
    channels are therefore a deterministic but not very physical function of the positions.
    """
    n = joints.shape[0]
    quat = np.zeros((n, sk.NUM_JOINTS, 4))
    quat[:, 0] = root_quat
    for chain in sk.KINEMATIC_CHAINS:
        acc = root_quat
        for parent, child in zip(chain[:-1], chain[1:]):
            u = np.broadcast_to(sk.RAW_OFFSETS[child], (n, 3))
            v = joints[:, child] - joints[:, parent]
            v = v / np.linalg.norm(v, axis=-1, keepdims=True)
            r_loc = qmul(qinv(acc), qbetween(u, v))
            quat[:, child] = r_loc
            acc = qmul(acc, r_loc)
    return quat


def foot_contacts(joints: np.ndarray, threshold: float = CONTACT_THRESHOLD) -> np.ndarray:
    """Binary contacts of joints 7, 10, 8, 11 (that order), ``(N, 22, 3) -> (N - 1, 4)``."""
    feet = joints[:, list(sk.CONTACT_JOINTS)]
    speed2 = ((feet[1:] - feet[:-1]) ** 2).sum(-1)
    return (speed2 < threshold).astype(np.float64)


def joints_to_features(
    joints: np.ndarray,
    *,
    canonical: bool = True,
    smooth_sigma: float = 20.0,
    heading_quirk: bool = True,
    contact_threshold: float = CONTACT_THRESHOLD,
    heading: np.ndarray | None = None,
    humanml3d_sign_bug: bool = False,
) -> np.ndarray:
    """Global joints to HumanML3D features, ``(N, 22, 3) -> (N - 1, 263)`` (float32).

    Args:
        joints: global positions in metres, y up, 20 fps, at least 2 frames.
        canonical: first move the clip into the canonical frame (:func:`canonicalize`). Turn it off
            only for joints that are canonical already (HumanML3D's ``new_joints``).
        smooth_sigma, heading_quirk: the heading rule (module docstring).
        contact_threshold: squared per-frame displacement under which a foot joint is in contact.
        heading: optional per-frame heading angles ``(N,)`` (radians, world -> body about +y, the
            convention of :func:`root_heading_and_position`) to use instead of the rule; the
            conformance tests use it to check every other channel against real files on its own.
        humanml3d_sign_bug: reproduce HumanML3D's missing quaternion sign fix (see the comment in the
            code); off by default, so that T(joints_to_features(j)) == j for clips that turn around.
    """
    joints = _check_joints(joints, "joints")
    if joints.shape[0] < 2:
        raise ValueError(f"joints: need at least 2 frames to compute velocities, got shape {joints.shape}")
    if canonical:
        joints, _ = canonicalize(joints)
    n = joints.shape[0]
    contacts = foot_contacts(joints, contact_threshold)

    if heading is None:
        r_rot = heading_quaternions(joints, smooth_sigma=smooth_sigma, quirk=heading_quirk)  # (N, 4)
    else:
        heading = np.asarray(heading, dtype=np.float64)
        if heading.shape != (n,):
            raise ValueError(f"heading: expected shape ({n},) (one angle per frame), got {heading.shape}")
        r_rot = yaw_quat(heading)
    rot6d = quat_to_cont6d(local_rotations(joints, r_rot))[:, 1:].reshape(n, -1)  # (N, 126)

    root_vel = qrot(r_rot[1:], joints[1:, 0] - joints[:-1, 0])  # next frame's heading
    # Keep consecutive heading quaternions in one hemisphere. HumanML3D does not (its shortest-arc
    # quaternions always have w >= 0, so q flips sign when the heading passes +-180 degrees), and then
    # asin(y) of the relative rotation has the wrong sign for that one frame: T of such features turns
    # the rest of the clip by twice that frame's yaw step. Only the yaw channel changes; the rotation
    # of every other channel does not depend on the quaternion's sign.
    if not humanml3d_sign_bug:
        flips = np.cumprod(np.where((r_rot[1:] * r_rot[:-1]).sum(-1) < 0, -1.0, 1.0))
        r_rot = r_rot.copy()
        r_rot[1:] *= flips[:, None]
    r_vel = qmul(r_rot[1:], qinv(r_rot[:-1]))
    yaw_vel = np.arcsin(np.clip(r_vel[:, 2:3], -1.0, 1.0))

    centred = joints.copy()
    centred[..., 0] -= joints[:, 0:1, 0]
    centred[..., 2] -= joints[:, 0:1, 2]
    ric = qrot(r_rot[:, None], centred)[:, 1:].reshape(n, -1)  # (N, 63)
    local_vel = qrot(r_rot[:-1, None], joints[1:] - joints[:-1]).reshape(n - 1, -1)  # (N-1, 66)

    feats = np.concatenate(
        [yaw_vel, root_vel[:, [0, 2]], joints[:-1, 0, 1:2], ric[:-1], rot6d[:-1], local_vel, contacts], axis=-1
    )
    return feats.astype(np.float32)


# --------------------------------------------------------------------------- features -> joints (T)
def root_heading_and_position(features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Integrate the root channels: heading angle ``(..., N)`` (radians) and root position ``(..., N, 3)``.

    The stored yaw velocity is a half angle, so the heading of frame t is ``2 * sum_{k<t} x_k[0]``;
    its rotation about +y by that angle maps global to body coordinates, and its inverse (used here)
    maps body to global. The root xz position is the running sum of the previous rows' velocities,
    each turned back into global coordinates with its own frame's heading.
    """
    root_ch = features[..., :4]
    half = torch.cumsum(root_ch[..., 0], dim=-1) - root_ch[..., 0]  # shifted cumulative sum
    heading = 2.0 * half
    c, s = torch.cos(heading), torch.sin(heading)
    # the velocity stored in row t-1 moves the root into frame t
    vel = torch.nn.functional.pad(root_ch[..., :-1, 1:3], (0, 0, 1, 0))
    vx, vz = vel[..., 0], vel[..., 1]
    # rotation about y by -heading: x' = c x - s z, z' = s x + c z
    gx = torch.cumsum(c * vx - s * vz, dim=-1)
    gz = torch.cumsum(s * vx + c * vz, dim=-1)
    root = torch.stack([gx, root_ch[..., 3], gz], dim=-1)
    return heading, root


def features_to_joints(
    features: torch.Tensor,
    yaw0: float | torch.Tensor = 0.0,
    origin_xz: tuple[float, float] | torch.Tensor | None = None,
) -> torch.Tensor:
    """The paper's T (Sec. 3.3): features to global joints, ``(B, N, 263) -> (B, N, 22, 3)``.

    Also accepts ``(N, 263)``. Differentiable; reads channels 0..66 only, so its gradient with respect
    to the rotation, velocity and contact channels is zero. Computes in the dtype of ``features``.

    Args:
        features: *denormalised* HumanML3D features.
        yaw0, origin_xz: optional rigid placement of the result: turn it by ``yaw0`` about +y (radians,
            per batch element or one value) and shift it by ``origin_xz``. With the defaults the output
            is canonical (frame 0 at the xz origin facing +Z). Chaining motions through a scene uses
            these to place each canonical segment.
    """
    if not isinstance(features, torch.Tensor):
        raise TypeError(f"features: expected a torch.Tensor (use features_to_joints_np for arrays), got {type(features).__name__}")
    if features.ndim not in (2, 3) or features.shape[-1] != FEATURE_DIM:
        raise ValueError(f"features: expected shape (B, N, {FEATURE_DIM}) or (N, {FEATURE_DIM}), got {tuple(features.shape)}")
    # the root channels are integrated: one NaN would spread to every later frame
    features = float_tensor(features, "features", f"(B, N, {FEATURE_DIM})", keep_dtype=True)
    # one narrow slice first: every further slice's backward then fills a (..., 67) buffer, not (..., 263)
    features = features[..., :67]
    heading, root = root_heading_and_position(features)
    c, s = torch.cos(heading)[..., None], torch.sin(heading)[..., None]
    ric = features[..., 4:67].reshape(*features.shape[:-1], 21, 3)
    x = c * ric[..., 0] - s * ric[..., 2] + root[..., None, 0]
    z = s * ric[..., 0] + c * ric[..., 2] + root[..., None, 2]
    joints = torch.cat([root[..., None, :], torch.stack([x, ric[..., 1], z], dim=-1)], dim=-2)
    if (isinstance(yaw0, torch.Tensor) or yaw0 != 0.0) or origin_xz is not None:
        joints = place(joints, yaw0, origin_xz)
    return joints


def place(joints: torch.Tensor, yaw: float | torch.Tensor, origin_xz=None) -> torch.Tensor:
    """Turn joints ``(..., N, 22, 3)`` by ``yaw`` about +y (+Z goes to (sin yaw, 0, cos yaw)), then shift in xz."""
    yaw = torch.as_tensor(yaw, dtype=joints.dtype, device=joints.device)
    while yaw.ndim < joints.ndim - 2:
        yaw = yaw[..., None]
    c, s = torch.cos(yaw)[..., None], torch.sin(yaw)[..., None]
    x = c * joints[..., 0] + s * joints[..., 2]
    z = -s * joints[..., 0] + c * joints[..., 2]
    if origin_xz is not None:
        o = torch.as_tensor(origin_xz, dtype=joints.dtype, device=joints.device)
        while o.ndim < joints.ndim - 1:
            o = o[..., None, :]
        x = x + o[..., None, 0]
        z = z + o[..., None, 1]
    return torch.stack([x, joints[..., 1], z], dim=-1)


def features_to_joints_np(features: np.ndarray, **kwargs) -> np.ndarray:
    """Numpy front of :func:`features_to_joints` (computes in float64), ``(..., N, 263) -> (..., N, 22, 3)``."""
    arr = np.asarray(features)
    if arr.ndim not in (2, 3) or arr.shape[-1] != FEATURE_DIM:
        raise ValueError(f"features: expected shape (B, N, {FEATURE_DIM}) or (N, {FEATURE_DIM}), got {arr.shape}")
    with torch.no_grad():
        return features_to_joints(torch.from_numpy(arr.astype(np.float64)), **kwargs).numpy()


# --------------------------------------------------------------------------- normalisation
def block_mean_std(features: np.ndarray | list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Mean and Std the HumanML3D way, ``(263,)`` each, float32.

    The mean is per channel over every frame of every clip; the std is per channel and then replaced
    by its average inside each of the 7 blocks of ``FEATURE_BLOCKS``, so that a block's channels keep
    their relative scale (and the contacts are not blown up where they barely vary).
    """
    data = np.concatenate(features, axis=0) if isinstance(features, (list, tuple)) else np.asarray(features)
    if data.ndim != 2 or data.shape[1] != FEATURE_DIM:
        raise ValueError(f"features: expected (frames, {FEATURE_DIM}) or a list of such arrays, got {data.shape}")
    data = data.astype(np.float64)
    mean = data.mean(axis=0)
    std = data.std(axis=0)
    for sl in FEATURE_BLOCKS.values():
        std[sl] = std[sl].mean()
    return mean.astype(np.float32), std.astype(np.float32)


class Normalizer:
    """z-normalisation with HumanML3D's Mean/Std: ``x_norm = (x - mean) / std``. Works on numpy and torch.

    ``dim``: channels per frame (263; 66 for the absolute twin, ``representation_abs``)."""

    def __init__(self, mean: np.ndarray, std: np.ndarray, dim: int = FEATURE_DIM):
        mean, std = np.asarray(mean, dtype=np.float32), np.asarray(std, dtype=np.float32)
        if mean.shape != (dim,) or std.shape != (dim,):
            raise ValueError(f"mean/std: expected shape ({dim},), got {mean.shape} and {std.shape}")
        if not np.all(std > 0):
            raise ValueError(f"std: every entry must be > 0, got minimum {std.min()}")
        self.mean, self.std, self.dim = mean, std, dim

    def _stats(self, x):
        if isinstance(x, torch.Tensor):
            if not x.is_floating_point():  # the statistics cast to an integer dtype would be truncated
                raise ValueError(f"x: expected float features (..., {self.dim}), got dtype {x.dtype}")
            return (torch.as_tensor(self.mean, dtype=x.dtype, device=x.device),
                    torch.as_tensor(self.std, dtype=x.dtype, device=x.device))
        return self.mean, self.std

    def normalize(self, x):
        mean, std = self._stats(x)
        return (x - mean) / std

    def denormalize(self, x):
        mean, std = self._stats(x)
        return x * std + mean


# --------------------------------------------------------------------------- checks
def _check_joints(joints, name: str) -> np.ndarray:
    kind = np.asarray(joints).dtype
    if kind.kind not in "fiu":
        raise ValueError(f"{name}: expected real positions in metres (N, {sk.NUM_JOINTS}, 3), got dtype {kind}")
    arr = np.asarray(joints, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (sk.NUM_JOINTS, 3):
        raise ValueError(f"{name}: expected shape (N, {sk.NUM_JOINTS}, 3) (frames, joints, xyz), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return arr
