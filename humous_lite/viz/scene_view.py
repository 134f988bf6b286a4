"""pythreejs views of a scene: coloured meshes, the occupancy grid, paths, waypoints, and a motion in it.

Everything is built from plain buffers (vertex positions, face indices, colours), so the view needs no
network and keeps working in exported HTML; the motion plays through the same browser-side animation
as :func:`humous_lite.viz.player.build_player`.
"""
from __future__ import annotations

import numpy as np

from ..export import check_metres, real_array
from ..scene.occupancy import Occupancy
from ..scene.rooms import check_scene, scene_meshes
from .player import build_player


def _points(x, name: str, dim: int) -> np.ndarray:
    p = real_array(x, name, f"(M, {dim}) points in metres")
    if p.ndim != 2 or p.shape[1] != dim or not len(p):
        raise ValueError(f"{name}: expected (M >= 1, {dim}) points in metres, got shape {p.shape}")
    return check_metres(p, name)


def mesh_objects(scene, skip=("floor",), opacity: float = 1.0) -> list:
    """One pythreejs mesh per named geometry of the trimesh ``scene``, in its face colour."""
    import pythreejs as p3  # optional: widgets, in a notebook only
    out = []
    for name, mesh in scene_meshes(scene).items():
        if name in skip:
            continue
        tri = np.asarray(mesh.vertices, dtype=np.float32)[np.asarray(mesh.faces)].reshape(-1, 3)  # unshared: flat shading
        colours = np.asarray(mesh.visual.face_colors)[:, :3].repeat(3, 0).astype(np.float32) / 255.0
        normals = np.repeat(np.asarray(mesh.face_normals, dtype=np.float32), 3, axis=0)
        geom = p3.BufferGeometry(attributes={"position": p3.BufferAttribute(tri, normalized=False),
                                             "normal": p3.BufferAttribute(normals, normalized=False),
                                             "color": p3.BufferAttribute(colours, normalized=False)})
        mat = p3.MeshLambertMaterial(vertexColors="VertexColors", transparent=opacity < 1, opacity=opacity)
        out.append(p3.Mesh(geom, mat, name=name))
    return out


def occupancy_object(occupancy, colour: str = "#d62728", opacity: float = 0.35, height: float = 0.01):
    """The blocked cells as flat translucent squares just above the floor (one buffer)."""
    import pythreejs as p3  # optional: widgets, in a notebook only
    cells = np.argwhere(occupancy.blocked)
    c = occupancy.cell
    x0 = occupancy.origin[0] + cells[:, 0] * c
    z0 = occupancy.origin[1] + cells[:, 1] * c
    corners = [(0, 0), (0, 1), (1, 1), (0, 0), (1, 1), (1, 0)]  # two triangles, facing up
    quads = np.stack([np.stack([x0 + dx * c, np.full_like(x0, height), z0 + dz * c], -1) for dx, dz in corners], 1)
    geom = p3.BufferGeometry(attributes={"position": p3.BufferAttribute(quads.reshape(-1, 3).astype(np.float32),
                                                                        normalized=False)})
    return p3.Mesh(geom, p3.MeshBasicMaterial(color=colour, transparent=True, opacity=opacity, side="DoubleSide"))


def path_object(xz: np.ndarray, colour: str = "#1f77b4", height: float = 0.03):
    import pythreejs as p3  # optional: widgets, in a notebook only
    pts = np.column_stack([xz[:, 0], np.full(len(xz), height), xz[:, 1]]).astype(np.float32)
    geom = p3.BufferGeometry(attributes={"position": p3.BufferAttribute(pts, normalized=False)})
    return p3.Line(geom, p3.LineBasicMaterial(color=colour, linewidth=3))


def point_objects(points: np.ndarray, colour: str = "#ff7f0e", radius: float = 0.06) -> list:
    import pythreejs as p3  # optional: widgets, in a notebook only
    geom = p3.SphereBufferGeometry(radius=radius, widthSegments=10, heightSegments=8)
    mat = p3.MeshLambertMaterial(color=colour)
    return [p3.Mesh(geom, mat, position=tuple(float(v) for v in p)) for p in np.asarray(points, dtype=float)]


def scene_view(scene, occupancy=None, path=None, points=None, motion=None, hints=None, width: int = 760,
               height: int = 460, fps: int = 20):
    """The scene in 3D: furniture, optionally the occupancy, a path ``(M, 2)`` on the floor, marker
    ``points (K, 3)``, and a ``motion (N, 22, 3)`` in scene coordinates playing in it (with its hint
    ``(positions, mask)`` drawn as spheres)."""
    check_scene(scene)
    if occupancy is not None and not isinstance(occupancy, Occupancy):
        raise ValueError(f"occupancy: expected an Occupancy or None, got {type(occupancy).__name__}")
    path = None if path is None else _points(path, "path", 2)
    points = None if points is None else _points(points, "points", 3)
    import ipywidgets as W  # optional: widgets, in a notebook only
    import pythreejs as p3  # optional: widgets, in a notebook only

    objects = mesh_objects(scene)
    if occupancy is not None:
        objects.append(occupancy_object(occupancy))
    if path is not None:
        objects.append(path_object(np.asarray(path, dtype=float)))
    if points is not None:
        objects.extend(point_objects(points))
    b = scene.bounds
    extent = float(max(b[1, 0] - b[0, 0], b[1, 2] - b[0, 2])) + 1.0
    floor = p3.Mesh(p3.PlaneBufferGeometry(width=float(b[1, 0] - b[0, 0]), height=float(b[1, 2] - b[0, 2])),
                    p3.MeshLambertMaterial(color="#dcd8cc", side="DoubleSide"),
                    position=(float(b[:, 0].mean()), -0.002, float(b[:, 2].mean())), rotation=(-np.pi / 2, 0, 0, "XYZ"))
    objects.append(floor)
    if motion is not None:
        return build_player([motion], hints=[hints] if hints is not None else None, side_by_side=False,
                            extra_objects=objects, extent=extent, grid=False, width=width, height=height, fps=fps)[0]
    lights = [p3.AmbientLight(color="#ffffff", intensity=0.55),
              p3.HemisphereLight(skyColor="#ffffff", groundColor="#888888", intensity=0.65)]
    view = p3.Scene(children=objects + lights, background="#f4f4f4")
    camera = p3.PerspectiveCamera(position=(0.0, 1.0 + 0.5 * extent, 0.8 * extent), up=(0, 1, 0), fov=45,
                                  aspect=width / height)
    renderer = p3.Renderer(camera=camera, scene=view, controls=[p3.OrbitControls(controlling=camera)],
                           width=width, height=height, antialias=True)
    return W.VBox([renderer])
