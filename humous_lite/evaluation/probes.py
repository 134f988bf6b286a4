"""Physical probes: does a motion show its action's signature? Used to check text adherence.

Each probe reads global joints ``(N, 22, 3)`` (real frames only) and answers True or False. The cruising
speed is the 90th percentile of the pelvis speed smoothed over 0.5 s (clips start and end standing).
Thresholds pass (nearly) all ground-truth synthetic clips (``benchmarks/bench_t2m_quality.py``):

    walk          cruising speed 0.25 .. 2.3 m/s, at least 0.5 m travelled, median pelvis above 0.75 m
    run           cruising speed above 0.9 m/s, with flight phases (both toes above 2 cm in 3 frames)
    jump          the pelvis rises 8 cm above its median height, with both toes above 8 cm at once
    sit           the pelvis stays below 0.65 m for at least 10 frames (0.5 s)
    crouch        the pelvis stays below 0.75 m for at least 6 frames
    wave / raise  the named wrist (or both) is above its shoulder by 5 cm for at least 10 frames
    kick          the named toe rises above 0.2 m
    turn          the heading changes by at least 60 degrees between the first and last second
    spin          the accumulated heading change exceeds 270 degrees
"""
from __future__ import annotations

import numpy as np

from ..data.humanml3d import load_entries
from ..data.spec import resolve_data
from ..data.synthetic import generate_motion
from ..representation import facing_direction
from ..skeleton import FPS, TOE_JOINTS


def _heading(j):
    f = facing_direction(j)
    return np.unwrap(np.arctan2(f[:, 0], f[:, 2]))


def _cruise(j):
    from scipy.ndimage import uniform_filter1d
    v = np.linalg.norm(np.diff(j[:, 0, [0, 2]], axis=0), axis=-1) * FPS
    return float(np.percentile(uniform_filter1d(v, 10, mode="nearest"), 90)) if len(v) else 0.0


def _path_speed(j):
    root = j[:, 0, [0, 2]]
    length = np.linalg.norm(np.diff(root, axis=0), axis=-1).sum()
    return length / max((len(j) - 1) / FPS, 1e-6), length


def _wrists_up(j, labels):
    sides = [20, 21] if "both_hands" in labels else [20] if "left_hand" in labels else [21] if "right_hand" in labels else [20, 21]
    shoulders = {20: 16, 21: 17}
    ups = [(j[:, w, 1] > j[:, shoulders[w], 1] + 0.05).sum() >= 10 for w in sides]
    return all(ups) if "both_hands" in labels else any(ups)


def probe(family: str, joints: np.ndarray, labels=frozenset()) -> bool:
    """True when ``joints`` show the signature of ``family`` (see the module table)."""
    j = np.asarray(joints, dtype=np.float64)
    if family == "walk":
        return bool(0.25 <= _cruise(j) <= 2.3 and _path_speed(j)[1] >= 0.5 and np.median(j[:, 0, 1]) > 0.75)
    if family == "run":
        flight = (j[:, list(TOE_JOINTS), 1].min(axis=1) > 0.02).sum() >= 3
        return bool(_cruise(j) > 0.9 and flight)
    if family == "jump":
        rise = j[:, 0, 1].max() - np.median(j[:, 0, 1])
        return bool(rise > 0.08 and (j[:, list(TOE_JOINTS), 1].min(axis=1) > 0.08).any())
    if family == "sit":
        return bool((j[:, 0, 1] < 0.65).sum() >= 10)
    if family == "crouch":
        return bool((j[:, 0, 1] < 0.75).sum() >= 6)
    if family in ("wave", "raise_arms"):
        return bool(_wrists_up(j, labels))
    if family == "kick":
        left, right = TOE_JOINTS
        toes = [left] if "left_foot" in labels else [right] if "right_foot" in labels else [left, right]
        return bool(j[:, toes, 1].max() > 0.2)
    if family == "turn":
        h = _heading(j)
        s = min(FPS, len(j) // 3)
        return bool(abs(np.mean(h[-s:]) - np.mean(h[:s])) > np.radians(60))
    if family == "spin":
        h = _heading(j)
        return bool(np.abs(np.diff(h)).sum() > np.radians(270) and abs(h[-1] - h[0]) > np.radians(200))
    raise ValueError(f"family: expected one of {FAMILIES}, got {family!r}")


FAMILIES = ("walk", "run", "jump", "sit", "crouch", "wave", "raise_arms", "kick", "turn", "spin")


def family_of(labels, program: str) -> str | None:
    """The probe family of a single-action synthetic motion (None for dances, reaches and chains)."""
    if "+" in program:
        return None
    for fam in ("run", "walk", "jump", "sit", "crouch", "kick", "spin", "turn", "wave", "raise_arms"):
        if fam in labels:
            if fam == "walk" and program == "walk_gesture":
                return "walk"
            return fam
    return None


def probe_cases(data: str, split: str = "test", limit: int = 8, max_frames: int = 120, multiple: int = 4) -> list[dict]:
    """Single-action motions of a synthetic split that a probe can judge, for text-adherence checks.

    ``data``: a ``"synthetic:<count>:<seed>"`` spec (the motions are regenerated from their seed, which
    gives their labels and program). Each case: family, the whole-clip caption, labels, length (cut to
    ``max_frames`` and to a multiple of ``multiple``) and the ground-truth joints ``(length, 22, 3)``.
    """
    parts = data.split(":")
    if len(parts) != 3 or parts[0] != "synthetic":
        raise ValueError(f"data: expected a 'synthetic:<count>:<seed>' spec (probes need the generator's labels), got {data!r}")
    root, seed = resolve_data(data), int(parts[2])
    cases = []
    for e in load_entries(root, split):
        if e.name != e.source:
            continue
        m = generate_motion(seed, int(e.name))
        fam = family_of(m.labels, m.program)
        if fam is None:
            continue
        n = min(len(m.joints) - 1, max_frames) // multiple * multiple
        caption = [c for c in m.captions if c.start == 0 and c.end == 0][0].text
        cases.append({"family": fam, "caption": caption, "labels": m.labels, "length": n, "joints": m.joints[:n]})
        if len(cases) == limit:
            break
    return cases
