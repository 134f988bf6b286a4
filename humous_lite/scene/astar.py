"""A* on the occupancy grid (Hart, Nilsson and Raphael 1968), and the smoothed path a body can walk.

The grid is 8-connected: straight moves cost 1 cell, diagonal moves sqrt(2) cells, and a diagonal move is
allowed only when both cells it passes between are free (no cutting corners, so the path never grazes an
obstacle's corner). The heuristic is the octile distance, the exact cost on an empty grid: it is
admissible and consistent, so A* returns an optimal path and never re-opens a closed cell. Ties in f are
broken toward larger g (deeper nodes), which expands far fewer cells on open floors.

Written out because it is the lesson; ``tests/test_scene.py`` checks optimality against
``networkx.astar_path`` on random grids.
"""
from __future__ import annotations

import heapq
import math

import sys
import types

import numpy as np

from ..checks import as_int, finite_number
from ..export import real_array

SQRT2 = math.sqrt(2.0)


class NoPathError(ValueError):
    """No path exists; the message says whether the start or goal is blocked or they are disconnected."""


def _check(blocked, cell, name):
    if isinstance(cell, (str, bytes)) or not hasattr(cell, "__len__") or len(cell) != 2:
        raise ValueError(f"{name}: expected a grid cell (i, j) of two integers, got {cell!r}")
    i, j = (as_int(v, f"{name}[{k}]") for k, v in enumerate(cell))  # (2.5, 1) is no cell; NaN neither
    if not (0 <= i < blocked.shape[0] and 0 <= j < blocked.shape[1]):
        raise NoPathError(f"{name}: cell {(i, j)} is outside the grid of shape {blocked.shape}")
    if blocked[i, j]:
        raise NoPathError(f"{name}: cell {(i, j)} is blocked (inside an obstacle inflated by the body radius)")
    return i, j


def astar(blocked: np.ndarray, start, goal) -> tuple[list[tuple[int, int]], float]:
    """Shortest 8-connected path on ``blocked (nx, nz)`` from cell ``start`` to cell ``goal``.

    Returns the cells (start and goal included) and the cost in cells. Raises :class:`NoPathError`.
    """
    blocked = _grid(blocked)
    s, g = _check(blocked, start, "start"), _check(blocked, goal, "goal")
    nx, nz = blocked.shape
    free = (~blocked).ravel().tolist()  # flat Python lists: much faster than numpy indexing per node
    gi, gj = g

    def h(i, j):
        di, dj = abs(i - gi), abs(j - gj)
        return (di + dj) + (SQRT2 - 2) * min(di, dj)

    start_id, goal_id = s[0] * nz + s[1], g[0] * nz + g[1]
    best = {start_id: 0.0}
    parent = {start_id: -1}
    closed = set()
    heap = [(h(*s), 0.0, start_id)]
    moves = [(1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0),
             (1, 1, SQRT2), (1, -1, SQRT2), (-1, 1, SQRT2), (-1, -1, SQRT2)]
    while heap:
        _, neg_g, node = heapq.heappop(heap)
        if node in closed:
            continue
        if node == goal_id:
            break
        closed.add(node)
        cost = -neg_g
        i, j = divmod(node, nz)
        for di, dj, step in moves:
            a, b = i + di, j + dj
            if not (0 <= a < nx and 0 <= b < nz) or not free[a * nz + b]:
                continue
            if di and dj and not (free[a * nz + j] and free[i * nz + b]):
                continue  # no corner cutting
            nid = a * nz + b
            new = cost + step
            if new < best.get(nid, math.inf) - 1e-12:
                best[nid] = new
                parent[nid] = node
                heapq.heappush(heap, (new + h(a, b), -new, nid))
    else:
        raise NoPathError(f"goal: cell {g} cannot be reached from start {s}: they lie in disconnected free regions "
                          f"({len(closed)} cells reachable from the start)")
    path, node = [], goal_id
    while node != -1:
        path.append(divmod(node, nz))
        node = parent[node]
    return path[::-1], best[goal_id]


def segment_is_free(blocked: np.ndarray, a, b) -> bool:
    """True when the straight segment between cell-space points ``a`` and ``b`` (cell units, cell (i, j)
    spans [i, i+1) x [j, j+1)) crosses only free cells, corners included (a supercover traversal)."""
    return _free(_grid(blocked), *_point(a, "a"), *_point(b, "b"))


def _free(blocked: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> bool:
    i, j = int(math.floor(x0)), int(math.floor(y0))
    i1, j1 = int(math.floor(x1)), int(math.floor(y1))
    dx, dy = x1 - x0, y1 - y0
    nx, nz = blocked.shape

    def bad(p, q):
        return not (0 <= p < nx and 0 <= q < nz) or blocked[p, q]
    if bad(i, j):
        return False
    si, sj = (1 if dx > 0 else -1), (1 if dy > 0 else -1)
    tdx = abs(1 / dx) if dx else math.inf
    tdy = abs(1 / dy) if dy else math.inf
    tx = ((i + (si > 0)) - x0) / dx if dx else math.inf
    ty = ((j + (sj > 0)) - y0) / dy if dy else math.inf
    for _ in range(abs(i1 - i) + abs(j1 - j) + 2):
        if (i, j) == (i1, j1):
            return True
        if abs(tx - ty) < 1e-12:  # through a corner: both side cells count
            if bad(i + si, j) or bad(i, j + sj):
                return False
            i, j, tx, ty = i + si, j + sj, tx + tdx, ty + tdy
        elif tx < ty:
            i, tx = i + si, tx + tdx
        else:
            j, ty = j + sj, ty + tdy
        if bad(i, j):
            return False
    return (i, j) == (i1, j1)


def smooth_path(blocked: np.ndarray, cells) -> np.ndarray:
    """Shortcut an A* cell path by line of sight ("string pulling"): from each kept corner jump to the
    farthest later cell whose centre it sees through free cells. Returns corner points ``(M, 2)`` in cell
    units (cell centres are at i + 0.5). The result is never longer than the grid path and stays in free cells.
    """
    blocked = _grid(blocked)
    pts = real_array(cells, "cells", "grid cells (M, 2)")
    if pts.ndim != 2 or pts.shape[1] != 2 or not len(pts) or not np.isfinite(pts).all():
        raise ValueError(f"cells: expected (M >= 1, 2) finite grid cells, got shape {pts.shape}")
    pts = pts + 0.5
    if len(pts) <= 2:
        return pts
    out, k = [pts[0]], 0
    while k < len(pts) - 1:
        far = k + 1
        for m in range(len(pts) - 1, k + 1, -1):  # farthest first: few checks on open floors
            if _free(blocked, *pts[k], *pts[m]):
                far = m
                break
        out.append(pts[far])
        k = far
    return np.asarray(out)


def resample(polyline: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` along ``polyline (M, 2)`` from its start; the end point is always included."""
    pts = _polyline(polyline)
    if not finite_number(spacing, "spacing") > 0:
        raise ValueError(f"spacing: expected a positive length, got {spacing!r}")
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    if s[-1] / spacing > 10_000_000:
        raise ValueError(f"spacing: expected at most 1e7 points along the polyline of length {s[-1]:g}, got spacing {spacing!r}")
    where = np.arange(0, s[-1], spacing) if s[-1] > 0 else np.zeros(1)
    if s[-1] - where[-1] > 1e-9:
        where = np.append(where, s[-1])
    return np.stack([np.interp(where, s, pts[:, d]) for d in range(pts.shape[1])], -1)


def path_length(polyline: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(_polyline(polyline), axis=0), axis=1).sum())


def _polyline(polyline) -> np.ndarray:
    pts = real_array(polyline, "polyline", "points (M, D)")
    if pts.ndim != 2 or not len(pts) or not np.isfinite(pts).all():
        raise ValueError(f"polyline: expected (M >= 1, D) finite points, got shape {pts.shape}"
                         + ("" if pts.ndim != 2 or not len(pts) else " with NaN or infinite values"))
    return pts


def _point(p, name: str) -> np.ndarray:
    a = real_array(p, name, "a point (x, y) in cell units")
    if a.shape != (2,) or not np.isfinite(a).all():
        raise ValueError(f"{name}: expected a point (x, y) of two finite numbers in cell units, got {a.tolist()}")
    return a


def _grid(blocked) -> np.ndarray:
    g = np.asarray(blocked)
    if g.ndim != 2 or g.dtype.kind not in "biuf" or (g.dtype.kind != "b" and not np.isin(g, (0, 1)).all()):
        raise ValueError(f"blocked: expected a 2-D boolean grid (or of 0 and 1), got shape {g.shape} and dtype {g.dtype}")
    return g.astype(bool)


class _CallableModule(types.ModuleType):
    """This module, callable as its function: ``from humous_lite.scene import astar`` gives the module, and
    both ``astar(blocked, start, goal)`` and ``astar.astar(...)`` (or ``astar.path_length``) work."""

    def __call__(self, blocked, start, goal):
        return astar(blocked, start, goal)


sys.modules[__name__].__class__ = _CallableModule
