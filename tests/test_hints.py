"""Control hints: OmniControl's sampling rules, clear errors, and statistics against real HumanML3D."""
import warnings

import numpy as np
import pytest
import torch

from humous_lite.data.hints import (DENSITIES, Hint, HintNormalizer, hint_statistics, make_hints, num_keyframes,
                                    protocol_hints, training_hints, validate_hint)
from humous_lite.skeleton import CONTROLLABLE_JOINTS


def _joints(b=4, n=60, seed=0):
    """Random joints that move at most a few cm per frame (plausible speeds)."""
    steps = 0.02 * torch.randn(b, n, 22, 3, generator=torch.Generator().manual_seed(seed))
    return steps.cumsum(1)


def test_keyframe_counts_follow_omnicontrol():
    assert [num_keyframes(196, d) for d in DENSITIES] == [1, 2, 5, 49, 196]  # the paper's "49" and "196"
    assert [num_keyframes(120, d) for d in DENSITIES] == [1, 2, 5, 30, 120]  # shorter clips get fewer
    with pytest.raises(ValueError, match=r"density: expected one of \(1, 2, 5, 25, 100\)"):
        num_keyframes(100, 10)


@pytest.mark.parametrize("density", DENSITIES)
@pytest.mark.parametrize("joint", [0, 20, "all"])
def test_make_hints_within_length_on_the_named_joint(density, joint):
    j, lengths = _joints(), [60, 41, 12, 50]
    h = make_hints(j, lengths, joint=joint, density=density, generator=torch.Generator().manual_seed(1))
    cols = list(CONTROLLABLE_JOINTS) if joint == "all" else [joint]
    for b, length in enumerate(lengths):
        frames = h.mask[b].any(-1).nonzero()[:, 0]
        assert len(frames) == num_keyframes(length, density)
        assert frames.max() < length  # never in padding
        assert h.mask[b][frames][:, cols].all() and h.mask[b].sum() == len(frames) * len(cols)
    torch.testing.assert_close(h.positions[h.mask], j[h.mask])
    assert (h.positions[~h.mask] == 0).all()  # zero off the mask (Eq. 4's convention)


def test_training_hints_one_joint_random_count():
    j, lengths = _joints(64, 50), torch.randint(2, 51, (64,), generator=torch.Generator().manual_seed(0))
    h = training_hints(j, lengths, generator=torch.Generator().manual_seed(2))
    per_joint = h.mask.any(1)  # (B, 22)
    assert (per_joint.sum(-1) == 1).all()
    assert set(per_joint.nonzero()[:, 1].tolist()) <= set(CONTROLLABLE_JOINTS)
    k = h.mask.any(-1).sum(-1)
    assert (k >= 1).all() and (k <= lengths - 1).all() and len(set(k.tolist())) > 10
    last = torch.stack([h.mask[b].any(-1).nonzero().max() for b in range(64)])
    assert (last < lengths).all()
    # seeded
    h2 = training_hints(j, lengths, generator=torch.Generator().manual_seed(2))
    assert torch.equal(h.mask, h2.mask)


def test_protocol_hints_draw_the_evaluation_settings():
    """Every hint is one of the evaluation's settings: a density of DENSITIES on one joint or a subset of the
    six sharing its keyframes; about half hold a single joint, and all five densities and all six joints occur."""
    b = 400
    j, lengths = _joints(b, 60), torch.randint(8, 61, (b,), generator=torch.Generator().manual_seed(0))
    h = protocol_hints(j, lengths, generator=torch.Generator().manual_seed(4))
    seen_k, singles = set(), 0
    for i, length in enumerate(lengths.tolist()):
        cols = h.mask[i].any(0).nonzero()[:, 0].tolist()
        frames = h.mask[i].any(-1).nonzero()[:, 0]
        assert cols and set(cols) <= set(CONTROLLABLE_JOINTS)
        assert h.mask[i][frames][:, cols].all() and h.mask[i].sum() == len(frames) * len(cols)  # shared keyframes
        assert frames.max() < length
        k = [d for d in DENSITIES if num_keyframes(length, d) == len(frames)]
        assert k, (length, len(frames))
        seen_k.update(k)
        singles += len(cols) == 1
    assert seen_k == set(DENSITIES)
    assert set(h.mask.any(1).nonzero()[:, 1].tolist()) == set(CONTROLLABLE_JOINTS)
    assert 0.5 < singles / b < 0.7   # 1/2 single-joint draws, plus the subsets of size one (6/63 of the rest)
    torch.testing.assert_close(h.positions[h.mask], j[h.mask])
    assert torch.equal(h.mask, protocol_hints(j, lengths, generator=torch.Generator().manual_seed(4)).mask)


def test_validate_hint_errors_name_the_problem():
    j = _joints(2, 30)
    h = make_hints(j, [30, 20], joint=0, density=5, generator=torch.Generator().manual_seed(0))
    validate_hint(h, [30, 20])
    bad = Hint(h.positions.clone(), h.mask)
    b, f, jj = (int(v) for v in h.mask.nonzero()[0])
    bad.positions[b, f, jj, 1] = float("nan")
    with pytest.raises(ValueError, match=rf"NaN or infinite value at constrained entry \(motion {b}, frame {f}, joint 0 pelvis\)"):
        validate_hint(bad)
    knee = Hint(h.positions, h.mask.clone())
    knee.mask[0, 3, 4] = True
    with pytest.raises(ValueError, match=r"joints \[4\] \(left_knee\) are constrained, but this model supports only"):
        validate_hint(knee)
    validate_hint(knee, controllable=None)
    late = Hint(h.positions, h.mask.clone())
    late.mask[1, 25, 0] = True
    with pytest.raises(ValueError, match="keyframe 25 of motion 1 is past its length 20"):
        validate_hint(late, [30, 20])
    with pytest.raises(ValueError, match=r"hint.positions: expected shape \(B, N, 22, 3\)"):
        validate_hint(Hint(torch.zeros(2, 30, 21, 3), h.mask))
    with pytest.raises(ValueError, match=r"hint.mask: expected a bool tensor of shape \(2, 30, 22\)"):
        validate_hint(Hint(h.positions, h.mask.float()))


def test_implausible_hint_warns():
    pos, mask = torch.zeros(1, 40, 22, 3), torch.zeros(1, 40, 22, dtype=torch.bool)
    mask[0, 10, 0] = True
    pos[0, 10, 0] = torch.tensor([0.0, 0.9, 20.0])  # 20 m in half a second
    with pytest.warns(UserWarning, match="pelvis of motion 0 must move 40.0 m/s between frames 0 and 10"):
        validate_hint(Hint(pos, mask))
    pos[0, 10, 0] = torch.tensor([0.0, 0.9, 1.0])  # 2 m/s: fine
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        validate_hint(Hint(pos, mask))


def test_hint_normalizer_zeroes_unconstrained_entries():
    j = _joints(2, 10)
    h = make_hints(j, [10, 10], joint="all", density=2, generator=torch.Generator().manual_seed(0))
    mean, std = np.full((22, 3), 0.5), np.full((22, 3), 2.0)
    z = HintNormalizer(mean, std)(h).reshape(2, 10, 22, 3)
    torch.testing.assert_close(z[h.mask], (j[h.mask] - 0.5) / 2.0)
    assert (z[~h.mask] == 0).all()


def test_synthetic_hint_statistics_resemble_real_humanml3d(conformance_dir):
    """Per joint-axis statistics of the stub's global joints against OmniControl's Mean_raw/Std_raw (66,).

    The layout (joint-major, x y z) must agree, and the mean heights of all 22 joints must match the real
    body within 8 cm: the synthetic actor has the real skeleton's bone lengths and stands upright (the
    largest gap, 6.4 cm on the stub, is the left wrist: the stub waves and raises its arms more often
    than people in HumanML3D do).
    """
    from humous_lite.data import stub_path
    from humous_lite.data.humanml3d import HumanML3D
    from humous_lite.train import joints_of
    real_mean = np.load(conformance_dir / "stats" / "Mean_raw.npy").reshape(22, 3)
    real_std = np.load(conformance_dir / "stats" / "Std_raw.npy").reshape(22, 3)
    mean, std = hint_statistics(joints_of(HumanML3D(stub_path(), "all")))
    assert abs(real_mean[0, 1] - 0.9386) < 1e-3  # pelvis height, as the reference notes
    np.testing.assert_allclose(mean[:, 1], real_mean[:, 1], atol=0.08)
    # people walk forwards from a start at the origin facing +Z in both
    assert mean[0, 2] > 0.1 and real_mean[0, 2] > 0.1
    assert (std > 0).all() and (real_std > 0).all()


def test_hint_repr_is_short_and_says_what_it_holds():
    import torch
    from humous_lite.data.hints import make_hints
    gt = torch.randn(20, 96, 22, 3)
    h = make_hints(gt, torch.full((20,), 96), joint="left_wrist", density=100, generator=torch.Generator().manual_seed(0))
    text = repr(h)
    assert len(text) < 200 and "20 samples x 96 frames" in text and "left_wrist" in text and "96, 96" in text
    assert "tensor" not in text
