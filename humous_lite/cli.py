"""The ``humous`` command.

    humous data --out data/synthetic --num 2000 --seed 1   build a synthetic HumanML3D folder
    humous stub                                            regenerate data_stubs/humanml3d from its recipe
    humous notebooks [--profile smoke|full] [--only 02,a]  execute the notebook sequence with papermill
    humous verify-full                                     the full-profile checks that depend on the checkpoints
    humous handout --out DIR                               student (solutions cleared) and instructor copies
    humous doctor                                          pre-flight check of a laptop, time per notebook
    humous export-html [--executed build/notebooks]        executed notebooks as offline HTML handouts
    humous zoo-train mdm_t2m --profile full --export      retrain a shipped checkpoint from its recipe
    humous reproduce [--profile smoke|full|paper]          the paper's Tables 1 and 2 into results/<profile>/
        [--workers N | --scheduler ADDRESS] [--data PATH]  on a Dask cluster; on another HumanML3D folder
    humous experiments-page [--check]                      docs/experiments.md's figures from docs/records/*.json

Subcommands import what they need when they run, so ``humous --help`` and a typo answer without torch.
"""
from __future__ import annotations

import argparse
import errno
import json
import os
import re
import shutil
import sys
from pathlib import Path

from .paths import REPO

# what a mistyped argument raises (the message names it); anything else is a bug and keeps its traceback
USER_ERRORS = (ValueError, FileExistsError, FileNotFoundError, ConnectionError)
# what the machine refuses (permissions, a read-only or full disk): one line, not a traceback
MACHINE_ERRNOS = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT}
BYTES_PER_MOTION = 160e3  # a synthetic motion on disk (data_stubs: 4.5 MB for 32), with some margin
RESULTS_KEYS = ("profile", "cases", "table1", "table2", "by_density", "claims", "departures", "generation_seconds",
                "wall_seconds", "machine", "threads", "date")


# ------------------------------------------------------------------ argument checks: "--flag: expected ..., got ..."
class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line (the flag, what it expects, the value) instead of the usage."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def _at_least(flag: str, value: int, minimum: int) -> int:
    if value < minimum:
        raise ValueError(f"{flag}: expected an integer >= {minimum}, got {value}")
    return value


def _out_path(flag: str, value, folder: bool = True) -> Path:
    """``value`` as a path that can be written: not empty, not under a file, a folder (or a file) if it exists."""
    kind = "folder" if folder else "file"
    text = str(value)
    if not text.strip():
        raise ValueError(f"{flag}: expected a {kind} path, got {text!r}")
    path = Path(text).expanduser()
    if path.is_symlink() and not path.exists():
        raise ValueError(f"{flag}: expected a {kind} path, got {text!r}, a link to {path.readlink()}, which is not there")
    if path.exists() and path.is_dir() != folder:
        raise ValueError(f"{flag}: expected a {kind} path, got {text!r}, which is a {'file' if folder else 'folder'}")
    parent = next((p for p in path.parents if p.exists()), Path("."))
    if not parent.is_dir():
        raise ValueError(f"{flag}: expected a {kind} path, got {text!r}, which is under the file {parent}")
    return path


def _existing(flag: str, value, what: str, folder: bool) -> Path:
    path = Path(str(value)).expanduser()
    if not (path.is_dir() if folder else path.is_file()):
        found = "not there" if not path.exists() else ("a file" if folder else "a folder")
        raise FileNotFoundError(f"{flag}: expected {what}, got {str(value)!r}, which is {found}")
    return path


def _free_bytes(path: Path) -> int:
    return shutil.disk_usage(next((p for p in (path, *path.parents) if p.exists()), Path("."))).free


def _notebook_keys(flag: str, folder: Path, only):
    """``only`` checked against the notebooks of ``folder`` (the message names ``flag``)."""
    from .workshop.runner import notebook_paths  # lazy: see the module docstring
    if only is not None and not only.strip(","):
        raise ValueError(f"{flag}: expected a comma list of notebook keys such as 02,03,a, got {only!r}")
    try:
        return notebook_paths(folder, only)
    except ValueError as e:
        raise ValueError(str(e).replace("only:", f"{flag}:", 1)) from None


def _results_file(flag: str, value) -> dict:
    """The results dict of a ``results.json`` that ``humous reproduce`` wrote."""
    what = "a results.json written by `humous reproduce --profile full`"
    path = _existing(flag, value, what, folder=False)
    try:
        results = json.loads(path.read_text())
    except (UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"{flag}: expected {what}, got {str(value)!r}, which is not JSON ({e})") from None
    if not isinstance(results, dict):
        raise ValueError(f"{flag}: expected {what}, got {str(value)!r}, which holds a {type(results).__name__}, not an object")
    lacking = [k for k in RESULTS_KEYS if k not in results]
    if lacking or not isinstance(results["profile"], dict) or "name" not in results["profile"]:
        raise ValueError(f"{flag}: expected {what}, got {str(value)!r}, which lacks {', '.join(lacking) or 'profile.name'}")
    if results["profile"]["name"] != "full":
        raise ValueError(f"{flag}: expected {what} (the README's block holds the full profile), got {str(value)!r}, "
                         f"the {results['profile']['name']!r} profile's results")
    from .evaluation import readme_block, results_page  # lazy: see the module docstring
    try:  # rendered here, so that a malformed file changes neither README.md nor RESULTS.md
        readme_block(results), results_page(results)
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, StopIteration) as e:
        raise ValueError(f"{flag}: expected {what}, got {str(value)!r}, which does not render "
                         f"({type(e).__name__}: {e})") from None
    return results


_PREFIX = re.compile(r"[A-Za-z_][\w.]*(?:\s*[,/]\s*[A-Za-z_][\w.]*)*(?=:)")


def _as_typed(message: str, flags: dict) -> str:
    """A library message in the words of the command line: its leading argument names as the flags they came from."""
    m = _PREFIX.match(message)
    if m:
        parts = re.split(r"(\s*[,/]\s*)", m[0])
        if all(p in flags for p in parts[::2]):
            message = "".join(flags.get(p, p) for p in parts) + message[m.end():]
    return message.replace("overwrite=True", flags["overwrite"]) if "overwrite" in flags else message


def _flags(parser: argparse.ArgumentParser, aliases: dict) -> dict:
    """Python argument name -> the flag a user types, for one subcommand."""
    flags = {a.dest: a.option_strings[-1] if a.option_strings else (a.metavar or a.dest)
             for a in parser._actions if a.dest != "help"}
    return {**flags, **aliases}


def _split_fractions(text: str) -> tuple[float, float, float]:
    """``--split`` as three non-negative fractions that sum to 1."""
    try:
        fractions = tuple(float(x) for x in text.split(","))
    except ValueError:
        fractions = ()
    if len(fractions) != 3 or not all(0 <= f <= 1 for f in fractions) or abs(sum(fractions) - 1) > 1e-6:
        raise ValueError(f"--split: expected three fractions train,val,test that sum to 1, e.g. 0.8,0.05,0.15; got {text!r}")
    return fractions


def _train_share(text: str, fractions, num: int):
    """Refuse a ``--split`` that leaves the train split empty (Mean.npy and Std.npy are computed from it)."""
    if int(round(fractions[0] * num)) < 1:
        raise ValueError(f"--split: expected a train fraction that gives --num {num} at least one training motion "
                         f"(above {0.5 / num:.3g}), got {text!r}")


def _data(args):
    from .data.synthetic import build_dataset  # lazy: see the module docstring
    if args.num < 1:
        raise ValueError(f"--num: expected a number of motions >= 1, got {args.num}")
    _at_least("--seed", args.seed, 0)
    fractions = _split_fractions(args.split)
    _train_share(args.split, fractions, args.num)
    from .data.humanml3d import check_target  # lazy: see the module docstring
    if str(args.out).strip():  # "" and "." are check_target's: the working directory is never a dataset
        _out_path("--out", args.out)
    out = check_target(args.out, args.overwrite)  # its "root:" is --out here (see main)
    need, free = args.num * (2 if args.mirror else 1) * BYTES_PER_MOTION, _free_bytes(out)
    if need > free:
        raise ValueError(f"--num: expected a number of motions that fits the disk ({free / 1e9:.3g} GB free under "
                         f"{out}, about {BYTES_PER_MOTION / 1e3:.0f} kB a motion), got {args.num} ({need / 1e9:.3g} GB)")
    root = build_dataset(args.out, args.num, seed=args.seed, split_fractions=fractions, overwrite=args.overwrite,
                         mirror=args.mirror)
    print(f"wrote {args.num * (2 if args.mirror else 1)} motions to {root}")


def _stub(args):
    from .data.synthetic import STUB_CONFIG, build_dataset  # lazy: see the module docstring
    c = STUB_CONFIG
    root = build_dataset(REPO / "data_stubs" / "humanml3d", c["num_motions"], c["seed"], c["split_fractions"], overwrite=True)
    print(f"regenerated {root}")


def _notebooks(args):
    from .workshop.doctor import record_timings, speed, update_headers, update_readme_times  # lazy: see the module docstring
    from .workshop.full_check import RECORD, fingerprint, record  # lazy: see the module docstring
    from .workshop.runner import NOTEBOOKS, run_notebooks  # lazy: see the module docstring
    _at_least("--timeout", args.timeout, 1)
    _notebook_keys("--only", NOTEBOOKS, args.only)
    out = _out_path("--out", args.out).resolve()
    before, timed = fingerprint(), speed()
    done = run_notebooks(args.profile, out, args.only, args.timeout, progress=not args.no_progress)
    print("\nexecuted notebooks:")
    for r in done:
        print(f"  {'FAILED' if r['error'] else 'ok':6s} {r['notebook']}  ({r['seconds']:.1f} s)"
              + (f"\n         {r['error']}" if r["error"] else ""))
    print(f"total {sum(r['seconds'] for r in done):.1f} s")
    results = REPO / "results" / "full"
    print(f"evaluation results (Tables 1 and 2, plots): {results}"
          + ("" if (results / "tables.md").is_file() else "  (not there yet: run `humous reproduce --profile full`)"))
    if record_timings(done, timed, args.profile, complete=not args.only):
        # the README's table, the notebook headers and the instructors' plan show the record: keep them in step with it
        from .workshop import instructors  # lazy: see the module docstring
        changed = (update_headers() + ([Path("README.md")] if update_readme_times() else [])
                   + ([instructors.PAGE] if instructors.update() else []))
        if changed:
            print("recorded times written into", ", ".join(p.name for p in changed))
    if args.profile == "full":
        if record(done, before):
            print(f"the full-profile checks of the shipped checkpoints passed: recorded in {RECORD}")
    failed = [r for r in done if r["error"]]
    if failed:
        print(f"{len(failed)} of {len(done)} notebooks failed: {', '.join(r['notebook'].name for r in failed)}")
        return 1
    return 0


def _doctor(args):
    from .workshop.doctor import report  # lazy: see the module docstring
    text, code = report()
    print(text)
    return code


def _readme(args):
    results = _results_file("--results", args.results)
    from .evaluation import update_readme  # lazy: see the module docstring
    print("updated", update_readme(results), "and RESULTS.md")


def _export_html(args):
    from .workshop.html_export import export_html  # lazy: see the module docstring
    executed = _existing("--executed", args.executed, "a folder of executed notebooks (`make` writes build/notebooks)",
                         folder=True)
    if not _notebook_keys("--executed", executed, None):
        raise FileNotFoundError(f"--executed: expected a folder of executed notebooks (`make` writes build/notebooks), "
                                f"got {args.executed!r}, which holds no notebooks")
    notebooks = _notebook_keys("--only", executed, args.only)
    pages = export_html(notebooks, _out_path("--out", args.out))
    print(f"wrote {len(pages)} pages and their widget JavaScript into {args.out}; open {pages[0]} in a browser")


def _headers(args):
    from .workshop.doctor import update_headers, update_readme_times  # lazy: see the module docstring
    for path in update_headers():
        print("updated", path.name)
    if update_readme_times():
        print("updated the README's notebook times")


def _generated_page(page, command: str, check: bool, current: str) -> None:
    """``--check``: exit naming the stale blocks of ``page`` (a module with PAGE, stale(), update()); else rewrite them."""
    if check:
        names = page.stale()
        if names:
            raise SystemExit(f"{page.PAGE} is stale in: {', '.join(names)}; run `humous {command}`")
        print(f"{page.PAGE}: {current}")
        return
    names = page.update()
    print(f"rewrote {', '.join(names)} in {page.PAGE}" if names else f"{page.PAGE} is current")


def _experiments_page(args):
    from .workshop import experiments_page as page  # lazy: see the module docstring
    _generated_page(page, "experiments-page", args.check, "every record block matches its JSON")


def _handout(args):
    from .workshop.handout import write_handouts  # lazy: see the module docstring
    from .workshop.runner import NOTEBOOKS  # lazy: see the module docstring
    out = _out_path("--out", args.out)
    _notebook_keys("--only", NOTEBOOKS, args.only)
    written = write_handouts(out, args.only)
    for kind, paths in written.items():
        print(f"{kind:>10}: {len(paths)} notebooks in {Path(args.out) / kind}")


def _grade(args):
    from .workshop.grade import grade_folder, score_table  # lazy: see the module docstring
    _at_least("--timeout", args.timeout, 1)
    if args.only is not None:
        from .workshop.runner import NOTEBOOKS  # lazy: see the module docstring
        _notebook_keys("--only", NOTEBOOKS, args.only)
    print(score_table(grade_folder(args.folder, args.profile, args.only, args.timeout, progress=not args.no_progress)))


def _wheelhouse(args):
    from .workshop.wheelhouse import REQUIREMENTS, build, install_lines  # lazy: see the module docstring
    out = _out_path("DIR", args.folder)
    record = build(out)
    print(f"{record['files']} files, {record['bytes'] / 1e9:.2f} GB, in {out} (the {record['requirements']} pins: "
          f"{out / REQUIREMENTS}); for {record['platform']}, Python {record['python']}")
    print("offline, on each laptop, in a clone of the repository:")
    print("\n".join(f"  {line}" for line in install_lines(out)))


def _instructors_page(args):
    from .workshop import instructors  # lazy: see the module docstring
    _generated_page(instructors, "instructors-page", args.check, "every generated block matches the record")


def _verify_full(args):
    from .workshop.full_check import verify_full  # lazy: see the module docstring
    _at_least("--timeout", args.timeout, 1)
    return verify_full(_out_path("--out", args.out).resolve(), args.timeout, every=args.all)


def _device(flag: str, value) -> str:
    """``value`` of a device flag (``--device``), checked before any work: one of cpu, cuda, cuda:N, mps that
    this machine has; the name torch gives it."""
    from .evaluation.cluster import check_device  # lazy: see the module docstring
    return check_device(value, flag)


def _cluster_flags(args):
    """--workers / --scheduler / --out / --data of reproduce and budget, checked before any work."""
    from .evaluation.cluster import check_address  # lazy: see the module docstring
    if args.workers is not None and args.scheduler is not None:
        raise ValueError(f"--workers, --scheduler: expected one of them, got --workers {args.workers} and "
                         f"--scheduler {args.scheduler!r}")
    if args.workers is not None:
        _at_least("--workers", args.workers, 1)
        most = 4 * (os.cpu_count() or 1)
        if args.workers > most:
            raise ValueError(f"--workers: expected at most {most} local workers (4 per core of this machine), got {args.workers}")
    if args.scheduler is not None:
        check_address(args.scheduler, "--scheduler")
    if args.out is not None:
        _out_path("--out", args.out)
    if args.data is not None:
        from .data.spec import check_data  # lazy: see the module docstring
        check_data(args.data, "--data", split="test")
    if args.workers is not None or args.scheduler is not None:
        import importlib.util
        if importlib.util.find_spec("distributed") is None:
            raise ValueError("--workers / --scheduler: Dask distributed is not installed; pip install 'humous_lite[scale]'")


def _increasing_ints(flag: str, text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{flag}: expected increasing integers >= 1 separated by commas, such as 10,20,40, got {text!r}") from None
    if any(v < 1 for v in values) or any(b <= a for a, b in zip(values, values[1:])):
        raise ValueError(f"{flag}: expected increasing integers >= 1 separated by commas, such as 10,20,40, got {text!r}")
    return values


def _budget_command(args) -> str:
    """The command line that reproduces this run, for its record."""
    parts = ["humous budget", f"--iterations {args.iterations}", f"--guided-steps {args.guided_steps}",
             f"--methods {args.methods}", f"--samples-per-cell {args.samples_per_cell}"]
    parts += [f"--{k} {getattr(args, k)}" for k in ("workers", "scheduler", "data", "out") if getattr(args, k) is not None]
    return " ".join(parts)


def _budget(args):
    from .evaluation.budget import CURVE_METHODS  # lazy: see the module docstring
    iterations = _increasing_ints("--iterations", args.iterations)
    guided = _increasing_ints("--guided-steps", args.guided_steps)
    methods = tuple(args.methods.split(","))
    for m in methods:
        if m not in CURVE_METHODS:
            raise ValueError(f"--methods: expected names from {', '.join(CURVE_METHODS)}, got {m!r}")
    _at_least("--samples-per-cell", args.samples_per_cell, 1)
    _cluster_flags(args)
    from .evaluation.budget import run_budget
    from .evaluation.reports import budget_table
    from .evaluation.cluster import dask_client
    out = Path(args.out) if args.out else REPO / "results" / "full"
    with dask_client(args.workers, args.scheduler) as client:
        summary = run_budget(out, data=args.data, samples_per_cell=args.samples_per_cell, iterations=iterations,
                             guided_steps=guided, methods=methods, client=client,
                             command=_budget_command(args))
    print(budget_table(summary))
    print(f"results: {out / 'budget.json'}, {out / 'budget.png'}")


def _reproduce(args):
    if args.update_readme and args.profile != "full":  # refused now, not after the run
        raise ValueError(f"--update-readme: the README's block holds the full profile's results; got --profile {args.profile}")
    if args.update_readme and args.checkpoints is not None:
        raise ValueError(f"--update-readme: the README's block holds the shipped checkpoints' results; got --checkpoints "
                         f"{args.checkpoints}")
    if args.update_readme and (args.device != "cpu" or args.compile):
        raise ValueError(f"--update-readme: the README's block holds the eager CPU run's results; got "
                         f"{'--compile' if args.compile else '--device ' + str(args.device)}")
    _cluster_flags(args)
    device = _device("--device", args.device)
    if args.checkpoints is not None:
        from .evaluation.methods import read_checkpoints  # lazy: see the module docstring
        read_checkpoints(args.checkpoints)  # its form and files, before the cluster starts (evaluate reads them again)
    from .evaluation import evaluate  # lazy: see the module docstring
    from .evaluation.cluster import dask_client
    with dask_client(args.workers, args.scheduler) as client:
        results = evaluate(args.profile, out=args.out, data=args.data, device=device, client=client,
                           checkpoints=args.checkpoints, compile=args.compile)
    out = Path(args.out) if args.out else REPO / "results" / args.profile
    print(f"\n{results['cases']} cases, {len(results['generation_seconds'])} methods, {results['wall_seconds']:.0f} s")
    for c in results["claims"]:
        print(f"  {c['verdict']:<32} {c['claim']}")
    print(f"results: {out}  (results.json, table1.csv, table2.csv, tables.md, error_vs_density.png, skating_vs_error.png)")
    if args.update_readme:
        from .evaluation import update_readme  # lazy: see the module docstring
        readme = update_readme(results)
        print("updated", readme, "and", readme.parent / "RESULTS.md")


def _zoo_train(args):
    from .weights import recipes, zoo  # lazy: see the module docstring
    if args.name != "evaluator" and args.name not in recipes.RECIPES:
        raise ValueError(f"NAME: expected a recipe from {', '.join(sorted(recipes.RECIPES))} or evaluator, got {args.name!r}")
    if args.name == "evaluator":
        given = [f for f, v in (("--out", args.out), ("--resume", args.resume), ("--data", args.data), ("--steps", args.steps),
                                ("--base", args.base), ("--device", args.device != "cpu"), ("--nproc", args.nproc != 1)) if v]
        if given or args.profile == "paper":
            raise ValueError(f"{given[0] if given else '--profile'}: expected only for a checkpoint's recipe (the evaluator "
                             f"trains on the CPU, in one process, smoke or full, and writes no training checkpoint), "
                             f"got it with evaluator")
        _, payload = recipes.train_evaluator(args.profile)
        print(f"trained the evaluator ({args.profile}): final loss {payload['history'][-1]['loss']:.4f} in {payload['seconds']} s")
        if args.export:
            print("exported", zoo.export_evaluator(payload, where=args.where))
        return
    from .train import ddp  # lazy: see the module docstring
    from .checks import as_device
    _at_least("--nproc", args.nproc, 1)
    device = as_device(args.device, "--device")
    if args.nproc > 1 and device.type not in ("cpu", "cuda"):
        raise ValueError(f"--device: expected 'cpu' (gloo) or 'cuda' (nccl) with --nproc {args.nproc}, got {args.device!r}")
    if args.nproc > 1 and device.index is not None:
        raise ValueError(f"--device: expected 'cuda' with --nproc {args.nproc} (each process takes the GPU of its "
                         f"local rank), got {args.device!r}")
    if args.base is not None and not str(args.base).endswith(".pt") and args.base not in zoo.manifest():
        raise ValueError(f"--base: expected a shipped model ({', '.join(sorted(zoo.manifest()))}) or a .pt file, "
                         f"got {args.base!r}")
    if args.nproc > 1 and device.type == "cuda":
        import torch
        if args.nproc > torch.cuda.device_count():
            raise ValueError(f"--nproc: expected at most {torch.cuda.device_count()} (one process per GPU), got {args.nproc}")
    if args.export:
        changed = [f for f, v in (("--data", args.data), ("--steps", args.steps), ("--base", args.base)) if v is not None]
        if changed or args.profile != "full":
            raise ValueError(f"--export: expected only with the recorded recipe (--profile full, no --data, --steps or "
                             f"--base: the notebooks and tables read the shipped files), got it with "
                             f"{changed[0] if changed else '--profile ' + args.profile}")
    cfg, _ = recipes.recipe(args.name, args.profile, data=args.data, steps=args.steps, base=args.base)
    ddp.check_world(cfg.batch_size, args.nproc, "--nproc")
    from .data.spec import resolve_data  # lazy: see the module docstring
    resolve_data(cfg.data)  # built here, once, before any rank reads it
    if args.data is not None and (cfg.init or cfg.base):
        _check_base_statistics(cfg.init or cfg.base, cfg.data)
    out = _out_path("--out", args.out, folder=False) if args.out is not None else \
        REPO / "build" / "zoo" / f"{args.name}-{args.profile}.pt"
    if args.nproc == 1:
        payload = recipes.train_recipe(args.name, args.profile, out=out, data=args.data, steps=args.steps, base=args.base,
                                       device=device, resume=out if args.resume and out.is_file() else None)
    else:
        payload = _torchrun(args, out)
        if isinstance(payload, int):
            return payload
    print(f"trained {args.name} ({args.profile}): {payload['step']} steps, final loss {payload['history'][-1]['loss']:.4f}; {out}")
    if args.export:
        print("exported", zoo.export(args.name, payload, where=args.where))


def _check_base_statistics(base, data) -> None:
    """The model a recipe builds on normalises with its own Mean/Std: refuse a ``--data`` folder whose
    statistics differ, naming ``--base``, before any training (a branch on it would learn the wrong scale)."""
    import numpy as np
    from .data.spec import resolve_data
    from .weights import zoo
    model = zoo.load(path=base) if str(base).endswith(".pt") else zoo.load(str(base))
    folder = Path(resolve_data(data))
    same = all(np.allclose(np.asarray(getattr(model.normalizer, k)), np.load(folder / f), atol=1e-6)
               for k, f in (("mean", "Mean.npy"), ("std", "Std.npy")))
    if not same:
        raise ValueError(f"--base: expected a model normalised with {folder}'s Mean.npy / Std.npy (train one on that "
                         f"folder first and pass it as --base), got {str(base)!r}, trained on {model.meta.get('data')!r}")


def _torchrun(args, out: Path) -> dict | int:
    """``python -m humous_lite.train`` in ``args.nproc`` processes through torchrun: the checkpoint rank 0 wrote,
    or torchrun's exit code when a rank failed (torchrun then stops the others)."""
    import subprocess
    from .weights.io import load_checkpoint  # lazy: see the module docstring
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", str(args.nproc),
               "-m", "humous_lite.train", args.name, "--profile", args.profile, "--out", str(out), "--device", args.device]
    for flag, value in (("--data", args.data), ("--steps", args.steps), ("--base", args.base)):
        if value is not None:
            command += [flag, str(value)]
    command += ["--resume"] if args.resume else []
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}  # one thread per rank unless told
    done = subprocess.run(command, env=env)
    if done.returncode:
        print(f"humous zoo-train: error: the {args.nproc} training processes stopped (torchrun exit code "
              f"{done.returncode}); {out} holds the last complete checkpoint, if one was written", file=sys.stderr)
        return done.returncode
    return load_checkpoint(out)


def main(argv=None):
    parser = _Parser(prog="humous", description="humous_lite: data, stubs and notebooks")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("data", help="build a synthetic HumanML3D folder")
    p.add_argument("--out", default=str(REPO / "data" / "synthetic"))
    p.add_argument("--num", type=int, default=2000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--split", default="0.8,0.05,0.15", help="train,val,test fractions")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--mirror", action="store_true", help="add HumanML3D's mirrored copies (M-prefixed)")
    p.set_defaults(func=_data, aliases={"root": "--out"})
    p = sub.add_parser("stub", help="regenerate data_stubs/humanml3d from its recorded recipe")
    p.set_defaults(func=_stub)
    p = sub.add_parser("notebooks", help="execute notebooks/ with papermill")
    p.add_argument("--profile", choices=("smoke", "full"), default="full")
    p.add_argument("--out", default=str(REPO / "build" / "notebooks"))
    p.add_argument("--timeout", type=int, default=1800, help="per-cell timeout in seconds")
    p.add_argument("--only", default=None, help="a comma list of notebook keys, e.g. 02,03,a")
    p.add_argument("--no-progress", action="store_true", help="no per-cell progress bar")
    p.set_defaults(func=_notebooks)
    p = sub.add_parser("doctor", help="pre-flight check of this machine for the notebooks, with a time estimate per notebook")
    p.set_defaults(func=_doctor)
    p = sub.add_parser("readme", help="rewrite README.md's results block and RESULTS.md from a stored results.json")
    p.add_argument("--results", default=str(REPO / "results" / "full" / "results.json"))
    p.set_defaults(func=_readme)
    p = sub.add_parser("export-html", help="executed notebooks as HTML handouts whose players play offline")
    p.add_argument("--executed", default=str(REPO / "build" / "notebooks"), help="folder of executed notebooks (make writes build/notebooks)")
    p.add_argument("--out", default=str(REPO / "build" / "html"))
    p.add_argument("--only", default=None, help="notebook keys, e.g. 00,05 or a for appendix A (default: all)")
    p.set_defaults(func=_export_html, aliases={"notebooks": "--executed"})
    p = sub.add_parser("headers", help="write the recorded times (notebooks/params/timings.json) into each notebook's header and the README's table")
    p.set_defaults(func=_headers)
    p = sub.add_parser("experiments-page", help="rewrite docs/experiments.md's generated blocks from the benchmark JSON in docs/records/")
    p.add_argument("--check", action="store_true", help="only report the blocks that are stale (exit 1)")
    p.set_defaults(func=_experiments_page)
    p = sub.add_parser("handout", help="student copies (solutions cleared with nbgrader) and instructor copies of the notebooks")
    p.add_argument("--out", required=True, help="a new or empty folder")
    p.add_argument("--only", default=None, help="notebook keys, e.g. 02,03 or a for appendix A (default: all)")
    p.set_defaults(func=_handout)
    p = sub.add_parser("grade", help="score the exercises in the notebooks students handed in "
                                     "(FOLDER/<student>/<notebook>.ipynb) with the notebooks' self-checks")
    p.add_argument("folder", metavar="FOLDER", help="one folder per student, holding that student's notebooks")
    p.add_argument("--profile", choices=("smoke", "full"), default="smoke", help="the parameters each copy runs with")
    p.add_argument("--only", default=None, help="notebook keys to grade, e.g. 00,02 (default: every notebook handed in)")
    p.add_argument("--timeout", type=int, default=600, help="per-cell timeout in seconds")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_grade)
    p = sub.add_parser("wheelhouse", help="pip download every pinned requirement into DIR, for installing with no network")
    p.add_argument("folder", metavar="DIR", help="a new or empty folder (or an earlier wheelhouse, to complete it)")
    p.set_defaults(func=_wheelhouse)
    p = sub.add_parser("instructors-page", help="rewrite docs/instructors.md's generated blocks from the record "
                                                "(notebooks/params/timings.json, docs/records/wheelhouse.json)")
    p.add_argument("--check", action="store_true", help="only report the blocks that are stale (exit 1)")
    p.set_defaults(func=_instructors_page)
    p = sub.add_parser("verify-full", help="run the notebooks whose full-profile checks the shipped checkpoints "
                                           "decide, and record what passed (tests/test_full_profile_guard.py)")
    p.add_argument("--out", default=str(REPO / "build" / "verify-full"))
    p.add_argument("--timeout", type=int, default=1800, help="per-cell timeout in seconds")
    p.add_argument("--all", action="store_true", help="every guarded notebook, not only those whose recorded pass no longer holds")
    p.set_defaults(func=_verify_full)
    p = sub.add_parser("zoo-train", help="retrain a zoo checkpoint with its recorded recipe")
    p.add_argument("name", metavar="NAME", help="a recipe of humous_lite.weights.recipes.RECIPES, or evaluator")
    p.add_argument("--profile", choices=("smoke", "full", "paper"), default="full",
                   help="paper: MDM's and OmniControl's model size and steps (needs --data)")
    p.add_argument("--data", default=None, help="a HumanML3D folder to train on; its Mean.npy/Std.npy normalise the motions")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N or mps")
    p.add_argument("--nproc", type=int, default=1, help="data-parallel processes (torchrun; gloo on CPU, nccl on CUDA)")
    p.add_argument("--steps", type=int, default=None, help="the run's length (default: the recipe's)")
    p.add_argument("--base", default=None, help="the model the recipe builds on: a zoo name or a checkpoint file "
                   "(default: the recipe's; for --data, a model trained on that folder)")
    p.add_argument("--out", default=None, help="training checkpoint (default build/zoo/<name>-<profile>.pt)")
    p.add_argument("--resume", action="store_true", help="continue from --out if it exists")
    p.add_argument("--export", action="store_true", help="write the float16 weights into humous_lite/weights/checkpoints/")
    p.add_argument("--where", default=None, help="where it was trained, for the manifest")
    p.set_defaults(func=_zoo_train)
    p = sub.add_parser("reproduce", help="the paper's evaluation (Tables 1 and 2) into results/<profile>/; resumable")
    p.add_argument("--profile", choices=("smoke", "full", "paper"), default="full")
    p.add_argument("--out", default=None, help="results folder (default results/<profile>)")
    p.add_argument("--data", default=None, help="a split spec such as synthetic:2000:1 or a HumanML3D folder whose "
                   "Mean/Std match the checkpoints' (default: the checkpoints' own data)")
    p.add_argument("--device", default="cpu", help="where the methods generate: cpu, cuda, cuda:N or mps (default cpu)")
    p.add_argument("--checkpoints", default=None, metavar="DIR|NAME=PATH,...",
                   help="your own models instead of the shipped ones: a folder of <name>.pt (mdm_t2m, spatial_cycle, "
                   "spatial_nocycle, spatial_additive, evaluator) or NAME=PATH pairs; read only, never written")
    p.add_argument("--compile", action="store_true", help="run the models through torch.compile (see docs/scale.md)")
    p.add_argument("--workers", type=int, default=None, help="generate on a local Dask cluster of N single-thread workers")
    p.add_argument("--scheduler", default=None, help="generate on an existing Dask cluster (its scheduler's address)")
    p.add_argument("--update-readme", action="store_true", help="write the tables into README.md's generated block")
    p.set_defaults(func=_reproduce, aliases={"root": "--data"})
    p = sub.add_parser("budget", help="the anytime curve: each method's quality against its compute, into "
                       "results/full/budget.json and budget.png; resumable")
    p.add_argument("--iterations", default="10,20,40,100,200", help="refinement iterations, increasing (default 10,20,40,100,200)")
    p.add_argument("--guided-steps", default="10,100,1000", help="OmniControl-lite's DDIM steps, increasing (default 10,100,1000)")
    p.add_argument("--methods", default="ours,no_initialization,no_regularization,dno_lite",
                   help="the refining methods, comma-separated")
    p.add_argument("--samples-per-cell", type=int, default=1, help="test motions per (joint, density) cell (1: 35 cases)")
    p.add_argument("--out", default=None, help="results folder (default results/full)")
    p.add_argument("--data", default=None, help="a split spec or a HumanML3D folder (default: the checkpoints' own data)")
    p.add_argument("--workers", type=int, default=None, help="generate on a local Dask cluster of N single-thread workers")
    p.add_argument("--scheduler", default=None, help="generate on an existing Dask cluster (its scheduler's address)")
    p.set_defaults(func=_budget, aliases={"root": "--data"})
    args = parser.parse_args(argv)
    flags = _flags(sub.choices[args.command], getattr(args, "aliases", {}))
    try:
        return args.func(args) or 0
    except USER_ERRORS as e:  # the package's argument checks: the message says what is wrong, no traceback
        print(f"humous {args.command}: error: {_as_typed(str(e), flags)}", file=sys.stderr)
        return 2
    except OSError as e:  # raw, from the machine: which file, and why
        if e.errno not in MACHINE_ERRNOS:
            raise
        text = f"cannot write {e.filename}: {e.strerror}" if e.filename and str(e).startswith("[Errno") else str(e)
        print(f"humous {args.command}: error: {_as_typed(text, flags)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
