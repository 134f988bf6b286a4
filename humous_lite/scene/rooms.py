"""Scenes for chained synthesis (paper Sec. 3.5): a furnished room, seeded random rooms, and loaded files.

Every scene is a ``trimesh.Scene`` in the motion's convention: metres, y up, the floor at y = 0. Each
object is one named geometry (``scene.geometry["sofa"]``) with a face colour, so that occupancy,
plots and the 3D view can refer to it by name.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from ..atomic import atomic_path
from ..checks import as_int, finite_number
from ..export import MAX_METRES, check_metres, output_path, real_array

MAX_OBJECTS = 100       # random_room: pieces of furniture
MAX_TRIES = 100_000     # random_room: draws per piece

COLOURS = {"floor": (200, 200, 190), "wall": (230, 228, 220), "table": (150, 100, 60), "chair": (120, 80, 50),
           "sofa": (70, 90, 150), "shelf": (110, 80, 60), "box": (160, 160, 160)}


def _box(extents, centre, kind: str) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=extents)
    m.apply_translation(centre)
    m.visual.face_colors = (*COLOURS.get(kind, COLOURS["box"]), 255)
    return m


def _add(scene: trimesh.Scene, name: str, parts: list[trimesh.Trimesh]):
    mesh = trimesh.util.concatenate(parts) if len(parts) > 1 else parts[0]
    scene.add_geometry(mesh, node_name=name, geom_name=name)


def _metres(value, name: str, low: float = 0.0, high: float = MAX_METRES, open_low: bool = True) -> float:
    """A finite number of metres in (low, high] (or [low, high] when not ``open_low``)."""
    v = finite_number(value, name)
    if not ((v > low) if open_low else (v >= low)) or v > high:
        raise ValueError(f"{name}: expected metres in {'(' if open_low else '['}{low:g}, {high:g}], got {value!r}")
    return float(v)


def room_shell(scene: trimesh.Scene, width: float, depth: float, height: float = 2.5, thickness: float = 0.1):
    """Floor (x in [-w/2, w/2], z in [-d/2, d/2], top at y = 0) and four walls around it."""
    if not isinstance(scene, trimesh.Scene):
        raise ValueError(f"scene: expected a trimesh.Scene, got {type(scene).__name__}")
    width, depth, height, thickness = (_metres(v, k) for k, v in
                                       (("width", width), ("depth", depth), ("height", height), ("thickness", thickness)))
    _add(scene, "floor", [_box([width, 0.05, depth], [0, -0.025, 0], "floor")])
    h, t = height, thickness
    walls = {"wall_north": ([width + 2 * t, h, t], [0, h / 2, depth / 2 + t / 2]),
             "wall_south": ([width + 2 * t, h, t], [0, h / 2, -depth / 2 - t / 2]),
             "wall_east": ([t, h, depth], [width / 2 + t / 2, h / 2, 0]),
             "wall_west": ([t, h, depth], [-width / 2 - t / 2, h / 2, 0])}
    for name, (ext, c) in walls.items():
        _add(scene, name, [_box(ext, c, "wall")])


def table(x, z, width=1.2, depth=0.7, height=0.75, yaw=0.0):
    top = _box([width, 0.04, depth], [0, height - 0.02, 0], "table")
    legs = [_box([0.05, height - 0.04, 0.05], [sx * (width / 2 - 0.05), (height - 0.04) / 2, sz * (depth / 2 - 0.05)],
                 "table") for sx in (-1, 1) for sz in (-1, 1)]
    return _place([top, *legs], x, z, yaw)


def chair(x, z, yaw=0.0):
    seat = _box([0.45, 0.05, 0.45], [0, 0.45, 0], "chair")
    back = _box([0.45, 0.45, 0.05], [0, 0.7, -0.2], "chair")
    legs = [_box([0.04, 0.43, 0.04], [sx * 0.2, 0.215, sz * 0.2], "chair") for sx in (-1, 1) for sz in (-1, 1)]
    return _place([seat, back, *legs], x, z, yaw)


def sofa(x, z, width=2.0, yaw=0.0):
    base = _box([width, 0.42, 0.9], [0, 0.21, 0], "sofa")
    back = _box([width, 0.45, 0.2], [0, 0.64, -0.35], "sofa")
    arms = [_box([0.2, 0.25, 0.9], [s * (width / 2 - 0.1), 0.545, 0], "sofa") for s in (-1, 1)]
    return _place([base, back, *arms], x, z, yaw)


def shelf(x, z, width=1.0, depth=0.35, height=1.9, yaw=0.0):
    return _place([_box([width, height, depth], [0, height / 2, 0], "shelf")], x, z, yaw)


def _place(parts, x, z, yaw):
    """Rotate the parts by ``yaw`` about +y (counter-clockwise seen from above) and move them to (x, z)."""
    m = trimesh.transformations.rotation_matrix(yaw, [0, 1, 0])
    m[[0, 2], 3] = x, z
    for p in parts:
        p.apply_transform(m)
    return parts


def furnished_room() -> trimesh.Scene:
    """The built-in 8 m x 6 m living room: a table with two chairs, a sofa and a shelf.

    Its free floor is connected, and the action points of :func:`~humous_lite.scene.plan.default_action_points` sit at the sofa,
    the shelf, the table and a chair.
    """
    scene = trimesh.Scene()
    room_shell(scene, 8.0, 6.0)
    _add(scene, "table", table(1.5, 0.8))
    _add(scene, "chair_1", chair(1.5, 0.0))
    _add(scene, "chair_2", chair(1.5, 1.6, yaw=np.pi))
    _add(scene, "sofa", sofa(-2.4, -2.35))
    _add(scene, "shelf", shelf(-3.75, 1.2, yaw=np.pi / 2))
    return scene


def random_room(seed: int, n_objects: int = 4, size=(8.0, 6.0), margin: float = 0.7, max_tries: int = 500) -> trimesh.Scene:
    """A seeded random layout: the room shell and ``n_objects`` pieces of furniture that do not overlap.

    Pieces keep ``margin`` metres of floor between each other and the walls, so the free floor stays
    connected for a body radius below margin / 2 (checked by the tests with the planner).
    """
    seed = as_int(seed, "seed", minimum=0)
    n_objects = as_int(n_objects, "n_objects", minimum=0)
    if n_objects > MAX_OBJECTS:
        raise ValueError(f"n_objects: expected at most {MAX_OBJECTS} pieces, got {n_objects}")
    max_tries = as_int(max_tries, "max_tries", minimum=1)
    if max_tries > MAX_TRIES:
        raise ValueError(f"max_tries: expected at most {MAX_TRIES} tries per piece, got {max_tries}")
    if isinstance(size, (str, bytes)) or not hasattr(size, "__len__") or len(size) != 2:
        raise ValueError(f"size: expected (width, depth) in metres, got {size!r}")
    w, d = (_metres(v, f"size[{k}]") for k, v in enumerate(size))
    margin = _metres(margin, "margin", open_low=False)
    rng = np.random.default_rng(seed)
    scene = trimesh.Scene()
    room_shell(scene, w, d)
    makers = [("table", table), ("chair", chair), ("sofa", sofa), ("shelf", shelf)]
    placed: list[np.ndarray] = []  # (xmin, zmin, xmax, zmax) of each piece
    for i in range(n_objects):
        kind, make = makers[i % len(makers)] if i < len(makers) else makers[int(rng.integers(len(makers)))]
        for _ in range(max_tries):
            x, z = rng.uniform(-w / 2, w / 2), rng.uniform(-d / 2, d / 2)
            yaw = float(rng.choice([0, np.pi / 2, np.pi, 3 * np.pi / 2]))
            parts = make(x, z, yaw=yaw)
            mesh = trimesh.util.concatenate(parts)
            (x0, _, z0), (x1, _, z1) = mesh.bounds
            inside = x0 > -w / 2 + margin and x1 < w / 2 - margin and z0 > -d / 2 + margin and z1 < d / 2 - margin
            clear = all(x0 > b[2] + margin or x1 < b[0] - margin or z0 > b[3] + margin or z1 < b[1] - margin for b in placed)
            if inside and clear:
                placed.append(np.array([x0, z0, x1, z1]))
                _add(scene, f"{kind}_{i}", [mesh])
                break
        else:
            raise RuntimeError(f"random_room: could not place object {i} ({kind}) in {max_tries} tries; "
                               f"use fewer objects than {n_objects} or a larger size than {size}")
    return scene


def load_scene(path: str | os.PathLike, up: str = "y") -> trimesh.Scene:
    """Load any mesh or scene file trimesh reads (.glb, .gltf, .obj, .ply, .stl, ...) as a y-up scene.

    ``up``: the file's up axis, "y" (glTF's convention) or "z" (common for scans and CAD); a z-up file is
    turned by -90 degrees about x so that its z becomes y. Unreadable or empty files raise ``ValueError``
    naming the file.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"path: expected a file name, got {type(path).__name__}")
    path = Path(path)
    if up not in ("y", "z"):
        raise ValueError(f"up: expected 'y' or 'z', got {up!r}")
    if not path.is_file():
        raise ValueError(f"path: {str(path)!r} is not a file")
    try:  # unprocessed first: processing drops non-finite vertices and their faces without a word
        scene = trimesh.load(str(path), force="scene", process=False)
    except Exception as e:  # trimesh raises many types for broken files
        raise ValueError(f"path: trimesh could not read {str(path)!r} ({type(e).__name__}: {e})") from e
    meshes = [g for g in scene.geometry.values() if isinstance(g, trimesh.Trimesh) and len(g.faces)]
    if not meshes:
        raise ValueError(f"path: {str(path)!r} holds no triangle geometry")
    for name, g in scene.geometry.items():
        if isinstance(g, trimesh.Trimesh):
            _check_mesh(g, f"path: {str(path)!r}: geometry {name!r}")
            g.process()
    check_scene(scene, f"path: {str(path)!r}")
    if up == "z":
        scene.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    return scene


def _check_mesh(mesh: trimesh.Trimesh, what: str):
    """Refuse a mesh whose vertices are not finite metres or whose faces name missing vertices."""
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    bad = ~np.isfinite(v).all(-1)
    if bad.any():
        raise ValueError(f"{what}: expected finite vertex coordinates (metres), got NaN or infinite ones at "
                         f"{int(bad.sum())} of {len(v)} vertices, the first vertex {int(np.argmax(bad))}: {v[bad][0].tolist()}")
    if v.size and np.abs(v).max() > MAX_METRES:
        raise ValueError(f"{what}: expected vertices within {MAX_METRES:g} m of the origin, got a coordinate of "
                         f"{np.abs(v).max():.3g} (centimetres or millimetres? scale the mesh first)")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"{what}: expected faces indexing vertices 0..{len(v) - 1}, got index "
                         f"{int(f.min()) if f.min() < 0 else int(f.max())}")


def check_scene(scene, name: str = "scene") -> dict[str, trimesh.Trimesh]:
    """:func:`scene_meshes` of ``scene``, refusing anything but a ``trimesh.Scene`` of finite geometry (named)."""
    if not isinstance(scene, trimesh.Scene):
        raise ValueError(f"{name}: expected a trimesh.Scene, got {type(scene).__name__}")
    for node in scene.graph.nodes_geometry:
        transform, geom = scene.graph[node]
        if not np.isfinite(transform).all():
            raise ValueError(f"{name}: node {node!r} has a transform with NaN or infinite entries")
        g = scene.geometry[geom]
        if isinstance(g, trimesh.Trimesh):
            _check_mesh(g, f"{name}: geometry {node!r}")
    meshes = scene_meshes(scene)
    for node, m in meshes.items():  # a finite mesh can still leave the range once placed
        _check_mesh(m, f"{name}: geometry {node!r} (placed by its node)")
    return meshes


def scene_meshes(scene: trimesh.Scene) -> dict[str, trimesh.Trimesh]:
    """Each named geometry of ``scene`` in world coordinates (node transforms applied)."""
    out = {}
    for node in scene.graph.nodes_geometry:
        transform, name = scene.graph[node]
        g = scene.geometry[name]
        if isinstance(g, trimesh.Trimesh) and len(g.faces):
            out[node] = g.copy().apply_transform(transform)
    return out


def export_glb(scene: trimesh.Scene, path: str | os.PathLike, root_path: np.ndarray | None = None,
               radius: float = 0.03) -> Path:
    """Write ``scene`` (plus the root path ``(M, 3)`` as a red tube, when given) to a .glb, atomically.

    A path of one point draws no tube."""
    check_scene(scene)
    path = output_path(path, (".glb",))
    radius = _metres(radius, "radius", high=1.0)
    pts = None
    if root_path is not None:
        pts = real_array(root_path, "root_path", "(M, 3) points in metres")
        if pts.ndim != 2 or pts.shape[1] != 3 or not len(pts):
            raise ValueError(f"root_path: expected (M >= 1, 3) points in metres, got shape {pts.shape}")
        check_metres(pts, "root_path")
    out = scene.copy()
    if pts is not None and len(pts) > 1:
        segs = []
        for a, b in zip(pts[:-1], pts[1:]):
            if np.linalg.norm(b - a) > 1e-6:
                c = trimesh.creation.cylinder(radius=radius, segment=[a, b], sections=8)
                segs.append(c)
        if segs:
            tube = trimesh.util.concatenate(segs)
            tube.visual.face_colors = (220, 40, 40, 255)
            out.add_geometry(tube, node_name="root_path", geom_name="root_path")
    with atomic_path(path) as tmp:
        tmp.write_bytes(out.export(file_type="glb"))
    return Path(path)
