"""The pythreejs player, built without a browser: tracks hold the motion, and the state serialises."""
import json

import numpy as np
import pytest

from humous_lite.data.synthetic import generate_motion
from humous_lite.viz.player import _quat_from_y, build_player, layout_offsets, show_motion


def test_player_tracks_hold_the_motion():
    a, b = generate_motion(0, 1).joints, generate_motion(0, 2).joints
    hint_mask = np.zeros(a.shape[:2], dtype=bool)
    hint_mask[10, 0] = True
    box, parts = build_player({"first": a, "second": b}, hints=[(a, hint_mask), None])
    n = max(len(a), len(b))
    tracks = {t.name: t for t in parts["tracks"]}
    assert len(tracks) == 2 * (22 + 2 * 21)  # joints + bone positions and rotations (bones keep their length)
    off = parts["offsets"][1]
    vals = np.asarray(tracks["m1_j15.position"].values).reshape(n, 3)
    np.testing.assert_allclose(vals[: len(b)], b[:, 15] + off, atol=1e-5)
    np.testing.assert_allclose(vals[len(b):], np.broadcast_to(b[-1, 15] + off, vals[len(b):].shape), atol=1e-5)
    assert parts["clip"].duration == pytest.approx((n - 1) / 20)
    # the bone cylinders point from parent to child
    q = np.asarray(tracks["m0_b4.quaternion"].values).reshape(n, 4)[:len(a)]
    d = a[:, 4] - a[:, 1]
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    x, y, z, w = q.T
    rotated_y = np.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], -1)
    np.testing.assert_allclose(rotated_y, d, atol=1e-5)
    # only widget-friendly lights (pythreejs logs state errors for directional/point/spot lights)
    kinds = {type(c).__name__ for c in parts["scene"].children}
    assert {"AmbientLight", "HemisphereLight"} <= kinds and not kinds & {"DirectionalLight", "PointLight", "SpotLight"}
    # the whole widget tree serialises (what papermill stores in the notebook)
    state = box.get_state()
    json.dumps(state, default=str)


def test_layout_is_centred():
    a = generate_motion(0, 3).joints
    offs = layout_offsets([a, a + 5.0], spacing=1.0)
    placed = [a + offs[0], a + 5.0 + offs[1]]
    xs = np.concatenate([p[..., 0].ravel() for p in placed])
    assert abs(xs.min() + xs.max()) < 1e-9
    assert placed[1][..., 0].min() - placed[0][..., 0].max() == pytest.approx(1.0)


def test_quaternions_turn_y_onto_direction():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(100, 3))
    d = np.concatenate([d, [[0, -1, 0], [0, 1, 0]]])
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    x, y, z, w = _quat_from_y(d).T
    np.testing.assert_allclose(np.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], -1), d, atol=1e-9)


def test_bad_input_and_fallback():
    with pytest.raises(ValueError, match=r"motions\[0\]: expected global joints of shape \(N, 22, 3\)"):
        build_player(np.zeros((10, 21, 3)))
    with pytest.raises(ValueError, match="titles: expected 1 titles"):
        build_player(np.zeros((10, 22, 3)), titles=["a", "b"])
    with pytest.raises(ValueError, match="backend: expected"):
        show_motion(np.zeros((10, 22, 3)), backend="vr")
    import matplotlib
    matplotlib.use("Agg")
    fig = show_motion(generate_motion(0, 4).joints, backend="mpl")
    assert len(fig.axes) == 2


def test_the_hint_spheres_and_tracks_are_the_data():
    """What notebook 04 shows: one pink sphere per hint entry, drawn beside each motion at the entry's position
    (in the mask's order), and each motion's pelvis track is that motion's pelvis, both shifted by its layout offset."""
    a, b = generate_motion(0, 5).joints, generate_motion(0, 6).joints
    L = min(len(a), len(b))
    a, b = a[:L], b[:L]
    rng = np.random.default_rng(3)
    mask = np.zeros((L, 22), dtype=bool)
    mask[rng.choice(L, 4, replace=False), 0] = True
    mask[rng.choice(L, 2, replace=False), 21] = True
    hint = (b + 0.1, mask)                   # a hint away from both motions, so a sphere on a joint would show
    _, parts = build_player({"first": a, "second": b}, hints=[hint, hint], strip=False)
    spheres = np.array([o.position for o in parts["scene"].children
                        if getattr(getattr(o, "geometry", None), "radius", None) == 0.05])
    k = int(mask.sum())
    assert len(spheres) == 2 * k
    for m, motion in enumerate((a, b)):
        off = parts["offsets"][m]
        np.testing.assert_allclose(spheres[m * k:(m + 1) * k] - off, hint[0][mask], atol=1e-5)
        track = next(t for t in parts["tracks"] if t.name == f"m{m}_j0.position")
        np.testing.assert_allclose(np.asarray(track.values).reshape(-1, 3)[:L] - off, motion[:, 0], atol=1e-5)
    assert not np.allclose(parts["offsets"][0], parts["offsets"][1])   # the motions stand apart
