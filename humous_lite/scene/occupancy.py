"""Floor occupancy: which cells of a 2-D grid over the floor a walking body can stand in.

A cell is *blocked* when its centre is within ``body_radius`` of any geometry between ``step_height``
above the floor (so the floor itself and thin rugs do not block) and ``head_height``. The footprint of
each mesh inside that slab is computed exactly with trimesh and shapely: the projection onto the floor
of (a) the mesh's faces clipped to the slab and (b) its cross-sections at the slab's two planes (which
close the clipped solid; without them a wall whose top and bottom lie outside the slab would project to
its outline only). Open, non-watertight meshes still block along their cut lines. The union is then
inflated by the body radius (shapely ``buffer``) and cell centres are tested against it.

Grid layout: ``blocked[ix, iz]``; cell (ix, iz) has its centre at ``origin + (ix + 0.5, iz + 0.5) * cell``
in (x, z). Optional dependencies: shapely (polygons), rtree and networkx (trimesh's path code).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from ..checks import finite_number
from ..export import real_array
from .rooms import _check_mesh, check_scene

MAX_CELLS = 4_000_000     # a 2000 x 2000 grid
MAX_BODY_RADIUS = 2.0     # metres


def _xz(xz, name: str = "xz") -> np.ndarray:
    xz = real_array(xz, name, "floor points (..., 2) (x, z) in metres")
    if xz.ndim < 1 or xz.shape[-1] != 2:
        raise ValueError(f"{name}: expected floor points (..., 2) (x, z) in metres, got shape {xz.shape}")
    if not np.isfinite(xz).all():
        raise ValueError(f"{name}: expected finite floor points (x, z), got {xz.reshape(-1, 2)[~np.isfinite(xz.reshape(-1, 2)).all(-1)][:3].tolist()}")
    return xz


def _shapely():
    try:
        import shapely  # optional: the scene extra
        import shapely.affinity  # optional: the scene extra
        from shapely import ops  # optional: the scene extra
    except ImportError as e:  # pragma: no cover - declared in the "scene" extra
        raise ImportError("floor occupancy needs shapely (and rtree, networkx for trimesh's paths): "
                          "pip install 'humous-lite[scene]'") from e
    return shapely, ops


@dataclass
class Occupancy:
    blocked: np.ndarray          # (nx, nz) bool: inflated by the body radius
    footprint_cells: np.ndarray  # (nx, nz) bool: centres inside the raw footprint (no inflation)
    origin: np.ndarray           # (2,) x, z of the grid's corner
    cell: float                  # metres
    body_radius: float
    footprint: object = None     # shapely geometry of the raw footprint (x, z)

    @property
    def shape(self):
        return self.blocked.shape

    def cell_of(self, xz) -> np.ndarray:
        """Integer cells ``(..., 2)`` of floor points ``(..., 2)`` (x, z); points off the grid raise."""
        xz = _xz(xz)
        ij = np.floor((xz - self.origin) / self.cell).astype(int)
        if (ij < 0).any() or (ij >= np.array(self.shape)).any():
            raise ValueError(f"xz: points outside the grid (x {self.origin[0]:.2f}..{self.origin[0] + self.shape[0] * self.cell:.2f}, "
                             f"z {self.origin[1]:.2f}..{self.origin[1] + self.shape[1] * self.cell:.2f}): {xz.reshape(-1, 2)[(ij < 0).any(-1).reshape(-1) | (ij >= np.array(self.shape)).any(-1).reshape(-1)][:3].tolist()}")
        return ij

    def centre_of(self, ij) -> np.ndarray:
        return self.origin + (np.asarray(ij, dtype=float) + 0.5) * self.cell

    def is_free(self, xz) -> np.ndarray:
        """True where floor points ``(..., 2)`` lie in free cells (points off the grid are not free)."""
        xz = _xz(xz)
        ij = np.floor((xz - self.origin) / self.cell).astype(int)
        inside = ((ij >= 0) & (ij < np.array(self.shape))).all(-1)
        out = np.zeros(xz.shape[:-1], dtype=bool)
        ok = ij[inside]
        out[inside] = ~self.blocked[ok[:, 0], ok[:, 1]]
        return out

    def nearest_free(self, xz) -> np.ndarray:
        """The centre of the free cell nearest to the floor point ``xz`` (2,)."""
        xz = _xz(xz)
        if xz.shape != (2,):
            raise ValueError(f"xz: expected one floor point (x, z), got shape {xz.shape}")
        free = np.argwhere(~self.blocked)
        if len(free) == 0:
            raise ValueError("occupancy: every cell is blocked")
        centres = self.centre_of(free)
        return centres[np.argmin(np.linalg.norm(centres - xz, axis=1))]


def _section(mesh: trimesh.Trimesh, h: float) -> list:
    """Cross-section of ``mesh`` at height ``h`` as shapely geometry in (x, z): closed loops filled
    (with holes, by trimesh's enclosure tree), open polylines as lines."""
    shapely, _ = _shapely()
    path = mesh.section(plane_origin=[0, h, 0], plane_normal=[0, 1, 0])
    if path is None:
        return []
    # a proper rotation taking (x, y, z) to (x, -z, y - h): the plane becomes z = 0, 2-D coords (x, -z)
    to_plane = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, -h], [0, 0, 0, 1.0]])
    flat, _ = path.to_2D(to_2D=to_plane)
    out = [shapely.affinity.scale(poly, 1.0, -1.0, origin=(0, 0)) for poly in flat.polygons_full]
    lines = [line[:, [0, 2]] for line in path.discrete if len(line) > 1]
    if lines:
        out.append(shapely.MultiLineString(lines))
    return out


def mesh_footprint(mesh: trimesh.Trimesh, low: float, high: float):
    """Shapely geometry (x, z) of the part of ``mesh`` between heights ``low`` and ``high`` (y up)."""
    shapely, ops = _shapely()
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"mesh: expected a trimesh.Trimesh, got {type(mesh).__name__}")
    _check_mesh(mesh, "mesh")
    low, high = finite_number(low, "low"), finite_number(high, "high")
    if not low < high:
        raise ValueError(f"low, high: expected heights with low < high, got {low} and {high}")
    ymin, ymax = mesh.bounds[:, 1]
    if ymax <= low or ymin >= high:
        return shapely.Polygon()
    parts = []
    clipped = mesh
    if ymin < low:
        clipped = trimesh.intersections.slice_mesh_plane(clipped, [0, 1, 0], [0, low, 0])
    if len(clipped.faces) and clipped.bounds[1, 1] > high:
        clipped = trimesh.intersections.slice_mesh_plane(clipped, [0, -1, 0], [0, high, 0])
    if len(clipped.faces):
        tri = clipped.triangles[:, :, [0, 2]]
        u, v = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        area = 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
        flat = tri[area > 1e-10]
        if len(flat):
            parts.append(shapely.union_all(shapely.polygons(np.concatenate([flat, flat[:, :1]], 1))))
    for h in (max(low, ymin + 1e-6), min(high, ymax - 1e-6)):
        parts.extend(_section(mesh, h))
    return shapely.union_all(parts) if parts else shapely.Polygon()


def floor_occupancy(scene: trimesh.Scene, cell: float = 0.1, body_radius: float = 0.25, head_height: float = 1.8,
                    step_height: float = 0.05, bounds=None, exclude=("floor",)) -> Occupancy:
    """The occupancy grid of ``scene`` (y up, floor at y = 0).

    ``bounds``: ((xmin, zmin), (xmax, zmax)) of the grid; default: the scene's bounding box. ``exclude``:
    names of geometries that never block (the floor slab); None: none. Non-finite geometry is refused, by name.
    """
    shapely, _ = _shapely()
    for name, v in (("cell", cell), ("head_height", head_height)):
        if not finite_number(v, name) > 0:
            raise ValueError(f"{name}: expected a positive number of metres, got {v!r}")
    if not 0 <= finite_number(body_radius, "body_radius") <= MAX_BODY_RADIUS:
        raise ValueError(f"body_radius: expected metres from 0 to {MAX_BODY_RADIUS:g}, got {body_radius!r}")
    if not 0 <= finite_number(step_height, "step_height") < head_height:
        raise ValueError(f"step_height: expected metres >= 0 and below head_height = {head_height}, got {step_height!r}")
    if exclude is None:
        exclude = ()
    if isinstance(exclude, (str, bytes)) or not isinstance(exclude, (list, tuple, set, frozenset)) \
            or not all(isinstance(e, str) for e in exclude):
        raise ValueError(f"exclude: expected a list of geometry names, got {type(exclude).__name__} {exclude!r:.60}"
                         + (f"; wrap it: ({exclude!r},)" if isinstance(exclude, str) else ""))
    every = check_scene(scene)
    meshes = {k: m for k, m in every.items() if k not in exclude}
    if bounds is None:
        if not every:
            raise ValueError("scene: expected a scene with at least one mesh (or pass bounds=((xmin, zmin), (xmax, zmax))), "
                             "got an empty scene")
        b = scene.bounds
        bounds = ((b[0, 0], b[0, 2]), (b[1, 0], b[1, 2]))
        given = "the scene's bounding box"
    else:
        given = "bounds"
    bounds = real_array(bounds, "bounds", "((xmin, zmin), (xmax, zmax))")
    if bounds.shape != (2, 2) or not np.all(np.isfinite(bounds)) or not np.all(bounds[1] > bounds[0]):
        raise ValueError(f"bounds: expected ((xmin, zmin), (xmax, zmax)) with finite max > min, got {bounds.tolist()}")
    cells = np.prod(np.ceil((bounds[1] - bounds[0]) / cell))
    if not cells <= MAX_CELLS:
        raise ValueError(f"cell: expected a cell size giving at most {MAX_CELLS} cells, got {cell} m: "
                         f"{given} {bounds.tolist()} would need {cells:.3g}")
    (x0, z0), (x1, z1) = bounds
    nx, nz = int(np.ceil((x1 - x0) / cell)), int(np.ceil((z1 - z0) / cell))
    origin = np.array([x0, z0])
    foot = shapely.union_all([mesh_footprint(m, step_height, head_height) for m in meshes.values()])
    cx = x0 + (np.arange(nx) + 0.5) * cell
    cz = z0 + (np.arange(nz) + 0.5) * cell
    gx, gz = np.meshgrid(cx, cz, indexing="ij")
    shapely.prepare(foot)
    raw = shapely.intersects_xy(foot, gx.ravel(), gz.ravel()).reshape(nx, nz)
    if body_radius > 0 and not foot.is_empty:
        fat = foot.buffer(body_radius, quad_segs=32)
        shapely.prepare(fat)
        blocked = shapely.intersects_xy(fat, gx.ravel(), gz.ravel()).reshape(nx, nz)
    else:
        blocked = raw.copy()
    return Occupancy(blocked, raw, origin, float(cell), float(body_radius), foot)
