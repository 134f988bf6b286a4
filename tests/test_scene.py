"""Scenes, occupancy, A* and planning. The model-dependent chain is in test_chain.py."""
import math

import networkx as nx
import numpy as np
import pytest
import trimesh

from humous_lite.scene import (ActionPoint, NoPathError, astar, default_action_points, export_glb, floor_occupancy,
                               furnished_room, load_scene, path_length, plan_chain, random_room, resample,
                               segment_is_free, smooth_path, to_canonical, to_scene)
from humous_lite.scene.plan import planning_grid
from humous_lite.scene.rooms import room_shell


def _box_scene(boxes):
    scene = trimesh.Scene()
    for k, (ext, c) in enumerate(boxes):
        m = trimesh.creation.box(extents=ext)
        m.apply_translation(c)
        scene.add_geometry(m, node_name=f"b{k}", geom_name=f"b{k}")
    return scene


def _rect_distance(x, z, x0, x1, z0, z1):
    return np.hypot(np.maximum.reduce([x0 - x, np.zeros_like(x), x - x1]), np.maximum.reduce([z0 - z, np.zeros_like(z), z - z1]))


def test_occupancy_matches_analytic_boxes():
    # a box in the slab, a table-like slab top (between floor and head), one above head height, one rotated
    boxes = [([1.0, 1.0, 0.6], [0.33, 0.5, -0.41]),     # blocks
             ([0.8, 0.04, 0.5], [-1.27, 0.74, 1.03]),   # thin top at 0.72..0.76: blocks
             ([1.0, 0.2, 1.0], [1.5, 2.4, 1.5]),        # above head height: does not block
             ([0.3, 0.02, 0.3], [-1.5, 0.01, -1.5])]    # under the step height: does not block
    scene = _box_scene(boxes)
    r, cell = 0.23, 0.05
    bounds = ((-2.5, -2.5), (2.5, 2.5))
    occ = floor_occupancy(scene, cell=cell, body_radius=r, bounds=bounds)
    cx = -2.5 + (np.arange(occ.shape[0]) + 0.5) * cell
    cz = -2.5 + (np.arange(occ.shape[1]) + 0.5) * cell
    gx, gz = np.meshgrid(cx, cz, indexing="ij")
    d = np.minimum(_rect_distance(gx, gz, -0.17, 0.83, -0.71, -0.11), _rect_distance(gx, gz, -1.67, -0.87, 0.78, 1.28))
    clear = np.abs(d - r) > 2e-3  # centres on the inflated boundary are ties; shapely's circle is a polygon
    assert clear.mean() > 0.98
    np.testing.assert_array_equal(occ.blocked[clear], (d <= r)[clear])
    np.testing.assert_array_equal(occ.footprint_cells[d > 1e-3], np.zeros_like(d[d > 1e-3], dtype=bool))
    assert occ.footprint_cells[d == 0].all()


def test_occupancy_of_a_hollow_room_mesh_keeps_the_inside_free():
    # one mesh whose cross-section is a ring (walls of a room as a single solid): the inside must stay free
    outer = trimesh.creation.box(extents=[6, 2.5, 5])
    inner = trimesh.creation.box(extents=[5.6, 2.6, 4.6])
    shell = trimesh.Trimesh(np.vstack([outer.vertices, inner.vertices]),
                            np.vstack([outer.faces, inner.faces[:, ::-1] + len(outer.vertices)]))
    shell.apply_translation([0, 1.25, 0])
    scene = trimesh.Scene(shell)
    occ = floor_occupancy(scene, cell=0.1, body_radius=0.2)
    assert occ.is_free([[0.0, 0.0], [2.0, 1.5], [-2.3, -1.8]]).all()
    assert not occ.is_free([[2.9, 0.0], [0.0, -2.45], [2.65, 0.0]]).any()


def test_rooms_are_connected_and_named():
    room = furnished_room()
    assert {"floor", "table", "chair_1", "chair_2", "sofa", "shelf", "wall_north"} <= set(room.geometry)
    for seed in range(4):
        scene = random_room(seed)
        occ = floor_occupancy(scene, cell=0.1)
        free = np.argwhere(~occ.blocked)
        # every free cell reaches every other one: one connected component (scipy labels, 8-connected)
        from scipy import ndimage
        labels, n = ndimage.label(~occ.blocked, structure=np.ones((3, 3)))
        assert n == 1, f"random_room({seed}) has {n} free regions"
        assert len(free) > 0.4 * occ.blocked.size
    a, b = random_room(3), random_room(3)
    assert np.allclose(a.bounds, b.bounds) and list(a.geometry) == list(b.geometry)


def _nx_graph(blocked):
    g = nx.Graph()
    nxg, nzg = blocked.shape
    for i in range(nxg):
        for j in range(nzg):
            if blocked[i, j]:
                continue
            g.add_node((i, j))
            for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
                a, b = i + di, j + dj
                if 0 <= a < nxg and 0 <= b < nzg and not blocked[a, b]:
                    if di and dj and (blocked[a, j] or blocked[i, b]):
                        continue
                    g.add_edge((i, j), (a, b), weight=math.hypot(di, dj))
    return g


def test_astar_is_optimal_against_networkx():
    rng = np.random.default_rng(0)
    checked = 0
    for trial in range(60):
        n = int(rng.integers(8, 40))
        blocked = rng.random((n, n)) < rng.uniform(0.1, 0.35)
        s, g = tuple(rng.integers(0, n, 2)), tuple(rng.integers(0, n, 2))
        blocked[s] = blocked[g] = False
        graph = _nx_graph(blocked)
        try:
            want = nx.astar_path_length(graph, s, g, heuristic=lambda a, b: math.dist(a, b), weight="weight")
        except nx.NetworkXNoPath:
            with pytest.raises(NoPathError, match="disconnected"):
                astar(blocked, s, g)
            continue
        path, cost = astar(blocked, s, g)
        assert cost == pytest.approx(want, abs=1e-9)
        steps = np.diff(np.array(path), axis=0)
        assert np.abs(steps).max() <= 1 and path[0] == s and path[-1] == g
        assert sum(math.hypot(*d) for d in steps) == pytest.approx(cost)
        assert not any(blocked[c] for c in path)
        checked += 1
    assert checked > 30


def test_astar_errors_name_the_problem():
    blocked = np.zeros((10, 10), dtype=bool)
    blocked[5, :] = True
    with pytest.raises(NoPathError, match="start: cell \\(5, 2\\) is blocked"):
        astar(blocked, (5, 2), (0, 0))
    with pytest.raises(NoPathError, match="goal: cell \\(5, 3\\) is blocked"):
        astar(blocked, (0, 0), (5, 3))
    with pytest.raises(NoPathError, match="disconnected"):
        astar(blocked, (0, 0), (9, 9))
    with pytest.raises(NoPathError, match="outside the grid"):
        astar(blocked, (0, 0), (10, 9))


def test_smoothed_path_is_shorter_and_stays_free():
    room = furnished_room()
    occ = floor_occupancy(room, cell=0.05)
    s, g = occ.cell_of([3.0, 2.0]), occ.cell_of([-3.0, -1.2])
    cells, cost = astar(occ.blocked, tuple(s), tuple(g))
    corners = smooth_path(occ.blocked, cells)
    assert path_length(corners) <= cost + 1e-9
    assert len(corners) < len(cells) / 10
    dense = resample(corners, 0.05)  # cell units: 1/20 of a cell
    ij = np.floor(dense).astype(int)
    assert not occ.blocked[ij[:, 0], ij[:, 1]].any()


def test_segment_is_free_counts_corner_touches():
    blocked = np.zeros((4, 4), dtype=bool)
    blocked[1, 0] = True
    assert not segment_is_free(blocked, (0.5, 0.5), (2.5, 0.5))
    assert not segment_is_free(blocked, (0.0, 0.0), (2.0, 2.0))  # passes the corner of (1, 0)... and (0, 1)
    assert segment_is_free(blocked, (0.5, 0.5), (0.5, 3.5))


def test_load_scene_errors_and_z_up(tmp_path):
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing here\n")
    with pytest.raises(ValueError, match="empty.obj.*no triangle geometry|empty.obj"):
        load_scene(empty)
    broken = tmp_path / "broken.glb"
    broken.write_bytes(b"not a glb at all")
    with pytest.raises(ValueError, match="broken.glb"):
        load_scene(broken)
    with pytest.raises(ValueError, match="is not a file"):
        load_scene(tmp_path / "missing.ply")
    # a z-up box 2 m tall standing on z = 0 becomes a y-up box standing on y = 0
    box = trimesh.creation.box(extents=[1, 0.5, 2])
    box.apply_translation([0, 0, 1])
    path = tmp_path / "zup.ply"
    box.export(path)
    scene = load_scene(path, up="z")
    np.testing.assert_allclose(scene.bounds[:, 1], [0, 2], atol=1e-6)
    with pytest.raises(ValueError, match="up: expected 'y' or 'z'"):
        load_scene(path, up="x")


def test_export_glb_round_trip(tmp_path):
    room = furnished_room()
    out = export_glb(room, tmp_path / "room.glb", root_path=np.array([[0, 0.05, 0], [1, 0.05, 0], [1, 0.05, 1.0]]))
    back = trimesh.load(out, force="scene")
    assert "root_path" in "".join(back.geometry) and len(back.geometry) == len(room.geometry) + 1
    assert not list(tmp_path.glob("*.tmp"))


def test_canonical_frame_round_trip():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(7, 22, 3))
    for yaw in (0.0, 0.7, -2.5, math.pi):
        q = to_canonical(p, (1.5, -0.3), yaw)
        np.testing.assert_allclose(to_scene(q, (1.5, -0.3), yaw), p, atol=1e-12)
    # the direction (sin yaw, cos yaw) of the scene is +Z of the canonical frame
    yaw = 0.9
    d = to_canonical(np.array([[1.5 + math.sin(yaw), 0, -0.3 + math.cos(yaw)]]), (1.5, -0.3), yaw)
    np.testing.assert_allclose(d, [[0, 0, 1]], atol=1e-12)


def test_plan_through_the_furnished_room():
    occ = floor_occupancy(furnished_room(), cell=0.05)
    start, points = default_action_points()
    plan = plan_chain(occ, start, points, split_actions=False)
    assert sum(s.action is not None for s in plan.segments) == 4
    for seg in plan.segments:
        assert seg.length <= 196 and seg.mask[0, 0]
        kf = seg.positions[seg.keyframes, 0]
        assert occ.is_free(kf[:, [0, 2]]).all()
        gaps = np.diff(seg.keyframes)
        assert gaps.max() <= 40
        h = seg.canonical_hint()
        np.testing.assert_allclose(h.positions[0, 0, 0].numpy()[[0, 2]], 0, atol=1e-6)  # starts at the origin ...
        first_corner = to_canonical(np.array([[seg.path[1][0], 0, seg.path[1][1]]]), seg.origin_xz, seg.yaw)[0]
        assert abs(first_corner[0]) < 1e-9 and first_corner[2] > 0  # ... walking along +Z
        if seg.action is not None:
            np.testing.assert_allclose(seg.positions[seg.action_frame, seg.action.joint_index], seg.action.position)
    # consecutive segments meet
    for a, b in zip(plan.segments[:-1], plan.segments[1:]):
        np.testing.assert_allclose(a.path[-1], b.origin_xz, atol=1e-9)
    # the planner's grid keeps the clearance
    assert planning_grid(occ, 0.15).sum() > occ.blocked.sum()


def test_split_actions_gives_in_place_action_segments():
    occ = floor_occupancy(furnished_room(), cell=0.05)
    start, points = default_action_points()
    joined, split = plan_chain(occ, start, points, split_actions=False), plan_chain(occ, start, points)
    acts = [s for s in split.segments if s.action is not None]
    assert len(acts) == 4 and len(split.segments) > len(joined.segments)
    for s in acts:
        assert s.caption == s.action.text and s.length == s.action.frames
        assert s.keyframes == [0] and np.allclose(s.positions[0, 0, [0, 2]], s.origin_xz)
    np.testing.assert_allclose(split.path[-1], joined.path[-1])


def test_action_point_errors():
    with pytest.raises(ValueError, match="joint"):
        ActionPoint("left_knee", (0, 1, 0), "a person waves")
    with pytest.raises(ValueError, match="position: expected three finite numbers"):
        ActionPoint("pelvis", (0, float("nan"), 0), "a person sits down")
    occ = floor_occupancy(furnished_room(), cell=0.1)
    with pytest.raises(ValueError, match="ActionPoint.frames"):
        plan_chain(occ, (3.0, 2.0), [ActionPoint("pelvis", (0, 0.9, 0), "a person sits down", frames=190)])
    with pytest.raises(NoPathError, match="disconnected|blocked"):
        scene = trimesh.Scene()
        room_shell(scene, 4.0, 4.0)
        wall = trimesh.creation.box(extents=[0.2, 2.0, 4.0])
        wall.apply_translation([0, 1.0, 0])
        scene.add_geometry(wall, node_name="divider", geom_name="divider")
        o = floor_occupancy(scene, cell=0.1)
        plan_chain(o, (-1.0, 0.0), [ActionPoint("pelvis", (1.0, 0.9, 0.0), "a person sits down")])
