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
    assert text.count("JOINT ") == 22 and text.count("End Site") == 5    # + spine_base; head, two toes, two wrists
    back = read_back(export.save_bvh(joints, tmp_path / "s.bvh"))
    # the generator's spine turns apart from its hips: spine_base carries that, and every joint comes back
    np.testing.assert_allclose(back, joints, atol=1e-5)
    rot = export.global_rotations(joints)
    own = export.forward_kinematics(joints[:, 0], rot, export.rest_offsets(joints, rot))[:, :22]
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
    with pytest.raises(ValueError, match="fps: expected an integer, got 20.5"):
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


def _decode(gltf, accessor):
    """An accessor's data as a numpy array (float32 or uint16), read from the GLB's binary chunk."""
    a = gltf.accessors[accessor]
    view = gltf.bufferViews[a.bufferView]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[a.type]
    dtype = np.float32 if a.componentType == 5126 else np.uint16
    raw = gltf.binary_blob()[view.byteOffset:view.byteOffset + view.byteLength]
    return np.frombuffer(raw, dtype=dtype).reshape(a.count, width)


def test_glb_animation_read_back_with_pygltflib(tmp_path):
    """Node count, animation length, the root track, and forward kinematics of the decoded tracks."""
    from pygltflib import GLTF2
    from scipy.spatial.transform import Rotation

    joints = np.load(sorted(glob.glob(str(stub_path() / "new_joints" / "*.npy")))[1])[:40]
    path = export.save_glb(joints, tmp_path / "m.glb")
    gltf = GLTF2.load(str(path))
    assert [n.name for n in gltf.nodes] == list(export.NAMES) and len(gltf.animations) == 1
    anim = gltf.animations[0]
    times = _decode(gltf, anim.samplers[0].input)[:, 0]
    assert len(times) == 40 and abs(times[-1] - 39 / 20) < 1e-6
    tracks = {(c.target.node, c.target.path): _decode(gltf, anim.samplers[c.sampler].output) for c in anim.channels}
    np.testing.assert_allclose(tracks[(0, "translation")], joints[:, 0], atol=1e-6)
    # forward kinematics of the file's nodes and tracks gives back the joints
    out = np.zeros((40, len(export.NAMES), 3))
    glob_rot = [None] * len(export.NAMES)
    for k in export._depth_first(export._children()):
        r = Rotation.from_quat(tracks[(k, "rotation")])
        parent = export.PARENTS[k]
        if parent < 0:
            out[:, k], glob_rot[k] = tracks[(0, "translation")], r
        else:
            out[:, k] = out[:, parent] + glob_rot[parent].apply(np.tile(gltf.nodes[k].translation, (40, 1)))
            glob_rot[k] = glob_rot[parent] * r
    np.testing.assert_allclose(out[:, :22], joints, atol=1e-5)
    import trimesh
    assert len(trimesh.load(str(path), force="scene").graph.nodes) >= 23   # another reader opens it
    with pytest.raises(ValueError, match=r"path: expected a file name ending in \.glb"):
        export.save_glb(joints, tmp_path / "m.gltf")
