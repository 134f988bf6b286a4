"""Sampling on any device: every tensor the samplers make is made on the model's device.

The ``meta`` device holds shapes and no values. An op that mixes a meta tensor with a CPU tensor of more
than one element raises, and so does reading a value back (``.item()``, ``.cpu()``, ``bool()``), so a
run on meta shows that nothing in the loop is made on the wrong device or read back. Three things meta
cannot follow, and what the ``meta_device`` fixture does about each (nothing else is changed):

- checks of values (finite weights, finite features and x_T: ``check_weights``, ``float_tensor``) have
  nothing to check on meta: they are let through for meta tensors;
- the spatial branch gathers its cross-attention keys by counting the hinted frames (``key_tokens``),
  which meta cannot count: it takes its own all-keys branch (every key, masked: the same softmax);
- ``refine()`` is a batch driver that decides on the host which samples go on (one read-back per
  iteration, by design), so meta runs :func:`~humous_lite.sampling.refine.refine_step`, the iteration
  itself, and CUDA runs the driver. Foot guidance is not run on meta: its foot term
  (``losses.foot_contact_loss``) still makes its frame mask on the CPU.

The same tests run on CUDA when it is present, with nothing patched, and there each result is also
compared with the CPU's (the noise comes from CPU generators, so a seed gives the same motions up to
float tolerance).
"""
import copy

import pytest
import torch

from humous_lite.data.hints import make_hints
from humous_lite.representation import features_to_joints
from humous_lite.sampling.omnicontrol import guided_ddim_sample
from humous_lite.sampling.refine import RefineConfig, refine, refine_step
from humous_lite.sampling.setup import as_device, prepare
from humous_lite.weights import zoo

@pytest.fixture
def device(request):
    if request.param == "meta":
        request.getfixturevalue("meta_device")
    return request.param


CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
DEVICES = [pytest.param("meta", id="meta"), pytest.param("cuda", id="cuda", marks=CUDA)]
CAPTIONS, LENGTHS = ["a person walks forward", "a person jumps"], torch.tensor([12, 9])


def _on(name: str, device: str):
    return copy.deepcopy(zoo.load(name)).to(device)


def _hint(model_name="spatial_cycle", n=12):
    m = zoo.load(model_name)
    x = 0.3 * torch.randn(2, n, 263, generator=torch.Generator().manual_seed(0))
    gt = features_to_joints(m.normalizer.denormalize(x))
    return make_hints(gt, LENGTHS, joint=0, density=2, generator=torch.Generator().manual_seed(1))


def _close(a, b, atol=1e-3):
    assert torch.allclose(a.cpu(), b, atol=atol), float((a.cpu() - b).abs().max())


def test_meta_refuses_what_these_tests_rely_on():
    x = torch.ones(3, device="meta")
    with pytest.raises((RuntimeError, NotImplementedError)):
        x + torch.ones(3)                     # a tensor made on the CPU
    with pytest.raises((RuntimeError, NotImplementedError)):
        x.sum().item()                        # a read-back
    with pytest.raises((RuntimeError, NotImplementedError)):
        x.cpu()


def test_to_moves_the_model_and_returns_it():
    m = copy.deepcopy(zoo.load("spatial_cycle"))
    assert m.device == torch.device("cpu")
    assert m.to("meta") is m and m.device.type == "meta"
    assert {p.device.type for p in m.model.parameters()} == {"meta"}        # the MDM and the branch
    assert {b.device.type for b in m.model.buffers()} == {"meta"}


@pytest.mark.parametrize("device", ["gpu", "cuda:x", "tpu", 3.5, "cpu:"])
def test_an_unknown_device_is_refused_naming_it(device):
    m = copy.deepcopy(zoo.load("mdm_t2m"))
    with pytest.raises(ValueError, match="device"):
        m.to(device)
    assert m.device.type == "cpu"  # before any work


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_without_a_cuda_device_is_refused():
    m = copy.deepcopy(zoo.load("mdm_t2m"))
    with pytest.raises(ValueError, match=r"device: 'cuda'.*no CUDA device"):
        m.to("cuda")
    with pytest.raises(ValueError, match="device"):
        as_device("cuda:1")
    assert m.device.type == "cpu"


@pytest.mark.parametrize("device", DEVICES, indirect=True)
def test_ddim_sample_with_cfg(device):
    m = _on("mdm_t2m", device)
    x0, joints = m.sample(CAPTIONS, LENGTHS, steps=2, cfg_scale=2.5, seed=0)
    assert x0.device.type == device and joints.device.type == device
    assert x0.shape == (2, 12, 263) and joints.shape == (2, 12, 22, 3)
    if device != "meta":
        ref = zoo.load("mdm_t2m").sample(CAPTIONS, LENGTHS, steps=2, cfg_scale=2.5, seed=0)
        _close(x0, ref[0]), _close(joints, ref[1])


@pytest.mark.parametrize("device", DEVICES, indirect=True)
def test_spatial_sample_with_a_hint_and_stochastic_steps(device):
    m, hint = _on("spatial_cycle", device), _hint()
    x0, joints = m.sample(CAPTIONS, LENGTHS, steps=2, seed=1, hint=hint, eta=0.5, hint_cfg_scale=2.0)
    assert x0.device.type == device and joints.shape == (2, 12, 22, 3)
    if device != "meta":
        ref = zoo.load("spatial_cycle").sample(CAPTIONS, LENGTHS, steps=2, seed=1, hint=hint, eta=0.5, hint_cfg_scale=2.0)
        _close(joints, ref[1])


@pytest.mark.parametrize("device", DEVICES, indirect=True)
@pytest.mark.parametrize("regularizer", ["probability", "decorrelation"])
def test_one_refinement_iteration(device, regularizer):
    """One :func:`refine_step`: the chain, reward, L_reg, the normalised gradient and Adam, on the device.
    (The foot term is off: ``losses.foot_contact_loss`` still makes its frame mask on the CPU.)"""
    cfg = RefineConfig(steps=1, warmup=1, ddim_steps=2, regularizer=regularizer, skate_weight=0.0)
    results = []
    for dev in (device, "cpu"):
        m = _on("spatial_cycle", dev)
        s = prepare(m, CAPTIONS, LENGTHS, _hint(), steps=cfg.ddim_steps, cfg_scale=cfg.cfg_scale, seed=0)
        z = s.x_T.clone().requires_grad_(True)
        opt = torch.optim.Adam([z], lr=cfg.lr)
        for p in m.model.parameters():
            p.requires_grad_(False)
        r, reg, skate = refine_step(m, z, opt, 0, s.denoiser, s.scheduler, s.hint, s.lengths, s.mask, cfg,
                                    torch.Generator().manual_seed(1))
        assert z.device.type == dev and r.device.type == dev and r.shape == reg.shape == (2,)
        results.append((r, reg, z.detach()))
        if device == "meta":
            break
    if device != "meta":
        (r, reg, z), (r0, reg0, z0) = results
        _close(r, r0, 1e-4), _close(reg, reg0, 1e-3)
        assert (z.cpu() - z0).abs().max() <= 2 * cfg.lr + 1e-6  # Adam's first step is +-lr per entry


@pytest.mark.parametrize("device", DEVICES, indirect=True)
def test_omnicontrol_lite(device):
    m, hint = _on("spatial_additive", device), _hint("spatial_additive")
    x, joints = guided_ddim_sample(m, CAPTIONS, LENGTHS, hint, steps=2, iterations=(2, 3), seed=0)
    assert x.device.type == device and joints.shape == (2, 12, 22, 3)
    if device != "meta":
        ref = guided_ddim_sample(zoo.load("spatial_additive"), CAPTIONS, LENGTHS, hint, steps=2, iterations=(2, 3), seed=0)
        _close(joints, ref[1], 1e-2)


@CUDA
def test_refine_driver_on_cuda():
    """The whole driver (per-sample stopping, history) on CUDA against the CPU's."""
    cfg = RefineConfig(steps=3, warmup=1, ddim_steps=2, skate_weight=0.0, stop_below=0.2)
    hint = _hint()
    res = refine(_on("spatial_cycle", "cuda"), CAPTIONS, LENGTHS, hint, cfg, progress=False)
    ref = refine(zoo.load("spatial_cycle"), CAPTIONS, LENGTHS, hint, cfg, progress=False)
    assert res.joints.device.type == "cuda" and len(res.history) == len(ref.history)
    _close(res.z_init, ref.z_init, 1e-3)
    assert abs(res.history[0]["reward"][0] - ref.history[0]["reward"][0]) < 1e-3
