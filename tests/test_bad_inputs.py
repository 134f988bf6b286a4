"""Hostile and careless inputs: each gets a clear error naming the argument, or a documented correct result.

The table ``CASES`` lists the inputs (entry point, what is wrong, the message it must give); the tests below
it cover what a table cannot (files on disk, signals, the CLI), and hypothesis draws shapes, dtypes and
non-finite values for the representation and the hint check.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from humous_lite.weights import zoo
from humous_lite.atomic import atomic_path, sweep
from humous_lite.weights.io import CheckpointError, load_checkpoint, save_checkpoint, sidecar
from humous_lite.cli import main
from humous_lite.data import stub_path
from humous_lite.data.hints import Hint, joint_index, make_hints, validate_hint
from humous_lite.data.humanml3d import (DatasetFormatError, DroppedClipsWarning, HumanML3D, check_target,
                                        parse_text_file)
from humous_lite.sampling.omnicontrol import guided_ddim_sample
from humous_lite.sampling.refine import RefineConfig, refine
from humous_lite.representation import Normalizer, features_to_joints, joints_to_features
from humous_lite.scene import ActionPoint, astar, floor_occupancy, furnished_room, plan_chain
from humous_lite.text import file_sha256

HERE = os.getpid()


# ------------------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def room():
    return floor_occupancy(furnished_room())


def _hint(b=1, n=20, dtype=torch.float32):
    j = torch.zeros(b, n, 22, 3, dtype=torch.float64)
    j[..., 1] = 0.9
    h = make_hints(j, [n] * b, joint=0, density=2, generator=torch.Generator().manual_seed(0))
    return Hint(h.positions.to(dtype), h.mask)


def _off_mask_nan():
    h = _hint()
    pos = h.positions.clone()
    pos[0, 0, 5, 0] = float("nan")  # a knee: never constrained, so off the mask
    return Hint(pos, h.mask)


def _feats(n=10):
    return torch.zeros(n, 263)


def _with(x, index, value):
    x = x.clone()
    x[index] = value
    return x


# ------------------------------------------------------------------------------------------ the table
# (id, call(fixtures) -> anything, regex the ValueError must match); a call that must succeed is in GOOD
CASES = [
    # representation
    ("features NaN", lambda f: features_to_joints(_with(_feats(), (3, 0), float("nan"))), r"features: contains NaN"),
    ("features inf off T's channels", lambda f: features_to_joints(_with(_feats(), (3, 100), float("inf"))), r"features: contains NaN"),
    ("features int dtype", lambda f: features_to_joints(torch.zeros(5, 263, dtype=torch.long)), r"features: expected a float tensor"),
    ("features bad shape", lambda f: features_to_joints(torch.zeros(5, 262)), r"features: expected shape"),
    ("joints all zero (degenerate)", lambda f: joints_to_features(np.zeros((5, 22, 3))), r"joints: expected a pose"),
    ("joints NaN", lambda f: joints_to_features(np.full((5, 22, 3), np.nan)), r"joints: contains NaN"),
    ("joints bool", lambda f: joints_to_features(np.zeros((5, 22, 3), bool)), r"joints: expected real positions"),
    ("normalize int tensor", lambda f: Normalizer(np.zeros(263), np.ones(263)).normalize(torch.ones(2, 263, dtype=torch.long)),
     r"x: expected float features"),
    # hints
    ("hint NaN off the mask", lambda f: validate_hint(_off_mask_nan(), [20]), r"hint.positions: expected finite values off the mask"),
    ("hint NaN on the mask", lambda f: validate_hint(Hint(torch.where(_hint().mask[..., None], torch.nan, _hint().positions), _hint().mask), [20]),
     r"hint.positions: NaN or infinite value at constrained entry"),
    ("hint int positions", lambda f: validate_hint(Hint(torch.zeros(1, 20, 22, 3, dtype=torch.long), _hint().mask)),
     r"hint.positions: expected a float tensor"),
    ("hint batch != lengths", lambda f: validate_hint(_hint(b=2), [20]), r"hint: expected one motion per length"),
    ("hint too few frames", lambda f: validate_hint(_hint(n=20), [30]), r"hint.positions: expected at least 30 frames"),
    ("hint not a Hint", lambda f: validate_hint((torch.zeros(1, 2, 22, 3), None)), r"hint: expected a Hint"),
    ("hint lengths fractional", lambda f: validate_hint(_hint(), [19.5]), r"lengths: expected integers"),
    ("joint float 0.9", lambda f: joint_index(0.9), r"joint: expected an integer"),
    ("joint bool", lambda f: joint_index(True), r"joint: expected an integer"),
    ("make_hints NaN joints", lambda f: make_hints(torch.full((1, 20, 22, 3), float("nan")), [20]), r"joints: expected finite"),
    ("make_hints int joints", lambda f: make_hints(torch.zeros(1, 20, 22, 3, dtype=torch.long), [20]), r"joints: expected a float tensor"),
    # sample
    ("sample string captions", lambda f: f["t2m"]().sample("a person walks", [40] * 14, steps=1), r"captions: expected a list of captions"),
    ("sample empty batch", lambda f: f["t2m"]().sample([], [], steps=1), r"captions: expected at least one caption"),
    ("sample fractional length", lambda f: f["t2m"]().sample(["a"], [40.7], steps=1), r"lengths: expected integers"),
    ("sample zero length", lambda f: f["t2m"]().sample(["a"], [0], steps=1), r"lengths: expected frames >= 1"),
    ("sample too many lengths", lambda f: f["t2m"]().sample(["a"], [40, 40], steps=1), r"lengths: expected one length per caption"),
    ("sample steps 0", lambda f: f["t2m"]().sample(["a"], [40], steps=0), r"steps: expected an integer >= 1"),
    ("sample steps 2.5", lambda f: f["t2m"]().sample(["a"], [40], steps=2.5), r"steps: expected an integer"),
    ("sample cfg_scale NaN", lambda f: f["t2m"]().sample(["a"], [40], steps=1, cfg_scale=float("nan")), r"cfg_scale: expected a finite number"),
    ("sample cfg_scale inf", lambda f: f["t2m"]().sample(["a"], [40], steps=1, cfg_scale=float("inf")), r"cfg_scale: expected a finite number"),
    ("sample eta NaN", lambda f: f["t2m"]().sample(["a"], [40], steps=1, eta=float("nan")), r"eta: expected a finite number"),
    ("sample eta negative", lambda f: f["t2m"]().sample(["a"], [40], steps=1, eta=-1.0), r"eta: expected a number >= 0"),
    ("sample x_T NaN", lambda f: f["t2m"]().sample(["a"], [8], steps=1, x_T=torch.full((1, 8, 263), float("nan"))), r"x_T: contains NaN"),
    ("sample x_T int", lambda f: f["t2m"]().sample(["a"], [8], steps=1, x_T=torch.zeros(1, 8, 263, dtype=torch.long)), r"x_T: expected a float"),
    ("sample x_T shape", lambda f: f["t2m"]().sample(["a"], [8], steps=1, x_T=torch.zeros(1, 9, 263)), r"x_T: expected shape"),
    ("sample seed negative", lambda f: f["t2m"]().sample(["a"], [8], steps=1, seed=-1), r"seed: expected an integer >= 0"),
    ("sample seed fractional", lambda f: f["t2m"]().sample(["a"], [8], steps=1, seed=2.5), r"seed: expected an integer"),
    ("sample seed string", lambda f: f["t2m"]().sample(["a"], [8], steps=1, seed="0"), r"seed: expected an integer >= 0 or a list"),
    ("sample seed bool", lambda f: f["t2m"]().sample(["a"], [8], steps=1, seed=True), r"seed: expected an integer"),
    ("sample seed NaN", lambda f: f["t2m"]().sample(["a"], [8], steps=1, seed=float("nan")), r"seed: expected an integer"),
    ("sample seeds too few", lambda f: f["t2m"]().sample(["a", "b"], [8, 8], steps=1, seed=[1]), r"seed: expected 2 seeds"),
    ("sample seeds one negative", lambda f: f["t2m"]().sample(["a", "b"], [8, 8], steps=1, seed=[1, -2]), r"seed\[1\]: expected an integer >= 0"),
    ("guidance seed negative", lambda f: guided_ddim_sample(f["spatial"](), ["a"], [20], _hint(), steps=1, seed=-3), r"seed: expected an integer >= 0"),
    ("refine seed negative", lambda f: refine(f["spatial"](), ["a"], [20], _hint(), RefineConfig(steps=1, seed=-1)), r"config.seed: expected an integer >= 0"),
    ("sample caption not a string", lambda f: f["t2m"]().sample([3], [8], steps=1), r"captions: expected strings"),
    ("sample hint on text-only", lambda f: f["t2m"]().sample(["a"], [20], steps=1, hint=_hint()), r"hint: this is a text-only model"),
    ("sample hint batch", lambda f: f["spatial"]().sample(["a", "b"], [20, 20], steps=1, hint=_hint()), r"hint: expected one motion per length"),
    ("sample hint NaN off mask", lambda f: f["spatial"]().sample(["a"], [20], steps=1, hint=_off_mask_nan()), r"hint.positions: expected finite"),
    # refine
    ("refine steps 0", lambda f: refine(f["spatial"](), ["a"], [20], _hint(), RefineConfig(steps=0)), r"config.steps: expected an integer >= 1"),
    ("refine steps -1", lambda f: refine(f["spatial"](), ["a"], [20], _hint(), RefineConfig(steps=-1)), r"config.steps: expected an integer >= 1"),
    ("refine lr NaN", lambda f: refine(f["spatial"](), ["a"], [20], _hint(), RefineConfig(steps=1, lr=float("nan"))), r"config.lr: expected a finite"),
    ("refine string captions", lambda f: refine(f["spatial"](), "a", [20], _hint(), RefineConfig(steps=1)), r"captions: expected a list"),
    ("refine fractional length", lambda f: refine(f["spatial"](), ["a"], [19.5], _hint(), RefineConfig(steps=1)), r"lengths: expected integers"),
    ("refine no hint", lambda f: refine(f["spatial"](), ["a"], [20], None, RefineConfig(steps=1)), r"hint: expected a Hint"),
    ("refine z_init int", lambda f: refine(f["spatial"](), ["a"], [20], _hint(), RefineConfig(steps=1),
                                           z_init=torch.zeros(1, 20, 263, dtype=torch.long)), r"z_init: expected a float"),
    # reader arguments
    ("reader max_motion_length 0", lambda f: HumanML3D(stub_path(), "val", max_motion_length=0), r"max_motion_length: expected an integer >= 4"),
    ("reader unit_length 0", lambda f: HumanML3D(stub_path(), "val", unit_length=0), r"unit_length: expected an integer >= 1"),
    ("reader max_length <= min_length", lambda f: HumanML3D(stub_path(), "val", min_length=40, max_length=40), r"max_length: expected"),
    # scenes, astar, plan_chain
    ("astar NaN start", lambda f: astar(np.zeros((4, 4), bool), (float("nan"), 0), (3, 3)), r"start\[0\]: expected an integer"),
    ("astar fractional start", lambda f: astar(np.zeros((4, 4), bool), (0.5, 0), (3, 3)), r"start\[0\]: expected an integer"),
    ("astar 3-tuple start", lambda f: astar(np.zeros((4, 4), bool), (0, 0, 0), (3, 3)), r"start: expected a grid cell \(i, j\)"),
    ("astar string goal", lambda f: astar(np.zeros((4, 4), bool), (0, 0), "33"), r"goal: expected a grid cell"),
    ("astar module attribute", lambda f: astar.astar(np.zeros((4, 4), bool), (0, 0), (9, 9)), r"goal: cell \(9, 9\) is outside"),
    ("floor_occupancy empty scene", lambda f: floor_occupancy(trimesh.Scene()), r"scene: expected a scene with at least one mesh"),
    ("floor_occupancy a mesh", lambda f: floor_occupancy(trimesh.creation.box()), r"scene: expected a trimesh.Scene"),
    ("floor_occupancy bad bounds", lambda f: floor_occupancy(furnished_room(), bounds=((1, 1), (0, 0))), r"bounds: expected"),
    ("plan_chain clearance 5", lambda f: plan_chain(f["room"](), (3.0, 2.0), [ActionPoint("pelvis", (-2.4, 0.5, -1.15), "a person sits")],
                                                    clearance=5.0), r"clearance: expected a clearance that leaves some floor free"),
    ("plan_chain max_frames 10", lambda f: plan_chain(f["room"](), (3.0, 2.0), [ActionPoint("pelvis", (-2.4, 0.5, -1.15), "a person sits")],
                                                      max_frames=10), r"max_frames: expected more than one waypoint interval"),
    ("plan_chain NaN start", lambda f: plan_chain(f["room"](), (float("nan"), 2.0), [ActionPoint("pelvis", (-2.4, 0.5, -1.15), "a person sits")]),
     r"start_xz: expected a floor point"),
    ("plan_chain NaN clearance", lambda f: plan_chain(f["room"](), (3.0, 2.0), [ActionPoint("pelvis", (-2.4, 0.5, -1.15), "a person sits")],
                                                      clearance=float("nan")), r"clearance: expected a finite number"),
]


@pytest.fixture(scope="module")
def lazy(request):
    """Fixtures by name, loaded only when a case uses them."""
    return {name: (lambda name=name: request.getfixturevalue(name)) for name in ("t2m", "spatial", "room")}


@pytest.mark.parametrize("call, message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_hostile_input_gives_a_clear_error(call, message, lazy):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ValueError, match="^" + message.lstrip("^")):  # the message starts with the argument's name
            call(lazy)


# documented correct results for inputs that look odd but are valid
def test_odd_but_valid_inputs_are_accepted(t2m, spatial):
    h64 = validate_hint(_hint(dtype=torch.float64), [20])
    assert h64.positions.dtype == torch.float32                            # float64 hint: cast, not refused
    assert joint_index(0.0) == 0 and joint_index("pelvis") == 0             # an integral float is an index
    x0, j = t2m.sample(["a person walks"], [8.0], steps=1)                  # an integral float length
    assert x0.shape == (1, 8, 263) and torch.isfinite(j).all()
    _, j64 = spatial.sample(["a person walks"], [20], steps=1, hint=_hint(dtype=torch.float64))
    _, j32 = spatial.sample(["a person walks"], [20], steps=1, hint=_hint())
    assert torch.equal(j64, j32)                                            # the same numbers as float32
    cells, cost = astar(np.zeros((4, 4), bool), (0.0, 0), (np.int64(3), 3))  # integral floats and numpy ints
    assert cells[0] == (0, 0) and cells[-1] == (3, 3) and cost == pytest.approx(3 * np.sqrt(2))


def test_spatial_model_without_hint_warns_once(spatial):
    model = zoo.load("spatial_cycle")  # a fresh one: the warning is once per model
    with pytest.warns(UserWarning, match="hint: this model has a spatial branch but no hint"):
        model.sample(["a person walks"], [8], steps=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.sample(["a person walks"], [8], steps=1)
    hint = Hint(torch.zeros(1, 8, 22, 3), torch.zeros(1, 8, 22, dtype=torch.bool))
    with pytest.warns(UserWarning):  # an explicit empty hint gives the same motion
        explicit = model.sample(["a person walks"], [8], steps=1, hint=hint)[1]
    assert torch.equal(explicit, model.sample(["a person walks"], [8], steps=1)[1])


# ------------------------------------------------------------------------------------------ the reader's files
@pytest.fixture
def folder(tmp_path):
    import shutil
    root = tmp_path / "ds"
    shutil.copytree(stub_path(), root)
    return root


def _first(root: Path, split: str = "val") -> str:
    return (root / f"{split}.txt").read_text().split()[0]


READER_CASES = [
    ("negative start#end", lambda r: (r / "texts" / f"{_first(r)}.txt").write_text("a person walks#a/DET#-5#-1\n"),
     r"texts/.+\.txt:1: start/end: expected seconds >= 0"),
    ("start inf", lambda r: (r / "texts" / f"{_first(r)}.txt").write_text("a person walks#a/DET#inf#2\n"), r"\.txt:1: start/end: expected"),
    ("texts not UTF-8", lambda r: (r / "texts" / f"{_first(r)}.txt").write_bytes(b"\xff\xfe\x00bad"), r"texts/.+\.txt: expected UTF-8 text"),
    ("all-NaN Mean.npy", lambda r: np.save(r / "Mean.npy", np.full(263, np.nan, np.float32)), r"Mean.npy: expected finite values"),
    ("zero Std.npy", lambda r: np.save(r / "Std.npy", np.zeros(263, np.float32)), r"Std.npy: expected finite values > 0"),
    ("pickled .npy", lambda r: np.save(r / "new_joint_vecs" / f"{_first(r)}.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True),
     r"new_joint_vecs/.+\.npy: expected a numeric .npy array"),
    ("truncated .npy", lambda r: (r / "new_joint_vecs" / f"{_first(r)}.npy").write_bytes(b"\x93NUMPY garbage"),
     r"new_joint_vecs/.+\.npy: expected a numeric .npy array"),
    ("Mean.npy garbage", lambda r: (r / "Mean.npy").write_bytes(b"not numpy"), r"Mean.npy: expected a numeric .npy array"),
    ("duplicate ids", lambda r: (r / "val.txt").write_text((r / "val.txt").read_text() * 2), r"val.txt: expected each id once"),
    ("NaN features", lambda r: np.save(r / "new_joint_vecs" / f"{_first(r)}.npy", np.full((50, 263), np.nan, np.float32)),
     r"new_joint_vecs/.+\.npy: contains NaN"),
    ("split not UTF-8", lambda r: (r / "val.txt").write_bytes(b"\xff\xff"), r"val.txt: expected UTF-8 text"),
]


@pytest.mark.parametrize("damage, message", [c[1:] for c in READER_CASES], ids=[c[0] for c in READER_CASES])
def test_reader_names_the_file(folder, damage, message):
    damage(folder)
    with pytest.raises(DatasetFormatError, match=message):
        HumanML3D(folder, "val")


def test_reader_reports_dropped_clips_in_one_line(folder):
    names = (folder / "val.txt").read_text().split()
    np.save(folder / "new_joint_vecs" / f"{names[0]}.npy", np.zeros((10, 263), np.float32))  # too short
    with pytest.warns(DroppedClipsWarning) as record:
        ds = HumanML3D(folder, "val")
    assert len(record) == 1 and "dropped 1 clips (1 shorter than 40 frames, 0 of 200 frames or more)" in str(record[0].message)
    assert names[0] not in {e.name for e in ds.entries}


def test_nan_times_still_mean_the_whole_clip(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("a person walks#a/DET#nan#nan\n")  # HumanML3D's rule, documented: NaN is 0
    assert parse_text_file(path)[0].start == 0.0


# ------------------------------------------------------------------------------------------ checkpoints
class _Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def _with_sidecar(path: Path):
    sidecar(path).write_text(f"{file_sha256(path)}  {path.name}\n")  # the checksum matches: only the pickle is bad


@pytest.mark.parametrize("loader", ["load_checkpoint", "zoo.load", "zoo.load_evaluator"])
def test_crafted_pickle_is_refused_and_runs_nothing(tmp_path, loader):
    marker, path = tmp_path / "pwned", tmp_path / "evil.pt"
    torch.save({"weights": {}, "kind": "evaluator", "x": _Evil(marker)}, path)
    _with_sidecar(path)
    load = {"load_checkpoint": load_checkpoint, "zoo.load": lambda p: zoo.load(path=p),
            "zoo.load_evaluator": lambda p: zoo.load_evaluator(path=p)}[loader]
    with pytest.raises(CheckpointError, match="path: .*holds more than weights"):
        load(path)
    assert not marker.exists()


def test_byte_flipped_checkpoint_is_refused(tmp_path):
    path = save_checkpoint(tmp_path / "c.pt", {"w": torch.arange(1000.0), "mean": np.ones(3, np.float32)})
    assert load_checkpoint(path)["mean"].tolist() == [1.0, 1.0, 1.0]  # numpy arrays are stored as tensors
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    for load in (load_checkpoint, lambda p: zoo.load(path=p), lambda p: zoo.load_evaluator(path=p)):
        with pytest.raises(CheckpointError, match="sha256 that differs"):
            load(path)


def test_checkpoint_without_a_recorded_sha256_is_refused(tmp_path):
    path = tmp_path / "c.pt"
    torch.save({"w": torch.zeros(2)}, path)
    with pytest.raises(CheckpointError, match=r"path: expected a checkpoint with its sha256 beside it"):
        load_checkpoint(path)
    assert load_checkpoint(path, sha256=file_sha256(path))["w"].tolist() == [0.0, 0.0]  # a checksum the caller knows


def test_shipped_checkpoints_load_weights_only():
    for name, entry in zoo.manifest().items():
        ckpt = load_checkpoint(zoo.CHECKPOINTS / entry["file"], sha256=entry["sha256"])
        assert isinstance(ckpt["mean"], torch.Tensor) and ckpt["mean"].dtype == torch.float32, name


def test_export_writes_weights_and_manifest_together(tmp_path, monkeypatch):
    monkeypatch.setattr(zoo, "CHECKPOINTS", tmp_path)
    monkeypatch.setattr(zoo, "MANIFEST", tmp_path / "manifest.json")
    payload = {"kind": "evaluator", "weights": {"a": torch.ones(2)}, "model_config": {}, "train_config": {"data": "x", "seed": 0, "steps": 1},
               "mean": np.zeros(263, np.float32), "std": np.ones(263, np.float32), "history": [{"loss": 1.0}], "seconds": 1.0}
    path = zoo.export_evaluator(payload, where="test")
    assert zoo.manifest()["evaluator"]["sha256"] == file_sha256(path)
    real_replace, calls = os.replace, []

    def crash_after_first(src, dst):  # the process dies between the renames of a second export
        calls.append(dst)
        if len(calls) == 1:
            raise OSError("killed")
        real_replace(src, dst)
    monkeypatch.setattr(os, "replace", crash_after_first)
    with pytest.raises(OSError):
        zoo.export_evaluator({**payload, "weights": {"a": torch.zeros(2)}}, where="test")
    monkeypatch.setattr(os, "replace", real_replace)
    assert calls == [tmp_path / ".humous-commit.json"]  # the commit point failed: neither file was touched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evaluator.pt", "manifest.json"]  # no temporaries left
    assert file_sha256(path) == zoo.manifest()["evaluator"]["sha256"]  # nothing was replaced


# ------------------------------------------------------------------------------------------ temporaries
def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_only_registered_temporaries_are_swept(tmp_path):
    """A name that fits the temporary pattern is the user's (tests/test_hostile_files.py has the sweep's cases)."""
    dead, live = _dead_pid(), os.getppid()
    (tmp_path / f".ds.tmp{dead}").mkdir()
    keep = [tmp_path / f".c.tmp{dead}.pt", tmp_path / f".c.tmp{live}.pt", tmp_path / "thesis.tex", tmp_path / "c.tmp1.pt",
            tmp_path / ".c.pt.bak"]
    for k in keep:
        k.write_text("mine")
    with atomic_path(tmp_path / "new.txt") as tmp:
        tmp.write_text("new")
    assert all(k.read_text() == "mine" for k in keep) and (tmp_path / f".ds.tmp{dead}").is_dir()
    assert sweep(tmp_path) == []


def test_sigterm_during_a_write_leaves_no_temporary(tmp_path):
    script = ("import sys, time\nfrom humous_lite.atomic import atomic_path\n"
              f"with atomic_path({str(tmp_path / 'big.pt')!r}) as tmp:\n"
              "    tmp.write_bytes(b'x' * 1000)\n    print('ready', flush=True)\n    time.sleep(60)\n")
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    assert len(list(tmp_path.iterdir())) == 1
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=30) == -signal.SIGTERM  # it still ends as SIGTERM ends a process
    assert list(tmp_path.iterdir()) == []


def test_a_save_killed_between_two_renames_is_finished_by_the_next_load(tmp_path):
    """A checkpoint and its checksum are one group: SIGKILL after the first rename, the next load completes it."""
    path = tmp_path / "a.pt"
    save_checkpoint(path, {"w": torch.zeros(3)})
    script = ("import os, signal, torch\nfrom humous_lite import atomic\nfrom humous_lite.weights.io import save_checkpoint\n"
              "real, calls = os.replace, []\n"
              "def replace(a, b):\n    real(a, b); calls.append(b)\n"
              "    if len(calls) == 2: os.kill(os.getpid(), signal.SIGKILL)  # the journal and one file renamed\n"
              "atomic.os.replace = replace\n"
              f"save_checkpoint({str(path)!r}, {{'w': torch.ones(3)}})\n")
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert p.returncode == -signal.SIGKILL, p.stderr
    assert (tmp_path / ".humous-commit.json").is_file()  # the group was committed but not finished
    assert (tmp_path / "a.pt.sha256").read_text().split()[0] != file_sha256(path)  # torn: new weights, old checksum
    assert torch.equal(load_checkpoint(path)["w"], torch.ones(3))  # load recovered the new group
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.pt", "a.pt.sha256"]


# ------------------------------------------------------------------------------------------ the CLI and its folders
def _cli(capsys, *argv):
    rc = main(list(argv))
    err = capsys.readouterr().err
    return rc, err


@pytest.mark.parametrize("out", ["", ".", "~", "/", ".."])
def test_cli_refuses_to_replace_the_working_tree_or_above(tmp_path, monkeypatch, capsys, out):
    work = tmp_path / "work"
    work.mkdir()
    (work / "thesis.tex").write_text("my thesis")
    monkeypatch.chdir(work)
    rc, err = _cli(capsys, "data", "--out", out, "--overwrite", "--num", "2")
    assert rc == 2 and err.count("\n") == 1 and "--out: expected a dataset folder" in err and "Traceback" not in err
    assert (work / "thesis.tex").read_text() == "my thesis"


def test_cli_refuses_a_folder_it_did_not_write_before_any_work(tmp_path, monkeypatch, capsys):
    from humous_lite.data import synthetic
    monkeypatch.setattr(synthetic, "generate_dataset", lambda *a, **k: pytest.fail("generated before the check"))
    mine = tmp_path / "thesis"
    mine.mkdir()
    (mine / "thesis.tex").write_text("my thesis")
    rc, err = _cli(capsys, "data", "--out", str(mine), "--overwrite", "--num", "2")
    assert rc == 2 and "was not written by humous_lite" in err and "thesis.tex" in err
    rc, err = _cli(capsys, "data", "--out", str(stub_path().parent.parent / "data_stubs" / "humanml3d"), "--num", "2")
    assert rc == 2 and "already exists" in err
    assert (mine / "thesis.tex").read_text() == "my thesis"


def test_cli_replaces_a_dataset_it_wrote(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["data", "--out", str(out), "--num", "2"]) == 0
    assert main(["data", "--out", str(out), "--num", "3", "--overwrite"]) == 0
    assert len((out / "all.txt").read_text().split()) == 3
    (out / "notes.md").write_text("mine")
    rc, err = _cli(capsys, "data", "--out", str(out), "--num", "2", "--overwrite")
    assert rc == 2 and "notes.md" in err and (out / "notes.md").exists()


@pytest.mark.parametrize("argv, message", [
    (["--num", "0"], "--num: expected a number of motions >= 1, got 0"),
    (["--split", "0.5,0.5"], "--split: expected three fractions"),
    (["--split", "a,b,c"], "--split: expected three fractions"),
    (["--split", "0.9,0.9,-0.8"], "--split: expected three fractions"),
])
def test_cli_user_errors_are_one_line(tmp_path, capsys, argv, message):
    rc, err = _cli(capsys, "data", "--out", str(tmp_path / "x"), *argv)
    assert rc == 2 and err.count("\n") == 1 and message in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_check_target_accepts_new_and_empty_folders(tmp_path):
    (tmp_path / "empty").mkdir()
    assert check_target(tmp_path / "empty", overwrite=False) == (tmp_path / "empty").resolve()
    assert check_target(tmp_path / "new" / "deeper") == (tmp_path / "new" / "deeper").resolve()


# ------------------------------------------------------------------------------------------ hypothesis
FLOATS = st.sampled_from([torch.float32, torch.float64])
DTYPES = st.sampled_from([torch.float32, torch.float64, torch.float16, torch.int64, torch.int32, torch.bool])
SPECIAL = st.sampled_from([float("nan"), float("inf"), float("-inf")])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(1, 12), b=st.integers(0, 3), width=st.sampled_from([263, 262, 67, 0]), dtype=DTYPES,
       special=st.one_of(st.none(), SPECIAL), where=st.integers(0, 10 ** 6))
def test_features_to_joints_is_finite_or_refused(n, b, width, dtype, special, where):
    x = torch.zeros(*((b,) if b else ()), n, width).to(dtype)
    if special is not None and x.numel() and x.is_floating_point():
        x.view(-1)[where % x.numel()] = special
    try:
        j = features_to_joints(x)
    except ValueError as e:
        assert str(e).startswith("features: "), e
        return
    assert j.shape == (*x.shape[:-1], 22, 3) and torch.isfinite(j).all() and j.dtype == x.dtype


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(b=st.integers(1, 3), n=st.integers(1, 10), dtype=DTYPES, special=st.one_of(st.none(), SPECIAL),
       where=st.integers(0, 10 ** 6), on_mask=st.booleans(), lengths=st.lists(st.integers(-1, 12), min_size=0, max_size=4))
def test_validate_hint_is_clean_or_refused(b, n, dtype, special, where, on_mask, lengths):
    pos = torch.zeros(b, n, 22, 3).to(dtype)
    mask = torch.zeros(b, n, 22, dtype=torch.bool)
    mask[:, 0, 0] = True
    if special is not None and pos.is_floating_point():
        f = where % n
        pos[where % b, f, 0 if on_mask and f == 0 else 5, where % 3] = special
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            h = validate_hint(Hint(pos, mask), lengths)
    except ValueError as e:
        assert str(e).split(":")[0] in ("hint", "hint.positions", "hint.mask", "lengths"), e
        return
    assert h.positions.dtype in (torch.float32, torch.float16) and torch.isfinite(h.positions).all()
    assert special is None or not pos.is_floating_point()
