"""The chain diagnostic of ``benchmarks/bench_branch_chain.py`` (``benchmarks/branch_chain_diagnostics.py``): its measures
are zero / one where they must be."""
import torch

import benchlib as benchmarking
from humous_lite.weights import zoo
from humous_lite.data.hints import make_hints
from branch_chain_diagnostics import hint_error, measure, speed_share


def test_measures_of_the_test_motions_themselves_and_a_short_run():
    model = zoo.load("spatial_cycle")
    b = benchmarking.test_batch(model.meta["train_config"]["data"], 6)  # the module's name: pytest would collect test_batch
    captions, lengths, x0, raw, gt = b.captions, b.lengths, b.x0, b.raw, b.joints
    mask = torch.arange(x0.shape[1])[None] < lengths[:, None]
    hint = make_hints(gt, lengths, joint=0, density=100, generator=torch.Generator().manual_seed(0))
    assert hint_error(model, x0, hint, mask) < 1e-5          # the test motion meets its own hint
    assert abs(speed_share(model, x0, raw, lengths) - 1.0) < 1e-6
    slow = model.normalizer.normalize(raw * torch.tensor([1.0, 0.5, 0.5] + [1.0] * 260))
    assert abs(speed_share(model, slow, raw, lengths) - 0.5) < 1e-5
    out = measure(model, captions, lengths, x0, raw, hint, steps=2, cfg_scale=1.0, seed=0)
    assert [c["t"] for c in out["chain"]] == [999, 499]
    # the branch reads the hint: at t = 999 the estimate is nearer to it than with an empty hint
    assert out["one_step"]["999"] < out["one_step_empty_hint"]["999"]
    # swapping in the test motion's own root velocity brings the sample nearer to the hint
    assert out["final"]["with_true_root_velocity"] < out["final"]["err"]
