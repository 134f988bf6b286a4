"""Per-sample seeds: a sample's motion depends on its seed, caption, length and hint, not on its batch."""
import pytest
import torch

from humous_lite.weights import zoo
from humous_lite.evaluation.methods import LEARNING, TABLE1, TABLE2, generate
from humous_lite.data.hints import Hint, make_hints
from humous_lite.sampling.omnicontrol import guided_ddim_sample
from humous_lite.sampling.refine import RefineConfig
from humous_lite.seeding import as_seeds, randn_tensor, sample_seeds

CAPTIONS = ["a person walks forward", "a person jumps", "a person waves with the right hand"]
LENGTHS = [24, 40, 16]  # unequal, so that padding differs between a batch and a sample alone
ATOL = 1e-4             # metres: batched matmuls may sum in another order (measured gaps: at most 4.2e-6 m
                        # over every method of both tables)


def _hints(lengths, densities):
    """A hint per sample from a straight walk, sample i at keyframe density ``densities[i]``."""
    n = max(lengths)
    j = torch.zeros(1, n, 22, 3)
    j[..., 1] = 0.9
    j[..., 2] = torch.linspace(0, 1.5, n)[:, None]
    parts = [make_hints(j[:, :n], [m], joint=0, density=d, generator=torch.Generator().manual_seed(i))
             for i, (m, d) in enumerate(zip(lengths, densities))]
    return Hint(torch.cat([p.positions for p in parts]), torch.cat([p.mask for p in parts]))


def test_sample_seeds_are_distinct_and_batches_of_two_seeds_share_none():
    a, b = sample_seeds(0, 50), sample_seeds(1, 50)
    assert a == sample_seeds(0, 50) and a[:7] == sample_seeds(0, 7)  # a prefix does not depend on n
    assert len(set(a) | set(b)) == 100
    assert as_seeds([5, 6], 2) == [5, 6] and as_seeds(3, 2) == sample_seeds(3, 2)


def test_randn_tensor_rows_do_not_depend_on_the_batch():
    gens = lambda: [torch.Generator().manual_seed(s) for s in (1, 2)]
    wide = randn_tensor((2, 40, 5), gens(), lengths=[10, 30])
    narrow = randn_tensor((2, 30, 5), gens(), lengths=[10, 30])
    assert torch.equal(wide[:, :30], narrow) and not wide[:, 30:].any()  # N does not move the numbers
    alone = randn_tensor((1, 10, 5), [torch.Generator().manual_seed(1)], lengths=[10])
    assert torch.equal(wide[0, :10], alone[0]) and not wide[0, 10:].any()  # padding is zero, not noise
    one = torch.Generator().manual_seed(0)
    assert torch.equal(randn_tensor((2, 3), one), torch.randn((2, 3), generator=torch.Generator().manual_seed(0)))


@pytest.mark.parametrize("kwargs", [dict(steps=10), dict(steps=10, eta=0.5), dict(steps=10, sampler="ddpm")],
                         ids=["ddim", "ddim-eta", "ddpm"])
def test_a_caption_alone_gives_the_motion_it_gives_in_a_batch(t2m, kwargs):
    _, batch = t2m.sample(CAPTIONS, LENGTHS, seed=7, **kwargs)
    seeds = sample_seeds(7, len(CAPTIONS))
    for i, (c, m) in enumerate(zip(CAPTIONS, LENGTHS)):
        _, alone = t2m.sample([c], [m], seed=seeds[i:i + 1], **kwargs)
        assert torch.allclose(alone[0, :m], batch[i, :m], atol=ATOL), (i, float((alone[0, :m] - batch[i, :m]).abs().max()))
    _, first = t2m.sample(CAPTIONS[:1], LENGTHS[:1], seed=7, **kwargs)  # an int seed: the first caption matches
    assert torch.allclose(first[0], batch[0, :LENGTHS[0]], atol=ATOL)
    _, other = t2m.sample(CAPTIONS, LENGTHS, seed=8, **kwargs)
    assert (other[0, :LENGTHS[0]] - batch[0, :LENGTHS[0]]).abs().max() > 0.01  # the seed matters


def test_spatial_sample_and_guidance_are_batch_independent(spatial):
    hint = _hints(LENGTHS, [1, 100, 2])  # a 1-keyframe case beside a dense one: OmniControl's scale is per sample
    seeds = [11, 12, 13]
    _, batch = spatial.sample(CAPTIONS, LENGTHS, steps=10, seed=seeds, hint=hint)
    _, gbatch = guided_ddim_sample(spatial, CAPTIONS, LENGTHS, hint, steps=2, iterations=(2, 3), seed=seeds)
    for i, m in enumerate(LENGTHS):
        h = Hint(hint.positions[i:i + 1, :m], hint.mask[i:i + 1, :m])
        _, alone = spatial.sample([CAPTIONS[i]], [m], steps=10, seed=seeds[i:i + 1], hint=h)
        assert torch.allclose(alone[0], batch[i, :m], atol=ATOL)
        _, galone = guided_ddim_sample(spatial, [CAPTIONS[i]], [m], h, steps=2, iterations=(2, 3), seed=seeds[i:i + 1])
        assert torch.allclose(galone[0], gbatch[i, :m], atol=ATOL), (i, float((galone[0] - gbatch[i, :m]).abs().max()))


@pytest.mark.slow
@pytest.mark.parametrize("method", TABLE1 + TABLE2[:-1] + LEARNING)
def test_every_method_gives_a_case_the_same_motion_alone_or_in_a_mixed_batch(method):
    """Nothing couples the samples of a batch: not the noise, OmniControl's scale, the regularisers' draws,
    per-sample stopping or padding. Cases of three lengths and densities (1 keyframe beside a dense one)."""
    hint = _hints(LENGTHS, [1, 100, 5])
    # at 0.4 m the 5-keyframe case leaves every refining method's batch after the first iteration while the
    # others go on (measured), so per-sample stopping is part of what is compared
    cfg = RefineConfig(steps=3, warmup=1, ddim_steps=3, stop_below=0.4)
    seeds = [3, 4, 5]
    batch = generate(method, CAPTIONS, LENGTHS, hint, cfg, seed=seeds)
    for i, m in enumerate(LENGTHS):
        alone = generate(method, [CAPTIONS[i]], [m], Hint(hint.positions[i:i + 1, :m], hint.mask[i:i + 1, :m]),
                         cfg, seed=seeds[i:i + 1])
        gap = float((alone[0] - batch[i, :m]).abs().max())
        assert gap < ATOL, (method, i, gap)


@pytest.mark.slow
def test_the_mixed_batch_stops_one_case_early_in_every_refining_method():
    """The premise of the test above: at its 0.4 m threshold each refining method freezes at least one of the
    three cases after the first iteration while another goes on, so per-sample stopping is compared too."""
    from dataclasses import replace

    from humous_lite.evaluation.methods import METHODS
    from humous_lite.sampling.refine import initial_noise, refine
    from humous_lite.seeding import generators
    hint = _hints(LENGTHS, [1, 100, 5])
    cfg = RefineConfig(steps=3, warmup=1, ddim_steps=3, stop_below=0.4)
    lengths = torch.tensor(LENGTHS)
    for method, (checkpoint, how, overrides, spatial) in METHODS.items():
        if how != "refine":
            continue
        model, c = zoo.load(checkpoint), replace(cfg, **overrides)
        x_T = randn_tensor((3, max(LENGTHS), model.model.config.feature_dim), generators([3, 4, 5], 3), lengths)
        z = initial_noise(model, CAPTIONS, lengths, hint, c, spatial, x_T=x_T)
        active = [h["active"] for h in refine(model, CAPTIONS, lengths, hint, c, spatial=spatial, z_init=z, progress=False).history]
        assert active[0] == 3 and 1 <= min(active[1:]) < 3, (method, active)


def test_the_sampling_set_up_draws_each_captions_noise_and_slices_the_hint():
    from humous_lite.sampling.setup import prepare
    from humous_lite.seeding import generators
    model = zoo.load("spatial_cycle")
    lengths = torch.tensor(LENGTHS)
    h = _hints(LENGTHS, [2, 5, 1])
    wide = Hint(torch.cat([h.positions, torch.zeros(3, 8, 22, 3)], 1), torch.cat([h.mask, torch.zeros(3, 8, 22, dtype=torch.bool)], 1))
    s = prepare(model, CAPTIONS, lengths, wide, steps=4, seed=7)
    n = max(LENGTHS)
    assert torch.equal(s.mask, torch.arange(n)[None] < lengths[:, None])
    assert s.hint.positions.shape == (3, n, 22, 3) and torch.equal(s.hint.mask, h.mask)
    assert torch.equal(s.x_T, randn_tensor((3, n, 263), generators(7, 3), lengths))
    assert s.scheduler.num_inference_steps == 4 and s.text.shape[0] == 3
    alone = prepare(model, CAPTIONS[1:2], lengths[1:2], wide[1:2], steps=4, seed=sample_seeds(7, 3)[1:2])
    assert torch.equal(alone.x_T[0], s.x_T[1, :LENGTHS[1]])
    # the sampler runs what the set-up built: its x_T, given back, gives the same motion
    a = model.sample(CAPTIONS, lengths, steps=2, seed=7, hint=wide)[1]
    b = model.sample(CAPTIONS, lengths, steps=2, seed=0, x_T=s.x_T, hint=wide)[1]
    assert torch.equal(a, b)


def test_the_sampling_set_up_is_written_once():
    """The samplers' frame mask and the default CFG scale are made in one place (``sampling/setup.py``)."""
    import inspect
    import re
    from pathlib import Path

    import humous_lite
    from humous_lite.sampling.omnicontrol import guided_ddim_sample as omni
    from humous_lite.sampling.pipeline import TextToMotion
    from humous_lite.sampling.setup import CFG_SCALE
    root = Path(humous_lite.__file__).parent
    mask_line = re.compile(r"torch\.arange\(n\b[^)]*\)\[None\] < lengths")
    bench = Path(__file__).parents[1] / "benchmarks"
    files = sorted((root / "sampling").glob("*.py")) + sorted(bench.glob("*.py"))
    where = [p.name for p in files if mask_line.search(p.read_text())]
    assert where == ["setup.py"], where
    for f in (TextToMotion.sample, omni):
        assert inspect.signature(f).parameters["cfg_scale"].default is CFG_SCALE
    assert RefineConfig().cfg_scale is CFG_SCALE
    assert not [p.name for p in bench.glob("*.py") if re.search(r"default=2\.5\b", p.read_text())]
