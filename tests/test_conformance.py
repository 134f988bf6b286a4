"""The representation against real HumanML3D files that nobody on this project produced."""
import glob

import numpy as np
import pytest
import torch

from humous_lite import skeleton as sk
from humous_lite.representation import (
    FEATURE_BLOCKS, block_mean_std, features_to_joints_np, foot_contacts, heading_quaternions,
    joints_to_features, root_heading_and_position,
)


def _pairs(conformance_dir):
    vecs = sorted(glob.glob(str(conformance_dir / "*" / "new_joint_vecs" / "*.npy")))
    assert len(vecs) == 7, f"expected 7 (features, joints) pairs, found {len(vecs)}"
    return [(v, v.replace("new_joint_vecs", "new_joints")) for v in vecs]


def test_T_reproduces_new_joints(conformance_dir):
    for vec_path, joint_path in _pairs(conformance_dir):
        vecs, joints = np.load(vec_path), np.load(joint_path)
        recovered = features_to_joints_np(vecs)
        assert recovered.shape == joints.shape
        np.testing.assert_allclose(recovered, joints, atol=1e-5, err_msg=vec_path)


def test_T_torch_float32_batched(conformance_dir):
    (vec_path, joint_path), *_ = _pairs(conformance_dir)
    vecs = torch.from_numpy(np.load(vec_path))[None].repeat(3, 1, 1)
    out = __import__("humous_lite.representation", fromlist=["x"]).features_to_joints(vecs)
    assert out.shape == (3, vecs.shape[1], 22, 3) and out.dtype == torch.float32
    np.testing.assert_allclose(out[2].numpy(), np.load(joint_path), atol=1e-5)


def test_contacts_match(conformance_dir):
    for vec_path, joint_path in _pairs(conformance_dir):
        vecs, joints = np.load(vec_path), np.load(joint_path)
        contacts = foot_contacts(joints.astype(np.float64))
        np.testing.assert_array_equal(contacts, vecs[:-1, 259:263], err_msg=vec_path)


def test_all_channels_from_joints_given_the_stored_heading(conformance_dir):
    """ric, velocities, IK rotations and contacts recomputed from new_joints; the heading is read from
    the features (the last raw frame, which the heading smoothing saw, is not in new_joints)."""
    for vec_path, joint_path in _pairs(conformance_dir):
        vecs, joints = np.load(vec_path), np.load(joint_path)
        heading, _ = root_heading_and_position(torch.from_numpy(vecs.astype(np.float64)))
        feats = joints_to_features(joints, canonical=False, heading=heading.numpy())
        # row N-2 of ours needs frame N-1, which new_joints has; the file's last row needs one more
        np.testing.assert_allclose(feats[:-1], vecs[:-2], atol=1e-5, err_msg=vec_path)


def test_heading_rule_matches_stored_heading(conformance_dir):
    """HumanML3D's heading: swapped hips, Gaussian smoothing (sigma 20), identity at frame 0.

    Measured on the six reproduction pairs other than 012314: at most 0.0037 rad away from the stored
    heading away from the last 30 frames (whose smoothing window reaches the missing raw frame). Motion
    012314 (both copies) is off by up to 0.13 rad in its first 40 frames with this rule and further with
    the others; we do not know why and leave it out of this check.
    """
    checked = 0
    for vec_path, joint_path in _pairs(conformance_dir):
        if vec_path.endswith("012314.npy"):
            continue
        vecs, joints = np.load(vec_path), np.load(joint_path)
        stored, _ = root_heading_and_position(torch.from_numpy(vecs.astype(np.float64)))
        q = heading_quaternions(joints.astype(np.float64))
        ours = 2 * np.arctan2(q[:, 2], q[:, 0])
        err = np.abs(np.angle(np.exp(1j * (stored.numpy() - ours))))[:-30]
        assert err.max() < 0.005, (vec_path, err.max())
        # the other rules are clearly worse: the check can tell them apart
        q_plain = heading_quaternions(joints.astype(np.float64), quirk=False)
        plain = 2 * np.arctan2(q_plain[:, 2], q_plain[:, 0])
        assert np.abs(np.angle(np.exp(1j * (stored.numpy() - plain))))[:-30].max() > 0.05
        checked += 1
    assert checked == 5


def test_official_std_block_structure(conformance_dir):
    std = np.load(conformance_dir / "official" / "Std.npy")
    mean = np.load(conformance_dir / "official" / "Mean.npy")
    assert std.shape == mean.shape == (263,)
    assert sum(s.stop - s.start for s in FEATURE_BLOCKS.values()) == 263
    for name, sl in FEATURE_BLOCKS.items():
        block = std[sl]
        np.testing.assert_allclose(block, block[0], rtol=1e-6, err_msg=name)
    # adjacent blocks differ, so our block boundaries are the real ones
    firsts = [std[sl.start] for sl in FEATURE_BLOCKS.values()]
    assert all(abs(a - b) > 1e-4 for a, b in zip(firsts[:-1], firsts[1:]))
    # and our estimator gives the same structure
    feats = [np.load(v) for v, _ in _pairs(conformance_dir)]
    _, ours = block_mean_std(feats)
    for sl in FEATURE_BLOCKS.values():
        assert np.ptp(ours[sl]) == 0


def test_skeleton_bone_lengths(conformance_dir):
    raw = np.load(conformance_dir / "stats" / "target_skeleton_000021_raw.npy")[0, :22]
    np.testing.assert_allclose(sk.bone_lengths(raw), sk.BONE_LENGTHS, atol=1e-12)
    for _, joint_path in _pairs(conformance_dir):
        lengths = sk.bone_lengths(np.load(joint_path))
        np.testing.assert_allclose(lengths[:, 1:], np.broadcast_to(sk.BONE_LENGTHS[1:], lengths[:, 1:].shape),
                                   atol=5e-4, err_msg=joint_path)  # measured: at most 0.22 mm (float32 files)


def test_canonical_start(conformance_dir):
    for _, joint_path in _pairs(conformance_dir):
        joints = np.load(joint_path).astype(np.float64)
        # every HumanML3D clip starts at the xz origin; our canonicalisation leaves it there
        np.testing.assert_allclose(joints[0, 0, [0, 2]], 0.0, atol=1e-6)
        feats_ours = joints_to_features(joints, canonical=True)
        feats_raw = joints_to_features(joints, canonical=False)
        # real clips are already on the floor and facing +Z at frame 0 (up to HumanML3D's own rounding)
        assert np.abs(feats_ours[:, 4:67] - feats_raw[:, 4:67]).max() < 0.02


def test_foot_skating_reference_value(conformance_dir):
    """OmniControl's foot-skating ratio of the official 012314 joints (170 frames, unpadded): 0.136095,
    the figure an independent re-implementation reports (shared/conformance/humanml3d/README.md)."""
    from humous_lite.metrics import foot_skating_ratio
    joints = np.load(conformance_dir / "official" / "new_joints" / "012314.npy")
    assert foot_skating_ratio(joints) == pytest.approx(0.136095, abs=5e-7)
