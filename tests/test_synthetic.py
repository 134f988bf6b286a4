"""Synthetic data: ground-truth quality, captions, determinism, and the committed stub."""
import json
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from humous_lite import skeleton as sk
from humous_lite.data.captions import tokenize
from humous_lite.data.humanml3d import HumanML3D
from humous_lite.data.synthetic import ACTIONS, PROGRAMS, STUB_CONFIG, build_dataset, generate_dataset, generate_motion
from humous_lite.metrics import foot_skating_ratio

ROOT = Path(__file__).resolve().parents[1]
STUB = ROOT / "data_stubs" / "humanml3d"


@pytest.fixture(scope="module")
def motions():
    return generate_dataset(240, seed=11, progress=False)


def test_lengths_and_layout(motions):
    for m in motions:
        assert 40 <= len(m.joints) <= 200, (m.name, len(m.joints))  # 2 to 10 s at 20 fps
        assert m.joints.shape[1:] == (22, 3)
        np.testing.assert_allclose(m.joints[0, 0, [0, 2]], 0.0, atol=1e-9)  # canonical start


def test_bone_lengths_constant(motions):
    for m in motions:
        err = np.abs(sk.bone_lengths(m.joints)[:, 1:] - sk.BONE_LENGTHS[1:]).max()
        assert err < 1e-3, (m.name, err)


def test_nothing_below_the_floor(motions):
    for m in motions:
        assert m.joints[..., 1].min() > -0.01, m.name


def test_locomotion_does_not_skate(motions):
    loco = [m for m in motions if m.labels & {"walk", "run"}]
    assert len(loco) > 60
    ratios = [foot_skating_ratio(m.joints) for m in loco]
    assert np.mean(ratios) < 0.005 and max(ratios) < 0.02, (np.mean(ratios), max(ratios))


def test_skating_metric_can_fail():
    """The metric sees sliding feet: drag a standing clip's toes along the floor at 1 m/s."""
    m = generate_motion(0, 0, program="wave")
    j = m.joints.copy()
    j[:, [10, 11], 0] += np.arange(len(j))[:, None] / 20.0
    assert foot_skating_ratio(j) > 0.5
    assert foot_skating_ratio(m.joints) < 0.02


def test_every_action_is_generated(motions):
    seen = Counter(label for m in motions for label in m.labels)
    for action in ACTIONS:
        assert seen[action] > 0, f"no motion with label {action!r} in 240 draws"
    assert seen["left_hand"] > 0 and seen["right_hand"] > 0 and seen["backward"] > 0 and seen["sideways"] > 0
    assert seen["circle"] > 0 and seen["zigzag"] > 0 and seen["curve"] > 0


def test_captions_agree_with_labels(motions):
    words = {"walk": ("walk", "stride", "step", "move"), "run": ("run", "jog"), "jump": ("jump", "hop"),
             "sit": ("sit",), "kick": ("kick",), "wave": ("wav",), "dance": ("danc", "sway"),
             "spin": ("spin", "twirl"), "crouch": ("crouch", "squat"), "reach": ("reach", "grab")}
    for m in motions:
        assert len(m.captions) >= 3
        whole = [c for c in m.captions if c.start == 0 and c.end == 0]
        assert len(whole) == 3 and len({c.text for c in whole}) >= 2
        for c in whole:
            for label, stems in words.items():
                if label in m.labels:
                    assert any(s in c.text for s in stems), (label, c.text)
            if "left_hand" in m.labels and not any("right" in label for label in m.labels):
                assert "left" in c.text and "right" not in c.text, c.text
            if "left_foot" in m.labels:
                assert "left" in c.text


def test_motion_actually_does_what_the_label_says(motions):
    for m in motions:
        j = m.joints
        travel = np.linalg.norm(j[:, 0, [0, 2]] - j[0, 0, [0, 2]], axis=-1).max()
        if m.program == "locomotion" and "circle" not in m.labels:
            assert travel > 0.4, (m.name, travel)
        if m.program in ("wave", "raise_arms"):
            assert travel < 0.3
            side = [20, 21] if "both_hands" in m.labels else [20] if "left_hand" in m.labels else [21]
            assert (j[:, side, 1] > j[:, [15], 1] - 0.15).any(), m.name  # a wrist goes up near the head
        if m.program == "sit":
            assert j[:, 0, 1].min() < 0.6
        if m.program == "jump":
            assert j[:, [10, 11], 1].min(axis=1).max() > 0.1  # both feet off the floor at once


def test_deterministic():
    a, b = generate_motion(5, 17), generate_motion(5, 17)
    np.testing.assert_array_equal(a.joints, b.joints)
    assert [c.line() for c in a.captions] == [c.line() for c in b.captions]
    assert not np.array_equal(generate_motion(6, 17).joints[:40], a.joints[:40])


def test_tokens():
    assert tokenize("A person walks forward.") == ["a/DET", "person/NOUN", "walk/VERB", "forward/ADV"]
    assert tokenize("waves with the left hand") == ["wave/VERB", "with/ADP", "the/DET", "left/ADJ", "hand/NOUN"]
    assert "zigzag/NOUN" in tokenize("in a zig-zag")


def test_stub_matches_its_recipe(tmp_path):
    """data_stubs/ is regenerated from its recorded seed and configuration and compared to 1e-6."""
    config = json.loads((STUB / "config.json").read_text())
    assert {k: config[k] for k in STUB_CONFIG} == STUB_CONFIG
    fresh = build_dataset(tmp_path / "stub", config["num_motions"], config["seed"], config["split_fractions"],
                          progress=False)
    for split in ("train", "val", "test", "all"):
        assert (fresh / f"{split}.txt").read_text() == (STUB / f"{split}.txt").read_text()
    names = (STUB / "all.txt").read_text().split()
    assert len(names) == config["num_motions"]
    for name in names:
        for sub in ("new_joint_vecs", "new_joints"):
            np.testing.assert_allclose(np.load(fresh / sub / f"{name}.npy"), np.load(STUB / sub / f"{name}.npy"),
                                       atol=1e-6, err_msg=f"{sub}/{name}")
        assert (fresh / "texts" / f"{name}.txt").read_text() == (STUB / "texts" / f"{name}.txt").read_text()
    for f in ("Mean.npy", "Std.npy"):
        np.testing.assert_allclose(np.load(fresh / f), np.load(STUB / f), atol=1e-6)
    total = sum(p.stat().st_size for p in STUB.rglob("*") if p.is_file())
    assert total < 6e6, f"data stub grew to {total / 1e6:.1f} MB"


def test_stub_loads():
    ds = HumanML3D(STUB, "train")
    item = ds[0]
    assert item["motion"].shape == (196, 263) and item["length"] % 4 == 0
    assert item["mask"].sum() == item["length"]
    assert not item["motion"][item["length"]:].any()
    assert len(PROGRAMS) >= 10


def test_mirror_copies():
    from humous_lite.data.synthetic import mirror_motion
    m = generate_motion(0, 0, program="wave")
    while "both_hands" in m.labels:
        m = generate_motion(0, m.joints.shape[0], program="wave")
    mm = mirror_motion(m)
    assert mm.name == "M" + m.name
    np.testing.assert_allclose(mm.joints[:, 20, 0], -m.joints[:, 21, 0], atol=0.02)  # up to retargeting
    np.testing.assert_allclose(sk.bone_lengths(mm.joints)[:, 1:], np.broadcast_to(sk.BONE_LENGTHS[1:], (len(mm.joints), 21)), atol=1e-9)
    side = "left" if "left_hand" in m.labels else "right"
    other = {"left": "right", "right": "left"}[side]
    assert f"{other}_hand" in mm.labels and f"{side}_hand" not in mm.labels
    for a, b in zip(m.captions, mm.captions):
        assert a.text.replace(side, other) == b.text
    assert foot_skating_ratio(mm.joints) < 0.02


def test_two_askers_for_one_dataset_build_it_once(tmp_path, monkeypatch):
    """resolve_data of the same "synthetic:N:S" from two threads (as from two notebooks, or a test beside a
    notebook): the second asks while the first is building, waits for it and then reads its folder; nobody
    builds it twice or fails on the first one's lock."""
    import threading

    import humous_lite.data.spec as spec
    built, real, building = [], spec.build_dataset, threading.Event()

    def slow_build(root, n, **kw):
        built.append(root)
        building.set()
        time.sleep(1.0)            # the second asker arrives while this one builds
        return real(root, n, progress=False, **kw)
    monkeypatch.setattr(spec, "build_dataset", slow_build)
    roots, errors = [], []

    def ask():
        try:
            roots.append(spec.resolve_data("synthetic:6:3", cache_root=tmp_path))
        except Exception as e:  # noqa: BLE001  (reported below)
            errors.append(e)
    first, second = threading.Thread(target=ask), threading.Thread(target=ask)
    first.start()
    assert building.wait(60)
    second.start()
    for t in (first, second):
        t.join(timeout=120)
    assert errors == [] and len(roots) == 2 and roots[0] == roots[1]
    assert len(built) == 1 and (roots[0] / "all.txt").is_file()


def test_an_asker_that_waits_too_long_is_told_who_holds_the_dataset(tmp_path, monkeypatch):
    import humous_lite.data.spec as spec
    from humous_lite.atomic import BusyError, lock
    monkeypatch.setattr(spec, "BUILD_WAIT_SECONDS", 0.2)
    root = tmp_path / f"synthetic-v{spec.GENERATOR_VERSION}-n6-s3"
    with lock(root.with_name(root.name + ".build")):
        with pytest.raises(BusyError, match=r"^data: 'synthetic:6:3' is still being built into .* by another process"):
            spec.resolve_data("synthetic:6:3", cache_root=tmp_path)
    assert not root.exists()
