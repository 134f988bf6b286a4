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


@pytest.mark.slow
def test_every_method_runs(request_):
    caps, lengths, hint = request_
    assert set(TABLE1) | set(TABLE2) <= set(METHODS)
    cfg = RefineConfig(steps=2, warmup=1, ddim_steps=4)
    for name in METHODS:
        joints = generate(name, caps, lengths, hint, cfg)
        assert joints.shape == (2, 32, 22, 3) and torch.isfinite(joints).all(), name
    with pytest.raises(ValueError, match="method: expected one of"):
        generate("omnicontrol", caps, lengths, hint, cfg)


@pytest.mark.slow
def test_refining_methods_beat_their_unrefined_samples(request_):
    caps, lengths, hint = request_
    def err(name, steps=12):
        j = generate(name, caps, lengths, hint, RefineConfig(steps=steps, warmup=3, ddim_steps=4)).numpy()
        return control_errors(j, hint.positions.numpy(), hint.mask.numpy())["avg_err"]
    assert err("ours") < 0.5 * err("unrefined_spatial")
    # DNO's decorrelation weight (1000) takes a large share of each unit gradient: it needs more steps
    assert err("dno_lite", steps=40) < 0.5 * err("unrefined_text")
    assert np.isfinite(err("omnicontrol_lite"))


def test_every_method_makes_its_tensors_on_the_models_device(request_, meta_device):
    """On the meta device, where a tensor made on another device meets the model's and raises: every
    sampling method keeps its work on the device it is given, and hands back joints there. The refining
    methods' driver decides on the host which samples go on (one read-back per iteration), which meta
    cannot answer: their iteration runs on meta in tests/test_device_sampling.py, their driver on CUDA below."""
    caps, lengths, hint = request_
    cfg = RefineConfig(steps=1, warmup=1, ddim_steps=2, stop_below=0.0)
    sampling = [m for m in METHODS if METHODS[m][1] != "refine"]
    assert len(sampling) >= 4   # unrefined text, spatial, no-cycle and OmniControl-lite
    for name in sampling:
        joints = generate(name, caps, lengths, hint, cfg, device="meta")
        assert joints.device.type == "meta" and joints.shape == (2, 32, 22, 3), name


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
def test_every_method_on_cuda_gives_the_cpu_motions(request_):
    caps, lengths, hint = request_
    cfg = RefineConfig(steps=2, warmup=1, ddim_steps=4)
    for name in METHODS:
        cpu, gpu = generate(name, caps, lengths, hint, cfg), generate(name, caps, lengths, hint, cfg, device="cuda")
        assert gpu.device.type == "cuda"
        torch.testing.assert_close(gpu.cpu(), cpu, atol=1e-3, rtol=0, msg=name)
