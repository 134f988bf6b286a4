"""Every method of Tables 1 and 2 runs from a hint to motions; cheap budgets, shapes and effects."""
import numpy as np
import pytest
import torch

from humous_lite.evaluation.methods import METHODS, TABLE1, TABLE2, generate
from humous_lite.data.hints import make_hints
from humous_lite.metrics import control_errors
from humous_lite.sampling.refine import RefineConfig


@pytest.fixture(scope="module")
def request_():
    n = 32
    j = torch.zeros(2, n, 22, 3)
    j[:, :, 0, 1] = 0.9
    j[:, :, 0, 2] = torch.linspace(0, 1.2, n)
    hint = make_hints(j, [n, n - 4], joint=0, density=2, generator=torch.Generator().manual_seed(0))
    return ["a person walks forward"] * 2, [n, n - 4], hint


def test_every_method_runs(request_):
    caps, lengths, hint = request_
    assert set(TABLE1) | set(TABLE2) <= set(METHODS)
    cfg = RefineConfig(steps=2, warmup=1, ddim_steps=4)
    for name in METHODS:
        joints = generate(name, caps, lengths, hint, cfg)
        assert joints.shape == (2, 32, 22, 3) and torch.isfinite(joints).all(), name
    with pytest.raises(ValueError, match="method: expected one of"):
        generate("omnicontrol", caps, lengths, hint, cfg)


def test_refining_methods_beat_their_unrefined_samples(request_):
    caps, lengths, hint = request_
    def err(name, steps=12):
        j = generate(name, caps, lengths, hint, RefineConfig(steps=steps, warmup=3, ddim_steps=4)).numpy()
        return control_errors(j, hint.positions.numpy(), hint.mask.numpy())["avg_err"]
    assert err("ours") < 0.5 * err("unrefined_spatial")
    # DNO's decorrelation weight (1000) takes a large share of each unit gradient: it needs more steps
    assert err("dno_lite", steps=40) < 0.5 * err("unrefined_text")
    assert np.isfinite(err("omnicontrol_lite"))
