"""From a laptop to a larger machine: the evaluation's device, the user's own checkpoints, the accelerator check."""
import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from humous_lite import cli
from humous_lite import evaluation as ev
from humous_lite.evaluation.cluster import check_device
from humous_lite.evaluation.methods import CHECKPOINT_NAMES, read_checkpoints
from humous_lite.weights import zoo
from humous_lite.weights.io import load_checkpoint, save_checkpoint

SHIPPED = list(CHECKPOINT_NAMES) + ["evaluator"]


def _snapshot(folder: Path) -> dict:
    """Every entry under ``folder`` with its bytes' sha256 and its modification time: what "untouched" means."""
    return {str(p.relative_to(folder)): (hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir",
                                         p.stat().st_mtime_ns) for p in sorted(folder.rglob("*"))}


@pytest.fixture(scope="module")
def user_dir(tmp_path_factory):
    """The shipped files copied into a folder of the user's, as ``<name>.pt`` (no sha256 beside them)."""
    folder = tmp_path_factory.mktemp("my_checkpoints")
    for name in SHIPPED:
        shutil.copyfile(zoo.CHECKPOINTS / zoo.manifest()[name]["file"], folder / f"{name}.pt")
    return folder


@pytest.fixture(scope="module")
def runs(user_dir, tmp_path_factory):
    """The smoke profile with the shipped checkpoints and with the user's copies, each `humous reproduce` in a
    process of its own on one thread (so that both reduce in the same order), side by side; then the user's
    run again in this process, which must resume."""
    import subprocess
    import sys
    before = _snapshot(user_dir)
    shipped_out, user_out = tmp_path_factory.mktemp("shipped"), tmp_path_factory.mktemp("user")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "TQDM_DISABLE": "1"}
    base = [sys.executable, "-m", "humous_lite.cli", "reproduce", "--profile", "smoke", "--out"]
    procs = [subprocess.Popen(base + [str(shipped_out)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True),
             subprocess.Popen(base + [str(user_out), "--checkpoints", str(user_dir)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)]
    for proc in procs:
        out, _ = proc.communicate()
        assert proc.returncode == 0, out[-3000:]
    shipped, user = (json.loads((o / "results.json").read_text()) for o in (shipped_out, user_out))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        again = ev.evaluate("smoke", out=user_out, progress=False, checkpoints=str(user_dir))
    finally:
        torch.set_num_threads(threads)
    return {"before": before, "after": _snapshot(user_dir), "shipped": (shipped_out, shipped),
            "user": (user_out, user), "again": again}


# ---------------------------------------------------------------------------------------------- the device
def test_a_device_is_checked_before_any_work():
    assert check_device("cpu") == "cpu" and check_device(torch.device("cpu")) == "cpu" and check_device("cpu:0") == "cpu"
    for bad in ("tpu", "gpu", "meta", "cuda:", "cuda:-1", "", None, 0, "CPU"):
        with pytest.raises(ValueError, match=r"^--device: expected cpu, cuda, cuda:N or mps, got "):
            check_device(bad, "--device")
    if not torch.cuda.is_available():
        for absent in ("cuda", "cuda:0", "cuda:3"):
            with pytest.raises(ValueError, match=rf"^--device: '{absent}' asked for, but this machine has no CUDA device"):
                check_device(absent, "--device")


@pytest.mark.parametrize("device, must", [("tpu", "--device: expected cpu, cuda, cuda:N or mps, got 'tpu'"),
                                          ("cuda:x", "--device: expected cpu, cuda, cuda:N or mps, got 'cuda:x'")]
                         + ([] if torch.cuda.is_available() else [("cuda", "--device: 'cuda' asked for, but this machine has no CUDA device")]))
def test_reproduce_refuses_a_device_in_one_line_before_any_work(monkeypatch, capsys, tmp_path, device, must):
    def no_work(*a, **k):
        raise AssertionError("the evaluation started")
    monkeypatch.setattr(ev, "evaluate", no_work)
    assert cli.main(["reproduce", "--profile", "smoke", "--out", str(tmp_path / "r"), "--device", device]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"humous reproduce: error: {must}") and err.count("\n") == 1, err
    assert not (tmp_path / "r").exists()


def test_reproduce_hands_the_device_checkpoints_and_compile_to_the_evaluation(monkeypatch, capsys, tmp_path, user_dir):
    seen = {}

    def fake(profile, **kw):
        seen.update(kw, profile=profile)
        return {"cases": 0, "generation_seconds": {}, "wall_seconds": 0.0, "claims": []}
    monkeypatch.setattr(ev, "evaluate", fake)
    assert cli.main(["reproduce", "--profile", "smoke", "--out", str(tmp_path), "--device", "cpu:0",
                     "--checkpoints", str(user_dir), "--compile"]) == 0
    assert seen["device"] == "cpu" and seen["checkpoints"] == str(user_dir) and seen["compile"] is True


# ------------------------------------------------------------------------------------ the user's checkpoints
@pytest.mark.slow
def test_the_users_copies_give_the_shipped_tables_byte_for_byte(runs, user_dir):
    (s_out, _), (u_out, user) = runs["shipped"], runs["user"]
    for table in ("table1.csv", "table2.csv"):
        assert (u_out / table).read_bytes() == (s_out / table).read_bytes(), table
    stored = json.loads((u_out / "results.json").read_text())
    for name in SHIPPED:
        file = user_dir / f"{name}.pt"
        assert stored["checkpoints"][name] == {"file": str(file), "sha256": hashlib.sha256(file.read_bytes()).hexdigest()}
    shipped = json.loads((s_out / "results.json").read_text())["checkpoints"]
    assert shipped == {n: {"file": "shipped", "sha256": zoo.manifest()[n]["sha256"]} for n in SHIPPED}
    assert stored["device"] == "cpu" and stored["compile"] is False


@pytest.mark.slow
def test_the_users_folder_is_read_and_never_written(runs):
    assert runs["after"] == runs["before"]


@pytest.mark.slow
def test_a_users_chunk_is_cached_under_its_own_sha256(runs):
    (s_out, _), (u_out, user) = runs["shipped"], runs["user"]
    assert user["chunks"]["made_now"] == user["chunks"]["total"]   # the shipped run's chunks are not theirs
    assert runs["again"]["chunks"]["made_now"] == 0                 # a second run with the same files resumes
    for p in sorted((s_out / "partial").glob("*.npz")):
        q = u_out / "partial" / p.name
        assert str(np.load(p)["fingerprint"]) != str(np.load(q)["fingerprint"]), p.name
        np.testing.assert_array_equal(np.load(p)["joints"], np.load(q)["joints"], err_msg=p.name)


def test_the_cpu_fingerprint_is_the_one_stored_before_devices_existed():
    profile, idx = ev.PROFILES["smoke"], np.arange(4)
    from humous_lite.evaluation.generation import _fingerprint
    base = _fingerprint(profile, "ours", idx, "synthetic:2000:1", "abc")
    assert base == _fingerprint(profile, "ours", idx, "synthetic:2000:1", "abc", None, "cpu", False)
    # the key as it was computed before devices, checkpoints and compile existed: CPU runs resume their chunks
    import hashlib
    import json
    decisive = {k: v for k, v in profile.to_dict().items() if k not in ("name", "methods", "rp_batch", "rp_draws")}
    before = json.dumps([decisive, "ours", idx.tolist(), "synthetic:2000:1", "abc"], sort_keys=True)
    assert base == hashlib.sha256(before.encode()).hexdigest()[:16]
    others = {_fingerprint(profile, "ours", idx, "synthetic:2000:1", "abc", *kw)
              for kw in ((("f" * 64), "cpu", False), (None, "cuda:0", False), (None, "cpu", True))}
    assert base not in others and len(others) == 3


def _bad_statistics(folder: Path) -> Path:
    """``spatial_cycle.pt`` trained, by its statistics, on other data: the shipped file with its Mean moved."""
    payload = load_checkpoint(zoo.CHECKPOINTS / "spatial_cycle.pt", sha256=zoo.manifest()["spatial_cycle"]["sha256"])
    payload["mean"] = payload["mean"] + 0.5
    return save_checkpoint(folder / "spatial_cycle.pt", payload)


def test_checkpoints_on_other_statistics_are_refused_naming_the_file(tmp_path, capsys):
    folder = tmp_path / "mine"
    folder.mkdir()
    bad = _bad_statistics(folder)
    out = tmp_path / "out"
    with pytest.raises(ValueError, match=rf"^checkpoints: {bad} \(for spatial_cycle\) was trained with a Mean / Std "
                                         r"that differ from .*largest difference 0.5"):
        ev.evaluate("smoke", out=out, progress=False, checkpoints=str(folder))
    assert not out.exists()  # refused before any work
    assert cli.main(["reproduce", "--profile", "smoke", "--out", str(out), "--checkpoints", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"humous reproduce: error: --checkpoints: {bad} (for spatial_cycle)") and err.count("\n") == 1, err


def test_checkpoints_of_the_wrong_kind_or_form_are_refused(tmp_path, user_dir):
    cases = [
        (f"spatial_cycle={user_dir / 'mdm_t2m.pt'}", r"expected a spatial model \(with a branch\) of 'humanml3d' features "
                                                     r"for spatial_cycle, got .*mdm_t2m.pt, a text-only model"),
        (f"mdm_t2m={user_dir / 'spatial_cycle.pt'}", r"expected a text-only model .* for mdm_t2m, got .*, a spatial model"),
        (f"spatial_cycle={user_dir / 'evaluator.pt'}", r"expected a model checkpoint"),
        (f"unknown={user_dir / 'mdm_t2m.pt'}", r"expected names from .*spatial_cycle.*, got 'unknown'"),
        ("spatial_cycle", r"expected a folder holding .*, got 'spatial_cycle', which is not there"),
        ("spatial_cycle=", r"expected a folder holding .* or NAME=PATH"),
        (f"mdm_t2m={user_dir / 'mdm_t2m.pt'},mdm_t2m={user_dir / 'mdm_t2m.pt'}", r"expected each name once"),
        (f"mdm_t2m={tmp_path}", r"expected a checkpoint file for mdm_t2m, got .*, which is not a regular file"),
        (str(tmp_path), r"expected a folder holding .*, got '.*', which holds no \.pt file"),
        ("", r"expected a folder holding"),
    ]
    for spec, must in cases:
        with pytest.raises((ValueError, FileNotFoundError), match=rf"^checkpoints: {must}"):
            ev.evaluate("smoke", out=tmp_path / "out", progress=False, checkpoints=spec)
        assert not (tmp_path / "out").exists(), spec


def test_a_fifo_or_a_replaced_file_is_never_loaded(tmp_path, user_dir):
    fifo = tmp_path / "mdm_t2m.pt"
    os.mkfifo(fifo)  # opening it would block: it must not be opened
    with pytest.raises(FileNotFoundError, match=r"^checkpoints: expected a checkpoint file for mdm_t2m, .*not a regular file"):
        read_checkpoints(f"mdm_t2m={fifo}")
    folder = tmp_path / "sidecar"
    folder.mkdir()
    save_checkpoint(folder / "spatial_cycle.pt", {"x": torch.zeros(1)})
    (folder / "spatial_cycle.pt").write_bytes(b"replaced")
    with pytest.raises(ValueError, match=r"^checkpoints: .*spatial_cycle.pt has a sha256 .* differs from the one recorded"):
        read_checkpoints(str(folder))


def test_out_inside_the_checkpoints_folder_is_refused(tmp_path, user_dir):
    for out in (user_dir, user_dir / "results"):
        with pytest.raises(ValueError, match=r"^out: expected a folder outside checkpoints"):
            ev.evaluate("smoke", out=out, progress=False, checkpoints=str(user_dir))
    assert not (user_dir / "results").exists()


@pytest.mark.slow
def test_reproduce_evaluates_what_zoo_train_wrote(tmp_path):
    """``humous zoo-train NAME --data ... --out DIR`` then ``reproduce --checkpoints DIR``, in the smoke profile."""
    import contextlib
    import io
    help_text = io.StringIO()
    with contextlib.redirect_stdout(help_text), pytest.raises(SystemExit):
        cli.main(["zoo-train", "--help"])
    if "--data" not in help_text.getvalue():
        pytest.skip("this checkout's zoo-train has no --data yet")
    folder = tmp_path / "trained"
    assert cli.main(["zoo-train", "spatial_cycle", "--profile", "smoke", "--data", "synthetic:2000:1",
                     "--out", str(folder)]) == 0
    written = sorted(folder.rglob("*.pt")) if folder.is_dir() else [folder]  # a folder, or the file itself
    assert written, "zoo-train wrote no checkpoint"
    pt = written[0]
    files = [p for p in (folder.rglob("*") if folder.is_dir() else pt.parent.glob(pt.name + "*")) if p.is_file()]
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in files}
    res = ev.evaluate("smoke", out=tmp_path / "results", progress=False, checkpoints=f"spatial_cycle={pt}")
    assert res["checkpoints"]["spatial_cycle"] == {"file": str(pt), "sha256": hashlib.sha256(pt.read_bytes()).hexdigest()}
    assert {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in files} == before
    assert res["chunks"]["made_now"] > 0 and np.isfinite(res["table1"]["ours"]["All"]["avg_err"]["value"])


# ----------------------------------------------------------------------------------- the accelerator check
@pytest.mark.slow
def test_the_accelerator_check_runs_every_step_in_smoke(tmp_path):
    import accelerator_check
    out = tmp_path / "record"
    result = accelerator_check.main(["--smoke", "--out", str(out)])
    record = json.loads((out / accelerator_check.RECORD).read_text())
    assert record["device"] == "cpu" and record["smoke"] is True and "machine" in record and "command" in record
    training = record["training"]
    assert training["steps"] >= 4 and Path(training["checkpoint"]).is_file() and np.isfinite(training["final_loss"])
    assert training["steps"] == max(training["steps_that_fit"], 4)  # what fits, and never fewer than --min-steps
    gain = record["screening"]["trained_vs_mdm_t2m_avg_err_reduction"]
    assert np.isfinite(gain["gain"]) and len(gain["ci95"]) == 2
    sr = record["sample_and_refine"]
    assert sr["device_vs_cpu_max_abs_difference_m"] == {"sample": 0.0, "refined_2_iterations": 0.0}  # the CPU twice
    chunk = record["evaluation_chunk"]
    assert chunk["finite"] and chunk["seconds"] > 0 and chunk["cases"] == ev.PROFILES["smoke"].chunk
    assert result["training"] == training
    assert sorted(p.name for p in out.iterdir()) == ["accelerator_check.json", "spatial_cycle.pt", "spatial_cycle.pt.sha256"]


def test_the_accelerator_check_refuses_a_missing_device(tmp_path, capsys):
    import accelerator_check
    with pytest.raises(ValueError, match=r"^--device: expected cpu, cuda, cuda:N or mps, got 'tpu'"):
        accelerator_check.main(["--out", str(tmp_path / "r"), "--device", "tpu"])
    assert not (tmp_path / "r").exists()


def test_seconds_per_step_drops_the_setup():
    import accelerator_check
    # 8 samples a step, 10 s of set-up, then 0.5 s a step: the cumulative rates at steps 10 and 30
    history = [{"step": 10, "samples_per_s": 10 * 8 / (10 + 10 * 0.5)}, {"step": 30, "samples_per_s": 30 * 8 / (10 + 30 * 0.5)}]
    assert accelerator_check.seconds_per_step(history, 8) == pytest.approx(0.5)


def test_checkpoints_links_and_misspelled_names_are_refused(tmp_path):
    from humous_lite.evaluation.methods import read_checkpoints
    from humous_lite.weights import zoo
    outside = zoo.CHECKPOINTS / "spatial_cycle.pt"
    linked = tmp_path / "linked"
    linked.mkdir()
    (linked / "spatial_cycle.pt").symlink_to(outside)
    with pytest.raises(ValueError, match=r"^checkpoints: expected a plain checkpoint file .* for spatial_cycle"):
        read_checkpoints(linked)
    typo = tmp_path / "typo"
    typo.mkdir()
    (typo / "spatial_cycel.pt").write_bytes(outside.read_bytes())
    with pytest.raises(ValueError, match=r"^checkpoints: expected only .*got spatial_cycel\.pt"):
        read_checkpoints(typo)
    assert sorted(p.name for p in typo.iterdir()) == ["spatial_cycel.pt"]
