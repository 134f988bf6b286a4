"""Data-parallel training through torch.distributed (gloo, on the CPU): two processes train as one does.

The model has no dropout and no condition dropout: those draws are each rank's own (as with DDP), while
every draw of the loop (indices, timesteps, noise) is the global batch's on every rank, so with them off
two ranks and one process compute the same sums, in a different order (float tolerance).
"""
import json
import os
import subprocess
import sys
import textwrap

import pytest
import torch

from humous_lite.data import stub_path
from humous_lite.models.mdm import MDMConfig
from humous_lite.paths import REPO
from humous_lite.train import TrainConfig, train
from humous_lite.train.ddp import Ranks, check_world
from humous_lite.weights.io import load_checkpoint

QUIET = MDMConfig(d_model=32, num_layers=2, num_heads=2, ff_size=64, dropout=0.0, cond_drop_prob=0.0)
CFG = dict(data=str(stub_path()), steps=20, batch_size=8, warmup=4, log_every=1, seed=5, text_encoder="bow")

WORKER = textwrap.dedent('''
    import json, os, sys
    from humous_lite.models.mdm import MDMConfig
    from humous_lite.train import TrainConfig, train, ddp
    ranks, device = ddp.init_from_env("cpu")
    quiet, cfg, out = MDMConfig(**json.loads(sys.argv[1])), TrainConfig(**json.loads(sys.argv[2])), sys.argv[3]
    if os.environ.get("SLOW_SAVE"):  # rank 0 takes a second to write: the other rank must wait for it
        import time
        import humous_lite.train as loop
        save = loop.save_checkpoint
        def slow(*args, **kwargs):
            time.sleep(float(os.environ["SLOW_SAVE"]))
            return save(*args, **kwargs)
        loop.save_checkpoint = slow
    crash = int(os.environ.get("CRASH_AT", "0"))
    if crash:  # rank 1 dies at step ``crash``, inside the run
        import humous_lite.train as loop
        step = loop.train_step
        def dying(run):
            if ranks.rank == 1 and run.state.step == crash:
                raise RuntimeError("rank 1 crashed")
            return step(run)
        loop.train_step = dying
        train(cfg, quiet, out=out + "/crash.pt", progress=False, save_every=2)
    else:
        train(cfg, quiet, out=out + "/straight.pt", progress=False)
        train(cfg, quiet, out=out + "/resumed.pt", progress=False, stop_after=7)
        train(cfg, quiet, out=out + "/resumed.pt", progress=False, resume=out + "/resumed.pt")
    ddp.close()
''')


def _torchrun(tmp_path, nproc: int, env: dict | None = None) -> subprocess.CompletedProcess:
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", str(nproc),
               str(script), json.dumps(QUIET.to_dict()), json.dumps(CFG), str(tmp_path)]
    return subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "OMP_NUM_THREADS": "1", "TQDM_DISABLE": "1", **(env or {})})


def _rank_errors(stderr: str) -> str:
    """Each rank's own error lines, then the end of the launcher's report (which alone names only the rank
    that saw its peer die)."""
    mine = [line for line in stderr.splitlines() if line.lstrip().startswith("[rank") and "Error" in line]
    return "\n".join(mine[-20:] + ["..."]) + stderr[-2000:]


@pytest.mark.slow
def test_two_processes_train_as_one_and_resume_exactly(tmp_path):
    """Also, with rank 0 slow to write: the resume in the same script reads the checkpoint only once it is on
    disk (train returns on every rank after rank 0's write)."""
    one = train(TrainConfig(**CFG), QUIET, progress=False)
    done = _torchrun(tmp_path, 2, env={"SLOW_SAVE": "1"})
    assert done.returncode == 0, _rank_errors(done.stderr)
    two = load_checkpoint(tmp_path / "straight.pt")
    assert two["step"] == one["step"] == 20
    losses = torch.tensor([h["loss"] for h in two["history"]])
    torch.testing.assert_close(losses, torch.tensor([h["loss"] for h in one["history"]]), rtol=1e-5, atol=1e-6)
    assert losses[-5:].mean() < losses[:5].mean()  # it trained
    for part in ("model", "ema", "text_encoder_state"):
        for k, v in one[part].items():
            torch.testing.assert_close(two[part][k], v, rtol=1e-4, atol=1e-5, msg=f"{part}.{k}")
    moved = [k for k, v in one["model"].items() if v.is_floating_point() and not torch.equal(v, two["model"][k])]
    assert moved, "the two runs are bit-identical: the comparison would not notice a sharding error"
    resumed = load_checkpoint(tmp_path / "resumed.pt")
    assert [h["loss"] for h in resumed["history"]] == [h["loss"] for h in two["history"]]
    for k, v in two["model"].items():
        assert torch.equal(v, resumed["model"][k]), k


@pytest.mark.slow
def test_a_crashed_rank_stops_the_run_and_leaves_the_last_complete_checkpoint(tmp_path):
    done = _torchrun(tmp_path, 2, {"CRASH_AT": "5"})
    assert done.returncode != 0 and "rank 1 crashed" in done.stderr
    ckpt = load_checkpoint(tmp_path / "crash.pt")  # its sha256 is checked: a half-written file would fail
    assert ckpt["step"] == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["crash.pt", "crash.pt.sha256", "worker.py"]  # nothing half-written


def test_the_world_size_must_divide_the_batch():
    check_world(64, 4)
    with pytest.raises(ValueError, match=r"^--nproc: expected a divisor of the batch size 64 .*got 3"):
        check_world(64, 3, "--nproc")
    assert [Ranks(r, 4).shard(8) for r in range(4)] == [slice(0, 2), slice(2, 4), slice(4, 6), slice(6, 8)]


@pytest.mark.slow
def test_zoo_train_on_the_stub_with_two_processes(tmp_path):
    """The command of the README, end to end on the committed stub, and the checkpoint it wrote loads."""
    from humous_lite.weights import zoo
    out = tmp_path / "mine.pt"
    command = [sys.executable, "-m", "humous_lite.cli", "zoo-train", "mdm_t2m_base", "--profile", "smoke", "--data",
               str(stub_path()), "--device", "cpu", "--nproc", "2", "--steps", "4", "--out", str(out)]
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "OMP_NUM_THREADS": "1", "TQDM_DISABLE": "1"})
    assert done.returncode == 0, done.stderr[-3000:]
    assert "trained mdm_t2m_base (smoke): 4 steps" in done.stdout
    ckpt = load_checkpoint(out)
    assert ckpt["step"] == 4 and ckpt["train_config"]["data"] == str(stub_path())
    model = zoo.load(path=out)
    _, joints = model.sample(["a person walks forward"], [40], steps=2)
    assert joints.shape == (1, 40, 22, 3) and torch.isfinite(joints).all()
