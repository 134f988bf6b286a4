"""The spatial branch: exact zero-initialisation, masking, the frozen base, caching, and the cycle loss."""
import copy

import numpy as np
import pytest
import torch

from humous_lite.weights import zoo, recipes
from humous_lite.data import stub_path
from humous_lite.data.hints import Hint, make_hints
from humous_lite.data.humanml3d import HumanML3D, collate
from humous_lite.models.controlnet import SpatialMDM
from humous_lite.models.mdm import MDM, MDMConfig
from humous_lite.representation import features_to_joints
from humous_lite.train import cycle_loss

SMALL = MDMConfig(d_model=32, num_layers=2, num_heads=2, ff_size=64)


@pytest.fixture(scope="module")
def batch():
    torch.manual_seed(0)
    b, n = 3, 40
    x, t, text = torch.randn(b, n, 263), torch.tensor([5, 300, 900]), torch.randn(b, 384)
    lengths = torch.tensor([40, 30, 20])
    mask = torch.arange(n)[None] < lengths[:, None]
    joints = torch.randn(b, n, 22, 3).mul(0.02).cumsum(1)
    hint = make_hints(joints, lengths, joint="all", density=5, generator=torch.Generator().manual_seed(0))
    return x, t, text, mask, hint


@pytest.mark.parametrize("injection", ["cross_attention", "additive"])
def test_zero_initialised_branch_reproduces_the_pretrained_mdm(injection, batch):
    x, t, text, mask, hint = batch
    base = zoo.load("mdm_t2m").model
    model = SpatialMDM(base, np.zeros((22, 3)), np.ones((22, 3)), injection).eval()
    with torch.no_grad():
        for uncond in (False, True):
            ref = base(x, t, text, mask, uncond=uncond)
            out = model(x, t, text, mask, hint=hint, uncond=uncond)
            assert (out - ref).abs().max() < 1e-6
    # the branch is a trainable copy initialised from the MDM's encoder
    torch.testing.assert_close(model.branch.layers[0].linear1.weight, base.layers[0].linear1.weight)
    assert model.branch.layers[0].linear1.weight.requires_grad and not base.layers[0].linear1.weight.requires_grad


@pytest.mark.parametrize("options", [{"frame_condition": True},
                                     {"frame_condition": True, "text_norm": True}])
@pytest.mark.parametrize("injection", ["cross_attention", "additive"])
def test_zero_init_holds_for_a_frame_conditioned_base(injection, options, batch):
    """The branch copies the base's conditioning rule too (``MDMConfig.frame_condition``, ``text_norm``)."""
    x, t, text, mask, hint = batch
    torch.manual_seed(0)
    base = MDM(MDMConfig(**{**SMALL.to_dict(), **options})).eval()
    model = SpatialMDM(base, np.zeros((22, 3)), np.ones((22, 3)), injection).eval()
    with torch.no_grad():
        assert (model(x, t, text, mask, hint=hint) - base(x, t, text, mask)).abs().max() < 1e-6
        # and the conditioning rule matters: the same weights without it give other numbers
        plain = copy.deepcopy(base)
        plain.config = MDMConfig(**SMALL.to_dict())
        assert (plain(x, t, text, mask) - base(x, t, text, mask)).abs().max() > 1e-3


def test_gathered_keys_equal_the_masked_attention():
    """The cross-attention reads only the K valid keys (SpatialMDM.key_tokens): same output as all N + 1
    tokens with the padding mask."""
    from humous_lite.models.controlnet import CrossAttentionInjection
    torch.manual_seed(0)
    inj = CrossAttentionInjection(32, 2, 0.0).eval()
    with torch.no_grad():
        inj.attn.out_proj.weight.normal_()
    h, b = torch.randn(3, 41, 32), torch.randn(3, 41, 32)
    off = torch.ones(3, 41, dtype=torch.bool)
    off[:, 0] = False
    off[0, [5, 17, 30]] = False
    off[1, 9] = False  # sample 2: the condition token only
    index, k_off = SpatialMDM.key_tokens(off)
    assert index.shape == (3, 4) and k_off.sum().item() == 3 * 4 - (4 + 2 + 1)
    full = (torch.arange(41).expand(3, 41), off)
    with torch.no_grad():
        torch.testing.assert_close(inj(h, b, (index, k_off)), inj(h, b, full), atol=1e-5, rtol=1e-5)


def _trained_like(model):
    """Give the zero-initialised injections random weights, as training would."""
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for p in model.inject.parameters():
            p.copy_(0.1 * torch.randn(p.shape, generator=g))
    return model.eval()


@pytest.mark.parametrize("injection", ["cross_attention", "additive"])
def test_only_constrained_entries_matter(injection, batch):
    x, t, text, mask, hint = batch
    torch.manual_seed(0)
    model = _trained_like(SpatialMDM(MDM(SMALL), np.zeros((22, 3)), np.ones((22, 3)), injection))
    with torch.no_grad():
        out = model(x, t, text, mask, hint=hint)
        # values at unconstrained entries are ignored
        noisy = Hint(hint.positions + 5.0 * (~hint.mask[..., None]), hint.mask)
        torch.testing.assert_close(model(x, t, text, mask, hint=noisy), out)
        # values at constrained entries are not
        moved = Hint(hint.positions + 0.5 * hint.mask[..., None], hint.mask)
        assert (model(x, t, text, mask, hint=moved) - out).abs().max() > 1e-3
        # no hint at all: the trained model is still defined (only the condition token is a key)
        empty = Hint(torch.zeros_like(hint.positions), torch.zeros_like(hint.mask))
        assert torch.isfinite(model(x, t, text, mask, hint=empty)).all()


def test_training_step_moves_only_the_branch(batch):
    x, t, text, mask, hint = batch
    torch.manual_seed(0)
    base = MDM(SMALL)
    model = SpatialMDM(base, np.zeros((22, 3)), np.ones((22, 3)), "cross_attention").train()
    assert not base.training  # the locked copy runs without dropout
    before = copy.deepcopy(model.state_dict())
    opt = torch.optim.AdamW(model.trainable_parameters(), lr=1e-2)
    (model(x, t, text, mask, hint=hint) ** 2).mean().backward()
    opt.step()
    after = model.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all(k.startswith(("branch.", "inject.")) for k in changed)
    assert any(k.startswith("inject.") for k in changed)  # zero-initialised outputs get a gradient


def test_cycle_loss_is_zero_on_ground_truth_and_measures_metres():
    data = HumanML3D(stub_path(), "train", seed=0)
    b = collate([data[i] for i in range(4)])
    x0, lengths = b["motion"][:, :120], b["length"].clamp(max=120)
    joints = features_to_joints(data.normalizer.denormalize(x0))
    hint = make_hints(joints, lengths, joint=0, density=25, generator=torch.Generator().manual_seed(0))
    t = torch.tensor([0, 50, 200, 201])
    assert cycle_loss(x0, hint, data.normalizer, t) < 1e-5
    # shift the hint by 10 cm: the loss is the mean distance, 0.1 m, over the samples with t <= 200
    shifted = Hint(hint.positions + torch.tensor([0.1, 0.0, 0.0]) * hint.mask[..., None], hint.mask)
    assert cycle_loss(x0, shifted, data.normalizer, t).item() == pytest.approx(0.1, abs=1e-4)
    assert cycle_loss(x0, shifted, data.normalizer, torch.tensor([201, 500, 900, 999])).item() == 0.0
    # it is differentiable through T
    x = x0.clone().requires_grad_(True)
    cycle_loss(x, shifted, data.normalizer, t).backward()
    assert x.grad.abs().sum() > 0 and x.grad[:, :, 67:].abs().sum() == 0  # T reads channels 0..66 only


@pytest.mark.slow
@pytest.mark.parametrize("name", ["spatial_nocycle", "spatial_cycle"])
def test_spatial_smoke_recipes_train_and_sample(name, tmp_path):
    payload = recipes.train_recipe(name, "smoke", out=tmp_path / "s.pt", progress=False)
    hist = payload["history"]
    assert payload["kind"] == "spatial" and len(hist) == 4
    assert ("cycle_loss" in hist[-1]) == (name == "spatial_cycle")
    model = zoo.load(path=tmp_path / "s.pt")
    assert model.spatial
    j = torch.zeros(2, 40, 22, 3)
    j[..., 1] = 0.9
    hint = make_hints(j, [40, 24], joint=0, density=2, generator=torch.Generator().manual_seed(0))
    feats, joints = model.sample(["a person walks", "a person jumps"], [40, 24], steps=3, hint=hint)
    assert joints.shape == (2, 40, 22, 3) and torch.isfinite(joints).all()
    with pytest.raises(ValueError, match="this is a text-only model"):
        zoo.load("mdm_t2m").sample(["a person walks"], [40], steps=2, hint=hint[:1])


@pytest.mark.slow
def test_spatial_training_with_cubic_timesteps_and_protocol_hints():
    """``t_sampling="cubic"`` and ``hint_sampling="protocol"`` run in the loop and are recorded; a bad rule
    is refused before any work."""
    from humous_lite.train import TrainConfig, train
    cfg, mcfg = recipes.recipe("spatial_cycle", "smoke")
    cfg = TrainConfig(**{**cfg.to_dict(), "steps": 6, "log_every": 3, "t_sampling": "cubic", "hint_sampling": "protocol"})
    payload = train(cfg, mcfg, progress=False)
    assert payload["train_config"]["t_sampling"] == "cubic" and payload["train_config"]["hint_sampling"] == "protocol"
    assert all(np.isfinite(h["loss"]) and np.isfinite(h["cycle_loss"]) for h in payload["history"])
    with pytest.raises(ValueError, match="t_sampling: expected one of"):
        train(TrainConfig(**{**cfg.to_dict(), "t_sampling": "linear"}), mcfg, progress=False)
    with pytest.raises(ValueError, match="hint_sampling: expected one of"):
        train(TrainConfig(**{**cfg.to_dict(), "hint_sampling": "dense"}), mcfg, progress=False)


@pytest.mark.slow
def test_train_base_trains_the_mdm_too_and_frozen_stays_bit_identical():
    """``train_base=True`` moves the MDM's weights with the branch's; the default leaves them exactly as
    loaded; asking for it without a base is refused by name."""
    from humous_lite.train import TrainConfig, train
    cfg, mcfg = recipes.recipe("spatial_cycle", "smoke")
    before = zoo.load("mdm_t2m").model.state_dict()
    moved = {}
    for flag in (False, True):
        payload = train(TrainConfig(**{**cfg.to_dict(), "steps": 3, "log_every": 3, "train_base": flag}), mcfg, progress=False)
        assert payload["train_config"]["train_base"] is flag
        base = {k[len("base."):]: v for k, v in payload["model"].items() if k.startswith("base.")}
        assert base.keys() == before.keys()
        moved[flag] = max(float((base[k] - before[k]).abs().max()) for k in before if before[k].is_floating_point())
    assert moved[False] == 0.0 and moved[True] > 0.0
    with pytest.raises(ValueError, match="train_base: only for spatial training"):
        train(TrainConfig(data="stub", steps=1, train_base=True), progress=False)


def test_hint_cfg_scale_scales_only_the_hint_direction():
    """hint_cfg_scale 1 is plain sampling; with the text scale at 0 and the hint scale at 0 the spatial model
    samples exactly like its frozen base unconditionally (the hint and the text are both guided away)."""
    spatial, t2m = zoo.load("spatial_cycle"), zoo.load("mdm_t2m")
    caps, lens = ["a person walks forward", "a person jumps"], [40, 32]
    gt = t2m.sample(caps, lens, steps=3, seed=1)[1]
    h = make_hints(gt, torch.tensor(lens), joint=0, density=5, generator=torch.Generator().manual_seed(0))
    plain = spatial.sample(caps, lens, steps=3, seed=1, hint=h)[0]
    same = spatial.sample(caps, lens, steps=3, seed=1, hint=h, hint_cfg_scale=1.0)[0]
    torch.testing.assert_close(plain, same, rtol=0, atol=0)
    off = spatial.sample(caps, lens, steps=3, seed=1, hint=h, cfg_scale=0.0, hint_cfg_scale=0.0)[0]
    base = t2m.sample(caps, lens, steps=3, seed=1, cfg_scale=0.0)[0]
    torch.testing.assert_close(off, base, rtol=1e-4, atol=1e-4)
    amplified = spatial.sample(caps, lens, steps=3, seed=1, hint=h, hint_cfg_scale=2.0)[0]
    assert (amplified - plain).abs().max() > 1e-3
    with pytest.raises(ValueError, match="hint_cfg_scale"):
        t2m.sample(caps, lens, steps=3, hint_cfg_scale=2.0)


def test_sample_with_hint_cfg_scale_is_the_two_scale_formula():
    """A single DDIM step from t = 999 returns the guided x0 estimate itself, so ``sample(steps=1)`` with
    both scales set can be checked against D(0, 0) + s_h (D(0, h) - D(0, 0)) + s_t (D(c, h) - D(0, h))
    computed by hand from the three passes (D(., 0): the frozen MDM under the branch)."""
    spatial, t2m = zoo.load("spatial_cycle"), zoo.load("mdm_t2m")
    caps, lens = ["a person walks forward", "a person jumps"], [40, 32]
    gt = t2m.sample(caps, lens, steps=3, seed=1)[1]
    h = make_hints(gt, torch.tensor(lens), joint=0, density=5, generator=torch.Generator().manual_seed(0))
    x_T = torch.randn(2, 40, 263, generator=torch.Generator().manual_seed(5))
    got = spatial.sample(caps, lens, steps=1, cfg_scale=2.0, hint_cfg_scale=3.0, hint=h, x_T=x_T)[0]
    mask = torch.arange(40)[None] < torch.tensor(lens)[:, None]
    text, t = spatial.encoder().encode(caps), torch.full((2,), 999)
    with torch.no_grad():
        cond = spatial.model(x_T, t, text, mask, hint=h)
        hint_only = spatial.model(x_T, t, text, mask, hint=h, uncond=True)
        null = spatial.model.base(x_T, t, text, mask, uncond=True)
    want = (null + 3.0 * (hint_only - null) + 2.0 * (cond - hint_only)) * mask[..., None]
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-4)
    wrong = (null + 2.0 * (hint_only - null) + 3.0 * (cond - hint_only)) * mask[..., None]   # the scales swapped
    assert (got - wrong).abs().max() > 1e-2
