"""From action points to per-segment hints: A* paths, waypoints 2 s apart, and canonical frames.

The paper's rule (Sec. 3.5): an obstacle-free path between action points is found with A*, longer paths
are cut into waypoints, and the root of frames 2 s apart is constrained to successive waypoints. What the
paper leaves open, and what we chose:

- *Clearance.* The planner runs on the occupancy grid inflated by a further ``clearance`` (default 15 cm),
  so that a root that misses a waypoint by a few centimetres still stays out of the body-radius grid,
  which is the one the checks use.
- *Corners.* Waypoints 2 s apart can skip a corner of the path, and a root interpolating between them
  would cut through the obstacle the corner goes round. Each corner of the smoothed path is therefore
  also a keyframe, at the frame the walk reaches it.
- *Segments.* One generated motion holds at most ``max_frames`` frames (196, as in HumanML3D). An action
  point's segment walks along its path piece and then performs the action for ``ActionPoint.frames``
  frames; a path too long for that is first cut into walk-only segments of whole 2 s intervals.
- *Standing spot.* The root walks to the free cell nearest to the action point's floor position (for a
  pelvis target such as sitting, the point itself when it is free). The named joint is held at the
  action position for ``ActionPoint.hold`` frames (9, about half a second) around the middle of the
  action: a single frame would be one entry among the root's many in the reward's mean, and is easily
  traded away.
- *Canonical frames.* The model only makes motions that start at the xz origin facing +Z (the HumanML3D
  features integrate the root from there), so each segment's scene-space hint is expressed in the frame
  where the segment starts at the origin facing along its first path leg: canonical = R_y(-yaw)(p - o).
  The result is mapped back with :func:`humous_lite.representation.place` (scene = R_y(yaw) c + o).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy import ndimage

from ..checks import as_int, finite_number
from ..data.captions import SUBJECTS
from ..data.hints import Hint, joint_index
from ..skeleton import FPS
from .astar import astar, path_length, smooth_path
from .occupancy import Occupancy

#: median pelvis height of the synthetic walking clips (1 000 motions, seed 1): the root's height at waypoints
WALK_PELVIS_HEIGHT = 0.93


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
        p = np.asarray(self.position, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ValueError(f"position: expected three finite numbers (x, y, z) in metres, got {self.position!r}")
        self.position = tuple(p.tolist())
        if not isinstance(self.frames, int) or self.frames < 1:
            raise ValueError(f"frames: expected a positive number of frames, got {self.frames!r}")
        if not isinstance(self.hold, int) or not 1 <= self.hold <= self.frames:
            raise ValueError(f"hold: expected 1 to frames = {self.frames} frames, got {self.hold!r}")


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


def to_canonical(points: np.ndarray, origin_xz, yaw: float) -> np.ndarray:
    """Scene points ``(..., 3)`` to a segment's canonical frame: R_y(-yaw) (p - origin)."""
    p = np.asarray(points, dtype=float).copy()
    p[..., 0] -= origin_xz[0]
    p[..., 2] -= origin_xz[1]
    c, s = math.cos(yaw), math.sin(yaw)
    x, z = p[..., 0].copy(), p[..., 2].copy()
    p[..., 0], p[..., 2] = c * x - s * z, s * x + c * z
    return p


def to_scene(points: np.ndarray, origin_xz, yaw: float) -> np.ndarray:
    """The inverse of :func:`to_canonical` (the same map as ``representation.place``)."""
    p = np.asarray(points, dtype=float).copy()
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
    if not action_points:
        raise ValueError("action_points: expected at least one ActionPoint, got none")
    if not speed > 0 or not interval_s > 0:
        raise ValueError(f"speed, interval_s: expected positive numbers, got {speed!r}, {interval_s!r}")
    for name, v in (("speed", speed), ("interval_s", interval_s), ("clearance", clearance)):
        finite_number(v, name)
    interval = int(round(interval_s * FPS))
    max_frames = as_int(max_frames, "max_frames")
    if max_frames <= interval:
        raise ValueError(f"max_frames: expected more than one waypoint interval ({interval} frames = interval_s * "
                         f"{FPS}), got {max_frames}")
    start_xz = np.asarray(start_xz, dtype=float)
    if start_xz.shape != (2,) or not np.all(np.isfinite(start_xz)):
        raise ValueError(f"start_xz: expected a floor point (x, z) of two finite numbers, got {start_xz.tolist()}")
    walk_max = (max_frames // interval) * interval          # whole intervals in one walk-only segment
    for a in action_points:
        if a.frames > max_frames - interval:
            raise ValueError(f"ActionPoint.frames: expected at most {max_frames - interval} (max_frames minus one "
                             f"waypoint interval), got {a.frames} for {a.text!r}")
    plan_blocked = planning_grid(occupancy, clearance)
    if plan_blocked.all():
        raise ValueError(f"clearance: expected a clearance that leaves some floor free, got {clearance} m: every cell "
                         f"of the grid is then within it of an obstacle")
    start = np.asarray(start_xz, dtype=float)
    here_cell = occupancy.cell_of(start)
    segments, route, goals = [], [start[None]], []
    here, yaw = start, 0.0
    for a in action_points:
        floor = np.array([a.position[0], a.position[2]])
        goal_cell = occupancy.cell_of(floor)
        if plan_blocked[tuple(goal_cell)]:
            free = np.argwhere(~plan_blocked)
            goal_cell = free[np.argmin(np.linalg.norm(occupancy.centre_of(free) - floor, axis=1))]
        cells, _ = astar(plan_blocked, tuple(here_cell), tuple(goal_cell))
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
