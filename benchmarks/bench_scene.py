"""Scene chaining: A* speed, and the checks of a four-point chain through the furnished room (JSON).

    python benchmarks/bench_scene.py                 # A* timings and the full chain (several minutes on 2 cores)
    python benchmarks/bench_scene.py --astar-only
    python benchmarks/bench_scene.py --steps 60 --out results/chain.npz
"""
import argparse
import time

import numpy as np
import torch

from humous_lite.weights import zoo
from benchlib import emit
from humous_lite.sampling.refine import RefineConfig
from humous_lite.scene import astar, chain, default_action_points, floor_occupancy, furnished_room, plan_chain


def astar_timings(repeats: int = 5) -> dict:
    rng = np.random.default_rng(0)
    out = {}
    room = floor_occupancy(furnished_room(), cell=0.04, bounds=((-4.1, -3.1), (3.9, 4.9)))  # 200 x 200 cells
    cases = {"furnished_room_200x200": (room.blocked, tuple(room.cell_of([3.0, 2.0])), tuple(room.cell_of([-3.0, -1.3])))}
    b = rng.random((200, 200)) < 0.25
    b[:3, :3] = b[-3:, -3:] = False
    cases["random_25pct_200x200"] = (b, (0, 0), (199, 199))
    w = np.zeros((200, 200), dtype=bool)
    for k, col in enumerate(range(20, 200, 40)):  # walls with gaps at alternate ends: A* expands most cells
        w[col, :190] = True if k % 2 == 0 else False
        if k % 2:
            w[col, 10:] = True
    cases["serpentine_200x200"] = (w, (0, 0), (199, 199))
    for name, (grid, s, g) in cases.items():
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            _, cost = astar(grid, s, g)
            times.append(time.perf_counter() - t)
        out[name] = {"seconds_median": round(float(np.median(times)), 4), "seconds_max": round(max(times), 4),
                     "cost_cells": round(cost, 2), "blocked_fraction": round(float(grid.mean()), 3)}
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--astar-only", action="store_true")
    ap.add_argument("--model", default="spatial_cycle")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--transition-steps", type=int, default=100)
    ap.add_argument("--skate-weight", type=float, default=None)
    ap.add_argument("--q", type=int, default=20)
    ap.add_argument("--j", type=int, default=40)
    ap.add_argument("--joined-actions", action="store_true", help="one 'walks ... and then <action>' segment per action point")
    ap.add_argument("--out", default=None, help="save the chained joints and the plan's path (.npz)")
    args = ap.parse_args()
    result = {"threads": torch.get_num_threads(), "astar": astar_timings()}
    if not args.astar_only:
        model = zoo.load_spec(args.model)
        occ = floor_occupancy(furnished_room(), cell=0.05)
        start, points = default_action_points()
        t = time.perf_counter()
        plan = plan_chain(occ, start, points, split_actions=not args.joined_actions)
        plan_s = time.perf_counter() - t
        extra = {} if args.skate_weight is None else {"skate_weight": args.skate_weight}
        # a quarter of the iterations as warm-up, as the notebooks do (the default's 50 is for 400)
        cfg = RefineConfig(steps=args.steps, warmup=max(args.steps // 4, 1), **extra)
        tcfg = RefineConfig(steps=args.transition_steps, warmup=max(args.transition_steps // 4, 1), **extra)
        res = chain(model, plan, cfg, q=args.q, j=args.j, transition_config=tcfg, progress=False)
        rep = res.report(plan)
        result["chain"] = {"model": args.model, "action_points": len(points), "segments": len(plan.segments),
                           "split_actions": not args.joined_actions, "captions": [s.caption for s in plan.segments],
                           "segment_frames": [s.length for s in plan.segments], "plan_seconds": round(plan_s, 3),
                           "refine_steps": args.steps, "transition_steps": args.transition_steps,
                           "config": cfg.to_dict(), **rep,
                           "checks": {"root_never_in_obstacle": rep["root_frames_in_obstacles"] == 0,
                                      "actions_within_10cm": bool(max(rep["action_reach_m"]) <= 0.10),
                                      "junction_ratio_at_most_1.5": bool(max(rep["junction_step_ratio"]) <= 1.5),
                                      "foot_skating_below_0.1": bool(rep["foot_skating"] < 0.1)}}
        if args.out:
            np.savez_compressed(args.out, joints=res.joints, path=plan.path,
                                **{f"segment_{k}": s["joints"] for k, s in enumerate(res.segments)})
    emit(result)


if __name__ == "__main__":
    main()
