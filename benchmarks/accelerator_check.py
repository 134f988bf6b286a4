"""The accelerator check: one command that answers, on a GPU, what a 2-core CPU cannot.

    python benchmarks/accelerator_check.py --device cuda --out DIR       # under 8 minutes on one GPU
    python benchmarks/accelerator_check.py --smoke --out DIR             # seconds on a CPU: every step, tiny budgets
    python benchmarks/accelerator_check.py --step-time mdm_t2m spatial_cycle   # seconds per training step here

1. Trains ``spatial_cycle`` from the frozen shipped ``mdm_t2m`` with its recipe (``weights.recipes``) on the
   synthetic set, for as many steps as a short timed run says fit in ``--train-minutes``, and never fewer
   than ``--min-steps`` (ten times the shipped 2,400): the schedule is set for that count before it starts.
2. Runs the branch-alone screening set of ``bench_control.py`` (its documented base command) on the
   text-only model and the new branch: does the branch alone reach about 30 % below text only?
3. Samples and refines one batch of the new branch on the device, and once on the CPU from the same seeds
   (the largest difference says whether a seed gives the same motion on both).
4. Times one full-profile evaluation chunk (``ours``, 12 cases) on the device.

It writes the record ``benchlib.emit`` prints into ``DIR/accelerator_check.json`` (and the trained
checkpoint beside it); nothing else is written.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import inspect
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from benchlib import emit, test_batch
from humous_lite.data.hints import make_hints
from humous_lite.data.spec import resolve_data
from humous_lite.evaluation.cluster import check_device
from humous_lite.evaluation.generation import generate_chunk
from humous_lite.evaluation.methods import METHODS
from humous_lite.evaluation.protocol import PROFILES, chunks, load_cases
from humous_lite.paths import REPO
from humous_lite.sampling.refine import refine
from humous_lite.train import train
from humous_lite.weights import recipes, zoo

RECORD = "accelerator_check.json"
#: the screening set of docs/experiments.md ("The screening set"), less the models, which this check names
SCREENING = ["--samples", "16", "--steps", "10", "--seed", "77", "--settings", "pelvis", "left_foot", "right_wrist",
             "--densities", "1", "5", "100", "--no-overhead"]
SMOKE_SCREENING = ["--samples", "2", "--steps", "2", "--seed", "77", "--settings", "pelvis", "--densities", "1",
                   "--no-overhead"]


def _train(config, model_config, device: str, **kwargs) -> dict:
    """``train`` on ``device``; a clear stop where this checkout's ``train`` has no ``device`` argument yet."""
    if "device" in inspect.signature(train).parameters:
        return train(config, model_config, device=device, **kwargs)
    if device != "cpu":
        raise SystemExit(f"accelerator_check: humous_lite.train.train has no device= argument in this checkout, so it "
                         f"cannot train on {device!r}; update the checkout (or run with --device cpu)")
    return train(config, model_config, **kwargs)


def seconds_per_step(history: list[dict], batch: int) -> float:
    """Seconds per training step between the first and the last logged step (``samples_per_s`` in the
    history is cumulative from the run's start, so the first log point's setup drops out)."""
    (s0, r0), (s1, r1) = [(h["step"], h["samples_per_s"]) for h in (history[0], history[-1])]
    if s1 <= s0:
        raise ValueError(f"history: expected two log points, got steps {s0} and {s1}")
    return (s1 * batch / r1 - s0 * batch / r0) / (s1 - s0)


def step_time(name: str, profile: str, device: str, steps: int) -> dict:
    """Seconds per training step of recipe ``name`` in ``profile`` on ``device``, from a run of ``steps``
    steps (nothing is written; its schedule is that of a long run, so the warm-up's rates are the recipe's)."""
    cfg, mcfg = recipes.recipe(name, profile)
    t = time.perf_counter()
    probe = _train(dataclasses.replace(cfg, steps=10 ** 6, log_every=max(steps // 4, 1)), mcfg, device,
                   stop_after=steps, progress=False)
    return {"recipe": name, "profile": profile, "device": device, "batch": cfg.batch_size, "steps": steps,
            "seconds_per_step": round(seconds_per_step(probe["history"], cfg.batch_size), 4),
            "seconds": round(time.perf_counter() - t, 1)}


def train_branch(args, out: Path) -> dict:
    profile = "smoke" if args.smoke else "full"
    cfg, mcfg = recipes.recipe("spatial_cycle", profile)
    calibration = step_time("spatial_cycle", profile, args.device, 6 if args.smoke else 120)
    per_step, calibration_seconds = calibration["seconds_per_step"], calibration["seconds"]
    fit = int(args.train_minutes * 60 / per_step)
    steps = max(fit, args.min_steps)
    cfg = dataclasses.replace(cfg, steps=steps, log_every=max(steps // 100, 1))
    path = out / "spatial_cycle.pt"
    t = time.perf_counter()
    payload = _train(cfg, mcfg, args.device, out=path, progress=not args.smoke, save_every=max(steps // 4, 1))
    seconds = time.perf_counter() - t
    return {"steps": steps, "shipped_steps": recipes.SPATIAL_STEPS, "times_shipped": round(steps / recipes.SPATIAL_STEPS, 2),
            "steps_that_fit": fit, "train_minutes_asked": args.train_minutes,
            "seconds_per_step_calibrated": round(per_step, 5), "calibration_seconds": round(calibration_seconds, 1),
            "seconds": round(seconds, 1), "seconds_per_step": round(seconds / steps, 5),
            "final_loss": payload["history"][-1]["loss"], "final_cycle_loss": payload["history"][-1].get("cycle_loss"),
            "checkpoint": str(path), "recipe": cfg.to_dict()}


def screening(args, checkpoint: Path) -> dict:
    """``bench_control.py``'s screening set on the text-only model and the new branch (in its own process:
    the benchmark samples on the CPU), its JSON parsed."""
    cmd = [sys.executable, str(Path(__file__).with_name("bench_control.py")),
           *(SMOKE_SCREENING if args.smoke else SCREENING), "--models", "mdm_t2m", str(checkpoint)]
    env = {**os.environ, "TQDM_DISABLE": "1", "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    t = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO)
    if run.returncode:
        raise SystemExit(f"accelerator_check: the screening set failed ({' '.join(cmd)}):\n{run.stderr[-2000:]}")
    record = json.loads(run.stdout[run.stdout.index("{"):])
    reduction = record[f"{checkpoint}_vs_mdm_t2m_avg_err_reduction"]
    return {"command": " ".join(cmd[1:]), "seconds": round(time.perf_counter() - t, 1),
            "avg_err": {"mdm_t2m": record["summary"]["mdm_t2m"]["avg_err"], "trained": record["summary"][str(checkpoint)]["avg_err"]},
            "trained_vs_mdm_t2m_avg_err_reduction": reduction,
            "about_30_percent_below_text_only": bool(reduction["gain"] >= 0.25),
            "per_joint_avg_err": {k: record["summary"][k]["per_joint_avg_err"] for k in ("mdm_t2m", str(checkpoint))}}


def _sync(device: str):
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _sample_refine(model, tb, hint, config, where: str) -> tuple[torch.Tensor, torch.Tensor, float, float]:
    """Joints of a DDIM sample and of its refinement on ``where``, back on the CPU, and the seconds of each."""
    if where != "cpu":
        model = model.to(where)  # the inputs stay on the CPU: the samplers check them there and move them
    _sync(where)
    t = time.perf_counter()
    _, joints = model.sample(tb.captions, tb.lengths, steps=config.ddim_steps, cfg_scale=config.cfg_scale, seed=0, hint=hint)
    _sync(where)
    t_sample, t = time.perf_counter() - t, time.perf_counter()
    refined = refine(model, tb.captions, tb.lengths, hint, config, progress=False).joints
    _sync(where)
    return joints.cpu(), refined.cpu(), t_sample, time.perf_counter() - t


def sample_and_refine(args, checkpoint: Path) -> dict:
    """One batch of the new branch on the device, sampled (DDIM-10) and refined (the full profile's
    refinement, every sample every iteration); then the sample and two refinement iterations on the device
    and on the CPU from the same seeds, and their largest difference."""
    batch = 2 if args.smoke else 12
    tb = test_batch(recipes.recipe("spatial_cycle", "smoke" if args.smoke else "full")[0].data, batch)
    hint = make_hints(tb.joints, tb.lengths, joint=0, density=25, generator=torch.Generator().manual_seed(0))
    config = dataclasses.replace(PROFILES["smoke" if args.smoke else "full"].refine, stop_below=0.0)
    _, _, t_sample, t_refine = _sample_refine(zoo.load(path=checkpoint), tb, hint, config, args.device)
    out = {"batch": len(tb.captions), "frames": int(tb.lengths.max()), "refine_steps": config.steps,
           "sample_seconds": round(t_sample, 3), "refine_seconds": round(t_refine, 2),
           "sample_iterations_per_s": round(len(tb.captions) * config.steps / t_refine, 2)}
    short = dataclasses.replace(config, steps=2, warmup=1)
    here = _sample_refine(zoo.load(path=checkpoint), tb, hint, short, args.device)
    cpu = _sample_refine(zoo.load(path=checkpoint), tb, hint, short, "cpu")  # on the CPU too: a second, independent run
    out["device_vs_cpu_max_abs_difference_m"] = {"sample": float((here[0] - cpu[0]).abs().max()),
                                                 "refined_2_iterations": float((here[1] - cpu[1]).abs().max())}
    return out


def evaluation_chunk(args) -> dict:
    """Seconds of one chunk of the full profile (``ours``: inversion and refinement of 12 cases), the
    chunk nearest the profile's median length, on the device."""
    profile = PROFILES["smoke" if args.smoke else "full"]
    data = zoo.load_evaluator().meta["train_config"]["data"]
    cases = load_cases(profile, data)
    groups = chunks(cases, profile.chunk)
    idx = groups[len(groups) // 2]
    t = time.perf_counter()
    joints, seconds, _ = generate_chunk("ours", [cases["caption"][i] for i in idx], cases["length"][idx], cases["hint"][idx],
                                     profile.refine, [cases["seed"][i] for i in idx], device=args.device)
    refining = sum(METHODS[m][1] == "refine" for m in profile.methods)
    return {"profile": profile.name, "method": "ours", "cases": len(idx), "frames": int(cases["length"][idx].max()),
            "iterations": profile.refine.steps, "seconds": round(seconds, 2), "wall_seconds": round(time.perf_counter() - t, 2),
            "finite": bool(np.isfinite(joints).all()),
            # every refining method costs about what ``ours`` does: the whole profile's refinement, if chunks ran one by one
            "profile_cases": len(cases["caption"]), "refining_methods": refining,
            "profile_minutes_if_every_chunk_took_this": round(seconds * refining * len(groups) / 60, 1)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="a folder for the record and the trained checkpoint (required but with --step-time)")
    ap.add_argument("--device", default=None, help="cpu, cuda, cuda:N or mps (default: cuda, or cpu with --smoke)")
    ap.add_argument("--train-minutes", type=float, default=5.0, help="the training's time budget (default 5)")
    ap.add_argument("--min-steps", type=int, default=None, help="at least this many steps (default 10x the shipped 2,400)")
    ap.add_argument("--smoke", action="store_true", help="tiny budgets on the data stub: that every step runs, on a CPU")
    ap.add_argument("--step-time", nargs="+", default=None, metavar="NAME",
                    help="only the seconds per training step of these recipes (full profile) on --device, as JSON")
    ap.add_argument("--steps", type=int, default=40, help="with --step-time: steps timed per recipe (default 40)")
    args = ap.parse_args(argv)
    args.device = check_device(args.device or ("cpu" if args.smoke or args.step_time else "cuda"), "--device")
    if args.step_time:
        unknown = [n for n in args.step_time if n not in recipes.RECIPES]
        if unknown or args.steps < 8:
            ap.error(f"--step-time / --steps: expected recipes from {', '.join(sorted(recipes.RECIPES))} and >= 8 steps, "
                     f"got {unknown or args.step_time} and {args.steps}")
        emit({"step_time": [step_time(n, "full", args.device, args.steps) for n in args.step_time]})
        return None
    if args.min_steps is None:
        args.min_steps = 4 if args.smoke else 10 * recipes.SPATIAL_STEPS
    if args.min_steps < 1 or not 0 < args.train_minutes < 60:
        ap.error(f"--min-steps: expected >= 1 and --train-minutes in (0, 60), got {args.min_steps} and {args.train_minutes}")
    if args.smoke:
        args.train_minutes = min(args.train_minutes, 0.05)
    if args.out is None:
        ap.error("--out: expected a folder for the record and the trained checkpoint, got none")
    out = Path(args.out)
    if out.is_file():
        ap.error(f"--out: expected a folder, got {args.out!r}, which is a file")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    t = time.perf_counter()
    resolve_data(recipes.recipe("spatial_cycle", "smoke" if args.smoke else "full")[0].data)  # built once, not timed below
    result = {"device": args.device, "device_name": torch.cuda.get_device_name(args.device) if args.device.startswith("cuda")
              else args.device, "smoke": args.smoke, "data_seconds": round(time.perf_counter() - t, 1)}
    result["training"] = train_branch(args, out)
    result["screening"] = screening(args, Path(result["training"]["checkpoint"]))
    result["sample_and_refine"] = sample_and_refine(args, Path(result["training"]["checkpoint"]))
    result["evaluation_chunk"] = evaluation_chunk(args)
    result["seconds"] = round(time.perf_counter() - t0, 1)
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        emit(result)
    (out / RECORD).write_text(text.getvalue())
    print(text.getvalue(), end="")
    return result


if __name__ == "__main__":
    main()
