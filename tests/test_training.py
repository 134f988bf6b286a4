"""MDM, training loop, checkpoints and the zoo."""

import re
from pathlib import Path

import pytest
import torch

from humous_lite.weights import zoo, recipes
from humous_lite.data import stub_path
from humous_lite.models.mdm import MDM, MDMConfig
from humous_lite.train import CheckpointMismatch, TrainConfig, load_resumable, save_checkpoint, train

SMALL = MDMConfig(d_model=32, num_layers=2, num_heads=2, ff_size=64)


def test_mdm_shapes_mask_and_null_condition():
    torch.manual_seed(0)
    m = MDM(SMALL).eval()
    x, t, text = torch.randn(2, 40, 263), torch.tensor([3, 900]), torch.randn(2, 384)
    mask = torch.ones(2, 40, dtype=torch.bool)
    mask[1, 30:] = False
    out = m(x, t, text, mask)
    assert out.shape == (2, 40, 263)
    # padded frames do not influence real ones
    x2 = x.clone()
    x2[1, 30:] = 100.0
    torch.testing.assert_close(m(x2, t, text, mask)[1, :30], out[1, :30])
    # the null condition is the zero text embedding
    torch.testing.assert_close(m(x, t, text, mask, uncond=True), m(x, t, torch.zeros_like(text), mask))
    assert not torch.allclose(m(x, t, text, mask, uncond=True), out)
    with pytest.raises(ValueError, match=r"text: expected shape \(2, 384\)"):
        m(x, t, torch.randn(2, 10), mask)
    with pytest.raises(ValueError, match=r"x: expected shape \(B, N <= 196, 263\)"):
        m(torch.randn(1, 200, 263), t[:1], text[:1])
    full = MDM()
    assert 0.9e6 < full.num_parameters() < 1.0e6
    assert 0.35e9 < full.flops_per_forward(196) < 0.5e9


def test_text_norm_gives_the_text_the_scale_of_the_other_conditions():
    """``text_norm``: the unit-norm sentence embedding, projected, is layer-normalised (norm sqrt(d) at
    initialisation, the timestep embedding's order of magnitude) instead of arriving several times smaller."""
    torch.manual_seed(0)
    text = torch.nn.functional.normalize(torch.randn(4, 384), dim=1)  # MiniLM's embeddings have norm 1
    plain, normed = MDM(SMALL), MDM(MDMConfig(**{**SMALL.to_dict(), "text_norm": True}))
    with torch.no_grad():
        e = normed.text_proj(text)
        torch.testing.assert_close(e.norm(dim=1), torch.full((4,), 32 ** 0.5), rtol=2e-2, atol=0)  # LayerNorm eps
        assert plain.text_proj(text).norm(dim=1).max() < 0.5 * e.norm(dim=1).min()
    # older checkpoints (no text_norm) keep their parameter names
    assert "text_proj.weight" in plain.state_dict() and "text_proj.0.weight" in normed.state_dict()


def test_geometric_losses_zero_on_ground_truth_and_in_metres():
    from humous_lite.data.humanml3d import HumanML3D, collate
    from humous_lite.train import geometric_losses
    ds = HumanML3D(stub_path(), "train", seed=0)
    b = collate([ds[i] for i in range(4)])
    x0, mask = b["motion"], b["mask"]
    same = geometric_losses(x0, x0, mask, ds.normalizer)
    # L_foot is not zero on real data either: HumanML3D's contact label allows 4.5 cm per frame
    assert float(same["pos"]) < 1e-10 and float(same["vel"]) < 1e-10 and 0 <= float(same["foot"]) < 0.1
    # an extra forward root speed of v m/frame: every joint velocity is off by 20 v m/s (L_vel = (20 v)^2),
    # and the position error grows along the clip (L_pos well above v^2)
    feats = ds.normalizer.denormalize(x0).clone()
    feats[:, :, 2] += 0.01
    geo = geometric_losses(ds.normalizer.normalize(feats), x0, mask, ds.normalizer)
    assert abs(float(geo["vel"]) - 0.2 ** 2) < 0.01
    assert float(geo["pos"]) > 100 * 0.01 ** 2
    # the weighted terms enter training and are logged
    out = train(_cfg(pos_weight=0.1, vel_weight=0.1, foot_weight=0.1, steps=4), SMALL, progress=False)
    assert {"pos_loss", "vel_loss", "foot_loss"} <= set(out["history"][-1])


def _cfg(**kw):
    base = dict(data=str(stub_path()), steps=8, batch_size=4, warmup=2, log_every=2, seed=3, text_encoder="bow")
    return TrainConfig(**{**base, **kw})


@pytest.mark.slow
def test_resume_is_exact(tmp_path):
    straight = train(_cfg(), SMALL, progress=False)
    train(_cfg(), SMALL, out=tmp_path / "c.pt", progress=False, stop_after=4)
    resumed = train(_cfg(), SMALL, out=tmp_path / "c.pt", progress=False, resume=tmp_path / "c.pt")
    for k, v in straight["model"].items():
        assert torch.equal(v, resumed["model"][k]), k
    assert [h["loss"] for h in straight["history"]] == [h["loss"] for h in resumed["history"]]
    with pytest.raises(CheckpointMismatch, match="training recipe differs"):
        train(_cfg(lr=1.0), SMALL, progress=False, resume=tmp_path / "c.pt")


def test_mismatching_config_lists_differences(tmp_path):
    train(_cfg(steps=2), SMALL, out=tmp_path / "c.pt", progress=False)
    with pytest.raises(CheckpointMismatch) as err:
        load_resumable(tmp_path / "c.pt", MDMConfig(d_model=64, num_layers=2, num_heads=2, ff_size=64, text_dim=128))
    assert "d_model: checkpoint 32 != expected 64" in str(err.value)


def test_checkpoint_write_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "c.pt"
    save_checkpoint(path, {"a": 1})

    def boom(obj, f):
        open(f, "wb").write(b"partial")
        raise OSError("disk full")
    monkeypatch.setattr(torch, "save", boom)
    with pytest.raises(OSError):
        save_checkpoint(path, {"a": 2})
    monkeypatch.undo()
    assert load_resumable(path) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.pt", "c.pt.sha256"]


@pytest.mark.slow
def test_smoke_recipe_loss_falls(tmp_path):
    payload = recipes.train_recipe("mdm_t2m_base", "smoke", out=tmp_path / "smoke.pt", progress=False)
    losses = [h["loss"] for h in payload["history"]]
    assert len(losses) >= 4 and losses[-1] < 0.85 * losses[0], losses
    model = zoo.load(path=tmp_path / "smoke.pt")
    x0, joints = model.sample(["a person walks forward"], [40], steps=5)
    assert x0.shape == (1, 40, 263) and joints.shape == (1, 40, 22, 3) and torch.isfinite(joints).all()


def test_shipped_checkpoints_match_manifest():
    entries = zoo.manifest()
    total = 0
    for name, entry in entries.items():
        path = zoo.CHECKPOINTS / entry["file"]
        assert zoo.sha256(path) == entry["sha256"], name
        total += path.stat().st_size
        for key in ("recipe", "seed", "final_loss", "trained_on", "data", "steps"):
            assert key in entry, (name, key)
        if name == "evaluator":  # the metrics' evaluator, not a motion model
            ev = zoo.load_evaluator()
            assert ev.meta["train_config"]["steps"] == entry["steps"]
            continue
        model = zoo.load(name)
        assert model.meta["step"] == entry["steps"]
        if entry.get("base"):  # a spatial branch is only valid on the base it was trained on
            assert entry["base_sha256"] == entries[entry["base"]]["sha256"], f"{name}: retrain it on the current {entry['base']}"
            assert model.spatial
        if entry.get("init_sha256"):  # so is a fine-tune of a shipped model
            assert entry["init_sha256"] == entries[entry["recipe"]["init"]]["sha256"], f"{name}: retrain it on the current {entry['recipe']['init']}"
    assert set(recipes.RECIPES) <= set(entries), f"recipes without a shipped checkpoint: {set(recipes.RECIPES) - set(entries)}"
    # every shipped file stays in git history: a budget that a new checkpoint (about 2 MB for a
    # text-to-motion model, 4.5 MB for a branch) has to be raised for, on purpose
    assert total < 28e6, total


def test_the_manifest_records_the_recipes_in_the_code():
    """Each shipped model's recorded recipe is its full recipe in ``recipes`` (a key recorded before it
    existed must hold its default)."""
    defaults = TrainConfig().to_dict()
    entries = zoo.manifest()
    for name in recipes.RECIPES:
        code = recipes.recipe(name, "full")[0].to_dict()
        assert {k: entries[name]["recipe"].get(k, defaults[k]) for k in code} == code, name
    assert entries["mdm_t2m_wide"]["init_sha256"] == entries["mdm_t2m"]["sha256"]


def test_timestep_sampling_uniform_is_the_old_rule_and_cubic_favours_high_noise():
    from humous_lite.train import sample_timesteps
    a = sample_timesteps(4096, 1000, "uniform", torch.Generator().manual_seed(3))
    torch.testing.assert_close(a, torch.randint(0, 1000, (4096,), generator=torch.Generator().manual_seed(3)))
    c = sample_timesteps(20000, 1000, "cubic", torch.Generator().manual_seed(3))
    assert c.dtype == torch.long and int(c.min()) >= 0 and int(c.max()) <= 999
    # P(t >= 500) = P(u^3 <= 1/2) = 0.5^(1/3) = 0.794 (uniform: 0.5)
    assert abs(float((c >= 500).float().mean()) - 0.5 ** (1 / 3)) < 0.015
    assert abs(float((a >= 500).float().mean()) - 0.5) < 0.03
    with pytest.raises(ValueError, match=r"t_sampling: expected one of \('uniform', 'cubic'\), got 'cubical'"):
        sample_timesteps(4, 1000, "cubical")



@pytest.mark.slow
def test_text_noise_is_checked_and_changes_only_what_it_should(tmp_path):
    """Embedding noise: refused when negative; when on, training moves differently; the clean recipe is untouched."""
    from humous_lite.weights import recipes
    cfg, mcfg = recipes.recipe("mdm_t2m_base", "smoke")
    with pytest.raises(ValueError, match=r"text_noise: expected a finite number >= 0 .* got -0.1"):
        train(TrainConfig(**{**cfg.to_dict(), "text_noise": -0.1}), mcfg, progress=False)
    short = {**cfg.to_dict(), "steps": 2, "log_every": 1}
    runs = [train(TrainConfig(**{**short, "text_noise": s}), mcfg, out=tmp_path / f"{s}.pt", progress=False) for s in (0.0, 0.0, 0.5)]
    loss = [[h["loss"] for h in r["history"]] for r in runs]
    assert loss[0] == loss[1] and loss[0] != loss[2]


def test_every_recipe_has_a_paper_profile_at_mdm_and_omnicontrols_scale():
    """The paper profile: MDM's transformer (512 wide, 8 layers, 4 heads, 1024 feed-forward) and budgets
    (MDM 600k steps of 64 at 1e-4; OmniControl's branch 400k of 64 at 1e-5), on a HumanML3D folder that
    must be given. Checked, not trained."""
    from humous_lite.models.mdm import MDM
    for name in recipes.RECIPES:
        cfg, mcfg = recipes.recipe(name, "paper", data=stub_path())
        full_cfg, full_mcfg = recipes.recipe(name, "full")
        assert (mcfg.d_model, mcfg.num_layers, mcfg.num_heads, mcfg.ff_size, mcfg.dropout, mcfg.cond_drop_prob) == \
            (512, 8, 4, 1024, 0.1, 0.1), name
        assert (mcfg.output_filter, mcfg.feature_dim) == (full_mcfg.output_filter, full_mcfg.feature_dim), name
        assert cfg.batch_size == 64 and cfg.data == str(stub_path()), name
        if cfg.base:
            assert (cfg.steps, cfg.lr) == (400_000, 1e-5), name
        else:
            assert cfg.lr == 1e-4 and cfg.steps == recipes.PAPER_STAGE_STEPS.get(name, 600_000), name
        # the method stays the shipped recipe's: only size, budget and data change
        same = {k for k in TrainConfig().to_dict() if k not in ("data", "steps", "batch_size", "lr", "warmup", "ema_decay",
                                                                "weight_decay", "log_every", "schedule")}
        assert {k: cfg.to_dict()[k] for k in same} == {k: full_cfg.to_dict()[k] for k in same}, name
        with pytest.raises(ValueError, match=r"^data: expected the HumanML3D folder"):
            recipes.recipe(name, "paper")
    size = MDM(recipes.recipe("mdm_t2m_base", "paper", data=stub_path())[1]).num_parameters()
    assert 15e6 < size < 25e6, size  # MDM's denoiser without its text encoder: about 18M parameters


def _stub_copy(tmp_path, name="hml"):
    import shutil
    return Path(shutil.copytree(stub_path(), tmp_path / name))


@pytest.mark.parametrize("case", ["nproc0", "no_mean", "width", "clip_width", "device", "nproc3", "paper", "steps",
                                  "evaluator", "synthetic"])
def test_zoo_train_refuses_bad_input_in_one_line_before_any_work(case, tmp_path, capsys, monkeypatch):
    import numpy as np
    from humous_lite import cli
    monkeypatch.setattr(recipes, "_train_loop", lambda *a, **k: pytest.fail("training started"))
    args = ["zoo-train", "mdm_t2m_base", "--profile", "smoke", "--out", str(tmp_path / "x.pt")]
    said = {"nproc0": (["--nproc", "0"], "--nproc: expected an integer >= 1, got 0"),
            "device": (["--device", "tpu"], "--device: expected cpu, cuda, cuda:N, mps or meta, got 'tpu'"),
            "nproc3": (["--nproc", "3"], "--nproc: expected a divisor of the batch size 16"),
            "steps": (["--steps", "0"], "--steps: expected an integer >= 1, got 0"),
            "synthetic": (["--data", "synthetic:0:1"], "--data: expected a HumanML3D folder or 'synthetic:<num motions >= 1>")}
    if case in said:
        extra, message = said[case]
    elif case == "paper":
        args[3], extra, message = "paper", [], "--data: expected the HumanML3D folder to train 'mdm_t2m_base' on"
    elif case == "evaluator":
        args = ["zoo-train", "evaluator", "--profile", "smoke"]
        extra, message = ["--data", str(stub_path())], "--data: expected only for a checkpoint's recipe"
    else:
        folder = _stub_copy(tmp_path)
        if case == "no_mean":
            (folder / "Mean.npy").unlink()
            message = "--data: expected a HumanML3D folder with Mean.npy, Std.npy"
        elif case == "width":
            np.save(folder / "Mean.npy", np.zeros(250, np.float32))
            message = r"--data: expected a HumanML3D folder whose Mean.npy and Std.npy .*expected shape \(263,\), got \(250,\)"
        else:
            first = (folder / "train.txt").read_text().split()[0]
            np.save(folder / "new_joint_vecs" / f"{first}.npy", np.zeros((60, 251), np.float32))
            message = rf"--data: expected a HumanML3D folder of 263-wide features, .*{first}.npy has shape \(60, 251\)"
        extra = ["--data", str(folder)]
    assert cli.main(args + extra) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(message, err), err
    assert not (tmp_path / "x.pt").exists()


def test_zoo_train_keeps_the_shipped_files_and_the_bases_scale(tmp_path, capsys):
    """``--export`` overwrites the shipped checkpoint only with the recorded recipe, and a recipe that builds on
    a model refuses a ``--data`` folder whose Mean/Std differ from that model's, before any training."""
    from humous_lite import cli
    before = {p.name: p.stat().st_mtime_ns for p in zoo.CHECKPOINTS.iterdir()}
    for extra, said in ((["--profile", "smoke", "--export"], "--export: expected only with the recorded recipe"),
                        (["--profile", "full", "--steps", "2", "--export"], "got it with --steps"),
                        (["--profile", "smoke", "--data", str(stub_path()), "--steps", "1"],
                         "--base: expected a model normalised with")):
        assert cli.main(["zoo-train", "spatial_cycle", "--out", str(tmp_path / "s.pt")] + extra) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and said in err, err
    assert not (tmp_path / "s.pt").exists()
    assert {p.name: p.stat().st_mtime_ns for p in zoo.CHECKPOINTS.iterdir()} == before
