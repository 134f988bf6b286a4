"""Training on a device: the device is checked first; one step runs with every tensor on the model's device."""

import re

import pytest
import torch

from humous_lite.data import stub_path
from humous_lite.models.mdm import MDMConfig
from humous_lite.train import TrainConfig, _setup, _text_table, train, train_step
from humous_lite.train import ddp
from humous_lite.checks import as_device

# no dropout and no condition dropout: the model itself draws nothing, so every device sees the same numbers
QUIET = MDMConfig(d_model=32, num_layers=2, num_heads=2, ff_size=64, dropout=0.0, cond_drop_prob=0.0)


def _cfg(**kw):
    base = dict(data=str(stub_path()), steps=6, batch_size=4, warmup=2, log_every=1, seed=3, text_encoder="bow")
    return TrainConfig(**{**base, **kw})


def _run(device: str):
    run = _setup(_cfg(), QUIET, None, torch.device(device), ddp.Ranks())
    run.texts = _text_table(run.dataset, run.encoder) if not run.encoder.trainable else None
    run.by_length = sorted(range(len(run.dataset)), key=lambda i: (len(run.dataset.entries[i].features), i))
    run.state.model.train()
    return run


@pytest.mark.parametrize("device, said", [("gpu", "expected cpu, cuda, cuda:N, mps or meta, got 'gpu'"),
                                          ("", "expected cpu"), ("cpu:3", "got 'cpu:3'"), (3, "got 3")])
def test_an_unknown_device_is_refused_before_any_work(device, said, monkeypatch):
    import humous_lite.train as loop
    monkeypatch.setattr(loop, "resolve_data", lambda *a: pytest.fail("data were read before the device was checked"))
    with pytest.raises(ValueError, match="^device: .*" + re.escape(said)):
        train(_cfg(), QUIET, progress=False, device=device)


def test_cuda_without_a_gpu_is_one_clear_error(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ValueError, match=r"^--device: 'cuda:1' asked for, but this machine has no CUDA device"):
        as_device("cuda:1", "--device")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    with pytest.raises(ValueError, match=r"^device: 'cuda:2' asked for, but this machine has 2 CUDA device\(s\): cuda:0..cuda:1"):
        as_device("cuda:2")
    assert as_device("cuda:1") == torch.device("cuda", 1)


def test_one_training_step_on_the_meta_device():
    """One step of the loop (``train_step``: the batch, Eq. 3, backward, AdamW, EMA) with the model on ``meta``.

    A meta tensor has a shape and no data, and an op that mixes it with a CPU tensor raises, so a tensor
    made on the wrong device anywhere in the step fails this test (the last check shows it does). Meta
    cannot give numbers, so what reads values is left out, honestly: the logging (``train`` refuses
    ``meta``), and the spatial model, whose cross-attention gathers a data-dependent number of keys
    (it runs on CUDA below when there is one). The batch is built on the host by design (as a
    DataLoader builds it) and moved once; the test checks that everything after that is on meta.
    """
    run = _run("meta")
    before = {k: v.shape for k, v in run.state.model.state_dict().items()}
    out = train_step(run)
    assert run.state.step == 1
    assert out["loss"].device.type == "meta" and out["grad_norm"].device.type == "meta"
    for tensors in (run.state.model.parameters(), run.state.ema.parameters(), run.encoder.parameters()):
        assert all(p.device.type == "meta" for p in tensors)
    state = [v for s in run.state.optimizer.state.values() for k, v in s.items() if k != "step"]
    assert state and all(v.device.type == "meta" for v in state)  # AdamW's moments were made on the device
    assert {k: v.shape for k, v in run.state.model.state_dict().items()} == before
    # the check has teeth: an input made on the CPU instead of the model's device raises
    x = torch.zeros(2, 40, 263)
    with pytest.raises((RuntimeError, NotImplementedError)):
        run.state.model(x, torch.zeros(2, dtype=torch.long, device="meta"), torch.zeros(2, run.model_config.text_dim, device="meta"))
    with pytest.raises(ValueError, match="^device: expected a device with data"):
        train(_cfg(), QUIET, progress=False, device="meta")


def test_a_trainable_encoder_moves_with_the_model():
    run = _run("meta")
    assert run.encoder.trainable and all(p.device.type == "meta" for p in run.encoder.parameters())
    assert run.state.model.pos_table.device.type == "meta"


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
def test_cuda_training_matches_the_cpu_to_float_tolerance():
    cpu = train(_cfg(), QUIET, progress=False, device="cpu")
    gpu = train(_cfg(), QUIET, progress=False, device="cuda")
    torch.testing.assert_close(torch.tensor([h["loss"] for h in gpu["history"]]),
                               torch.tensor([h["loss"] for h in cpu["history"]]), rtol=1e-4, atol=1e-5)
    for k, v in cpu["model"].items():
        assert gpu["model"][k].device.type == "cuda"
        torch.testing.assert_close(gpu["model"][k].cpu(), v, rtol=1e-3, atol=1e-4)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
def test_a_spatial_step_on_cuda():
    from humous_lite.weights import recipes
    cfg, mcfg = recipes.recipe("spatial_cycle", "smoke", steps=2)
    out = train(TrainConfig(**{**cfg.to_dict(), "log_every": 1}), mcfg, progress=False, device="cuda")
    assert out["step"] == 2 and all(v.device.type == "cuda" for v in out["model"].values())
    assert all(torch.isfinite(torch.tensor(h["cycle_loss"])) for h in out["history"])
