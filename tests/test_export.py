"""BVH export, read back with bvhio (an independent BVH parser) and compared with the joints it came from."""
import glob

import numpy as np
import pytest

from humous_lite import export
from humous_lite.data import stub_path
from humous_lite.skeleton import JOINT_NAMES

bvhio = pytest.importorskip("bvhio")


def read_back(path) -> np.ndarray:
    """Global joints (N, 22, 3) in metres, from bvhio's forward kinematics of the file."""
    root = bvhio.readAsHierarchy(str(path))
    layout = root.layout()
    frames = []
    for f in range(len(root.Keyframes)):
        root.loadPose(f)
        pos = {joint.Name: np.array(joint.PositionWorld) for joint, _, _ in layout}
        frames.append(np.stack([pos[n] for n in JOINT_NAMES]) / 100.0)
    return np.stack(frames)


def test_real_humanml3d_clips_round_trip_exactly(conformance_dir, tmp_path):
    """The real files' skeleton is rigid: the file gives back every joint to a micrometre."""
    for f in sorted(glob.glob(str(conformance_dir / "*" / "new_joints" / "*.npy")))[:3]:
        joints = np.load(f)
        path = export.save_bvh(joints, tmp_path / "clip.bvh")
        back = read_back(path)
        assert back.shape == joints.shape
        np.testing.assert_allclose(back, joints, atol=1e-5, err_msg=f)


def test_synthetic_clip_and_the_file_layout(tmp_path):
    joints = np.load(sorted(glob.glob(str(stub_path() / "new_joints" / "*.npy")))[0])[:50]
    text = export.to_bvh(joints)
    assert text.startswith("HIERARCHY\nROOT pelvis") and "Frames: 50\nFrame Time: 0.05000000" in text
    assert text.count("JOINT ") == 21 and text.count("End Site") == 5    # head, two toes, two wrists
    back = read_back(export.save_bvh(joints, tmp_path / "s.bvh"))
    # the generator's pelvis is not one rigid body (its hips and spine turn apart), which a BVH cannot hold:
    # the hips and legs are off by about a centimetre, everything above the pelvis is exact
    err = np.abs(back - joints).max(axis=(0, 2))
    legs = [JOINT_NAMES.index(n) for n in ("left_hip", "right_hip", "left_knee", "right_knee",
                                          "left_ankle", "right_ankle", "left_foot", "right_foot")]
    assert err[legs].max() < 0.02
    assert np.delete(err, legs).max() < 1e-5
    rot = export.global_rotations(joints)
    own = export.forward_kinematics(joints[:, 0], rot, export.rest_offsets(joints, rot))
    np.testing.assert_allclose(own, back, atol=1e-5)   # bvhio reads what we meant to write


def test_bad_inputs_get_clear_errors(tmp_path):
    good = np.load(sorted(glob.glob(str(stub_path() / "new_joints" / "*.npy")))[0])[:10]
    with pytest.raises(ValueError, match=r"joints: expected global positions \(N >= 1, 22, 3\) in metres, got shape \(10, 21, 3\)"):
        export.to_bvh(good[:, :21])
    bad = good.copy()
    bad[3, 5, 1] = np.nan
    with pytest.raises(ValueError, match="joints: contains NaN"):
        export.to_bvh(bad)
    bad = good.copy()
    bad[:, 4] = bad[:, 1]
    with pytest.raises(ValueError, match="a bone has zero length"):
        export.to_bvh(bad)
    with pytest.raises(ValueError, match=r"path: expected a file name ending in \.bvh, got '.*clip\.txt'"):
        export.save_bvh(good, tmp_path / "clip.txt")
    with pytest.raises(ValueError, match="scale: expected a positive number"):
        export.to_bvh(good, scale=0)
    with pytest.raises(ValueError, match="fps: expected a positive integer"):
        export.to_bvh(good, fps=20.5)
    assert not list(tmp_path.iterdir())


def test_animation_gif_has_every_frame(tmp_path):
    from PIL import Image

    from humous_lite.viz.video import save_animation
    joints = np.load(sorted(glob.glob(str(stub_path() / "new_joints" / "*.npy")))[0])[:12]
    hints = (joints, np.zeros(joints.shape[:2], dtype=bool))
    hints[1][5, 0] = True
    path = save_animation(joints, tmp_path / "walk.gif", hints=hints, size=2.0, dpi=40)
    im = Image.open(path)
    assert im.n_frames == 12 and im.info["duration"] == 50          # 20 fps
    assert [p.name for p in tmp_path.iterdir()] == ["walk.gif"]       # no temporary left behind
    with pytest.raises(ValueError, match=r"path: expected a file name ending in \.gif or \.mp4"):
        save_animation(joints, tmp_path / "walk.png")
    bad = joints.copy()
    bad[2, 3, 0] = np.inf
    with pytest.raises(ValueError, match="joints: contains NaN or infinite"):
        save_animation(bad, tmp_path / "bad.gif")
    with pytest.raises(ValueError, match=r"hints: expected \(positions \(12, 22, 3\), mask \(12, 22\)\)"):
        save_animation(joints, tmp_path / "h.gif", hints=(joints[:5], hints[1]))
