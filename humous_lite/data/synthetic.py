"""Synthetic "HumanML3D": procedural whole-body motions with captions, in HumanML3D's layout.

The real HumanML3D cannot be shipped (AMASS licence), so the package makes data good enough for every
effect of the paper to show: 20 fps clips of 2 to 10 s on HumanML3D's skeleton, locomotion planned
footstep by footstep (no foot sliding), and the actions the paper's figures use: walking and running along
straight, curved, circular and zig-zag paths at several speeds, forwards, backwards and sideways; turning;
spinning; jumping; sitting down and standing up; crouching; kicking; reaching with either hand; waving;
raising one or both arms; a simple dance; and combinations (walking while waving, one action after another).

Each motion gets three captions (paraphrases, like HumanML3D's annotations) and, when it chains two
actions, a fourth describing only the second over its ``start#end`` window, as HumanML3D does for sub-clips.
``generate_motion(seed, index)`` is deterministic: every motion draws from its own generator seeded with
``(seed, index)``, so a dataset can be rebuilt, extended or generated in parallel.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from ..checks import as_int, finite_number
from ..representation import canonicalize
from ..skeleton import mirror_permutation, retarget
from .builder import FPS, MotionBuilder
from .captions import SUBJECTS, Caption, foot_phrase, hand_phrase, pick, side_word
from .humanml3d import check_target, write_humanml3d

MIN_SECONDS, MAX_SECONDS = 2.0, 10.0
ACTIONS = ("walk", "run", "turn", "spin", "jump", "sit", "crouch", "kick", "reach", "wave", "raise_arms", "dance")


@dataclass
class Action:
    """What one program did: caption fragments and labels, and when it happened (seconds)."""

    labels: set
    phrases: list          # callables rng -> verb phrase ("walks forward in a circle")
    t0: float = 0.0
    t1: float = 0.0


@dataclass
class SyntheticMotion:
    name: str
    joints: np.ndarray     # (N, 22, 3) global joints, canonical (start at the origin facing +Z)
    captions: list = field(default_factory=list)
    labels: frozenset = frozenset()
    program: str = ""


# ---------------------------------------------------------------------------------------- programs
def _locomotion(b: MotionBuilder, rng, budget, gait=None, overlay=None) -> Action:
    gait = gait or pick(rng, ["walk", "walk", "walk", "run"])
    if gait == "walk":
        direction = pick(rng, ["forward"] * 5 + ["backward", "left", "right"])
    else:
        direction = "forward"
    path = pick(rng, ["straight", "straight", "curve_left", "curve_right", "circle_left", "circle_right", "zigzag"])
    if direction in ("left", "right"):
        path = "straight"
        speed = rng.uniform(0.25, 0.4)
    elif direction == "backward":
        speed = rng.uniform(0.5, 0.9)
        path = pick(rng, ["straight", "straight", "curve_left", "curve_right"])
    elif gait == "walk":
        speed = pick(rng, [rng.uniform(0.6, 0.95), rng.uniform(1.0, 1.5), rng.uniform(1.5, 1.9)])
    else:
        speed = rng.uniform(2.4, 3.6)
    duration = float(np.clip(rng.uniform(2.5, 6.0), 1.5, budget - 0.8))
    radius = rng.uniform(1.5, 3.5)
    if path.startswith("circle"):
        duration = float(np.clip(duration * 1.3, 2.0, budget - 0.8))
        speed = min(speed, 2.0 * np.pi * 1.2 / duration)  # keep the circle's radius above about 1.2 m
    t0 = b.t
    if overlay:
        overlay(b, rng, t0 + 0.4, t0 + duration)
    b.locomote(duration, speed, path=path, direction=direction, gait=gait, radius=radius,
               zigzag_angle=rng.uniform(0.4, 0.7), zigzag_period=rng.uniform(1.8, 3.0))
    labels = {gait, direction if direction in ("forward", "backward") else "sideways", path.split("_")[0]}
    if "_" in path:
        labels.add(path.split("_")[1])  # which way the curve or circle turns
    if direction in ("left", "right"):
        labels.add(direction)

    def verb(rng):
        if gait == "run":
            return pick(rng, ["runs", "jogs", "runs"] if speed < 3.0 else ["runs", "runs fast", "runs quickly"])
        return pick(rng, ["walks", "walks", "strides", "steps"]) if direction == "forward" else pick(rng, ["walks", "steps", "moves"])

    def how(rng):
        if direction == "backward":
            d = pick(rng, ["backward", "backwards"])
        elif direction in ("left", "right"):
            d = pick(rng, [f"sideways to the {direction}", f"to the {direction} side", f"sideways to their {direction}"])
        else:
            d = pick(rng, ["forward", "forwards", "ahead", ""])
        p = {
            "straight": ["", "in a straight line", "straight"],
            "curve": [f"in a curve to the {path.split('_')[-1]}", f"curving to the {path.split('_')[-1]}",
                      f"along a {path.split('_')[-1]}ward arc"],
            "circle": [f"in a circle to the {path.split('_')[-1]}", "around in a circle", "in a full circle"],
            "zigzag": ["in a zigzag", "in a zigzag pattern", "in a zig-zag"],
        }[path.split("_")[0]]
        s = ""
        if gait == "walk" and direction == "forward":
            s = "slowly" if speed < 0.95 else pick(rng, ["quickly", "briskly"]) if speed > 1.5 else ""
        parts = [x for x in (d, pick(rng, p), s) if x]
        return " ".join(parts)

    return Action(labels, [lambda rng: f"{verb(rng)} {how(rng)}".strip()], t0, b.t)


def _overlay_wave(side):
    def apply(b, rng, t0, t1):
        b.wave(side, t0, t1)
    return apply, {"wave", f"{side_word(side)}_hand"}, lambda rng: f"{pick(rng, ['waving', 'waving', 'waving hello'])} {hand_phrase(rng, side)}"


def _overlay_raise(both):
    def apply(b, rng, t0, t1):
        for side in ((0, 1) if both else (int(rng.integers(2)),)):
            b.raise_arm(side, t0, t1, height=rng.uniform(0.4, 0.52))
    return apply, {"raise_arms", "both_hands" if both else "one_hand"}, (
        lambda rng: pick(rng, ["holding both hands up", "with both arms raised", "with raised hands"]) if both
        else pick(rng, ["holding one arm up", "with one arm raised"]))


def _walk_with_gesture(b, rng, budget) -> Action:
    kind = pick(rng, ["wave", "wave", "raise_both"])
    if kind == "wave":
        side = int(rng.integers(2))
        apply, labels, gerund = _overlay_wave(side)
    else:
        apply, labels, gerund = _overlay_raise(True)
    act = _locomotion(b, rng, budget, gait="walk", overlay=apply)
    base = act.phrases[0]
    return Action(act.labels | labels, [lambda rng: f"{base(rng)} while {gerund(rng)}" if "wave" in labels
                                       else f"{base(rng)} {gerund(rng)}"], act.t0, act.t1)


def _turn(b, rng, budget) -> Action:
    angle = pick(rng, [np.pi / 2, -np.pi / 2, np.pi, -np.pi, 3 * np.pi / 4, -3 * np.pi / 4])
    t0 = b.t
    b.turn(angle)
    d = "left" if angle > 0 else "right"
    if abs(angle) > 3:
        phr = lambda rng: pick(rng, ["turns around", "turns around on the spot", f"turns around to the {d}", "turns back"])
    else:
        phr = lambda rng: pick(rng, [f"turns to the {d}", f"turns {d}", f"turns {d} in place", f"turns to their {d} on the spot"])
    return Action({"turn", d}, [phr], t0, b.t)


def _spin(b, rng, budget) -> Action:
    turns = pick(rng, [1, 1, 2])
    sgn = pick(rng, [1, -1])
    t0 = b.t
    duration = turns * rng.uniform(1.3, 1.9)
    arms = rng.random() < 0.5
    if arms:
        for side in (0, 1):
            b.raise_arm(side, t0 + 0.2, t0 + duration, height=rng.uniform(0.3, 0.5))
    b.turn(sgn * 2 * np.pi * turns, duration=duration)
    times = "twice" if turns == 2 else pick(rng, ["once", "", "in a full circle"])
    return Action({"spin", "left" if sgn > 0 else "right"},
                  [lambda rng: f"{pick(rng, ['spins around', 'twirls', 'spins', 'twirls around'])} {times}".strip()
                   + (pick(rng, [" with the arms up", " with raised arms"]) if arms else "")], t0, b.t)


def _jump(b, rng, budget) -> Action:
    count = pick(rng, [1, 1, 2])
    forward = rng.random() < 0.6
    t0 = b.t
    for _ in range(count):
        b.jump(distance=rng.uniform(0.3, 0.7) if forward else 0.0, height=rng.uniform(0.15, 0.32))
        b.stand(rng.uniform(0.1, 0.4))
    where = pick(rng, ["forward", "forwards", "ahead"]) if forward else pick(rng, ["in place", "up", "on the spot"])
    times = " twice" if count == 2 else ""
    return Action({"jump", "forward" if forward else "in_place"},
                  [lambda rng: f"{pick(rng, ['jumps', 'hops', 'jumps'])} {where}{times}"], t0, b.t)


def _sit(b, rng, budget) -> Action:
    up = rng.random() < 0.6 and budget > 5
    t0 = b.t
    b.sit(hold=rng.uniform(1.0, 2.5), seat=rng.uniform(0.45, 0.55), stand_up=up, down=rng.uniform(1.0, 1.5))
    labels = {"sit"} | ({"stand_up"} if up else set())
    return Action(labels, [lambda rng: pick(rng, ["sits down", "sits down on a chair", "sits down on a seat"])
                           + (pick(rng, [" and stands back up", " and then stands up", " and gets back up"]) if up else "")], t0, b.t)


def _crouch(b, rng, budget) -> Action:
    t0 = b.t
    b.crouch(hold=rng.uniform(0.6, 1.6), depth=rng.uniform(0.25, 0.38), down=rng.uniform(0.6, 1.0))
    return Action({"crouch"}, [lambda rng: pick(rng, ["crouches down and stands up", "squats down and comes back up",
                                                       "crouches down low", "squats down"])], t0, b.t)


def _kick(b, rng, budget) -> Action:
    side = int(rng.integers(2))
    count = pick(rng, [1, 1, 2])
    t0 = b.t
    for _ in range(count):
        b.kick(side, height=rng.uniform(0.25, 0.55), reach=rng.uniform(0.35, 0.55), duration=rng.uniform(0.7, 1.0))
        b.stand(rng.uniform(0.2, 0.5))
    times = " twice" if count == 2 else ""
    return Action({"kick", f"{side_word(side)}_foot"},
                  [lambda rng: f"{pick(rng, ['kicks', 'kicks forward', 'kicks out'])} {foot_phrase(rng, side)}{times}"], t0, b.t)


def _reach(b, rng, budget) -> Action:
    side = int(rng.integers(2))
    level = pick(rng, ["low", "middle", "high"])
    height = {"low": rng.uniform(0.55, 0.75), "middle": rng.uniform(0.95, 1.2), "high": rng.uniform(1.55, 1.75)}[level]
    sgn = 1.0 if side == 0 else -1.0
    # a target in front of the reaching shoulder, within reach of a standing (or slightly bending) actor
    fwd = rng.uniform(0.35, 0.5) if level != "low" else rng.uniform(0.3, 0.4)
    lat = sgn * rng.uniform(0.1, 0.3)
    c, s = np.cos(b.yaw), np.sin(b.yaw)
    target = np.array([b.xz[0] + c * lat + s * fwd, height, b.xz[1] - s * lat + c * fwd])
    t0 = b.t
    hold = rng.uniform(0.8, 1.5)
    b.reach(side, target, t0 + 0.6, t0 + 0.6 + hold)
    b.stand(hold + 1.3, height=-0.12 if level == "low" else 0.0, lean=0.45 if level == "low" else 0.05)
    where = {"low": ["down low", "down to something low", "low in front of them"],
             "middle": ["in front of them", "forward", "out in front"],
             "high": ["up high", "up to a high shelf", "above their head"]}[level]
    return Action({"reach", f"{side_word(side)}_hand", level},
                  [lambda rng: f"{pick(rng, ['reaches', 'reaches out', 'grabs something', 'reaches for something'])} "
                   f"{pick(rng, where)} {hand_phrase(rng, side)}"], t0, b.t)


def _wave(b, rng, budget) -> Action:
    side = pick(rng, [0, 1, 0, 1, None])
    t0 = b.t
    duration = rng.uniform(1.5, 3.5)
    for s in ((0, 1) if side is None else (side,)):
        b.wave(s, t0 + 0.3, t0 + duration)
    b.stand(duration + 0.6)
    labels = {"wave", "both_hands" if side is None else f"{side_word(side)}_hand"}
    return Action(labels, [lambda rng: f"{pick(rng, ['waves', 'waves hello', 'waves'])} {hand_phrase(rng, side)}"], t0, b.t)


def _raise_arms(b, rng, budget) -> Action:
    side = pick(rng, [0, 1, None, None])
    t0 = b.t
    duration = rng.uniform(1.2, 2.5)
    for s in ((0, 1) if side is None else (side,)):
        b.raise_arm(s, t0 + 0.3, t0 + duration, height=rng.uniform(0.4, 0.52))
    b.stand(duration + 0.7)
    if side is None:
        phr = lambda rng: pick(rng, ["raises both arms", "raises both hands above the head", "lifts both arms up", "puts both hands up"])
    else:
        w = side_word(side)
        phr = lambda rng: pick(rng, [f"raises the {w} arm", f"lifts the {w} hand above the head", f"raises their {w} hand up"])
    return Action({"raise_arms", "both_hands" if side is None else f"{w}_hand"}, [phr], t0, b.t)


def _dance(b, rng, budget) -> Action:
    beat = rng.uniform(0.5, 0.7)
    beats = int(np.clip(rng.integers(4, 9), 2, (budget - 1.0) / beat))
    t0 = b.t
    b.dance_arms(t0 + 0.2, t0 + beats * beat, beat)
    b.side_steps(beats=beats, beat=beat, amplitude=rng.uniform(0.18, 0.3))
    return Action({"dance"}, [lambda rng: pick(rng, ["dances", "does a little dance", "dances stepping side to side",
                                                      "sways from side to side moving the arms"])], t0, b.t)


PROGRAMS = {
    "locomotion": (_locomotion, 6), "walk_gesture": (_walk_with_gesture, 2), "turn": (_turn, 1), "spin": (_spin, 1),
    "jump": (_jump, 1), "sit": (_sit, 1), "crouch": (_crouch, 1), "kick": (_kick, 1), "reach": (_reach, 1.5),
    "wave": (_wave, 1), "raise_arms": (_raise_arms, 1), "dance": (_dance, 1),
}
#: programs that may follow another in a chained motion ("... and then ...")
FOLLOWERS = ("turn", "jump", "sit", "wave", "kick", "reach", "crouch", "raise_arms", "locomotion")


# ---------------------------------------------------------------------------------------- generation
def generate_motion(seed: int, index: int, program: str | None = None, chain_probability: float = 0.3) -> SyntheticMotion:
    """Motion number ``index`` of the dataset with this ``seed`` (deterministic), canonical joints and captions."""
    seed, index = as_int(seed, "seed", minimum=0), as_int(index, "index", minimum=0)
    if not 0 <= finite_number(chain_probability, "chain_probability") <= 1:
        raise ValueError(f"chain_probability: expected a probability from 0 to 1, got {chain_probability!r}")
    if program is not None and not isinstance(program, str):
        raise ValueError(f"program: expected one of {list(PROGRAMS)} or None, got {type(program).__name__} {program!r}")
    rng = np.random.default_rng([seed, index])
    names = list(PROGRAMS)
    weights = np.array([PROGRAMS[k][1] for k in names], dtype=np.float64)
    if program is None:
        program = names[int(rng.choice(len(names), p=weights / weights.sum()))]
    elif program not in PROGRAMS:
        raise ValueError(f"program: expected one of {names}, got {program!r}")
    b = MotionBuilder(rng, yaw0=0.0)
    b.stand(rng.uniform(0.2, 0.7), sway=rng.uniform(0.0, 0.01))
    actions = [PROGRAMS[program][0](b, rng, MAX_SECONDS - 1.5 - b.t)]
    chained = None
    if rng.random() < chain_probability and b.t < 5.0:
        chained = pick(rng, [f for f in FOLLOWERS if f != program])
        b.stand(rng.uniform(0.1, 0.4))
        actions.append(PROGRAMS[chained][0](b, rng, MAX_SECONDS - 1.0 - b.t))
    b.stand(max(rng.uniform(0.2, 0.7), MIN_SECONDS - b.t))
    joints = b.build()
    max_frames = int(MAX_SECONDS * FPS)
    if len(joints) > max_frames:
        joints = joints[:max_frames]
    joints, _ = canonicalize(joints)

    labels = frozenset().union(*[a.labels for a in actions])
    captions, texts = [], set()
    for attempt in range(12):  # three distinct paraphrases where the templates allow
        subject = pick(rng, SUBJECTS)
        text = f"{subject} {actions[0].phrases[0](rng)}"
        if len(actions) > 1:
            text += f" {pick(rng, ['and then', 'then', 'and then'])} {actions[1].phrases[0](rng)}"
        text = " ".join(text.split()) + "."
        core = text.split(" ", 2)[-1]
        if core in texts and attempt < 11:  # the last try keeps a repeat
            continue
        texts.add(core)
        captions.append(Caption(text, labels))
        if len(captions) == 3:
            break
    if len(actions) > 1 and (actions[1].t1 - actions[1].t0) * FPS >= 40:
        a = actions[1]
        sub = f"{pick(rng, SUBJECTS)} {a.phrases[0](rng)}."
        captions.append(Caption(sub, frozenset(a.labels), start=round(a.t0, 1), end=round(min(a.t1, len(joints) / FPS), 1)))
    return SyntheticMotion(name=f"{index:06d}", joints=joints, captions=captions, labels=labels,
                           program=program + (f"+{chained}" if chained else ""))


def generate_dataset(num_motions: int, seed: int = 0, start: int = 0, progress: bool = True) -> list[SyntheticMotion]:
    """Motions ``start .. start + num_motions - 1`` of the dataset with this seed."""
    num_motions = as_int(num_motions, "num_motions", minimum=1)
    seed, start = as_int(seed, "seed", minimum=0), as_int(start, "start", minimum=0)
    return [generate_motion(seed, i) for i in tqdm(range(start, start + num_motions), desc="synthetic motions",
                                                   disable=not progress)]


# ---------------------------------------------------------------------------------------- datasets on disk
STUB_CONFIG = {"seed": 0, "num_motions": 32, "split_fractions": [0.625, 0.125, 0.25], "generator_version": 2}
GENERATOR_VERSION = 2  # bump whenever the motions or captions change (and rebuild data_stubs)


def split_names(names: list[str], fractions, seed: int) -> dict:
    """Deterministic train/val/test split of ``names`` with the given fractions."""
    want = "three non-negative numbers summing to 1"
    try:
        given = np.asarray(fractions)
    except (TypeError, ValueError):
        raise ValueError(f"split_fractions: expected {want}, got {fractions!r:.60}") from None
    if given.dtype.kind not in "fiu" or isinstance(fractions, (str, bytes)):
        raise ValueError(f"split_fractions: expected {want}, got {fractions!r:.60}")
    fractions = given.astype(np.float64)
    if fractions.shape != (3,) or not np.isfinite(fractions).all() or np.any(fractions < 0) \
            or abs(fractions.sum() - 1) > 1e-9:
        raise ValueError(f"split_fractions: expected {want}, got {fractions.tolist()}")
    seed = as_int(seed, "seed", minimum=0)
    order = np.random.default_rng([seed, 7]).permutation(len(names))
    n_train = int(round(fractions[0] * len(names)))
    n_val = int(round(fractions[1] * len(names)))
    pick_ = lambda idx: sorted(names[i] for i in idx)
    return {"train": pick_(order[:n_train]), "val": pick_(order[n_train:n_train + n_val]),
            "test": pick_(order[n_train + n_val:])}


_SWAP = {"left": "right", "right": "left", "leftward": "rightward", "rightward": "leftward",
         "counterclockwise": "clockwise", "clockwise": "counterclockwise"}


def _swap_sides(text: str) -> str:
    return " ".join(_SWAP.get(w.rstrip("."), w.rstrip(".")) + ("." if w.endswith(".") else "") for w in text.split(" "))


def mirror_motion(m: SyntheticMotion) -> SyntheticMotion:
    """HumanML3D's mirror augmentation: x -> -x, left and right joints swapped, and left/right swapped in
    the captions and labels; the copy is named ``M<name>`` and goes into the same split. As in HumanML3D
    the mirrored joints are retargeted to the target skeleton, whose left and right bones differ by up
    to 7 mm."""
    joints = canonicalize(retarget(m.joints[:, mirror_permutation()] * np.array([-1.0, 1.0, 1.0])))[0]
    swap_label = lambda label: "_".join(_SWAP.get(part, part) for part in label.split("_"))
    captions = [Caption(_swap_sides(c.text), frozenset(map(swap_label, c.labels)), c.start, c.end) for c in m.captions]
    return SyntheticMotion(f"M{m.name}", joints, captions, frozenset(map(swap_label, m.labels)), m.program)


def build_dataset(root, num_motions: int, seed: int = 0, split_fractions=(0.8, 0.05, 0.15),
                  overwrite: bool = False, progress: bool = True, mirror: bool = False):
    """Generate ``num_motions`` motions and write them as a HumanML3D folder (with ``config.json``).

    ``mirror=True`` adds HumanML3D's mirrored copy of every motion (``M``-prefixed, same split).
    """

    num_motions, seed = as_int(num_motions, "num_motions", minimum=1), as_int(seed, "seed", minimum=0)
    split_names([], split_fractions, seed)  # the fractions' check, before any work
    for name, flag in (("overwrite", overwrite), ("mirror", mirror)):
        if not isinstance(flag, (bool, np.bool_)):
            raise ValueError(f"{name}: expected True or False, got {flag!r}")
    check_target(root, overwrite)  # before minutes of generation, not after
    motions = generate_dataset(num_motions, seed=seed, progress=progress)
    splits = split_names([m.name for m in motions], split_fractions, seed)
    if mirror:
        motions = motions + [mirror_motion(m) for m in motions]
        splits = {k: sorted(v + [f"M{n}" for n in v]) for k, v in splits.items()}
    config = {"seed": seed, "num_motions": num_motions, "split_fractions": list(split_fractions),
              "generator_version": GENERATOR_VERSION, "mirror": mirror}
    return write_humanml3d(root, motions, splits, config=config, overwrite=overwrite)
