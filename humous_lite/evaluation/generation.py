"""Generation with its cache: every (method, chunk) is generated once and stored with a fingerprint of
what decides it, so that an interrupted run resumes and a changed setting regenerates only what it changes."""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from ..atomic import atomic_path
from .cluster import check_device
from .methods import METHODS, UserCheckpoint, _model, generate
from ..paths import PACKAGE
from ..sampling.refine import refine
from .protocol import Profile, chunks

#: the sources and files that decide what a method generates (hashed into every chunk's fingerprint)
GENERATING_CODE = ("sampling/refine.py", "evaluation/methods.py", "diffusion.py", "sampling/guidance.py", "sampling/omnicontrol.py",
                   "representation.py", "sampling/pipeline.py", "weights/io.py", "weights/zoo.py", "losses.py", "skeleton.py",
                   "schedules.py", "sampling/foot_guidance.py", "seeding.py", "text.py", "models/mdm.py", "models/controlnet.py",
                   "data/hints.py", "evaluation/protocol.py", "evaluation/generation.py", "weights/checkpoints/manifest.json",
                   "sampling/setup.py", "representation_abs.py", "checks.py")


#: what a chunk's seconds count: "cpu", the CPU time of the thread that generated it, when torch runs in
#: that one thread on the CPU (another task of the same worker, or another job sharing the cores, does not
#: count), else "wall": several torch threads (their CPU time would sum, spin-waits included) or an
#: accelerator (its kernels run outside any CPU thread)
CLOCKS = ("cpu", "wall")


def clock_of(device, threads: int) -> str:
    """The clock a chunk generated on ``device`` with ``threads`` torch threads is timed with (:data:`CLOCKS`)."""
    return "cpu" if torch.device(device).type == "cpu" and threads == 1 else "wall"


def code_version(root: Path | None = None) -> str:
    """sha256 (16 hex digits) of the package files in ``GENERATING_CODE``: a change to refinement, the
    samplers, the models or the shipped weights (their sha256 is in the manifest) changes it, so a resumed
    run regenerates its stored chunks instead of mixing motions of two code versions. An edit that
    changes no number (a docstring) regenerates them too: the safe side."""
    root = PACKAGE if root is None else Path(root)
    h = hashlib.sha256()
    for name in GENERATING_CODE:
        h.update(name.encode() + b"\0" + (root / name).read_bytes())
    return h.hexdigest()[:16]


def _fingerprint(profile: Profile, method: str, idx: np.ndarray, data: str, code: str, checkpoint: str | None = None,
                 device: str = "cpu", compile: bool = False) -> str:
    """What decides a chunk's motions: the profile's generation settings, the method, the cases, the data
    and the code (``code``: :func:`code_version`, hashed once per run); the sha256 of a user's checkpoint
    for the method (``checkpoint``; the shipped ones are in the code's manifest), a device other than the
    CPU and a compiled model (float rounding, which the refinement can grow: a resumed run never mixes
    them). The run's other methods and its metric settings do not, so adding a method or changing
    R-precision's draws reuses every stored chunk."""
    decisive = {k: v for k, v in profile.to_dict().items() if k not in ("name", "methods", "rp_batch", "rp_draws")}
    extra = {k: v for k, v in (("checkpoint", checkpoint), ("device", None if device == "cpu" else device),
                               ("compile", compile or None)) if v is not None}
    blob = json.dumps([decisive, method, idx.tolist(), data, code] + ([extra] if extra else []), sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def cost_estimate(profile: Profile, cases: dict, todo: list | None = None, workers: int = 1, device="cpu",
                  checkpoints: dict | None = None) -> dict:
    """What the profile's refinement still costs here: sample-iterations (cases x refining methods x
    iterations, over the chunks in ``todo``, default all) and minutes, from the best of two timed
    iterations on the 4 cases nearest the mean clip length (their own lengths and hints) through the
    spatial model, with every case running every iteration (the refinement is 99 % of the timed
    profile; early stopping makes the run shorter). ``workers`` > 1: the time if they scaled perfectly,
    which single-thread workers on shared cores do not (two ran 1.15x one process here)."""
    refining = {m for m in profile.methods if METHODS[m][1] == "refine"}
    if todo is None:
        todo = [(m, idx) for m in profile.methods for idx in chunks(cases, profile.chunk)]
    n_todo = sum(len(t[1]) for t in todo if t[0] in refining)
    sample_iterations = n_todo * profile.refine.steps
    model = _model("spatial_cycle", device, (checkpoints or {}).get("spatial_cycle"))  # where, and which, the run uses
    mean = float(cases["length"].float().mean())
    idx = np.argsort(np.abs(cases["length"].numpy() - mean), kind="stable")[:4]
    lengths = cases["length"][idx]
    hint = cases["hint"][idx][:, :int(lengths.max())]
    cfg = replace(profile.refine, steps=1, stop_below=0.0, init="random")
    z = torch.zeros(len(idx), int(lengths.max()), model.model.config.feature_dim)  # on the CPU: refine moves it
    captions = [cases["caption"][i] for i in idx]
    refine(model, captions, lengths, hint, cfg, z_init=z, progress=False)  # warm-up
    times = []
    for _ in range(2):
        t0 = time.perf_counter()
        refine(model, captions, lengths, hint, cfg, z_init=z, progress=False)
        times.append((time.perf_counter() - t0) / len(idx))
    per = min(times)
    serial = sample_iterations * per / 60
    return {"cases": len(cases["caption"]), "refining_methods": len(refining), "iterations": profile.refine.steps,
            "pending_sample_iterations": sample_iterations, "seconds_per_sample_iteration": round(per, 3),
            "frames": int(lengths.max()), "serial_minutes": round(serial, 1),
            "perfect_scaling_minutes": round(serial / max(workers, 1), 1)}


def generate_chunk(method: str, captions: list[str], lengths: torch.Tensor, hint, refine_config, seeds: list[int],
                   threads: int | None = None, device="cpu", checkpoint: UserCheckpoint | None = None,
                   compile: bool = False) -> tuple[np.ndarray, float, str]:
    """One (method, chunk): the joints ``(B, max(lengths), 22, 3)`` as float32, the seconds they took and
    the clock that timed them (:func:`clock_of`: one torch thread on the CPU counts that thread's CPU time).

    A task on its own: everything it needs is in its arguments and the result comes back to the caller,
    which stores it, so a Dask worker on another machine can run it without a shared file system
    (``threads``: torch threads in that process, one per worker core; ``device``: where it generates,
    checked on the worker; ``checkpoint``: a user's file for the method, as bytes). The joints leave the
    device once, at the chunk's end."""
    if threads is not None:
        torch.set_num_threads(threads)
    if str(device) != "cpu":
        check_device(device)
    m = int(lengths.max())
    clock = clock_of(device, torch.get_num_threads())
    timer = time.thread_time if clock == "cpu" else time.perf_counter
    t0 = timer()
    j = generate(method, captions, lengths, hint[:, :m], refine_config, seed=seeds, device=device,
                 checkpoint=checkpoint, compile=compile)
    j = j[:, :m].cpu().numpy().astype(np.float32)
    return j, timer() - t0, clock


def _store(path: Path, key: str, joints: np.ndarray, seconds: float, clock: str) -> None:
    with atomic_path(path) as tmp:
        np.savez_compressed(tmp, joints=joints, fingerprint=np.array(key), seconds=np.array(seconds), clock=np.array(clock))


def _user_file(checkpoints: dict | None, method: str) -> UserCheckpoint | None:
    """The user's file for ``method``'s checkpoint, if ``checkpoints`` holds one."""
    return (checkpoints or {}).get(METHODS[method][0])


def pending(profile: Profile, cases: dict, out: Path, data: str, checkpoints: dict | None = None, device: str = "cpu",
            compile: bool = False) -> list[tuple]:
    """The (method, case indices, path, fingerprint) of every chunk not yet stored under ``out/partial``
    with the fingerprint it would have now (``checkpoints``: the user's files, by checkpoint name)."""
    partial = out / "partial"
    code = code_version()  # once per run, not per chunk
    todo = []
    for method in profile.methods:
        user = _user_file(checkpoints, method)
        for c, idx in enumerate(chunks(cases, profile.chunk)):
            path = partial / f"{method}-{c:03d}.npz"
            key = _fingerprint(profile, method, idx, data, code, user.sha256 if user else None, str(device), compile)
            stored = np.load(path) if path.is_file() else None
            if stored is None or str(stored["fingerprint"]) != key:
                todo.append((method, idx, path, key))
    return todo


def generate_all(profile: Profile, cases: dict, out: Path, data: str, progress: bool = True, client=None,
                 device="cpu", checkpoints: dict | None = None, compile: bool = False) -> dict:
    """Joints ``(B, N, 22, 3)`` of every method for every case, seconds per method and the clock that timed
    them (one of :data:`CLOCKS`, or "mixed" when the chunks were timed with different clocks).

    Each (method, chunk) is generated once and stored under ``out/partial`` with a fingerprint of the
    profile, the method and the cases; a stored chunk with the right fingerprint is reused (resume).
    ``client``: a Dask ``distributed.Client``; the chunks still to make are then its tasks (see
    :func:`generate_chunk`), run by its workers in any order. Every case draws its noise from its own seed
    and no method couples the samples of a batch, so the motions do not depend on which worker made a chunk.
    ``device``: where every chunk is generated (on each worker too); ``checkpoints``: the user's files by
    checkpoint name (:func:`~humous_lite.evaluation.methods.read_checkpoints`), sent to the workers once."""
    partial = out / "partial"
    partial.mkdir(parents=True, exist_ok=True)
    n = cases["joints"].shape[1]
    groups = chunks(cases, profile.chunk)
    todo = pending(profile, cases, out, data, checkpoints, device, compile)
    bar = tqdm(total=len(profile.methods) * len(groups), initial=len(profile.methods) * len(groups) - len(todo),
               desc=f"evaluation ({profile.name})", disable=not progress)

    def args(method, idx):
        return (method, [cases["caption"][i] for i in idx], cases["length"][idx], cases["hint"][idx],
                profile.refine, [cases["seed"][i] for i in idx])
    if client is None:
        for method, idx, path, key in todo:
            bar.set_postfix(method=method)
            _store(path, key, *generate_chunk(*args(method, idx), device=device,
                                              checkpoint=_user_file(checkpoints, method), compile=compile))
            bar.update()
    else:
        from distributed import as_completed  # optional: the scale-out extra
        threads = {w: info["nthreads"] for w, info in client.scheduler_info()["workers"].items()}
        per_worker = min(threads.values()) if threads else 1
        # pure=False: every submission is its own task (keys made by Dask, unique on a shared scheduler)
        # a user's file goes to every worker once, not with each task
        sent = {name: client.scatter(c, broadcast=True) for name, c in (checkpoints or {}).items() if name != "evaluator"}
        futures = {client.submit(generate_chunk, *args(method, idx), threads=per_worker, device=device,
                                 checkpoint=sent.get(METHODS[method][0]), compile=compile, pure=False): (path, key)
                   for method, idx, path, key in todo}
        for f in as_completed(futures):
            _store(*futures[f], *f.result())  # a failed task raises here, with the worker's traceback
            bar.update()
    bar.close()
    joints, seconds, clocks = {}, {}, set()
    for method in profile.methods:
        joints[method] = torch.zeros(len(cases["caption"]), n, 22, 3)
        seconds[method] = 0.0
        for c, idx in enumerate(groups):
            stored = np.load(partial / f"{method}-{c:03d}.npz")  # read back: fresh and resumed runs see the same float32
            m = int(stored["joints"].shape[1])
            joints[method][idx, :m] = torch.from_numpy(stored["joints"])
            seconds[method] += float(stored["seconds"])
            clocks.add(str(stored["clock"]) if "clock" in stored.files else "wall")   # chunks stored before the key: wall
    return {"joints": joints, "seconds": seconds, "clock": clocks.pop() if len(clocks) == 1 else "mixed"}
