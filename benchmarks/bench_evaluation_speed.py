"""Where the evaluation's time goes: the refinement's throughput and how far it is from the machine's rate.

    python benchmarks/bench_evaluation_speed.py                       # every setting below, as JSON
    python benchmarks/bench_evaluation_speed.py --frames 64 --batch 12 --iters 2
    python benchmarks/bench_evaluation_speed.py --frames 64 --batch 12 --parts   # what an iteration is made of
    python benchmarks/bench_evaluation_speed.py --frames 64 --compile            # eager against torch.compile

For each (clip length, batch): sample-iterations per second of ``refine`` with the full profile's
refinement (classifier-free guided DDIM-10 through the spatial model, the reward, the regulariser, the
foot term, Adam), with early stopping off so every sample runs every iteration; the floating-point
operations of one iteration counted by ``torch.utils.flop_counter`` (forward and backward); the achieved
GFLOP/s and its fraction of the best of several float32 matmul trials measured in the same process (the
matmul rate itself swings between processes on this machine, hence the best). ``--layouts`` compares one
process with two threads against two single-thread processes side by side (total throughput).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from humous_lite.weights import zoo
from benchlib import emit, test_batch
from humous_lite.data.hints import make_hints
from humous_lite.workshop.doctor import matmul_gflops
from humous_lite.evaluation.protocol import PROFILES
from humous_lite.sampling.refine import initial_noise, refine


def cases(model, frames: int, batch: int):
    """``batch`` test captions at ``frames`` frames with pelvis hints (25 %) from test motions at least that long."""
    tb = test_batch(model.meta["train_config"]["data"], 10_000)
    keep = [i for i in range(len(tb.captions)) if tb.lengths[i] >= frames][:batch]
    keep = (keep * batch)[:batch]
    lengths = torch.full((batch,), frames)
    hint = make_hints(tb.joints[keep][:, :frames], lengths, joint=0, density=25, generator=torch.Generator().manual_seed(0))
    return [tb.captions[i] for i in keep], lengths, hint


def _loop_seconds(model, captions, lengths, hint, config, z0, iters: int) -> float:
    """Seconds of ``iters`` iterations of the loop alone: a run of ``iters + 1`` less a run of 1, so that the
    final no-grad chain that turns the optimised noise into motions (once per run) is not counted."""
    times = []
    for steps in (iters + 1, 1):
        t = time.perf_counter()
        refine(model, captions, lengths, hint, dataclasses.replace(config, steps=steps), z_init=z0, progress=False)
        times.append(time.perf_counter() - t)
    return times[0] - times[1]


def measure(frames: int, batch: int, iters: int) -> dict:
    model = zoo.load("spatial_cycle")
    config = dataclasses.replace(PROFILES["full"].refine, warmup=1, stop_below=0.0)
    captions, lengths, hint = cases(model, frames, batch)
    t = time.perf_counter()
    z0 = initial_noise(model, captions, lengths, hint, config, True)
    inversion = time.perf_counter() - t
    refine(model, captions[:1], lengths[:1], hint[:1], dataclasses.replace(config, steps=1), z_init=z0[:1], progress=False)  # warm-up
    flops = []
    for steps in (2, 1):  # one iteration's operations: two less one (the final chain counted once in each)
        with FlopCounterMode(display=False) as fc:
            refine(model, captions, lengths, hint, dataclasses.replace(config, steps=steps), z_init=z0, progress=False)
        flops.append(fc.get_total_flops())
    flops_per_iteration = flops[0] - flops[1]
    seconds = _loop_seconds(model, captions, lengths, hint, config, z0, iters)
    rate = max(matmul_gflops() for _ in range(3))
    achieved = flops_per_iteration * iters / seconds / 1e9
    return {"frames": frames, "batch": batch, "iters": iters, "threads": torch.get_num_threads(),
            "seconds": round(seconds, 2), "sample_iterations_per_s": round(batch * iters / seconds, 3),
            "inversion_seconds_per_sample": round(inversion / batch, 3),
            "gflop_per_sample_iteration": round(flops_per_iteration / batch / 1e9, 3),
            "achieved_gflops": round(achieved, 1), "matmul_gflops_best": round(rate, 1),
            "fraction_of_matmul": round(achieved / rate, 3)}


#: what one refinement iteration is made of: each variant leaves one part out (or halves it)
PARTS = {"shipped": {}, "one_cfg_pass (cfg_scale 1)": {"cfg_scale": 1.0}, "no_regulariser": {"regularizer": "none"},
         "no_foot_term": {"skate_weight": 0.0}, "ddim_5_steps": {"ddim_steps": 5}}


def parts(frames: int, batch: int, iters: int) -> dict:
    """Seconds per sample-iteration of the full profile's refinement loop with each of :data:`PARTS` changed,
    from the same start (early stopping off): what each part of an iteration costs."""
    model = zoo.load("spatial_cycle")
    base = dataclasses.replace(PROFILES["full"].refine, warmup=1, stop_below=0.0)
    captions, lengths, hint = cases(model, frames, batch)
    z0 = initial_noise(model, captions, lengths, hint, base, True)
    refine(model, captions[:1], lengths[:1], hint[:1], dataclasses.replace(base, steps=1), z_init=z0[:1], progress=False)  # warm-up
    out = {name: round(_loop_seconds(model, captions, lengths, hint, dataclasses.replace(base, **change), z0, iters)
                       / (batch * iters), 4) for name, change in PARTS.items()}
    t = time.perf_counter()
    initial_noise(model, captions, lengths, hint, base, True)
    out["inversion (once per case and method)"] = round((time.perf_counter() - t) / batch, 4)
    return {"frames": frames, "batch": batch, "iters": iters, "threads": torch.get_num_threads(),
            "seconds_per_sample_iteration": out}


#: the largest difference (m) from eager at which compiled kernels could be the default
COMPILE_TOLERANCE = 1e-5


def _compiled():
    """A fresh ``spatial_cycle`` whose network runs through ``torch.compile`` (inductor on a CPU)."""
    model = zoo.load("spatial_cycle")
    model.model.compile()
    return model


def compile_setting(frames: int, batch: int, iters: int) -> dict:
    """Eager against compiled at one (clip length, batch): the first call's seconds (the compilation, in
    the compiled model), the loop's seconds per sample-iteration, and the largest difference of the
    refined joints from the same start."""
    eager = zoo.load("spatial_cycle")
    config = dataclasses.replace(PROFILES["full"].refine, warmup=1, stop_below=0.0)
    captions, lengths, hint = cases(eager, frames, batch)
    z0 = initial_noise(eager, captions, lengths, hint, config, True)
    out, joints = {"frames": frames, "batch": batch, "iters": iters, "threads": torch.get_num_threads()}, {}
    for name, model in (("eager", eager), ("compiled", _compiled())):
        t = time.perf_counter()
        refine(model, captions, lengths, hint, dataclasses.replace(config, steps=1), z_init=z0, progress=False)
        first = time.perf_counter() - t
        seconds = _loop_seconds(model, captions, lengths, hint, config, z0, iters)
        joints[name] = refine(model, captions, lengths, hint, dataclasses.replace(config, steps=iters), z_init=z0,
                              progress=False).joints
        out[name] = {"first_call_seconds": round(first, 2), "seconds_per_sample_iteration": round(seconds / (batch * iters), 4)}
    out["speedup"] = round(out["eager"]["seconds_per_sample_iteration"] / out["compiled"]["seconds_per_sample_iteration"], 3)
    out["max_abs_difference_m"] = float((joints["eager"] - joints["compiled"]).abs().max())
    return out


def compile_chunk() -> dict:
    """One full-profile evaluation chunk (``ours``, the chunk of the shortest clips: the one whose time the
    compilation weighs most on; early stopping on as in the evaluation), eager and compiled in this process,
    each from a fresh model: seconds, compilation included, and the largest difference of the joints."""
    from humous_lite.evaluation import methods
    from humous_lite.evaluation.generation import generate_chunk
    from humous_lite.evaluation.protocol import chunks, load_cases
    profile = PROFILES["full"]
    cs = load_cases(profile, zoo.load_evaluator().meta["train_config"]["data"])
    idx = chunks(cs, profile.chunk)[0]
    args = ("ours", [cs["caption"][i] for i in idx], cs["length"][idx], cs["hint"][idx], profile.refine,
            [cs["seed"][i] for i in idx])
    out, joints = {"cases": len(idx), "frames": int(cs["length"][idx].max()), "iterations": profile.refine.steps}, {}
    for name, flag in (("eager", False), ("compiled", True)):
        methods._model.cache_clear()  # each from a fresh load: the compiled run pays its compilation here
        t = time.perf_counter()
        joints[name] = generate_chunk(*args, compile=flag)[0]
        out[f"{name}_seconds"] = round(time.perf_counter() - t, 1)
    out["speedup"] = round(out["eager_seconds"] / out["compiled_seconds"], 3)
    out["max_abs_difference_m"] = float(abs(joints["eager"] - joints["compiled"]).max())
    out["compile_pays"] = bool(out["speedup"] > 1 and out["max_abs_difference_m"] <= COMPILE_TOLERANCE)
    return out


def layouts(frames: int, batch: int, iters: int) -> dict:
    """Total throughput of one 2-thread process against two 1-thread processes (each with the batch)."""
    def run(threads: int, n: int) -> list[dict]:
        cmd = [sys.executable, __file__, "--frames", str(frames), "--batch", str(batch), "--iters", str(iters), "--worker"]
        env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
        procs = [subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, text=True) for _ in range(n)]
        return [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    one = run(2, 1)
    two = run(1, 2)
    return {"one_process_two_threads": one[0]["sample_iterations_per_s"],
            "two_processes_one_thread": round(sum(r["sample_iterations_per_s"] for r in two), 3),
            "runs": {"2x1": two, "1x2": one}}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, nargs="+", default=[64, 96])
    ap.add_argument("--batch", type=int, nargs="+", default=[12, 32])
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--layouts", action="store_true", help="also compare thread layouts (at the first frames and batch)")
    ap.add_argument("--parts", action="store_true", help="only the cost of each part of an iteration (at the first frames and batch)")
    ap.add_argument("--compile", action="store_true", help="only eager against torch.compile: each (frames, batch) and "
                    "one full-profile chunk")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(measure(args.frames[0], args.batch[0], args.iters)))
        return
    if args.parts:
        emit({"parts": parts(args.frames[0], args.batch[0], args.iters)})
        return
    if args.compile:
        emit({"compile": {"settings": [compile_setting(f, b, args.iters) for f in args.frames for b in args.batch],
                          "chunk": compile_chunk(), "tolerance_m": COMPILE_TOLERANCE}})
        return
    out = {"settings": [measure(f, b, args.iters) for f in args.frames for b in args.batch]}
    if args.layouts:
        out["layouts"] = layouts(args.frames[0], args.batch[0], args.iters)
    emit(out)


if __name__ == "__main__":
    main()
