"""From action points to per-segment hints: A* paths, waypoints 2 s apart, and canonical frames.

The paper's rule (Sec. 3.5): an obstacle-free path between action points is found with A*, longer paths
are cut into waypoints, and the root of frames 2 s apart is constrained to successive waypoints.
Where the paper is silent, what we chose:
- clearance: A* runs on the occupancy grid inflated by ``clearance`` (15 cm), so a root that misses a
  waypoint by a few centimetres still stays out of the body-radius grid the checks use;
- corners: each corner of the smoothed path is also a keyframe, so roots do not cut through obstacles;
- segments: at most ``max_frames`` (196) frames each; an action point's segment walks its path piece, then
  acts for ``ActionPoint.frames``; a longer path is first cut into walk-only segments of whole 2 s;
- standing spot: the free cell nearest the action's floor position; the named joint is held for
  ``ActionPoint.hold`` frames (9) around the action's middle, since one frame is easily traded away;
- canonical frames: the model makes motions starting at the origin facing +Z, so each segment's hint is
  canonical = R_y(-yaw)(p - o) and the result goes back with :func:`humous_lite.representation.place`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy import ndimage

from ..checks import as_int, finite_number
from ..export import real_array
from ..data.captions import SUBJECTS
from ..data.hints import Hint, joint_index
from ..skeleton import FPS
from .astar import NoPathError, astar, path_length, smooth_path
from .occupancy import Occupancy

#: median pelvis height of the synthetic walking clips (1 000 motions, seed 1): the root's height at waypoints
WALK_PELVIS_HEIGHT = 0.93
SPEED_RANGE = (0.1, 10.0)      # m/s, a shuffle to a sprint: slower routes take minutes to cut into segments
MAX_PELVIS_HEIGHT = 2.0        # metres


def _text(value, name: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ValueError(f"{name}: expected a caption such as 'a person sits down', got {type(value).__name__} {value!r:.60}")
    return value


def _frames(value, name: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name}: expected a positive number of frames, got {value!r}")
    return int(value)


@dataclass
class ActionPoint:
    """Where and what: a controllable ``joint`` (name or index) should reach ``position`` (scene metres, y
    up) while the body performs ``text``; the action lasts ``frames`` frames."""

    joint: str | int
    position: tuple
    text: str
    frames: int = 80
    hold: int = 9      # frames around the action frame on which the joint is held at the position

    def __post_init__(self):
        self.joint_index = joint_index(self.joint)
        want = "three finite numbers (x, y, z) in metres"
        p = real_array(self.position, "position", want) if not isinstance(self.position, (str, bytes)) else None
        if p is None or p.shape != (3,) or not np.isfinite(p).all() or np.abs(p).max() > 1e4:
            raise ValueError(f"position: expected {want}, got {self.position!r}")
        self.position = tuple(p.tolist())
        self.text = _text(self.text, "text")
        self.frames = _frames(self.frames, "frames")
        if isinstance(self.hold, (bool, np.bool_)) or not isinstance(self.hold, (int, np.integer)) \
                or not 1 <= self.hold <= self.frames:
            raise ValueError(f"hold: expected 1 to frames = {self.frames} frames, got {self.hold!r}")
        self.hold = int(self.hold)


@dataclass
class Segment:
    """One generated motion of the chain, with its hint in scene coordinates."""

    caption: str
    length: int                    # frames
    origin_xz: np.ndarray          # where frame 0's root stands (scene)
    yaw: float                     # the canonical +Z turned by yaw is the segment's first walking direction
    positions: np.ndarray          # (length, 22, 3) scene-space hint positions, zero off the mask
    mask: np.ndarray               # (length, 22) bool
    path: np.ndarray               # (M, 2) the smoothed path piece it walks (scene xz)
    action: ActionPoint | None = None
    action_frame: int | None = None
    keyframes: list = field(default_factory=list)   # root keyframes (frame numbers)

    def canonical_hint(self) -> Hint:
        """The hint in the segment's canonical frame, ``(1, length, 22, 3)``."""
        p = to_canonical(self.positions, self.origin_xz, self.yaw) * self.mask[..., None]
        return Hint(torch.as_tensor(p, dtype=torch.float32)[None], torch.as_tensor(self.mask)[None])


def _frame_args(points, origin_xz, yaw):
    p = real_array(points, "points", "(..., 3) points in metres")
    if p.ndim < 1 or p.shape[-1] != 3:
        raise ValueError(f"points: expected (..., 3) points in metres, got shape {p.shape}")
    o = real_array(origin_xz, "origin_xz", "a floor point (x, z)")
    if o.shape != (2,) or not np.isfinite(o).all():
        raise ValueError(f"origin_xz: expected a floor point (x, z) of two finite numbers, got {o.tolist()}")
    return p.copy(), o, finite_number(yaw, "yaw")


def to_canonical(points: np.ndarray, origin_xz, yaw: float) -> np.ndarray:
    """Scene points ``(..., 3)`` to a segment's canonical frame: R_y(-yaw) (p - origin)."""
    p, origin_xz, yaw = _frame_args(points, origin_xz, yaw)
    p[..., 0] -= origin_xz[0]
    p[..., 2] -= origin_xz[1]
    c, s = math.cos(yaw), math.sin(yaw)
    x, z = p[..., 0].copy(), p[..., 2].copy()
    p[..., 0], p[..., 2] = c * x - s * z, s * x + c * z
    return p


def to_scene(points: np.ndarray, origin_xz, yaw: float) -> np.ndarray:
    """The inverse of :func:`to_canonical` (the same map as ``representation.place``)."""
    p, origin_xz, yaw = _frame_args(points, origin_xz, yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    x, z = p[..., 0].copy(), p[..., 2].copy()
    p[..., 0], p[..., 2] = c * x + s * z + origin_xz[0], -s * x + c * z + origin_xz[1]
    return p


def planning_grid(occupancy: Occupancy, clearance: float) -> np.ndarray:
    """The occupancy's blocked cells grown by ``clearance`` metres (Euclidean, scipy's distance transform)."""
    if clearance <= 0:
        return occupancy.blocked.copy()
    dist = ndimage.distance_transform_edt(~occupancy.blocked) * occupancy.cell
    return dist <= clearance + 1e-9


def walk_caption_with(action_text: str, walk: str = "walks forward") -> str:
    """"a person sits down" -> "a person walks forward and then sits down" (captions of chained clips)."""
    text = action_text.strip().rstrip(".")
    for subject in sorted(SUBJECTS, key=len, reverse=True):
        if text.lower().startswith(subject + " "):
            return f"{subject} {walk} and then {text[len(subject) + 1:]}"
    return f"a person {walk} and then {text}"


@dataclass
class ChainPlan:
    occupancy: Occupancy
    planning_blocked: np.ndarray
    start_xz: np.ndarray
    segments: list
    path: np.ndarray               # (M, 2) the whole smoothed route (scene xz)
    goals: list                    # standing spot of each action point


def _leg_yaw(path: np.ndarray, fallback: float) -> float:
    for a, b in zip(path[:-1], path[1:]):
        d = b - a
        if np.linalg.norm(d) > 1e-6:
            return math.atan2(d[0], d[1])
    return fallback


def _keyframes(piece: np.ndarray, corners: np.ndarray, speed: float, interval: int):
    """Root keyframes along a path piece walked at ``speed``: every ``interval`` frames, each corner, the end."""
    total = path_length(piece)
    walk_frames = int(math.ceil(total / speed * FPS)) if total > 1e-6 else 0
    arc = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(piece, axis=0), axis=1))])
    frames = set(range(0, walk_frames, interval)) | {walk_frames}
    for c in corners:
        k = np.argmin(np.linalg.norm(piece - c, axis=1))
        if 0 < arc[k] < total and np.linalg.norm(piece[k] - c) < 1e-6:
            frames.add(int(round(arc[k] / speed * FPS)))
    frames = sorted(frames)
    where = np.clip(np.array(frames, dtype=float) / FPS * speed, 0, total)
    xz = np.stack([np.interp(where, arc, piece[:, d]) for d in range(2)], -1)
    return frames, xz, walk_frames


def _cut(path: np.ndarray, at: float):
    """Split a polyline at arc length ``at``: (before, after), sharing the cut point."""
    arc = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    p = np.array([np.interp(at, arc, path[:, d]) for d in range(2)])
    k = int(np.searchsorted(arc, at, side="right"))
    return np.vstack([path[:k], p]), np.vstack([p, path[k:]])


def _action_points(points) -> list:
    want = "a list of ActionPoint"
    if isinstance(points, ActionPoint):
        raise ValueError(f"action_points: expected {want}, got one ActionPoint; wrap it: [point]")
    if isinstance(points, (str, bytes)):
        raise ValueError(f"action_points: expected {want}, got the string {points!r:.60}")
    if points is None or isinstance(points, dict) or not isinstance(points, (list, tuple)):
        raise ValueError(f"action_points: expected {want}, got {type(points).__name__}")
    if not points:
        raise ValueError("action_points: expected at least one ActionPoint, got none")
    for k, a in enumerate(points):
        if not isinstance(a, ActionPoint):
            raise ValueError(f"action_points[{k}]: expected an ActionPoint, got {type(a).__name__} {a!r:.60}")
        try:  # again: a dataclass's fields can be changed after it was made
            a.__post_init__()
        except ValueError as e:
            raise ValueError(f"action_points[{k}].{e}") from None
    return list(points)


def _on_grid(occupancy: Occupancy, xz, name: str, want: str) -> np.ndarray:
    p = real_array(xz, name, want) if not isinstance(xz, (str, bytes)) else None
    if p is None or p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name}: expected {want}, got {xz!r:.60}")
    lo, hi = occupancy.origin, occupancy.origin + np.array(occupancy.shape) * occupancy.cell
    if (p < lo).any() or (p >= hi).any():
        raise ValueError(f"{name}: expected a floor point on the grid (x {lo[0]:.2f}..{hi[0]:.2f}, z {lo[1]:.2f}..{hi[1]:.2f}), "
                         f"got (x, z) = {tuple(p.tolist())}")
    return p


def plan_chain(occupancy: Occupancy, start_xz, action_points: list[ActionPoint], speed: float = 1.0,
               interval_s: float = 2.0, max_frames: int = 196, clearance: float = 0.15,
               walk_text: str = "a person walks forward", pelvis_height: float = WALK_PELVIS_HEIGHT,
               split_actions: bool = True) -> ChainPlan:
    """Plan the route through ``action_points`` from ``start_xz`` and cut it into segments with hints.

    ``split_actions`` (default): give each action its own in-place segment (caption: the action text)
    after a walk-only segment to the standing spot; ``False``: one segment "walks forward and then
    <action>". The shipped model acts composite captions out in place (it does not walk first), so
    splitting keeps every caption one that it follows (on the default room it kept the root out of the
    obstacles and the action points reached, where the joined captions did not; docs/experiments.md);
    the price is one more junction per action point. A walk shorter than one waypoint interval stays in
    the action's segment.

    Raises :class:`~humous_lite.scene.astar.NoPathError` when an action point cannot be reached.
    """
    if not isinstance(occupancy, Occupancy):
        raise ValueError(f"occupancy: expected an Occupancy (floor_occupancy(scene)), got {type(occupancy).__name__}")
    action_points = _action_points(action_points)
    lo, hi = SPEED_RANGE
    if not lo <= finite_number(speed, "speed") <= hi:
        raise ValueError(f"speed: expected a walking speed from {lo:g} to {hi:g} m/s, got {speed!r}")
    frames = finite_number(interval_s, "interval_s") * FPS
    interval = int(round(frames))
    if interval < 1 or abs(frames - interval) > 1e-6:
        raise ValueError(f"interval_s: expected a whole number of frames at {FPS} fps (a multiple of {1 / FPS:g} s, "
                         f"at least {1 / FPS:g} s), got {interval_s!r}")
    if not finite_number(clearance, "clearance") >= 0:
        raise ValueError(f"clearance: expected metres >= 0, got {clearance!r}")
    max_frames = as_int(max_frames, "max_frames")
    if max_frames <= interval:
        raise ValueError(f"max_frames: expected more than one waypoint interval ({interval} frames = interval_s * "
                         f"{FPS}), got {max_frames}")
    walk_text = _text(walk_text, "walk_text")
    if not 0 < finite_number(pelvis_height, "pelvis_height") <= MAX_PELVIS_HEIGHT:
        raise ValueError(f"pelvis_height: expected metres above the floor in (0, {MAX_PELVIS_HEIGHT:g}], got {pelvis_height!r}")
    if not isinstance(split_actions, (bool, np.bool_)):
        raise ValueError(f"split_actions: expected True or False, got {split_actions!r}")
    speed, clearance, pelvis_height = float(speed), float(clearance), float(pelvis_height)
    start = _on_grid(occupancy, start_xz, "start_xz", "a floor point (x, z) of two finite numbers")
    walk_max = (max_frames // interval) * interval          # whole intervals in one walk-only segment
    floors = []
    for k, a in enumerate(action_points):
        if a.frames > max_frames - interval:
            raise ValueError(f"action_points[{k}].frames (ActionPoint.frames): expected at most {max_frames - interval} "
                             f"(max_frames minus one waypoint interval), got {a.frames} for {a.text!r}")
        floors.append(_on_grid(occupancy, (a.position[0], a.position[2]), f"action_points[{k}].position",
                               "(x, y, z) whose (x, z) lies on the floor grid"))
    if occupancy.blocked.all():
        raise ValueError(f"occupancy: every cell of the {occupancy.shape} grid is blocked (body_radius "
                         f"{occupancy.body_radius} m): nowhere to walk")
    plan_blocked = planning_grid(occupancy, clearance)
    if plan_blocked.all():
        raise ValueError(f"clearance: expected a clearance that leaves some floor free, got {clearance} m: every cell "
                         f"of the grid is then within it of an obstacle")
    here_cell = occupancy.cell_of(start)
    if plan_blocked[tuple(here_cell)]:
        raise NoPathError(f"start_xz: {tuple(start.tolist())} lies in cell {tuple(here_cell.tolist())}, which is blocked "
                          f"(within body_radius + clearance = {occupancy.body_radius + clearance:g} m of an obstacle)")
    segments, route, goals = [], [start[None]], []
    here, yaw = start, 0.0
    for k, (a, floor) in enumerate(zip(action_points, floors)):
        goal_cell = occupancy.cell_of(floor)
        if plan_blocked[tuple(goal_cell)]:
            free = np.argwhere(~plan_blocked)
            goal_cell = free[np.argmin(np.linalg.norm(occupancy.centre_of(free) - floor, axis=1))]
        try:
            cells, _ = astar(plan_blocked, tuple(here_cell), tuple(goal_cell))
        except NoPathError as e:
            raise NoPathError(f"action_points[{k}]: no path to its standing spot ({e})") from None
        corners = occupancy.origin + smooth_path(plan_blocked, cells) * occupancy.cell
        corners[0] = here  # start exactly where the previous segment ended
        goal = corners[-1]
        goals.append(goal)
        piece = corners
        # walk-only segments while the rest of the path does not fit before the action
        while math.ceil(path_length(piece) / speed * FPS) > max_frames - a.frames:
            # keep at least one interval of walking for the action segment
            head, piece = _cut(piece, min(walk_max / FPS * speed, path_length(piece) - interval / FPS * speed))
            segments.append(_segment(walk_text, head, corners, speed, interval, yaw, pelvis_height, None))
            yaw = segments[-1].yaw
            route.append(head[1:])
        if split_actions and path_length(piece) / speed * FPS >= interval - 1e-6:
            walk = _segment(walk_text, piece, corners, speed, interval, yaw, pelvis_height, None)
            segments.append(walk)
            route.append(piece[1:])
            seg = _segment(a.text, goal[None], corners, speed, interval, walk.yaw, pelvis_height, a)
        else:
            seg = _segment(walk_caption_with(a.text), piece, corners, speed, interval, yaw, pelvis_height, a)
            route.append(piece[1:])
        segments.append(seg)
        yaw = seg.yaw
        here, here_cell = goal, tuple(goal_cell)
    return ChainPlan(occupancy, plan_blocked, start, segments, np.vstack(route), goals)


def _segment(caption, piece, corners, speed, interval, prev_yaw, pelvis_height, action: ActionPoint | None) -> Segment:
    frames, xz, walk_frames = _keyframes(piece, corners, speed, interval)
    if action is not None:
        fallback = math.atan2(action.position[0] - piece[-1, 0], action.position[2] - piece[-1, 1]) \
            if np.linalg.norm(np.array([action.position[0], action.position[2]]) - piece[-1]) > 1e-3 else prev_yaw
        length = walk_frames + action.frames
    else:
        fallback = prev_yaw
        length = walk_frames + 1  # a walk-only segment ends where its path piece ends
    yaw = _leg_yaw(piece, fallback)
    pos = np.zeros((length, 22, 3))
    mask = np.zeros((length, 22), dtype=bool)
    for f, p in zip(frames, xz):
        if f < length:
            pos[f, 0] = (p[0], pelvis_height, p[1])
            mask[f, 0] = True
    action_frame = None
    if action is not None:
        action_frame = walk_frames + action.frames // 2
        held = slice(action_frame - action.hold // 2, action_frame - action.hold // 2 + action.hold)
        mask[held, action.joint_index] = True
        pos[held, action.joint_index] = action.position
    return Segment(caption, length, piece[0].copy(), yaw, pos, mask, piece, action, action_frame,
                   [f for f in frames if f < length])


def default_action_points():
    """Four action points in :func:`~humous_lite.scene.rooms.furnished_room`, and a start: sit in front of the sofa, wave at the
    shelf, reach over the table, crouch in the open corner. Returns ``(start_xz, [ActionPoint, ...])``.

    Targets for hands sit 0.25 to 0.3 m beyond the nearest free standing spot, within arm's reach; the
    sitting target is half a metre in front of the sofa's inflated footprint, because the root may not
    enter it and the synthetic "sit" moves the pelvis back as it sits (a first layout 0.2 m from the
    footprint put 23 frames of the root inside it; one with the reach target 0.37 m out leaned into the
    table).
    """
    return (3.0, 2.0), [
        ActionPoint("pelvis", (-2.4, 0.50, -1.15), "a person sits down and stands back up"),
        ActionPoint("right_wrist", (-3.45, 1.55, 1.2), "a person waves with the right hand"),
        ActionPoint("right_wrist", (0.72, 0.95, 0.8), "a person reaches forward with the right hand"),
        ActionPoint("head", (2.8, 1.15, -1.8), "a person crouches down"),
    ]
