"""Motion builder: a timeline of root motion, foot plants and arm gestures, turned into joints.

The builder is the procedural "actor" behind the synthetic dataset. Actions are appended one after
the other (``walk``, ``turn``, ``jump``, ``sit`` ...), gestures are laid over a time window
(``wave``, ``raise_arms``, ``reach`` ...), and :meth:`MotionBuilder.build` renders everything with
the rig in ``rig.py``.

Why the feet do not slide: locomotion is planned footstep by footstep. A foot is either *planted*
(ankle, yaw and pitch fixed, so the toe joint does not move at all) or *swinging* from one plant to
the next; a swing first lifts the foot and only then moves it forward, so the toe is never low and
fast at the same time. The pelvis is then lowered wherever a planted foot would otherwise be out of
the leg's reach, so the leg IK always reaches its plant.

Time is in seconds, positions in metres, angles in radians; 20 fps.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ..rotations import yaw_matrix
from ..skeleton import FPS
from . import rig

STANCE_PITCH = 0.45          # foot bone pitch while planted: toe on the floor, ankle about 6 cm up
ROLL = 0.25                  # seconds of heel-off (rolling onto the toe) before a step
ROLL_PITCH = 0.6             # extra foot pitch at the end of the roll
HIP_DROP = rig.L[1] * 0.78   # hip joints sit this far below the pelvis


def smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6 * x - 15) + 10)  # quintic: zero velocity and acceleration at the ends


def window(t: np.ndarray, t0: float, t1: float, ramp: float) -> np.ndarray:
    """1 inside ``[t0, t1]``, smooth ramps of length ``ramp`` outside, 0 elsewhere."""
    ramp = max(ramp, 1e-3)
    return smoothstep((t - t0 + ramp) / ramp) * smoothstep((t1 + ramp - t) / ramp)


def _foot_dir(yaw, pitch):
    """Unit direction of the foot bone (ankle -> toe); pitch > 0 points the toe down."""
    pitch = np.asarray(pitch, dtype=np.float64)
    return np.stack([np.sin(yaw) * np.cos(pitch), -np.sin(pitch), np.cos(yaw) * np.cos(pitch)], -1)


def ankle_height(side: int) -> float:
    return float(rig.L[rig.LEG_IDS[side][3]] * np.sin(STANCE_PITCH))


@dataclass
class Plant:
    t0: float
    t1: float
    xz: np.ndarray
    yaw: float


@dataclass
class Swing:
    t0: float
    t1: float
    kind: str = "step"           # "step", "jump" or "kick"
    lift: float = 0.1
    via: np.ndarray | None = None  # kick: the ankle's furthest point (global)


@dataclass
class Gesture:
    """A body-relative wrist target for one arm over a time window (see ``MotionBuilder.gesture``)."""

    side: int
    t0: float
    t1: float
    ramp: float
    rel: callable            # t (n,) -> (n, 3) wrist target relative to the shoulder, body frame
    pole: np.ndarray
    world: np.ndarray | None = None


@dataclass
class MotionBuilder:
    """Build one motion. ``rng`` drives every random style choice; all actions take explicit parameters.

    Style (drawn once per actor): stand height, foot width, arm-swing amplitude, posture.
    """

    rng: np.random.Generator
    yaw0: float = 0.0
    t: float = 0.0
    root_keys: list = field(default_factory=list)   # (t, x, z, yaw, height_offset, lean, side_bend, twist)
    feet: list = field(default_factory=lambda: [[], []])
    gestures: list = field(default_factory=list)
    lean_bias: float = 0.0

    def __post_init__(self):
        r = self.rng
        self.stand_ratio = r.uniform(0.955, 0.985)      # how straight the standing legs are
        self.width = r.uniform(0.085, 0.115)             # lateral offset of each ankle from the pelvis
        self.arm_swing = r.uniform(0.25, 0.55)           # walking arm swing amplitude (rad)
        self.posture = r.uniform(-0.03, 0.08)            # habitual forward lean
        self.toe_out = r.uniform(0.0, 0.15)              # feet turn outwards a little
        self._key(0.0, 0.0, 0.0, self.yaw0)
        for side in (0, 1):
            self.feet[side].append(Plant(0.0, np.inf, self._rest_xz(np.zeros(2), self.yaw0, side), self._foot_yaw(self.yaw0, side)))

    # ------------------------------------------------------------------ state helpers
    @property
    def xz(self) -> np.ndarray:
        return np.array(self.root_keys[-1][1:3])

    @property
    def yaw(self) -> float:
        return float(self.root_keys[-1][3])

    def _key(self, t, x, z, yaw, height=0.0, lean=0.0, bend=0.0, twist=0.0):
        self.root_keys.append((t, x, z, yaw, height, lean, bend, twist))

    def _rest_xz(self, xz, yaw, side, forward=-0.03):
        lateral = self.width if side == 0 else -self.width
        off = yaw_matrix(yaw) @ np.array([lateral, 0.0, forward])
        return np.asarray(xz, dtype=np.float64) + off[[0, 2]]

    def _foot_yaw(self, yaw, side):
        return yaw + (self.toe_out if side == 0 else -self.toe_out)

    def _step_foot(self, side, t_lift, t_land, xz, yaw, kind="step", lift=0.1, via=None, min_move=0.02):
        """End the foot's current plant at ``t_lift``, swing, and plant it at ``xz`` from ``t_land``."""
        last = self.feet[side][-1]
        if kind == "step" and np.linalg.norm(last.xz - xz) < min_move and abs(last.yaw - yaw) < 0.1:
            return  # too small a step to bother: stay planted
        last.t1 = t_lift
        self.feet[side].append(Swing(t_lift, t_land, kind, lift, via))
        self.feet[side].append(Plant(t_land, np.inf, np.asarray(xz, dtype=np.float64), float(yaw)))

    # ------------------------------------------------------------------ lower-body actions
    def stand(self, duration: float, height=0.0, lean=0.0, sway=0.0):
        """Stand still (optionally with a gentle sway of the pelvis)."""
        n = max(int(duration * FPS), 1)
        x0, z0 = self.xz
        for k in range(1, n + 1):
            tk = self.t + k / FPS
            s = sway * np.sin(2 * np.pi * tk / 2.5)
            off = yaw_matrix(self.yaw) @ np.array([s, 0.0, 0.0])
            self._key(tk, x0 + off[0], z0 + off[2], self.yaw, height, lean)
        self.t += n / FPS

    def locomote(self, duration, speed, path="straight", direction="forward", gait="walk",
                 radius=2.0, zigzag_period=2.5, zigzag_angle=0.6, cycle=None, first_side=None):
        """Walk or run along a path, footstep by footstep.

        path: "straight", "curve_left", "curve_right", "circle_left", "circle_right", "zigzag";
        direction: "forward", "backward", "left", "right" (sideways); gait: "walk" or "run".
        """
        r = self.rng
        if cycle is None:
            cycle = (r.uniform(0.95, 1.15) / (0.6 + 0.4 * min(speed / 1.3, 1.5)) if gait == "walk"
                     else r.uniform(0.62, 0.74))
        duty = 0.62 if gait == "walk" else 0.36
        heading_offset = {"forward": 0.0, "backward": np.pi, "left": -np.pi / 2, "right": np.pi / 2}[direction]
        n = max(int(duration * FPS), 2)
        tt = self.t + np.arange(1, n + 1) / FPS
        ramp = min(0.6, duration / 3)
        v = speed * smoothstep((tt - self.t) / ramp) * smoothstep((self.t + duration - tt) / ramp)
        dist = np.cumsum(v) / FPS
        phi0 = self.yaw - heading_offset
        total = dist[-1]
        if path == "straight":
            phi = np.full(n, phi0)
        elif path in ("curve_left", "curve_right"):
            phi = phi0 + (1 if path == "curve_left" else -1) * dist / radius
        elif path in ("circle_left", "circle_right"):
            phi = phi0 + (1 if path == "circle_left" else -1) * 2 * np.pi * dist / max(total, 1e-6)
        elif path == "zigzag":
            phi = phi0 + zigzag_angle * np.tanh(3 * np.sin(2 * np.pi * dist / (speed * zigzag_period)))
        else:
            raise ValueError(f"path: expected straight, curve_left, curve_right, circle_left, circle_right or zigzag, got {path!r}")
        # positive yaw turns +Z towards +X (left), so travel direction phi maps to (sin phi, cos phi)
        step = np.stack([np.sin(phi), np.cos(phi)], -1) * v[:, None] / FPS
        xz = self.xz + np.cumsum(step, axis=0)
        yaw = phi + heading_offset
        phase = 2 * np.pi * (tt - self.t) / cycle
        bob = (-0.015 * np.cos(2 * phase) if gait == "walk" else 0.035 * np.cos(2 * phase) - 0.06) * (v / max(speed, 1e-6))
        lean = {"walk": 0.03, "run": 0.16}[gait] * (v / max(speed, 1e-6)) * (1 if direction == "forward" else 0.3)
        sway = 0.015 * np.sin(phase) * (v / max(speed, 1e-6)) * (gait == "walk")  # runners do not sway
        side_vec = np.stack([np.cos(yaw), -np.sin(yaw)], -1)  # the body's left in the xz plane
        xz_sway = xz + side_vec * sway[:, None]
        for k in range(n):
            self._key(tt[k], xz_sway[k, 0], xz_sway[k, 1], yaw[k], bob[k], lean[k])
        end = self._plan_steps(self.t, self.t + duration, tt, xz, yaw, cycle, duty, first_side,
                               lift=0.1 if gait == "walk" else 0.16)
        self.t += n / FPS
        self._hold_until(end)

    def turn(self, angle, duration=None, first_side=None):
        """Turn on the spot by ``angle`` (positive = to the left) with small steps."""
        duration = duration or abs(angle) / np.pi * self.rng.uniform(1.3, 1.8) + 0.4
        n = max(int(duration * FPS), 2)
        tt = self.t + np.arange(1, n + 1) / FPS
        yaw = self.yaw + angle * smoothstep((tt - self.t) / duration)
        xz = np.repeat(self.xz[None], n, axis=0)
        for k in range(n):
            self._key(tt[k], xz[k, 0], xz[k, 1], yaw[k])
        if first_side is None:
            first_side = 0 if angle > 0 else 1
        cycle = min(0.9, max(0.5, duration / max(2.0, abs(angle) / 1.2)))
        end = self._plan_steps(self.t, self.t + duration, tt, xz, yaw, cycle, 0.55, first_side, lift=0.06)
        self.t += n / FPS
        self._hold_until(end)

    def _plan_steps(self, t_a, t_b, tt, xz, yaw, cycle, duty, first_side, lift):
        """Place footsteps under a root path given at frame times ``tt``: each foot lands beside where
        the pelvis will be in the middle of its next stance, turned with the body."""
        if first_side is None:
            first_side = int(self.rng.integers(2))
        swing = (1 - duty) * cycle

        def at(t):
            i = int(np.clip(np.searchsorted(tt, t), 0, len(tt) - 1))
            return xz[i], yaw[i]

        for side in (0, 1):
            offset = 0.0 if side == first_side else 0.5 * cycle
            s = t_a + offset
            while s + swing < t_b:
                t_land = s + swing
                c, y = at(min(t_land + 0.5 * duty * cycle, t_b))
                self._step_foot(side, s, t_land, self._rest_xz(c, y, side, forward=0.0), self._foot_yaw(y, side), lift=lift)
                s += cycle
            # bring the foot back beside the pelvis at the end
            c, y = at(t_b)
            s = max(s, self.feet[side][-1].t0 + 0.05)
            self._step_foot(side, s, s + swing, self._rest_xz(c, y, side), self._foot_yaw(y, side), lift=lift * 0.6)
        return max(f[-1].t0 for f in self.feet)

    def _hold_until(self, t_end):
        """Keep the root still until ``t_end`` (closing steps may end after the root has stopped)."""
        if t_end > self.t:
            self.stand(t_end - self.t + 0.05)

    def jump(self, distance=0.0, height=0.25, prep=0.45, recover=0.5):
        """Jump with both feet (forward by ``distance``)."""
        g = 9.81
        flight = 2 * np.sqrt(2 * height / g)
        t_take = self.t + prep
        t_land = t_take + flight
        fwd = yaw_matrix(self.yaw) @ np.array([0.0, 0.0, distance])
        dest = self.xz + fwd[[0, 2]]
        total = prep + flight + recover
        n = int(total * FPS)
        x0 = self.xz.copy()
        for k in range(1, n + 1):
            tk = self.t + k / FPS
            if tk < t_take:
                u = (tk - self.t) / prep
                h = -0.16 * np.sin(np.pi * u) ** 2
                p = x0
                lean = 0.35 * np.sin(np.pi * u)
            elif tk < t_land:
                u = (tk - t_take) / flight
                h = 4 * height * u * (1 - u)
                p = x0 + (dest - x0) * u
                lean = 0.05
            else:
                u = min((tk - t_land) / recover, 1.0)
                h = -0.12 * np.sin(np.pi * u)
                p = dest
                lean = 0.25 * np.sin(np.pi * u)
            self._key(tk, p[0], p[1], self.yaw, h, lean)
        for side in (0, 1):
            last = self.feet[side][-1]
            target = last.xz + fwd[[0, 2]]
            last.t1 = t_take
            self.feet[side].append(Swing(t_take, t_land, "jump", height))
            self.feet[side].append(Plant(t_land, np.inf, target, last.yaw))
        self.t += n / FPS

    def sit(self, hold=1.5, seat=0.5, stand_up=True, down=1.2):
        """Sit down on an (invisible) seat behind the actor, hold, and optionally stand up again."""
        stand_h = self.stand_height()
        back = yaw_matrix(self.yaw) @ np.array([0.0, 0.0, -self.rng.uniform(0.22, 0.32)])
        x0 = self.xz.copy()
        x1 = x0 + back[[0, 2]]
        drop = seat - stand_h

        def ramp(t0, dur, a, b, peak_lean):
            n = int(dur * FPS)
            for k in range(1, n + 1):
                u = smoothstep(k / n)
                p = a + (b - a) * u
                h = drop * (u if b is x1 else 1 - u)
                self._key(self.t + k / FPS, p[0], p[1], self.yaw, h, 0.12 + peak_lean * np.sin(np.pi * k / n))
            self.t += n / FPS

        ramp(self.t, down, x0, x1, 0.45)
        n = int(hold * FPS)
        for k in range(1, n + 1):
            self._key(self.t + k / FPS, x1[0], x1[1], self.yaw, drop, 0.12)
        self.t += n / FPS
        if stand_up:
            ramp(self.t, down, x1, x0, 0.5)

    def crouch(self, hold=1.0, depth=0.32, down=0.8):
        """Crouch down (knees bent, torso forward), hold, come back up."""
        x0 = self.xz.copy()
        back = x0 + (yaw_matrix(self.yaw) @ np.array([0.0, 0.0, -0.08]))[[0, 2]]
        total = 2 * down + hold
        n = int(total * FPS)
        for k in range(1, n + 1):
            tk = k / FPS
            w = window(np.array([tk]), down, down + hold, down)[0]
            p = x0 + (back - x0) * w
            self._key(self.t + tk, p[0], p[1], self.yaw, -depth * w, 0.45 * w)
        self.t += n / FPS

    def kick(self, side, height=0.45, reach=0.5, duration=0.9):
        """Kick forward with one foot while standing on the other."""
        prep, ret = 0.3, 0.25
        support = 1 - side
        x0 = self.xz.copy()
        sup_xz = self.feet[support][-1].xz
        shift = x0 + 0.45 * (sup_xz - x0)  # shift the weight over the support foot
        total = prep + duration + ret
        n = int(total * FPS)
        for k in range(1, n + 1):
            tk = k / FPS
            w = window(np.array([tk]), prep, prep + duration, prep)[0]
            p = x0 + (shift - x0) * w
            u = np.clip((tk - prep) / duration, 0, 1)
            self._key(self.t + tk, p[0], p[1], self.yaw, -0.03 * w, -0.15 * np.sin(np.pi * u))
        last = self.feet[side][-1]
        fwd = yaw_matrix(self.yaw) @ np.array([0.0, height, reach])
        via = np.array([last.xz[0] + fwd[0], ankle_height(side) + fwd[1], last.xz[1] + fwd[2]])
        t0 = self.t + prep
        last.t1 = t0
        self.feet[side].append(Swing(t0, t0 + duration, "kick", 0.0, via))
        self.feet[side].append(Plant(t0 + duration, np.inf, last.xz.copy(), last.yaw))
        self.t += n / FPS

    def side_steps(self, beats=4, beat=0.6, amplitude=0.25):
        """Dance-like side steps: the pelvis rocks left and right, one step per beat."""
        duration = beats * beat
        n = int(duration * FPS)
        tt = self.t + np.arange(1, n + 1) / FPS
        lat = amplitude * np.sin(np.pi * (tt - self.t) / beat) * window(tt, self.t + 0.2, self.t + duration - 0.2, 0.3)
        left = np.array([np.cos(self.yaw), -np.sin(self.yaw)])
        xz = self.xz + lat[:, None] * left
        bob = -0.04 * np.abs(np.sin(2 * np.pi * (tt - self.t) / beat))
        for k in range(n):
            self._key(tt[k], xz[k, 0], xz[k, 1], self.yaw, bob[k], 0.05, 0.12 * np.sin(np.pi * (tt[k] - self.t) / beat))
        end = self._plan_steps(self.t, self.t + duration, tt, xz, np.full(n, self.yaw), 2 * beat, 0.6, 0, lift=0.07)
        self.t += n / FPS
        self._hold_until(end)

    # ------------------------------------------------------------------ gestures (arms)
    def gesture(self, side, t0, t1, rel, pole, ramp=0.35, world=None):
        self.gestures.append(Gesture(side, t0, t1, ramp, rel, np.asarray(pole, dtype=np.float64), world))

    def wave(self, side, t0, t1, freq=None):
        """Wave with one hand: forearm up, hand going side to side."""
        freq = freq or self.rng.uniform(1.4, 2.4)
        sgn = 1.0 if side == 0 else -1.0
        amp = self.rng.uniform(0.08, 0.14)

        def rel(t):
            return np.stack([sgn * (0.28 + amp * np.sin(2 * np.pi * freq * (t - t0))),
                             0.30 + 0.02 * np.cos(4 * np.pi * freq * (t - t0)), np.full_like(t, 0.12)], -1)
        self.gesture(side, t0, t1, rel, [sgn * 1.0, -0.6, -0.2])

    def raise_arm(self, side, t0, t1, height=0.5):
        """Raise one arm above the head (height of the wrist above the shoulder, metres)."""
        sgn = 1.0 if side == 0 else -1.0
        self.gesture(side, t0, t1, lambda t: np.tile([sgn * 0.12, height, 0.08], (len(t), 1)), [sgn * 1.0, 0.0, -0.3])

    def reach(self, side, target, t0, t1):
        """Reach for (and hold at) a global ``target`` position with one hand."""
        sgn = 1.0 if side == 0 else -1.0
        self.gesture(side, t0, t1, lambda t: np.tile([sgn * 0.1, -0.2, 0.35], (len(t), 1)),
                     [sgn * 0.7, -0.7, -0.1], ramp=0.5, world=np.asarray(target, dtype=np.float64))

    def dance_arms(self, t0, t1, beat):
        for side in (0, 1):
            sgn = 1.0 if side == 0 else -1.0

            def rel(t, sgn=sgn, side=side):
                ph = np.pi * (t - t0) / beat + side * np.pi
                return np.stack([sgn * (0.32 + 0.08 * np.sin(ph)), 0.05 + 0.28 * np.sin(ph), np.full_like(t, 0.18)], -1)
            self.gesture(side, t0, t1, rel, [sgn * 1.0, -0.5, -0.3])

    # ------------------------------------------------------------------ rendering
    def stand_height(self) -> float:
        """Pelvis height of this actor standing upright."""
        return ankle_height(0) + self.stand_ratio * rig.LEG_REACH[0] + HIP_DROP

    def build(self) -> np.ndarray:
        """Render the timeline to global joints ``(N, 22, 3)`` at 20 fps (N = duration * 20 + 1)."""
        keys = np.array(self.root_keys)
        n = int(round(self.t * FPS)) + 1
        tt = np.arange(n) / FPS
        cols = [np.interp(tt, keys[:, 0], keys[:, i]) for i in range(1, 8)]
        x, z, yaw, height, lean, bend, twist = cols
        lean = gaussian_filter1d(lean, 2.0, mode="nearest") + self.posture
        ankles, fyaw, fpitch, planted = self._feet(tt)
        root_xz = np.stack([x, z], -1)
        hips = rig.hip_positions(np.stack([x, np.zeros(n), z], -1), yaw)
        # the highest pelvis that keeps every planted ankle within 98.5 % of the leg's reach (a swinging
        # foot may fall short of its target for a moment: it is in the air)
        limit = np.full(n, np.inf)
        for side in (0, 1):
            horiz2 = ((hips[:, side, [0, 2]] - ankles[:, side, [0, 2]]) ** 2).sum(-1)
            reach = 0.985 * rig.LEG_REACH[side]
            lim = ankles[:, side, 1] + np.sqrt(np.maximum(reach ** 2 - horiz2, 0.0)) + HIP_DROP
            limit = np.minimum(limit, np.where(planted[:, side], lim, np.inf))
        want = self.stand_height() + gaussian_filter1d(height, 1.0, mode="nearest")
        capped = np.minimum(want, limit - 0.004)
        y = np.minimum(gaussian_filter1d(capped, 1.5, mode="nearest"), limit)
        wrist_rel, pole, world, weight = self._arms(tt, ankles, yaw)
        controls = rig.RigControls(
            root=np.stack([root_xz[:, 0], y, root_xz[:, 1]], -1), yaw=yaw, lean=lean, side_bend=bend,
            twist=twist, ankle=ankles, foot_yaw=fyaw, foot_pitch=fpitch, wrist_rel=wrist_rel,
            wrist_world=world, world_weight=weight, elbow_pole=pole)
        return rig.pose(controls)

    def _feet(self, tt):
        """Ankle targets ``(n, 2, 3)``, foot yaw and pitch ``(n, 2)``, and a flag ``(n, 2)`` that is True where
        the ankle must be reached exactly (planted, or about to leave or touch the floor).

        A plant that ends in a step rolls onto its toe over its last ``ROLL`` seconds (heel off): the toe
        joint stays exactly where it is while the ankle rises, which lets the trailing leg reach further.
        """
        n = len(tt)
        ankles = np.zeros((n, 2, 3))
        fyaw = np.zeros((n, 2))
        fpitch = np.full((n, 2), STANCE_PITCH)
        planted = np.zeros((n, 2), dtype=bool)
        for side in (0, 1):
            events = self.feet[side]
            h0 = ankle_height(side)
            lf = rig.L[rig.LEG_IDS[side][3]]
            start_state = {}  # swing index -> (ankle at lift-off, pitch at lift-off)
            for i, ev in enumerate(events):
                if isinstance(ev, Plant):
                    rolls = i + 1 < len(events) and events[i + 1].kind == "step"
                    roll = min(ROLL, 0.45 * (ev.t1 - ev.t0)) if rolls else 0.0
                    base = np.array([ev.xz[0], h0, ev.xz[1]])
                    toe = base + lf * _foot_dir(ev.yaw, STANCE_PITCH)

                    def state(t, ev=ev, base=base, toe=toe, roll=roll):
                        u = smoothstep((t - (ev.t1 - roll)) / max(roll, 1e-6)) if roll > 0 else np.zeros_like(t)
                        p = STANCE_PITCH + ROLL_PITCH * u
                        ank = np.where(u[:, None] > 0, toe - lf * _foot_dir(ev.yaw, p), base)
                        return ank, p
                    m = (tt >= ev.t0) & (tt < ev.t1)
                    if m.any():
                        ankles[m, side], fpitch[m, side] = state(tt[m])
                        fyaw[m, side] = ev.yaw
                        planted[m, side] = True
                    if i + 1 < len(events):
                        a, p = state(np.array([ev.t1]))
                        start_state[i + 1] = (a[0], float(p[0]))
                    continue
                m = (tt >= ev.t0) & (tt < ev.t1)
                if not m.any():
                    continue
                a, b = events[i - 1], events[i + 1]
                a_ank, a_pitch = start_state[i]
                b_ank = np.array([b.xz[0], h0, b.xz[1]])
                phi = (tt[m] - ev.t0) / (ev.t1 - ev.t0)
                dy = np.angle(np.exp(1j * (b.yaw - a.yaw)))
                if ev.kind == "kick":
                    # up first, then out: the toe leaves the floor before it moves forward
                    up = np.sin(np.pi * phi) ** 0.6
                    out = np.sin(np.pi * phi) ** 2.5
                    ankles[m, side] = a_ank + out[:, None] * (ev.via - a_ank)
                    ankles[m, side, 1] = a_ank[1] + np.maximum(up * 0.12, out * (ev.via[1] - a_ank[1]))
                    fyaw[m, side] = a.yaw
                    fpitch[m, side] = STANCE_PITCH - 1.1 * out
                    continue
                delay = 0.12 if ev.kind == "step" else 0.0
                s = smoothstep((phi - delay) / (1 - 2 * delay))
                # near lift-off and touch-down the foot must be reachable too, or the leg would fall short
                # of its target just before landing and the toe would jump onto its plant
                near_floor = np.zeros(n, dtype=bool)
                near_floor[m] = (phi < 0.2) | (phi > 0.75)
                planted[:, side] |= near_floor
                lift = np.sin(np.pi * phi)
                ankles[m, side] = a_ank + s[:, None] * (b_ank - a_ank)
                if ev.kind == "jump":
                    ankles[m, side, 1] += 4 * ev.lift * phi * (1 - phi) * 0.9
                    fpitch[m, side] = STANCE_PITCH + 0.25 * lift
                else:
                    ankles[m, side, 1] += ev.lift * lift
                    # the foot turns only once it is moving (s), not as it lifts: a toe that is still
                    # near the floor must not sweep forward
                    pitch0 = a_pitch + (STANCE_PITCH - a_pitch) * s
                    turn = np.sin(np.pi * s)
                    fpitch[m, side] = pitch0 * (1 - turn) - 0.1 * turn
                fyaw[m, side] = a.yaw + s * dy
        return ankles, fyaw, fpitch, planted

    def _arms(self, tt, ankles, yaw):
        n = len(tt)
        fwd = np.stack([np.sin(yaw), np.cos(yaw)], -1)
        # arm swing follows the legs: an arm goes forward as the opposite foot does
        lead = ((ankles[:, 1, [0, 2]] - ankles[:, 0, [0, 2]]) * fwd).sum(-1)  # > 0: right foot ahead
        swing = self.arm_swing * np.tanh(lead / 0.35)
        swing = gaussian_filter1d(swing, 1.5, mode="nearest")
        rel = np.zeros((n, 2, 3))
        pole = np.zeros((n, 2, 3))
        for side, sgn in ((0, 1.0), (1, -1.0)):
            a = swing if side == 0 else -swing
            rel[:, side] = np.stack([np.full(n, sgn * 0.05), -0.49 * np.cos(a), 0.49 * np.sin(a) + 0.02], -1)
            pole[:, side] = [sgn * 0.3, 0.0, -1.0]
        world = np.zeros((n, 2, 3))
        weight = np.zeros((n, 2))
        for g in self.gestures:
            w = window(tt, g.t0, g.t1, g.ramp)[:, None]
            if g.world is not None:
                world[:, g.side] = g.world
                weight[:, g.side] = np.maximum(weight[:, g.side], w[:, 0])
            rel[:, g.side] = (1 - w) * rel[:, g.side] + w * g.rel(tt)
            pole[:, g.side] = (1 - w) * pole[:, g.side] + w * g.pole
        return rel, pole, world, weight
