"""Representation: shapes, errors, gradients and properties on synthetic motions (no real data needed)."""
import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st

from humous_lite import skeleton as sk
from humous_lite.data.synthetic import PROGRAMS, generate_motion
from humous_lite.representation import (
    FEATURE_BLOCKS, Normalizer, block_mean_std, canonicalize, features_to_joints, features_to_joints_np,
    joints_to_features,
)
from humous_lite.rotations import yaw_matrix

motion_index = st.integers(min_value=0, max_value=10_000)


def _motion(i):
    return generate_motion(123, i).joints


def test_block_layout():
    assert [s.stop - s.start for s in FEATURE_BLOCKS.values()] == [1, 2, 1, 63, 126, 66, 4]
    assert FEATURE_BLOCKS["foot_contacts"].stop == 263


@settings(max_examples=15, deadline=None)
@given(motion_index)
def test_joints_features_joints_round_trip(i):
    joints = _motion(i)
    feats = joints_to_features(joints)
    assert feats.shape == (len(joints) - 1, 263) and feats.dtype == np.float32
    np.testing.assert_allclose(features_to_joints_np(feats), joints[:-1], atol=2e-5)


@settings(max_examples=15, deadline=None)
@given(motion_index)
def test_features_joints_features_round_trip(i):
    """Exact without heading smoothing (instantaneous heading); with HumanML3D's smoothing the heading
    of the last frames depends on frames that are dropped, so only earlier rows are compared."""
    joints = _motion(i)
    for sigma, tail, tol in ((0.0, 1, 2e-5), (20.0, 40, 2e-3)):
        feats = joints_to_features(joints, smooth_sigma=sigma)
        again = joints_to_features(features_to_joints_np(feats), smooth_sigma=sigma)
        assert again.shape == (len(feats) - 1, 263)
        np.testing.assert_allclose(again[:-tail], feats[:-tail - 1], atol=tol)
        np.testing.assert_allclose(again[:, 259:], feats[:-1, 259:])  # contacts exactly


@settings(max_examples=15, deadline=None)
@given(motion_index, st.floats(-np.pi, np.pi), st.floats(-5, 5), st.floats(-5, 5))
def test_rigid_motion_equivariance(i, yaw, dx, dz):
    joints = _motion(i)
    moved = joints @ yaw_matrix(yaw).T + np.array([dx, 0.0, dz])
    # features do not see a rotation about y or a shift in xz: re-canonicalisation removes it
    f0, f1 = joints_to_features(joints), joints_to_features(moved)
    np.testing.assert_allclose(f1, f0, atol=5e-4)
    # and T places the canonical result back where it was
    back = features_to_joints_np(f1, yaw0=yaw, origin_xz=(dx, dz))
    np.testing.assert_allclose(back, moved[:-1], atol=1e-3)
    # T itself commutes with the placement
    t0 = features_to_joints(torch.from_numpy(f0).double())
    t1 = features_to_joints(torch.from_numpy(f0).double(), yaw0=yaw, origin_xz=(dx, dz))
    np.testing.assert_allclose(t1.numpy(), t0.numpy() @ yaw_matrix(yaw).T + np.array([dx, 0, dz]), atol=1e-9)


def test_canonicalize():
    joints = _motion(3) @ yaw_matrix(1.0).T + np.array([2.0, 0.3, -1.0])
    canon, t = canonicalize(joints)
    np.testing.assert_allclose(canon[0, 0, [0, 2]], 0.0, atol=1e-12)
    assert abs(canon[..., 1].min()) < 1e-12
    np.testing.assert_allclose(t.apply_inverse(canon), joints, atol=1e-12)


def test_T_gradcheck():
    feats = torch.from_numpy(joints_to_features(_motion(5))[:12]).double().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: features_to_joints(x[None]), (feats,), eps=1e-6, atol=1e-5)
    yaw = torch.tensor([0.3], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda y: features_to_joints(feats.detach()[None], yaw0=y), (yaw,))


def test_T_reads_only_channels_0_to_66():
    feats = torch.from_numpy(joints_to_features(_motion(6))).double().requires_grad_(True)
    features_to_joints(feats).sum().backward()
    assert feats.grad[:, 67:].abs().max() == 0
    assert feats.grad[:, :67].abs().max() > 0


def test_T_batched_matches_single():
    fa, fb = (torch.from_numpy(joints_to_features(_motion(k))[:40]) for k in (7, 8))
    both = features_to_joints(torch.stack([fa, fb]))
    assert both.shape == (2, 40, 22, 3)
    torch.testing.assert_close(both[1], features_to_joints(fb))


def test_bad_input_errors():
    with pytest.raises(ValueError, match=r"features: expected shape \(B, N, 263\)"):
        features_to_joints(torch.zeros(2, 10, 262))
    with pytest.raises(TypeError, match="features: expected a torch.Tensor"):
        features_to_joints(np.zeros((10, 263)))
    with pytest.raises(ValueError, match=r"joints: expected shape \(N, 22, 3\)"):
        joints_to_features(np.zeros((10, 21, 3)))
    with pytest.raises(ValueError, match="joints: contains NaN"):
        joints_to_features(np.full((10, 22, 3), np.nan))
    with pytest.raises(ValueError, match="at least 2 frames"):
        joints_to_features(np.zeros((1, 22, 3)))
    with pytest.raises(ValueError, match="std: every entry must be > 0"):
        Normalizer(np.zeros(263), np.zeros(263))


def test_block_std_and_normalizer():
    feats = [joints_to_features(_motion(k)) for k in range(6)]
    mean, std = block_mean_std(feats)
    for sl in FEATURE_BLOCKS.values():
        assert np.ptp(std[sl]) == 0
    raw = np.concatenate(feats).std(0)
    np.testing.assert_allclose(std[4:67], raw[4:67].mean(), rtol=1e-5)
    norm = Normalizer(mean, std)
    x = torch.from_numpy(feats[0])
    torch.testing.assert_close(norm.denormalize(norm.normalize(x)), x, atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(norm.normalize(feats[0]), (feats[0] - mean) / std, rtol=1e-6)


def test_skeleton_tables_consistent():
    assert len(sk.JOINT_NAMES) == len(sk.PARENTS) == 22
    for chain in sk.KINEMATIC_CHAINS:
        for parent, child in zip(chain[:-1], chain[1:]):
            assert sk.PARENTS[child] == parent
    perm = sk.mirror_permutation()
    assert sorted(perm) == list(range(22)) and all(perm[perm] == np.arange(22))
    assert set(sk.CONTROLLABLE_JOINTS) == {0, 10, 11, 15, 20, 21}
    assert len(PROGRAMS) >= 10


def test_heading_sign_fix_matters_for_clips_that_turn_around():
    """A clip whose heading passes 180 degrees: HumanML3D's unfixed quaternion sign breaks the round trip."""
    joints = generate_motion(123, 3328).joints  # walks in a circle: the heading passes 180 degrees
    fixed = features_to_joints_np(joints_to_features(joints))
    buggy = features_to_joints_np(joints_to_features(joints, humanml3d_sign_bug=True))
    assert np.abs(fixed - joints[:-1]).max() < 1e-4
    assert np.abs(buggy - joints[:-1]).max() > 0.01
