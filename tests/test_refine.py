"""Runtime refinement: the regulariser's facts, G(z) with and without checkpointing, errors, and progress."""
import math

import pytest
import torch

from humous_lite.weights import zoo
from humous_lite.data.hints import Hint, make_hints
from humous_lite.diffusion import DDIMScheduler, guided
from humous_lite.sampling.refine import (RefineConfig, ddim_chain, decorrelation_regularizer, initial_noise,
                                probability_regularizer, refine, reward)


def _z(seed=0, shape=(1, 196, 263)):
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)


def test_probability_regularizer_reference_values():
    """Standard normal noise sits near the minimum 4 ln 2; a 5 % scale or a 0.02 shift is far from it.

    Reference (an independent NumPy transcription of Tang et al.'s code, seed 0, S = 100, k = 4, 196 x 263):
    2.80, 28.2 and 7.06. Over our seeds 0-5 we measured 2.79-3.52, 14.8-31.7 and 4.76-9.15: the
    figures depend on the draw, so they are matched loosely.
    """
    z = _z()
    g = torch.Generator().manual_seed(0)
    base = probability_regularizer(z, generator=g).item()
    scaled = probability_regularizer(1.05 * z, generator=g).item()
    shifted = probability_regularizer(z + 0.02, generator=g).item()
    assert base >= 4 * math.log(2) - 1e-9
    assert base < 3.0, base
    assert 20 < scaled < 40, scaled
    assert 4.5 < shifted < 10, shifted


def test_probability_regularizer_gradient_restores_unit_variance():
    """Normalised gradient steps of length 1 (||z|| is about 227) on L_reg alone shrink 1.05 z back."""
    z = (1.05 * _z(1)).requires_grad_(True)
    g = torch.Generator().manual_seed(0)
    stds = [z.std().item()]
    for _ in range(20):
        z.grad = None
        probability_regularizer(z, num_permutations=10, generator=g).sum().backward()
        if z.grad.norm() == 0:  # every term clamped: the minimum 4 ln 2 is reached
            break
        with torch.no_grad():
            z -= z.grad / z.grad.norm()
        stds.append(z.std().item())
    assert stds[-1] < stds[0] and abs(stds[-1] - 1) < abs(stds[0] - 1) / 2, stds[::5]


def test_probability_regularizer_lengths_and_odd_sizes():
    z = _z(2, (2, 40, 263))
    g = torch.Generator().manual_seed(0)
    both = probability_regularizer(z, lengths=[40, 13], generator=g)  # 13 * 263 = 3419 values: 3 left out
    assert both.shape == (2,) and torch.isfinite(both).all()
    z2 = z.clone()
    z2[1, 13:] = 100.0  # padding is not part of the motion
    torch.testing.assert_close(probability_regularizer(z2, lengths=[40, 13], generator=torch.Generator().manual_seed(0)),
                               probability_regularizer(z, lengths=[40, 13], generator=torch.Generator().manual_seed(0)))


def test_shared_permutations_and_their_backward():
    """The samples share one set of permutations (a shorter sample keeps the entries below its size, in
    order: still a permutation); the gather's custom backward equals indexing's own."""
    from humous_lite.sampling.refine import _permute
    g = torch.Generator().manual_seed(0)
    shared = torch.stack([torch.randperm(50, generator=g) for _ in range(6)])
    sub = shared[shared < 20].reshape(6, 20)
    assert torch.equal(sub.sort(1).values, torch.arange(20).expand(6, 20))
    flat = torch.randn(50, requires_grad=True, dtype=torch.float64)
    w = torch.randn(6, 50, dtype=torch.float64)
    (grad_custom,) = torch.autograd.grad((_permute(flat, shared) * w).sum(), flat)
    (grad_index,) = torch.autograd.grad((flat[shared] * w).sum(), flat)
    torch.testing.assert_close(grad_custom, grad_index)
    torch.testing.assert_close(_permute(flat, shared), flat[shared])
    # a sample's value does not depend on which other samples share the call when lengths are equal
    z = _z(4, (3, 30, 263))
    alone = probability_regularizer(z[:1], generator=torch.Generator().manual_seed(5))
    together = probability_regularizer(z, generator=torch.Generator().manual_seed(5))
    torch.testing.assert_close(together[:1], alone)


def test_decorrelation_regularizer_sees_smooth_noise():
    z = _z(3, (1, 128, 263))
    smooth = torch.cumsum(z, 1) / torch.arange(1, 129, dtype=z.dtype)[None, :, None].sqrt()
    assert decorrelation_regularizer(smooth).item() > 50 * decorrelation_regularizer(z).item()


@pytest.fixture(scope="module")
def t2m():
    return zoo.load("mdm_t2m")


def test_chain_checkpointing_gives_the_same_gradients(t2m):
    n = 24
    mask = torch.ones(2, n, dtype=torch.bool)
    text = t2m.encoder().encode(["a person walks", "a person jumps"])
    den = guided(lambda x, t, uncond=False: t2m.model(x, t, text, mask, uncond=uncond), 2.5)
    sched = DDIMScheduler(t2m.diffusion)
    sched.set_timesteps(4)
    grads = []
    for ckpt in (False, True):
        z = torch.randn(2, n, 263, generator=torch.Generator().manual_seed(0)).requires_grad_(True)
        ddim_chain(den, z, sched, checkpointing=ckpt)[..., :4].pow(2).sum().backward()
        grads.append(z.grad)
    torch.testing.assert_close(grads[0], grads[1], atol=1e-5, rtol=1e-5)


def test_reward_kinds_and_errors():
    j = torch.zeros(1, 5, 22, 3)
    pos, mask = torch.zeros(1, 5, 22, 3), torch.zeros(1, 5, 22, dtype=torch.bool)
    mask[0, [1, 3], 0] = True
    pos[0, 1, 0] = torch.tensor([0.3, 0.0, 0.4])  # 0.5 m away
    h = Hint(pos, mask)
    assert reward(j, h, "l2").item() == pytest.approx(0.25)
    assert reward(j, h, "l1").item() == pytest.approx(0.7 / 3 / 2)
    assert reward(j, h, "mse").item() == pytest.approx(0.125)
    with pytest.raises(ValueError, match="samples \\[0\\] have no constrained entry"):
        reward(j, Hint(pos, torch.zeros_like(mask)))


def test_refine_errors_are_clear(t2m):
    j = torch.zeros(1, 20, 22, 3)
    j[..., 1] = 0.9
    h = make_hints(j, [20], joint=0, density=2, generator=torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match="needs a model with a spatial branch"):
        refine(t2m, ["a person walks"], [20], h, RefineConfig(steps=1))
    with pytest.raises(ValueError, match=r"num_inference_steps: expected an integer in 1..1000"):
        refine(t2m, ["a person walks"], [20], h, RefineConfig(steps=1, ddim_steps=2000), spatial=False)
    with pytest.raises(ValueError, match="no constrained entry"):
        with pytest.warns(UserWarning):
            refine(t2m, ["a person walks"], [20], Hint(h.positions, torch.zeros_like(h.mask)), RefineConfig(steps=1), spatial=False)
    bad = torch.full((1, 20, 263), float("nan"))
    with pytest.raises(ValueError, match="z_init: contains NaN"):
        refine(t2m, ["a person walks"], [20], h, RefineConfig(steps=1), spatial=False, z_init=bad)


def test_refinement_reduces_the_reward_text_only(t2m):
    """The DNO baseline path: a few iterations through DDIM-4 move the pelvis onto two keyframes."""
    n = 40
    j = torch.zeros(2, n, 22, 3)
    j[:, :, 0, 1] = 0.9
    j[:, :, 0, 2] = torch.linspace(0, 1.5, n)  # walk 1.5 m forward
    h = make_hints(j, [n, n], joint=0, density=2, generator=torch.Generator().manual_seed(0))
    cfg = RefineConfig(steps=15, ddim_steps=4, warmup=3, init="random", gamma=0.0)
    res = refine(t2m, ["a person walks forward", "a person walks forward"], [n, n], h, cfg, spatial=False, progress=False)
    first, last = sum(res.history[0]["reward"]), sum(res.history[-1]["reward"])
    assert last < 0.6 * first, (first, last)
    assert res.joints.shape == (2, n, 22, 3) and len(res.history) == 15
    # seeded: the same config gives the same numbers
    again = refine(t2m, ["a person walks forward"] * 2, [n, n], h, cfg, spatial=False, progress=False)
    torch.testing.assert_close(again.z, res.z)


def test_per_sample_stop_freezes_converged_samples(t2m):
    """``stop_below``: a sample under the threshold keeps the noise that reached it and leaves the batch;
    the others go on exactly as they would in a batch of their own."""
    n = 40
    j = torch.zeros(2, n, 22, 3)
    j[:, :, 0, 1] = 0.9
    j[:, :, 0, 2] = torch.linspace(0, 1.5, n)
    h = make_hints(j, [n, n], joint=0, density=2, generator=torch.Generator().manual_seed(0))
    caps = ["a person walks forward"] * 2
    z0 = torch.randn(2, n, 263, generator=torch.Generator().manual_seed(3))
    cfg = RefineConfig(steps=6, ddim_steps=4, warmup=2, init="random", gamma=0.0)
    free = refine(t2m, caps, [n, n], h, cfg, spatial=False, progress=False, z_init=z0)
    r0 = free.history[0]["reward"]
    thr = (r0[0] + r0[1]) / 2  # between the two first rewards: exactly one sample stops at once
    stopped = refine(t2m, caps, [n, n], h, RefineConfig(**{**cfg.to_dict(), "stop_below": thr}), spatial=False,
                     progress=False, z_init=z0)
    low = int(r0[1] < r0[0])
    torch.testing.assert_close(stopped.z[low], z0[low])           # frozen at the noise it was measured at
    assert [h_["active"] for h_ in stopped.history][:2] == [2, 1]
    assert all(h_["reward"][low] == r0[low] for h_ in stopped.history)
    # every sample below a huge threshold: one iteration, nothing moves
    done = refine(t2m, caps, [n, n], h, RefineConfig(**{**cfg.to_dict(), "stop_below": 100.0}), spatial=False,
                  progress=False, z_init=z0)
    assert len(done.history) == 1
    torch.testing.assert_close(done.z, z0)


def test_foot_contact_loss_sees_sliding_feet_only():
    from humous_lite.losses import foot_contact_loss
    n = 21
    joints = torch.zeros(1, n, 22, 3)
    contact = torch.ones(1, n, 4)                   # every foot joint in contact
    assert float(foot_contact_loss(joints, contact, [n])) == 0.0          # standing still: nothing
    joints[:, :, [7, 10, 8, 11], 0] = torch.linspace(0, 1.0, n)[None, :, None]  # all feet slide 1 m in 1 s
    assert float(foot_contact_loss(joints, contact, [n])) == pytest.approx(1.0, rel=1e-4)   # 1 m/s
    assert float(foot_contact_loss(joints, contact, [n], squared=True)) == pytest.approx(1.0, rel=1e-4)
    assert float(foot_contact_loss(joints, 0 * contact, [n])) == 0.0     # the same slide while the feet swing
    lift = torch.zeros(1, n, 22, 3)
    lift[:, :, [7, 10, 8, 11], 1] = torch.linspace(0, 1.0, n)[None, :, None]   # straight up: no slide
    assert float(foot_contact_loss(lift, contact, [n])) == 0.0
    assert float(foot_contact_loss(lift, contact, [n], horizontal=False)) == pytest.approx(1.0, rel=1e-4)
    # padding frames do not count
    joints2 = joints.clone().requires_grad_(True)
    loss = foot_contact_loss(joints2, contact, [11])
    loss.backward()
    assert float(loss) == pytest.approx(1.0, rel=1e-4)
    assert float(joints2.grad[:, 11:].abs().sum()) == 0.0
    # "batch" pools every real pair of the batch (longer clips weigh more); "sample" averages per clip
    two = torch.cat([joints, 2 * joints]); per = foot_contact_loss(two, contact.expand(2, -1, -1), [21, 6])
    pooled = foot_contact_loss(two, contact.expand(2, -1, -1), [21, 6], reduction="batch")
    assert per.tolist() == pytest.approx([1.0, 2.0], rel=1e-4)
    assert float(pooled) == pytest.approx((20 * 1.0 + 5 * 2.0) / 25, rel=1e-4)



@pytest.fixture(scope="module")
def spatial():
    return zoo.load("spatial_cycle")


def test_inversion_from_the_chain_state_gives_unit_noise(spatial):
    """The refinement's start: "skip" inverts from the sampler's own state at t_1 and returns noise
    with unit std that stays close to the x_T the sample came from; the textbook first step does not."""
    n = 40
    j = torch.zeros(2, n, 22, 3)
    j[:, :, 0, 1] = 0.9
    j[:, :, 0, 2] = torch.linspace(0, 1.5, n)
    h = make_hints(j, [n, n], joint=0, density=5, generator=torch.Generator().manual_seed(0))
    caps = ["a person walks forward", "a person walks forward"]
    x_T = initial_noise(spatial, caps, [n, n], h, RefineConfig(init="random"))
    z = initial_noise(spatial, caps, [n, n], h, RefineConfig(init_text="caption"))
    corr = torch.corrcoef(torch.stack([z.flatten(), x_T.flatten()]))[0, 1]
    assert 0.9 < float(z.std()) < 1.1 and float(corr) > 0.9, (float(z.std()), float(corr))
    textbook = initial_noise(spatial, caps, [n, n], h, RefineConfig(init_text="caption", inversion_first_step="model"))
    assert float(textbook.std()) > 2.0   # the ill-conditioned first step inflates the noise
    empty = initial_noise(spatial, caps, [n, n], h, RefineConfig(init_text="empty"))
    assert not torch.allclose(empty, z) and 0.9 < float(empty.std()) < 1.1


def test_planted_labels_carry_no_gradient():
    """The foot term's weights are constants: switching a label off is no way to lower it (refine, foot guidance)."""
    from humous_lite.losses import foot_contact_loss, planted_labels
    feats = torch.zeros(1, 11, 263)
    feats[..., 259:263] = 1.0
    feats.requires_grad_(True)
    joints = torch.zeros(1, 11, 22, 3)
    joints[:, :, [7, 10, 8, 11], 0] = torch.linspace(0, 0.5, 11)[None, :, None]
    joints.requires_grad_(True)
    foot_contact_loss(joints, planted_labels(feats), [11]).backward()
    assert feats.grad is None or float(feats.grad.abs().sum()) == 0.0
    assert float(joints.grad.abs().sum()) > 0
    assert planted_labels(torch.full((1, 2, 263), 1.7))[0, :, 0].tolist() == [1.0, 1.0]   # clamped to [0, 1]
    assert planted_labels(torch.full((1, 2, 263), -0.3))[0, :, 0].tolist() == [0.0, 0.0]


def test_refine_is_refine_step_in_a_loop():
    """With nothing to stop early, ``refine()`` adds only bookkeeping around :func:`refine_step`: the
    same iterations by hand give the same noise, bit for bit (the foot term and L_reg included)."""
    import dataclasses

    from humous_lite.sampling.refine import refine_step
    from humous_lite.sampling.setup import prepare
    model = zoo.load("spatial_cycle")
    n = 24
    j = torch.zeros(2, n, 22, 3)
    j[:, :, 0, 1] = 0.9
    j[:, :, 0, 2] = torch.linspace(0, 1.0, n)
    caps, lengths = ["a person walks forward", "a person turns"], torch.tensor([24, 17])
    h = make_hints(j, lengths, joint=0, density=2, generator=torch.Generator().manual_seed(0))
    cfg = dataclasses.replace(RefineConfig(steps=3, lr=0.1), warmup=1, ddim_steps=3, stop_below=0.0, init="random")
    res = refine(model, caps, lengths, h, cfg, progress=False)
    s = prepare(model, caps, lengths, h, steps=cfg.ddim_steps, cfg_scale=cfg.cfg_scale, seed=cfg.seed)
    z = s.x_T.clone().requires_grad_(True)
    opt, gen = torch.optim.Adam([z], lr=cfg.lr), torch.Generator().manual_seed(cfg.seed + 1)
    for p in model.model.parameters():
        p.requires_grad_(False)
    try:
        rewards = [refine_step(model, z, opt, it, s.denoiser, s.scheduler, s.hint, s.lengths, s.mask, cfg, gen)[0].tolist()
                   for it in range(cfg.steps)]
    finally:
        for p in model.model.parameters():
            p.requires_grad_(True)
    assert torch.equal(res.z, z.detach()) and torch.equal(res.z_init, s.x_T)
    assert [h_["reward"] for h_ in res.history] == rewards


def test_refine_config_keeps_its_field_names_and_order():
    """Callers build it by keyword and ``dataclasses.replace`` it; its ``to_dict`` order is written into the
    evaluation's results.json, so a regrouping must not reorder it."""
    import dataclasses
    cfg = dataclasses.replace(RefineConfig(steps=3, lr=0.2), steps=5)
    assert (cfg.steps, cfg.lr) == (5, 0.2)
    assert list(cfg.to_dict()) == [
        "steps", "ddim_steps", "lr", "warmup", "gamma", "regularizer", "init", "init_text", "init_cfg_scale", "cfg_scale",
        "reward", "normalize_grad", "checkpointing", "num_permutations", "block", "early_stop_tol", "early_stop_every",
        "stop_below", "inversion_steps", "skate_weight", "inversion_first_step", "seed"]
