"""Foot-contact guidance while sampling (humous_lite.sampling.foot_guidance)."""
import numpy as np
import pytest
import torch

from humous_lite.weights import zoo
from humous_lite.data.synthetic import generate_motion
from humous_lite.sampling.foot_guidance import FootGuidance, foot_sliding, plant_feet, with_foot_guidance
from humous_lite.metrics import foot_skating_ratio
from humous_lite.representation import features_to_joints, joints_to_features


@pytest.fixture(scope="module")
def walk():
    """A synthetic walk as normalised features (1, N, 263), with the shipped model's normaliser."""
    m = generate_motion(1, 0, program="locomotion")
    model = zoo.load("mdm_t2m")
    f = torch.as_tensor(joints_to_features(m.joints))[None]
    return model.normalizer, model.normalizer.normalize(f)


def _slide(normalizer, x, extra=0.03):
    """The same motion with the root pushed forward by ``extra`` m/frame more: its feet slide."""
    f = normalizer.denormalize(x).clone()
    f[..., 2] += extra  # ground velocity along the facing direction (m/frame)
    return normalizer.normalize(f)


def _sliding(normalizer, x, mask):
    f = normalizer.denormalize(x)
    return foot_sliding(f, features_to_joints(f), mask)


def test_sliding_is_zero_for_planted_feet_and_grows_when_the_root_drags_them(walk):
    normalizer, x = walk
    mask = torch.ones(x.shape[:2], dtype=torch.bool)
    planted = float(_sliding(normalizer, x, mask))
    assert planted < 0.03, planted  # labels come from a speed threshold (0.89 m/s): touch-downs count a little
    slid = float(_sliding(normalizer, _slide(normalizer, x), mask))
    # 0.03 m/frame = 0.6 m/s at every contact frame: about 0.36 (m/s)^2 times the share of contact
    assert 0.1 < slid < 0.4, slid


def test_plant_feet_stops_the_slide_without_moving_the_root_or_padding(walk):
    normalizer, x = walk
    n = x.shape[1]
    xs = torch.cat([_slide(normalizer, x), _slide(normalizer, x)])
    mask = torch.ones(2, n, dtype=torch.bool)
    mask[1, n - 20:] = False
    before = _sliding(normalizer, xs, mask)
    out = plant_feet(xs, normalizer, mask, FootGuidance(strength=0.3, iterations=10))
    after = _sliding(normalizer, out, mask)
    assert (after < 0.25 * before).all(), (before, after)
    assert torch.equal(out[..., :4], xs[..., :4])                     # the root channels are held
    assert torch.equal(out[1, n - 20:], xs[1, n - 20:])               # padding is left alone
    j = features_to_joints(normalizer.denormalize(out))[0].numpy()
    j0 = features_to_joints(normalizer.denormalize(xs))[0].numpy()
    assert foot_skating_ratio(j) < 0.5 * foot_skating_ratio(j0)       # the metric agrees
    # with the root free, the body is slowed instead
    free = plant_feet(xs, normalizer, mask, FootGuidance(strength=0.3, iterations=10, move_root=True))
    assert not torch.equal(free[..., :4], xs[..., :4])


def test_the_low_pass_keeps_the_correction_smooth(walk):
    normalizer, x = walk
    xs = _slide(normalizer, x)
    mask = torch.ones(xs.shape[:2], dtype=torch.bool)
    rough = lambda c: float((c[:, 2:] - 2 * c[:, 1:-1] + c[:, :-2]).abs().mean() / c.abs().mean())
    raw = plant_feet(xs, normalizer, mask, FootGuidance(iterations=3, sigma=0.0)) - xs
    smooth = plant_feet(xs, normalizer, mask, FootGuidance(iterations=3, sigma=2.0)) - xs
    assert rough(smooth) < 0.5 * rough(raw), (rough(smooth), rough(raw))


def test_the_wrapper_applies_below_t_max_only(walk):
    normalizer, x = walk
    xs = _slide(normalizer, x)
    mask = torch.ones(xs.shape[:2], dtype=torch.bool)
    den = with_foot_guidance(lambda x_t, t: xs, normalizer, mask, FootGuidance(t_max=400, iterations=2))
    assert torch.equal(den(xs, torch.tensor([900])), xs)
    assert not torch.equal(den(xs, torch.tensor([400])), xs)


@pytest.mark.parametrize("kwargs, name", [({"strength": 0.0}, "strength"), ({"strength": 1.5}, "strength"),
                                          ({"iterations": 0}, "iterations"), ({"sigma": -1.0}, "sigma"),
                                          ({"t_max": -5}, "t_max")])
def test_bad_settings_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        FootGuidance(**kwargs)


def test_settings_from_the_command_line():
    assert FootGuidance.from_spec("default") == FootGuidance()
    assert FootGuidance.from_spec("strength=0.5, t_max=400,move_root=True") == FootGuidance(strength=0.5, t_max=400, move_root=True)
    with pytest.raises(ValueError, match="unknown setting"):
        FootGuidance.from_spec("strenght=0.5")
    with pytest.raises(ValueError, match="key=value"):
        FootGuidance.from_spec("strength")


def test_sampling_with_foot_guidance_is_seeded_and_plants_the_feet():
    model = zoo.load("mdm_t2m")
    caps, lengths = ["a person walks forward quickly."] * 2, [60, 48]
    plain = model.sample(caps, lengths, steps=5, seed=3)[1]
    fg = FootGuidance(iterations=5)
    a = model.sample(caps, lengths, steps=5, seed=3, foot_guidance=fg)[1]
    b = model.sample(caps, lengths, steps=5, seed=3, foot_guidance=fg)[1]
    assert torch.equal(a, b)
    assert not torch.equal(a, plain)
    s = lambda j: np.mean([foot_skating_ratio(j[i, :n].numpy()) for i, n in enumerate(lengths)])
    assert s(a) <= s(plain)
    with pytest.raises(ValueError, match="foot_guidance"):
        model.sample(caps, lengths, steps=2, foot_guidance={"strength": 0.3})


@pytest.mark.parametrize("sigma,n", [(2.0, 40), (0.7, 9), (3.0, 5)])
def test_the_devices_low_pass_is_scipys(sigma, n):
    """Off the CPU the low-pass runs in torch (no read-back per iteration); it is scipy's filter."""
    from scipy.ndimage import gaussian_filter1d

    from humous_lite.sampling.foot_guidance import gaussian_nearest
    x = torch.randn(3, n, 7, generator=torch.Generator().manual_seed(0))
    want = torch.as_tensor(gaussian_filter1d(x.numpy(), sigma, axis=1, mode="nearest"))
    got = gaussian_nearest(x, sigma)
    assert got.dtype == x.dtype and torch.allclose(got, want, atol=1e-6), float((got - want).abs().max())
    assert gaussian_nearest(x.to("meta"), sigma).device.type == "meta"
