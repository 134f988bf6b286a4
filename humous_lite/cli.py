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

Each subcommand imports what it needs when it runs (lazy imports), so that ``humous --help`` and a
mistyped argument answer at once, without loading torch.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .paths import REPO

# what a mistyped argument raises (the message names it); anything else is a bug and keeps its traceback
USER_ERRORS = (ValueError, FileExistsError, FileNotFoundError, ConnectionError)


def _split_fractions(text: str) -> tuple[float, float, float]:
    """``--split`` as three non-negative fractions that sum to 1."""
    try:
        fractions = tuple(float(x) for x in text.split(","))
    except ValueError:
        fractions = ()
    if len(fractions) != 3 or not all(0 <= f <= 1 for f in fractions) or abs(sum(fractions) - 1) > 1e-6:
        raise ValueError(f"--split: expected three fractions train,val,test that sum to 1, e.g. 0.8,0.05,0.15; got {text!r}")
    return fractions


def _data(args):
    from .data.synthetic import build_dataset  # lazy: see the module docstring
    if args.num < 1:
        raise ValueError(f"--num: expected a number of motions >= 1, got {args.num}")
    fractions = _split_fractions(args.split)
    from .data.humanml3d import DatasetTargetError, check_target  # lazy: see the module docstring
    try:
        check_target(args.out, args.overwrite)
    except DatasetTargetError as e:  # the user typed --out, not root
        raise DatasetTargetError(str(e).replace("root:", "--out:", 1)) from None
    root = build_dataset(args.out, args.num, seed=args.seed, split_fractions=fractions, overwrite=args.overwrite,
                         mirror=args.mirror)
    print(f"wrote {args.num * (2 if args.mirror else 1)} motions to {root}")


def _stub(args):
    from .data.synthetic import STUB_CONFIG, build_dataset  # lazy: see the module docstring
    c = STUB_CONFIG
    root = build_dataset(REPO / "data_stubs" / "humanml3d", c["num_motions"], c["seed"], c["split_fractions"], overwrite=True)
    print(f"regenerated {root}")


def _notebooks(args):
    from .doctor import record_timings, speed, update_headers, update_readme_times  # lazy: see the module docstring
    from .full_check import RECORD, fingerprint, record  # lazy: see the module docstring
    from .runner import run_notebooks  # lazy: see the module docstring
    before, measured = fingerprint(), speed()
    done = run_notebooks(args.profile, Path(args.out).resolve(), args.only, args.timeout, progress=not args.no_progress)
    print("\nexecuted notebooks:")
    for r in done:
        print(f"  {'FAILED' if r['error'] else 'ok':6s} {r['notebook']}  ({r['seconds']:.1f} s)"
              + (f"\n         {r['error']}" if r["error"] else ""))
    print(f"total {sum(r['seconds'] for r in done):.1f} s")
    results = REPO / "results" / "full"
    print(f"evaluation results (Tables 1 and 2, plots): {results}"
          + ("" if (results / "tables.md").is_file() else "  (not there yet: run `humous reproduce --profile full`)"))
    if record_timings(done, measured, args.profile, complete=not args.only):
        # the README's table and the notebook headers show the record: keep them in step with it
        changed = update_headers() + ([Path("README.md")] if update_readme_times() else [])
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
    from .doctor import report  # lazy: see the module docstring
    text, code = report()
    print(text)
    return code


def _readme(args):

    from .evaluation import update_readme  # lazy: see the module docstring
    print("updated", update_readme(json.loads(Path(args.results).read_text())), "and RESULTS.md")


def _export_html(args):
    from .html_export import export_html  # lazy: see the module docstring
    from .runner import notebook_paths  # lazy: see the module docstring
    pages = export_html(notebook_paths(Path(args.executed), args.only), Path(args.out))
    print(f"wrote {len(pages)} pages and their widget JavaScript into {args.out}; open {pages[0]} in a browser")


def _headers(args):
    from .doctor import update_headers, update_readme_times  # lazy: see the module docstring
    for path in update_headers():
        print("updated", path.name)
    if update_readme_times():
        print("updated the README's notebook times")


def _experiments_page(args):
    from . import experiments_page as page  # lazy: see the module docstring
    if args.check:
        names = page.stale()
        if names:
            raise SystemExit(f"{page.PAGE} is stale in: {', '.join(names)}; run `humous experiments-page`")
        print(f"{page.PAGE}: every record block matches its JSON")
        return
    names = page.update()
    print(f"rewrote {', '.join(names)} in {page.PAGE}" if names else f"{page.PAGE} is current")


def _handout(args):
    from .handout import write_handouts  # lazy: see the module docstring
    written = write_handouts(Path(args.out), args.only)
    for kind, paths in written.items():
        print(f"{kind:>10}: {len(paths)} notebooks in {Path(args.out) / kind}")


def _verify_full(args):
    from .full_check import verify_full  # lazy: see the module docstring
    return verify_full(Path(args.out).resolve(), args.timeout, every=args.all)


def _reproduce(args):
    if args.update_readme and args.profile != "full":  # refused now, not after the run
        raise ValueError(f"--update-readme: the README's block holds the full profile's results; got --profile {args.profile}")
    if args.workers is not None or args.scheduler is not None:
        import importlib.util
        if importlib.util.find_spec("distributed") is None:
            raise ValueError("--workers / --scheduler: Dask distributed is not installed; pip install 'humous_lite[scale]'")
    from .evaluation import evaluate  # lazy: see the module docstring
    from .evaluation.cluster import dask_client
    with dask_client(args.workers, args.scheduler) as client:
        results = evaluate(args.profile, out=args.out, data=args.data, device=args.device, client=client)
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
    from . import recipes, zoo  # lazy: see the module docstring
    if args.name == "evaluator":
        _, payload = recipes.train_evaluator(args.profile)
        print(f"trained the evaluator ({args.profile}): final loss {payload['history'][-1]['loss']:.4f} in {payload['seconds']} s")
        if args.export:
            print("exported", zoo.export_evaluator(payload, where=args.where))
        return
    out = Path(args.out or REPO / "build" / "zoo" / f"{args.name}-{args.profile}.pt")
    payload = recipes.train_recipe(args.name, args.profile, out=out, resume=out if args.resume and out.is_file() else None)
    print(f"trained {args.name} ({args.profile}): {payload['step']} steps, final loss {payload['history'][-1]['loss']:.4f}; {out}")
    if args.export:
        print("exported", zoo.export(args.name, payload, where=args.where))


def main(argv=None):
    parser = argparse.ArgumentParser(prog="humous", description="humous_lite: data, stubs and notebooks")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("data", help="build a synthetic HumanML3D folder")
    p.add_argument("--out", default=str(REPO / "data" / "synthetic"))
    p.add_argument("--num", type=int, default=2000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--split", default="0.8,0.05,0.15", help="train,val,test fractions")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--mirror", action="store_true", help="add HumanML3D's mirrored copies (M-prefixed)")
    p.set_defaults(func=_data)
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
    p.set_defaults(func=_export_html)
    p = sub.add_parser("headers", help="write the recorded times (notebooks/params/timings.json) into each notebook's header and the README's table")
    p.set_defaults(func=_headers)
    p = sub.add_parser("experiments-page", help="rewrite docs/experiments.md's measured blocks from the benchmark JSON in docs/records/")
    p.add_argument("--check", action="store_true", help="only report the blocks that are stale (exit 1)")
    p.set_defaults(func=_experiments_page)
    p = sub.add_parser("handout", help="student copies (solutions cleared with nbgrader) and instructor copies of the notebooks")
    p.add_argument("--out", required=True, help="a new or empty folder")
    p.add_argument("--only", default=None, help="notebook keys, e.g. 02,03 or a for appendix A (default: all)")
    p.set_defaults(func=_handout)
    p = sub.add_parser("verify-full", help="run the notebooks whose full-profile checks the shipped checkpoints "
                                           "decide, and record what passed (tests/test_full_profile_guard.py)")
    p.add_argument("--out", default=str(REPO / "build" / "verify-full"))
    p.add_argument("--timeout", type=int, default=1800, help="per-cell timeout in seconds")
    p.add_argument("--all", action="store_true", help="every guarded notebook, not only those whose recorded pass no longer holds")
    p.set_defaults(func=_verify_full)
    p = sub.add_parser("zoo-train", help="retrain a zoo checkpoint with its recorded recipe")
    p.add_argument("name")
    p.add_argument("--profile", choices=("smoke", "full"), default="full")
    p.add_argument("--out", default=None, help="training checkpoint (default build/zoo/<name>-<profile>.pt)")
    p.add_argument("--resume", action="store_true", help="continue from --out if it exists")
    p.add_argument("--export", action="store_true", help="write the float16 weights into humous_lite/checkpoints/")
    p.add_argument("--where", default=None, help="where it was trained, for the manifest")
    p.set_defaults(func=_zoo_train)
    p = sub.add_parser("reproduce", help="the paper's evaluation (Tables 1 and 2) into results/<profile>/; resumable")
    p.add_argument("--profile", choices=("smoke", "full", "paper"), default="full")
    p.add_argument("--out", default=None, help="results folder (default results/<profile>)")
    p.add_argument("--data", default=None, help="a split spec such as synthetic:2000:1 or a HumanML3D folder whose "
                   "Mean/Std match the checkpoints' (default: the checkpoints' own data)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--workers", type=int, default=None, help="generate on a local Dask cluster of N single-thread workers")
    p.add_argument("--scheduler", default=None, help="generate on an existing Dask cluster (its scheduler's address)")
    p.add_argument("--update-readme", action="store_true", help="write the tables into README.md's generated block")
    p.set_defaults(func=_reproduce)
    args = parser.parse_args(argv)
    try:
        return args.func(args) or 0
    except USER_ERRORS as e:  # the package's argument checks: the message says what is wrong, no traceback
        print(f"humous {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
