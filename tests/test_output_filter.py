"""The noise-gated output filter of the MDM and fine-tuning it on a frozen model (TrainConfig.init, train_only)."""
import numpy as np
import pytest
import torch
from scipy.ndimage import convolve1d

from humous_lite.weights import zoo, recipes
from humous_lite.data import stub_path
from humous_lite.models.controlnet import SpatialMDM
from humous_lite.models.mdm import MDM, MDMConfig, OutputFilter
from humous_lite.train import CheckpointMismatch, TrainConfig, train

SMALL = MDMConfig(d_model=32, num_layers=2, num_heads=2, ff_size=64)
FILTERED = MDMConfig(**{**SMALL.to_dict(), "output_filter": 5})


def _batch():
    g = torch.Generator().manual_seed(0)
    x, text = torch.randn(2, 40, 263, generator=g), torch.randn(2, 384, generator=g)
    mask = torch.ones(2, 40, dtype=torch.bool)
    mask[1, 30:] = False
    return x, torch.tensor([900, 10]), text, mask


def test_a_new_filter_leaves_the_model_unchanged_and_ignores_padding():
    torch.manual_seed(0)
    plain = MDM(SMALL).eval()
    filtered = MDM(FILTERED).eval()
    missing, unexpected = filtered.load_state_dict(plain.state_dict(), strict=False)
    assert not unexpected and missing and all(k.startswith("output_filter.") for k in missing)
    x, t, text, mask = _batch()
    with torch.no_grad():
        assert (filtered(x, t, text, mask) - plain(x, t, text, mask)).abs().max() < 1e-6
        # the zero-gated filter in a spatial model changes nothing either
        sp = SpatialMDM(filtered, np.zeros((22, 3)), np.ones((22, 3))).eval()
        from humous_lite.data.hints import Hint
        hint = Hint(torch.zeros(2, 40, 22, 3), torch.zeros(2, 40, 22, dtype=torch.bool))
        assert (sp(x, t, text, mask, hint=hint) - plain(x, t, text, mask)).abs().max() < 1e-6
        # once the gate opens, the output changes, but padded frames still never reach real ones
        torch.nn.init.normal_(filtered.output_filter.gate[-1].weight, std=0.5)
        out = filtered(x, t, text, mask)
        assert (out - plain(x, t, text, mask)).abs().max() > 1e-2
        x2 = x.clone()
        x2[1, 30:] = 100.0
        torch.testing.assert_close(filtered(x2, t, text, mask)[1, :30], out[1, :30])


def test_the_open_filter_is_binomial_smoothing_against_scipy():
    """Gate 1 everywhere: x + (k - 1) * x = k * x, with k the binomial (1 4 6 4 1) / 16 and the motion's
    last real frame repeated past its length (scipy's mode "nearest" on the real frames)."""
    f = OutputFilter(263, 32, 5)
    with torch.no_grad():
        f.gate[-1].bias.fill_(1.0)
    x, _, _, mask = _batch()
    with torch.no_grad():
        out = f(x, torch.zeros(2, 32), mask)
    for i, n in enumerate((40, 30)):
        ref = convolve1d(x[i, :n].numpy(), np.array([1, 4, 6, 4, 1]) / 16, axis=0, mode="nearest")
        np.testing.assert_allclose(out[i, :n].numpy(), ref, atol=1e-5)
    with pytest.raises(ValueError, match="output_filter: expected an odd number of taps >= 3"):
        OutputFilter(263, 32, 4)


def _cfg(**kw):
    base = dict(data=str(stub_path()), steps=6, batch_size=4, warmup=2, log_every=2, seed=3, text_encoder="bow")
    return TrainConfig(**{**base, **kw})


@pytest.mark.slow
def test_fine_tuning_the_filter_moves_only_the_filter(tmp_path):
    train(_cfg(), SMALL, out=tmp_path / "base.pt", progress=False)
    start = zoo.load(path=tmp_path / "base.pt")
    out = train(_cfg(init=str(tmp_path / "base.pt"), train_only="output_filter", lr=1e-2), FILTERED, progress=False)
    for k, v in start.model.state_dict().items():
        assert torch.equal(out["ema"][k], v) and torch.equal(out["model"][k], v), k
    assert out["ema"]["output_filter.gate.2.weight"].abs().max() > 0
    assert out["text_encoder_state"] is not None
    for k, v in start.text_state.items():
        assert torch.equal(out["text_encoder_state"][k], v), k
    with pytest.raises(CheckpointMismatch, match="only output_filter may be added"):
        train(_cfg(init=str(tmp_path / "base.pt")), MDMConfig(**{**FILTERED.to_dict(), "d_model": 64, "num_heads": 2}),
              progress=False)
    with pytest.raises(ValueError, match="train_only: no parameter of the model starts with 'nothing'"):
        train(_cfg(init=str(tmp_path / "base.pt"), train_only="nothing"), FILTERED, progress=False)


@pytest.mark.slow
def test_the_shipped_recipe_fine_tunes_the_shipped_base(tmp_path):
    """``recipes.train_recipe("mdm_t2m", "smoke")`` starts from the shipped transformer (``mdm_t2m_base``): after 30
    steps its weights are near those (a fresh initialisation is nowhere near), the filter has opened, and
    the result loads and samples like any text-to-motion model."""
    payload = recipes.train_recipe("mdm_t2m", "smoke", out=tmp_path / "ft.pt", progress=False)
    base = zoo.load("mdm_t2m_base").model.state_dict()
    w = lambda sd: torch.cat([sd[k].flatten().float() for k in base if sd[k].is_floating_point()])
    start, end = w(base), w(payload["model"])
    fresh = w(MDM(recipes.RECIPES["mdm_t2m"]["smoke"][1]).state_dict())
    assert 0 < (end - start).norm() < 0.05 * start.norm() < (fresh - start).norm()
    assert payload["ema"]["output_filter.gate.2.bias"].abs().max() > 0
    model = zoo.load(path=tmp_path / "ft.pt")
    x0, joints = model.sample(["a person walks forward"], [40], steps=5)
    assert x0.shape == (1, 40, 263) and torch.isfinite(joints).all()
