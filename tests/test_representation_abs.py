"""The absolute-coordinate twin: T is a reshape, a hint is three channels, and training and sampling use it end to end."""
import dataclasses
import glob

import numpy as np
import pytest
import torch

from humous_lite.weights import zoo, recipes
from humous_lite.data.hints import make_hints
from humous_lite.representation import FEATURE_DIM, Normalizer, features_to_joints
from humous_lite.representation_abs import (
    ABS_DIM, REPRESENTATIONS, abs_mean_std, abs_normalizer, abs_to_joints, features_batch_to_abs, joints_to_abs, to_joints,
)
from humous_lite.train import CheckpointMismatch, TrainConfig, train


def test_a_hint_is_three_channels_of_one_row():
    joints = torch.randn(2, 30, 22, 3, dtype=torch.float64)
    x = joints_to_abs(joints)
    assert x.shape == (2, 30, ABS_DIM) and torch.equal(abs_to_joints(x), joints)
    j, t = 20, 17  # the left wrist at frame 17
    torch.testing.assert_close(x[1, t, 3 * j:3 * j + 3], joints[1, t, j], rtol=0, atol=0)
    assert to_joints("absolute") is abs_to_joints and to_joints("humanml3d") is features_to_joints
    assert REPRESENTATIONS == {"humanml3d": FEATURE_DIM, "absolute": 66}
    with pytest.raises(ValueError, match=r"x: expected absolute features \(\.\.\., N, 66\), got \(2, 30, 65\)"):
        abs_to_joints(x[..., :65])
    with pytest.raises(ValueError, match="representation: expected one of"):
        to_joints("relative")


def test_the_pelvis_depends_on_every_earlier_row_in_humanml3d_and_on_one_row_in_absolute():
    """Sec. 3.1's point, as a Jacobian: a pelvis hint at frame t constrains an integral of the 263 features,
    but a single row of the absolute ones."""
    g = torch.Generator().manual_seed(0)
    feats = (torch.randn(40, FEATURE_DIM, generator=g) * 0.05).requires_grad_(True)
    features_to_joints(feats)[25, 0].sum().backward()
    rows = feats.grad.abs().sum(1) > 0
    assert rows[:25].all() and rows[25] and not rows[26:].any()   # frames 0..24 (velocities) and 25 (height)
    x = torch.randn(40, ABS_DIM, generator=g, requires_grad=True)
    abs_to_joints(x)[25, 0].sum().backward()
    assert (x.grad.abs().sum(1) > 0).nonzero().flatten().tolist() == [25]
    assert (x.grad[25] != 0).nonzero().flatten().tolist() == [0, 1, 2]


def test_features_batch_to_abs_on_real_humanml3d(conformance_dir):
    """Real new_joint_vecs, normalised with the real Mean/Std, give the real new_joints as absolute features."""
    mean, std = np.load(conformance_dir / "official" / "Mean.npy"), np.load(conformance_dir / "official" / "Std.npy")
    feats_n = Normalizer(mean, std)
    vec = sorted(glob.glob(str(conformance_dir / "official" / "new_joint_vecs" / "*.npy")))[0]
    joints = np.load(vec.replace("new_joint_vecs", "new_joints"))
    n = len(joints)
    x0 = torch.zeros(1, n + 4, FEATURE_DIM)
    x0[0, :n] = torch.from_numpy(feats_n.normalize(np.load(vec)))
    mask = torch.arange(n + 4)[None] < n
    absn = abs_normalizer([joints])
    x = features_batch_to_abs(x0, mask, feats_n, absn)
    assert x.shape == (1, n + 4, ABS_DIM) and (x[0, n:] == 0).all()
    back = abs_to_joints(torch.from_numpy(absn.denormalize(x[0, :n].numpy())))
    np.testing.assert_allclose(back.numpy(), joints, atol=2e-4)
    m, s = abs_mean_std([joints])
    np.testing.assert_allclose(m, joints.reshape(n, 66).mean(0), atol=1e-5)
    assert s.shape == (66,) and (s > 0).all()


def test_normalizer_dimension_is_checked():
    with pytest.raises(ValueError, match=r"mean/std: expected shape \(66,\), got \(263,\)"):
        Normalizer(np.zeros(263), np.ones(263), dim=66)
    with pytest.raises(ValueError, match=r"expected float features \(\.\.\., 66\)"):
        Normalizer(np.zeros(66), np.ones(66), dim=66).normalize(torch.zeros(3, 66, dtype=torch.long))


def abs_t2m_smoke() -> tuple[TrainConfig, object]:
    """The twin's smoke recipe."""
    return recipes.recipe("abs_t2m", "smoke")


@pytest.mark.parametrize("profile", ["smoke", "full"])
def test_the_twins_recipes_change_only_the_representation(profile):
    """A controlled experiment: the branch recipe is spatial_nocycle's but for what it predicts and its base;
    the text-to-motion recipe has mdm_t2m's data, batch, seed and total steps (its two stages in one run)."""
    (a, am), (r, rm) = recipes.recipe("abs_spatial", profile), recipes.recipe("spatial_nocycle", profile)
    differ = {k for k, v in a.to_dict().items() if r.to_dict()[k] != v}
    assert differ == {"representation", "base"} and a.representation == "absolute" and a.base == "abs_t2m"
    assert am == rm
    (t, tm), (s1, _), (s2, s2m) = (recipes.recipe(n, profile) for n in ("abs_t2m", "mdm_t2m_base", "mdm_t2m"))
    assert (t.data, t.batch_size, t.seed) == (s1.data, s1.batch_size, s1.seed) == (s2.data, s2.batch_size, s2.seed)
    if profile == "full":
        assert t.steps == s1.steps + s2.steps and t.lr == s1.lr
    assert tm == dataclasses.replace(s2m, feature_dim=ABS_DIM)


@pytest.fixture(scope="module")
def abs_pair(tmp_path_factory):
    """An absolute text-to-motion model and a branch on it, a few smoke steps each."""
    d = tmp_path_factory.mktemp("abs")
    cfg, mcfg = abs_t2m_smoke()
    train(TrainConfig(**{**cfg.to_dict(), "steps": 6, "log_every": 3}), mcfg, out=d / "t2m.pt", progress=False)
    cfg, mcfg = recipes.recipe("abs_spatial", "smoke")
    spatial = TrainConfig(**{**cfg.to_dict(), "steps": 4, "log_every": 2, "base": str(d / "t2m.pt")})
    train(spatial, mcfg, out=d / "sp.pt", progress=False)
    return d, spatial


@pytest.mark.slow
def test_absolute_models_train_and_sample(abs_pair):
    d, _ = abs_pair
    t2m, sp = zoo.load(path=d / "t2m.pt"), zoo.load(path=d / "sp.pt")
    assert t2m.representation == sp.representation == "absolute" and sp.spatial
    assert t2m.model.config.feature_dim == ABS_DIM and t2m.normalizer.dim == ABS_DIM
    x, j = t2m.sample(["a person walks", "a person jumps"], [40, 24], steps=3)
    assert x.shape == (2, 40, ABS_DIM)
    # the joints are the denormalised channels, reshaped (padding frames: the denormalised zeros)
    torch.testing.assert_close(j, abs_to_joints(x * torch.from_numpy(t2m.normalizer.std) + torch.from_numpy(t2m.normalizer.mean)))
    hint = make_hints(j.detach(), [40, 24], joint=0, density=2, generator=torch.Generator().manual_seed(0))
    _, jh = sp.sample(["a person walks", "a person jumps"], [40, 24], steps=3, hint=hint)
    assert jh.shape == (2, 40, 22, 3) and torch.isfinite(jh).all()


@pytest.mark.slow
def test_absolute_training_resumes_exactly(abs_pair, tmp_path):
    d, spatial = abs_pair
    full = train(spatial, out=tmp_path / "a.pt", progress=False)
    train(spatial, out=tmp_path / "b.pt", progress=False, stop_after=2)
    resumed = train(spatial, out=tmp_path / "b.pt", resume=tmp_path / "b.pt", progress=False)
    for k, v in full["model"].items():
        assert torch.equal(v, resumed["model"][k]), k


@pytest.mark.slow
def test_representation_mismatches_are_refused(abs_pair):
    d, spatial = abs_pair
    with pytest.raises(CheckpointMismatch, match=r"base: .* predicts the 'absolute' representation, but representation='humanml3d'"):
        train(TrainConfig(**{**spatial.to_dict(), "representation": "humanml3d"}), progress=False)
    with pytest.raises(ValueError, match="representation: expected one of"):
        train(TrainConfig(**{**spatial.to_dict(), "representation": "abs"}), progress=False)
    cfg, mcfg = abs_t2m_smoke()
    with pytest.raises(ValueError, match="pos_weight/vel_weight/foot_weight"):
        train(TrainConfig(**{**cfg.to_dict(), "pos_weight": 1.0}), mcfg, progress=False)
