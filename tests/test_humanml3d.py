"""Reader, writer and Dataset of the HumanML3D layout, including on real files."""
import shutil

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from humous_lite.data.humanml3d import DatasetFormatError, HumanML3D, collate, load_entries, parse_text_file, write_humanml3d
from humous_lite.data.synthetic import build_dataset, generate_dataset, split_names
from humous_lite.representation import features_to_joints_np


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return build_dataset(tmp_path_factory.mktemp("d") / "hml", 24, seed=3, split_fractions=(0.5, 0.25, 0.25), progress=False)


def test_layout(folder):
    for name in ("new_joint_vecs", "new_joints", "texts", "Mean.npy", "Std.npy", "train.txt", "val.txt", "test.txt", "all.txt"):
        assert (folder / name).exists(), name
    name = (folder / "all.txt").read_text().split()[0]
    vecs, joints = np.load(folder / "new_joint_vecs" / f"{name}.npy"), np.load(folder / "new_joints" / f"{name}.npy")
    assert vecs.dtype == np.float32 and joints.shape == (len(vecs), 22, 3)
    np.testing.assert_allclose(features_to_joints_np(vecs), joints, atol=1e-5)
    for line in (folder / "texts" / f"{name}.txt").read_text().splitlines():
        caption, tokens, start, end = line.split("#")
        assert caption and all("/" in t for t in tokens.split()) and float(start) >= 0 and float(end) >= 0


def test_items_are_reproducible_and_vary_by_epoch(folder):
    a, b = HumanML3D(folder, "train", seed=1), HumanML3D(folder, "train", seed=1)
    for i in range(len(a)):
        torch.testing.assert_close(a[i]["motion"], b[i]["motion"])
    a.set_epoch(1)
    assert any(a[i]["caption"] != b[i]["caption"] or a[i]["length"] != b[i]["length"] for i in range(len(a)))


def test_crop_pad_normalise(folder):
    ds = HumanML3D(folder, "train", random_crop=False)
    for i in range(len(ds)):
        item = ds[i]
        n = item["length"]
        raw = ds.entries[i].features
        assert n % 4 == 0 and n <= min(len(raw), 196) and n > min(len(raw), 196) - 4
        np.testing.assert_allclose(ds.normalizer.denormalize(item["motion"][:n].numpy()), raw[:n], atol=1e-5)
        assert not item["motion"][n:].any()


def test_sub_clips(folder):
    entries = load_entries(folder, "all")
    subs = [e for e in entries if e.name != e.source]
    assert subs, "the synthetic data has chained motions with start#end annotations"
    for e in subs:
        ann = e.annotations[0]
        assert 40 <= len(e.features) < 200 and ann.end > ann.start


def test_dataloader(folder):
    loader = DataLoader(HumanML3D(folder, "train"), batch_size=4, collate_fn=collate, shuffle=False)
    batch = next(iter(loader))
    assert batch["motion"].shape == (4, 196, 263) and batch["mask"].shape == (4, 196)
    assert (batch["mask"].sum(1) == batch["length"]).all() and len(batch["caption"]) == 4


def test_clear_errors(folder, tmp_path):
    with pytest.raises(DatasetFormatError, match="is not a folder"):
        HumanML3D(tmp_path / "nope")
    broken = tmp_path / "broken"
    shutil.copytree(folder, broken)
    name = (broken / "train.txt").read_text().split()[0]
    (broken / "new_joint_vecs" / f"{name}.npy").unlink()
    with pytest.raises(DatasetFormatError, match=f"{name}.npy: listed in train.txt but not found"):
        HumanML3D(broken, "train")
    bad_txt = tmp_path / "bad.txt"
    bad_txt.write_text("a person walks#a/DET#0.0\n")
    with pytest.raises(DatasetFormatError, match=r"bad.txt:1: expected 'caption#tokens#start#end'"):
        parse_text_file(bad_txt)
    shutil.copy(folder / "Mean.npy", broken / "Std.npy")
    np.save(broken / "Mean.npy", np.zeros(10, dtype=np.float32))
    with pytest.raises(DatasetFormatError, match=r"Mean.npy: expected shape \(263,\)"):
        HumanML3D(broken, "val")
    with pytest.raises(ValueError, match="split: expected"):
        HumanML3D(folder, "training")
    with pytest.raises(FileExistsError, match="already exists"):
        build_dataset(folder, 2, progress=False)


def test_write_is_atomic(tmp_path):
    motions = generate_dataset(3, seed=0, progress=False)
    splits = split_names([m.name for m in motions], (1 / 3, 1 / 3, 1 / 3), 0)
    splits["test"] = splits["test"] + ["missing"]
    with pytest.raises(ValueError, match="names not among the motions"):
        write_humanml3d(tmp_path / "out", motions, splits)
    assert list(tmp_path.iterdir()) == []


def test_reads_real_humanml3d_files(conformance_dir, tmp_path):
    """The same reader on real HumanML3D features (a throwaway folder in tmp, never in the project)."""
    root = tmp_path / "real"
    (root / "new_joint_vecs").mkdir(parents=True)
    (root / "texts").mkdir()
    src = conformance_dir / "reproduction" / "new_joint_vecs"
    names = sorted(p.stem for p in src.glob("*.npy"))
    for n in names:
        shutil.copy(src / f"{n}.npy", root / "new_joint_vecs" / f"{n}.npy")
        (root / "texts" / f"{n}.txt").write_text(
            "a person moves.#a/DET person/NOUN move/VERB#0.0#0.0\nthe first part.#the/DET first/ADJ part/NOUN#0.5#3.0\n")
    shutil.copy(conformance_dir / "official" / "Mean.npy", root / "Mean.npy")
    shutil.copy(conformance_dir / "official" / "Std.npy", root / "Std.npy")
    (root / "train.txt").write_text("\n".join(names) + "\n")
    ds = HumanML3D(root, "train")
    # 6 whole clips (all 40..199 frames) plus 6 sub-clips of 50 frames
    assert len(ds) == 12 and sum(e.name != e.source for e in ds.entries) == 6
    item = ds[0]
    assert item["motion"].shape == (196, 263) and np.isfinite(item["motion"].numpy()).all()
    assert abs(float(item["motion"][: item["length"]].mean())) < 1.0  # normalised by real statistics


def test_mirrored_dataset(tmp_path):
    root = build_dataset(tmp_path / "m", 6, seed=2, split_fractions=(0.5, 0.0, 0.5), progress=False, mirror=True)
    names = (root / "all.txt").read_text().split()
    assert len(names) == 12 and sum(n.startswith("M") for n in names) == 6
    for split in ("train", "test"):
        listed = (root / f"{split}.txt").read_text().split()
        assert {n for n in listed if not n.startswith("M")} == {n[1:] for n in listed if n.startswith("M")}
    assert len(HumanML3D(root, "train")) >= 6
