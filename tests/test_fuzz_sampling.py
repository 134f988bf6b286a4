"""Hostile inputs to the samplers, and the per-sample seed promise under every sampler option.

Every bad input gets one clear error naming the argument the user gave, before any work starts (the text
encoder is made to fail, so an error raised after it would not match); an input of an exactly convertible
dtype gives the result of its float32 copy. A caption sampled alone equals itself inside a batch of other
captions of other lengths, with every sampler option.
"""
import re

import pytest
import torch

from humous_lite.data.hints import Hint
from humous_lite.diffusion import DDIMScheduler, DDPMScheduler, GaussianDiffusion, ddim_sample, ddpm_sample, dual_guided, guided
from humous_lite.sampling.foot_guidance import FootGuidance, plant_feet, with_foot_guidance
from humous_lite.sampling.guidance import gradient_steps, largest_curvature
from humous_lite.sampling.omnicontrol import guided_ddim_sample
from humous_lite.sampling.pipeline import TextToMotion
from humous_lite.sampling.refine import RefineConfig, initial_noise, refine
from humous_lite.seeding import generators, randn_tensor, sample_seeds

CAPTIONS = ["a person walks forward", "a person jumps", "a person waves with the right hand"]
LENGTHS = [24, 40, 16]  # unequal: a sample alone has no padding, in the batch it has some
ATOL = 1e-5             # metres


def _hint(lengths, n=None):
    """A pelvis hint per sample: a straight walk at every 4th frame of the sample's own frames."""
    n = max(lengths) if n is None else n
    mask = torch.zeros(len(lengths), n, 22, dtype=torch.bool)
    pos = torch.zeros(len(lengths), n, 22, 3)
    for i, m in enumerate(lengths):
        mask[i, 3:m:4, 0] = True
        pos[i, :m, 0, 1] = 0.9
        pos[i, :m, 0, 2] = torch.linspace(0, 0.04 * m, m)
    return Hint(pos * mask[..., None], mask)


def _alone(hint, i, m):
    return Hint(hint.positions[i:i + 1, :m], hint.mask[i:i + 1, :m])


# --------------------------------------------------------------------------------- the seed promise
def _sample(model, captions, lengths, seeds, hint, **kw):
    return model.sample(captions, lengths, seed=seeds, hint=hint, **kw)[1]


def _omni(model, captions, lengths, seeds, hint):
    return guided_ddim_sample(model, captions, lengths, hint, steps=2, iterations=(3, 4), seed=seeds)[1]


def _refine(model, captions, lengths, seeds, hint):
    config = RefineConfig(steps=3, warmup=1, ddim_steps=2, inversion_steps=2)
    lengths = torch.tensor(lengths)
    x_T = randn_tensor((len(captions), int(lengths.max()), model.model.config.feature_dim), generators(seeds, len(captions)), lengths)
    z = initial_noise(model, captions, lengths, hint, config, True, x_T=x_T)
    return refine(model, captions, lengths, hint, config, z_init=z, progress=False).joints


OPTIONS = {  # option: (model fixture, sampler, uses a hint)
    "ddim": ("t2m", lambda m, *a: _sample(m, *a, steps=3), False),
    "ddpm": ("t2m", lambda m, *a: _sample(m, *a, steps=3, sampler="ddpm"), False),
    "ddim eta 0.5": ("t2m", lambda m, *a: _sample(m, *a, steps=3, eta=0.5), False),
    "foot guidance": ("t2m", lambda m, *a: _sample(m, *a, steps=3, foot_guidance=FootGuidance(t_max=999)), False),
    "spatial hint": ("spatial", lambda m, *a: _sample(m, *a, steps=3), True),
    "spatial hint_cfg_scale 2": ("spatial", lambda m, *a: _sample(m, *a, steps=3, hint_cfg_scale=2.0), True),
    "spatial foot guidance": ("spatial", lambda m, *a: _sample(m, *a, steps=3, foot_guidance=FootGuidance(t_max=999)), True),
    "omnicontrol": ("spatial", _omni, True),
    "refine": ("spatial", _refine, True),
}


@pytest.mark.parametrize("option", list(OPTIONS))
def test_a_caption_alone_equals_itself_in_a_batch(option, request):
    fixture, run, uses_hint = OPTIONS[option]
    model = request.getfixturevalue(fixture)
    seeds = sample_seeds(5, len(CAPTIONS))
    hint = _hint(LENGTHS) if uses_hint else None
    batch = run(model, CAPTIONS, LENGTHS, seeds, hint)
    for i, m in enumerate(LENGTHS):
        alone = run(model, [CAPTIONS[i]], [m], seeds[i:i + 1], _alone(hint, i, m) if uses_hint else None)
        gap = float((alone[0, :m] - batch[i, :m]).abs().max())
        assert gap < ATOL, (option, i, gap)
    other = run(model, CAPTIONS[:1], LENGTHS[:1], sample_seeds(6, 1), _alone(hint, 0, LENGTHS[0]) if uses_hint else None)
    assert float((other[0] - batch[0, :LENGTHS[0]]).abs().max()) > 1e-3  # the seed matters


def test_foot_guidance_of_a_clip_does_not_read_the_padding_of_its_batch(t2m):
    x = torch.randn(2, 48, 263, generator=torch.Generator().manual_seed(0)) * 0.5
    mask = torch.arange(48)[None] < torch.tensor([48, 30])[:, None]
    cfg = FootGuidance(iterations=3)
    batch = plant_feet(x, t2m.normalizer, mask, cfg)
    alone = plant_feet(x[1:, :30], t2m.normalizer, mask[1:, :30], cfg)
    assert torch.equal(batch[1, :30], alone[0])
    assert torch.equal(batch[1, 30:], x[1, 30:])  # padding is left alone


def test_foot_guidance_does_not_amplify_round_off(t2m):
    """A 1e-6 change of the estimate stays a change of that order (Polyak's step alone: up to 20 units)."""
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 80, 263, generator=g) * 0.5
    mask = torch.ones(2, 80, dtype=torch.bool)
    a = plant_feet(x, t2m.normalizer, mask)
    b = plant_feet(x + 1e-6 * torch.randn(x.shape, generator=g), t2m.normalizer, mask)
    assert float((a - b).abs().max()) < 1e-4


def test_the_step_cap_is_the_largest_stable_step():
    curv = torch.tensor([[1.0, 4.0, 2.0], [0.5, 0.5, 0.25]])  # per sample: y^T diag(curv) y / 2
    objective = lambda y: 0.5 * (curv[:, None] * y ** 2).flatten(1).sum(1)
    y0 = torch.ones(2, 5, 3)
    torch.testing.assert_close(largest_curvature(y0, objective, iterations=30), torch.tensor([4.0, 0.5]), rtol=1e-3, atol=0)
    huge = lambda v, g, d: 1e6
    assert float(gradient_steps(y0, objective, 3, huge).abs().max()) > 1e6           # the step diverges
    capped = gradient_steps(y0, objective, 3, huge, stable=30)
    assert float(capped.abs().max()) <= 1.0 and float(objective(capped).max()) < float(objective(y0).min())


# ------------------------------------------------------------------------------------- bad inputs
def _spatial_hint(n=20, value=0.0):
    mask = torch.zeros(1, n, 22, dtype=torch.bool)
    mask[:, 5, 0] = True
    pos = torch.zeros(1, n, 22, 3)
    pos[0, 5, 0, 2] = value
    return Hint(pos, mask)


def _nan_weights(model):
    broken = TextToMotion(**{k: getattr(model, k) for k in ("normalizer", "diffusion", "text_encoder", "meta", "text_state")},
                          model=__import__("copy").deepcopy(model.model))
    with torch.no_grad():
        next(broken.model.parameters()).view(-1)[0] = float("nan")
    return broken


def _ddim(steps=2):
    s = DDIMScheduler(GaussianDiffusion())
    s.set_timesteps(steps)
    return s


def _ddpm(steps=2):
    s = DDPMScheduler(GaussianDiffusion())
    s.set_timesteps(steps)
    return s


ident = lambda x, t: x
NAN = float("nan")
BAD = [  # (name, call on (t2m, spatial), the error's pattern)
    # knobs that are finite but absurd
    ("sample cfg_scale 1e6", lambda t, s: t.sample(["a"], [8], steps=1, cfg_scale=1e6), r"cfg_scale: expected a guidance scale in \[-100, 100\]"),
    ("sample cfg_scale -1e3", lambda t, s: t.sample(["a"], [8], steps=1, cfg_scale=-1e3), r"cfg_scale: expected a guidance scale"),
    ("sample hint_cfg_scale 1e30", lambda t, s: s.sample(["a"], [20], steps=1, hint=_spatial_hint(), hint_cfg_scale=1e30), r"hint_cfg_scale: expected a guidance scale"),
    ("guidance cfg_scale 1e6", lambda t, s: guided_ddim_sample(s, ["a"], [20], _spatial_hint(), steps=1, cfg_scale=1e6), r"cfg_scale: expected a guidance scale"),
    ("guided scale 1e6", lambda t, s: guided(lambda x, tt, u: x, 1e6), r"scale: expected a guidance scale"),
    ("dual_guided hint_scale 1e30", lambda t, s: dual_guided(lambda x, tt, u, h: x, 2.5, 1e30), r"hint_scale: expected a guidance scale"),
    ("sample eta 2", lambda t, s: t.sample(["a"], [8], steps=1, eta=2.0), r"eta: expected a number >= 0 and <= 1"),
    ("sample eta with ddpm", lambda t, s: t.sample(["a"], [8], steps=1, sampler="ddpm", eta=0.5), r"eta: applies to sampler='ddim' only"),
    ("ddim_sample eta 1.5", lambda t, s: ddim_sample(ident, torch.zeros(1, 4, 3), _ddim(), eta=1.5, progress=False), r"eta: expected a number >= 0 and <= 1"),
    ("DDIM step eta 3", lambda t, s: _ddim().step(torch.zeros(1, 4), 999, torch.zeros(1, 4), eta=3.0), r"eta: expected a number >= 0 and <= 1"),
    ("sample x_T 1e30", lambda t, s: t.sample(["a"], [8], steps=1, x_T=torch.full((1, 8, 263), 1e30)), r"x_T: expected values within \+-1000"),
    ("guidance x_T 1e30", lambda t, s: guided_ddim_sample(s, ["a"], [20], _spatial_hint(), steps=1, x_T=torch.full((1, 20, 263), 1e30)), r"x_T: expected values within"),
    ("sample hint 1e30 m", lambda t, s: s.sample(["a"], [20], steps=1, hint=_spatial_hint(value=1e30)), r"hint.positions: expected metres within \+-1000"),
    ("guidance hint 1e30 m", lambda t, s: guided_ddim_sample(s, ["a"], [20], _spatial_hint(value=1e30), steps=1), r"hint.positions: expected metres within"),
    ("guidance scale 1e30", lambda t, s: guided_ddim_sample(s, ["a"], [20], _spatial_hint(), steps=1, scale=1e30), r"scale: expected a step scale in \(0, 1000\]"),
    ("guidance iterations 1e9", lambda t, s: guided_ddim_sample(s, ["a"], [20], _spatial_hint(), steps=1, iterations=(10, 10 ** 9)), r"iterations: expected at most 10000"),
    ("guidance floor -1", lambda t, s: guided_ddim_sample(s, ["a"], [20], _spatial_hint(), steps=1, floor=-1.0), r"floor: expected a variance floor in \[0, 1\]"),
    ("foot iterations 1e9", lambda t, s: FootGuidance(iterations=10 ** 9), r"iterations: expected an integer in 1\.\.1000"),
    ("foot sigma inf", lambda t, s: FootGuidance(sigma=float("inf")), r"sigma: expected frames in \[0, 100\]"),
    ("foot sigma 1e9", lambda t, s: FootGuidance(sigma=1e9), r"sigma: expected frames in \[0, 100\]"),
    # wrong types and containers
    ("sample captions dict", lambda t, s: t.sample({"a": 1}, [8], steps=1), r"captions: expected a list of strings .* got dict"),
    ("sample captions set", lambda t, s: t.sample({"a person walks"}, [8], steps=1), r"captions: expected a list of strings .* got set"),
    ("sample captions generator", lambda t, s: t.sample((c for c in ["a"]), [8], steps=1), r"captions: expected a list of strings .* got generator"),
    ("guidance captions dict", lambda t, s: guided_ddim_sample(s, {"a": 1}, [20], _spatial_hint(), steps=1), r"captions: expected a list of strings"),
    ("refine captions dict", lambda t, s: refine(s, {"a": 1}, [20], _spatial_hint(), RefineConfig(steps=1)), r"captions: expected a list of strings"),
    ("sample seed float tensor", lambda t, s: t.sample(["a"], [8], steps=1, seed=torch.tensor(3.5)), r"seed: expected an integer >= 0 or a list"),
    ("sample seed bool tensor", lambda t, s: t.sample(["a"], [8], steps=1, seed=torch.tensor(True)), r"seed: expected an integer >= 0 or a list"),
    ("guidance seed 2-d tensor", lambda t, s: guided_ddim_sample(s, ["a"], [20], _spatial_hint(), steps=1, seed=torch.ones(1, 1, dtype=torch.long)), r"seed: expected an integer"),
    ("sample seed over 64 bits", lambda t, s: t.sample(["a"], [8], steps=1, seed=[2 ** 64]), r"seed\[0\]: expected a seed in 0\.\.2\^64 - 1"),
    ("sample x_T complex", lambda t, s: t.sample(["a"], [8], steps=1, x_T=torch.zeros(1, 8, 263, dtype=torch.complex64)), r"x_T: expected a float tensor"),
    ("sample x_T float64 beyond float32", lambda t, s: t.sample(["a"], [8], steps=1, x_T=torch.full((1, 8, 263), 1e300, dtype=torch.float64)), r"x_T: expected values within"),
    ("guidance x_T shape", lambda t, s: guided_ddim_sample(s, ["a"], [20], _spatial_hint(), steps=1, x_T=torch.zeros(1, 19, 263)), r"x_T: expected shape"),
    ("guidance iterations one count", lambda t, s: guided_ddim_sample(s, ["a"], [20], _spatial_hint(), steps=1, iterations=(1,)), r"iterations: expected two counts"),
    ("guidance model", lambda t, s: guided_ddim_sample(s.model, ["a"], [20], _spatial_hint(), steps=1), r"model: expected a TextToMotion"),
    ("sample progress string", lambda t, s: t.sample(["a"], [8], steps=1, progress="yes"), r"progress: expected True or False"),
    ("foot move_root string", lambda t, s: FootGuidance(move_root="no"), r"move_root: expected True or False"),
    ("foot strength string", lambda t, s: FootGuidance(strength="0.3"), r"strength: expected a fraction in \(0, 1\]"),
    ("foot iterations bool", lambda t, s: FootGuidance(iterations=True), r"iterations: expected an integer"),
    ("plant_feet config", lambda t, s: plant_feet(torch.zeros(1, 8, 263), t.normalizer, torch.ones(1, 8, dtype=torch.bool), {}), r"config: expected a FootGuidance"),
    ("plant_feet mask gap", lambda t, s: plant_feet(torch.zeros(1, 8, 263), t.normalizer, torch.tensor([[True, False] * 4])), r"mask: expected each sample's real frames first"),
    ("with_foot_guidance mask dtype", lambda t, s: with_foot_guidance(ident, t.normalizer, torch.ones(1, 8)), r"mask: expected a bool tensor"),
    # messages that must blame the argument given, not the features
    ("sample x_T NaN", lambda t, s: t.sample(["a"], [8], steps=1, x_T=torch.full((1, 8, 263), NAN)), r"x_T: contains NaN"),
    ("guidance x_T NaN", lambda t, s: guided_ddim_sample(s, ["a"], [20], _spatial_hint(), steps=1, x_T=torch.full((1, 20, 263), NAN)), r"x_T: contains NaN"),
    ("guidance x_T inf", lambda t, s: guided_ddim_sample(s, ["a"], [20], _spatial_hint(), steps=1, x_T=torch.full((1, 20, 263), float("inf"))), r"x_T: contains NaN"),
    ("ddim_sample x_T NaN", lambda t, s: ddim_sample(ident, torch.full((1, 4, 3), NAN), _ddim(), progress=False), r"x_T: contains NaN"),
    ("ddpm_sample x_T inf", lambda t, s: ddpm_sample(ident, torch.full((1, 4, 3), float("inf")), _ddpm(), progress=False), r"x_T: contains NaN"),
    ("guidance cfg_scale NaN", lambda t, s: guided_ddim_sample(s, ["a"], [20], _spatial_hint(), steps=1, cfg_scale=NAN), r"cfg_scale: expected a finite number"),
    ("guidance scale NaN", lambda t, s: guided_ddim_sample(s, ["a"], [20], _spatial_hint(), steps=1, scale=NAN), r"scale: expected a finite number"),
    ("ddim_sample eta NaN", lambda t, s: ddim_sample(ident, torch.zeros(1, 4, 3), _ddim(), eta=NAN, progress=False), r"eta: expected a finite number"),
    ("sample NaN weights", lambda t, s: _nan_weights(t).sample(["a"], [8], steps=1), r"model: the checkpoint's model\..* NaN or infinite"),
    ("spatial sample NaN weights", lambda t, s: _nan_weights(s).sample(["a"], [20], steps=1, hint=_spatial_hint()), r"model: the checkpoint's model\..* NaN"),
    ("guidance NaN weights", lambda t, s: guided_ddim_sample(_nan_weights(s), ["a"], [20], _spatial_hint(), steps=1), r"model: the checkpoint's model\..* NaN"),
    ("refine lr NaN", lambda t, s: refine(s, ["a"], [20], _spatial_hint(), RefineConfig(steps=1, lr=NAN)), r"config\.lr: expected a finite number"),
]


@pytest.fixture()
def no_work(monkeypatch):
    """The text encoder fails: an error raised after the work started is not the argument's."""
    def encoder(self):
        raise AssertionError("the work started before the arguments were checked")
    monkeypatch.setattr(TextToMotion, "encoder", encoder)


@pytest.mark.filterwarnings("ignore:hint")  # a 1e30 m keyframe also gets validate_hint's speed warning
@pytest.mark.parametrize("name, call, pattern", BAD, ids=[b[0] for b in BAD])
def test_a_bad_input_is_named_before_any_work(name, call, pattern, t2m, spatial, no_work):
    with pytest.raises(ValueError, match=pattern) as err:
        call(t2m, spatial)
    assert "features:" not in str(err.value) and "\n" not in str(err.value)


def test_the_guidance_scale_bound_is_inclusive(t2m):
    t2m.sample(["a"], [8], steps=1, cfg_scale=100.0)
    with pytest.raises(ValueError, match=re.escape("got 100.5")):
        t2m.sample(["a"], [8], steps=1, cfg_scale=100.5)


def test_exactly_convertible_inputs_give_the_float32_result(t2m, spatial):
    x16 = torch.randn(2, 12, 263, generator=torch.Generator().manual_seed(0)).half()
    base = t2m.sample(["a", "b"], [12, 9], steps=2, x_T=x16.float())[1]
    assert torch.equal(t2m.sample(["a", "b"], [12, 9], steps=2, x_T=x16)[1], base)
    assert torch.equal(t2m.sample(["a", "b"], [12, 9], steps=2, x_T=x16.bfloat16().float())[1],
                       t2m.sample(["a", "b"], [12, 9], steps=2, x_T=x16.bfloat16())[1])
    hint = _spatial_hint()
    h16 = torch.randn(1, 20, 263, generator=torch.Generator().manual_seed(2)).half()
    g = guided_ddim_sample(spatial, ["a"], [20], hint, steps=1, iterations=(1, 1), x_T=h16.float())[1]
    assert torch.equal(guided_ddim_sample(spatial, ["a"], [20], hint, steps=1, iterations=(1, 1), x_T=h16)[1], g)
    # seeds: a 0-d integer tensor is its int, a 1-D one its list
    assert torch.equal(t2m.sample(["a"], [8], steps=1, seed=torch.tensor(3))[1], t2m.sample(["a"], [8], steps=1, seed=3)[1])
    assert torch.equal(t2m.sample(["a", "b"], [8, 8], steps=1, seed=torch.tensor([3, 4]))[1],
                       t2m.sample(["a", "b"], [8, 8], steps=1, seed=[3, 4])[1])
    assert torch.equal(t2m.sample(("a", "b"), [8, 8], steps=1)[1], t2m.sample(["a", "b"], [8, 8], steps=1)[1])


def test_a_float16_z_init_refines_as_its_float32_copy(spatial):
    hint = _spatial_hint()
    z = torch.randn(1, 20, 263, generator=torch.Generator().manual_seed(1)).half()
    cfg = RefineConfig(steps=1, warmup=0, ddim_steps=2)
    a = refine(spatial, ["a"], [20], hint, cfg, z_init=z, progress=False).joints
    b = refine(spatial, ["a"], [20], hint, cfg, z_init=z.float(), progress=False).joints
    assert torch.equal(a, b)
