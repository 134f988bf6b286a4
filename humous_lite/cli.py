"""The ``humous`` command.

    humous data --out data/synthetic --num 2000 --seed 1   build a synthetic HumanML3D folder
    humous stub                                            regenerate data_stubs/humanml3d from its recipe
    humous notebooks [--profile smoke|full] [--out build]  execute the notebook sequence with papermill
    humous zoo-train mdm_t2m --profile full --export      retrain a shipped checkpoint from its recipe
    humous reproduce [--profile smoke|full|paper]          the paper's Tables 1 and 2 into results/<profile>/
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _data(args):
    from .data.synthetic import build_dataset
    fractions = tuple(float(x) for x in args.split.split(","))
    root = build_dataset(args.out, args.num, seed=args.seed, split_fractions=fractions, overwrite=args.overwrite,
                         mirror=args.mirror)
    print(f"wrote {args.num * (2 if args.mirror else 1)} motions to {root}")


def _stub(args):
    from .data.synthetic import STUB_CONFIG, build_dataset
    c = STUB_CONFIG
    root = build_dataset(REPO / "data_stubs" / "humanml3d", c["num_motions"], c["seed"], c["split_fractions"], overwrite=True)
    print(f"regenerated {root}")


def notebook_paths(folder: Path) -> list[Path]:
    return sorted(p for p in folder.glob("[0-9][0-9]_*.ipynb"))


def _notebooks(args):
    import os

    import papermill as pm
    import yaml

    nb_dir = REPO / "notebooks"
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("TQDM_DISABLE", "1" if args.profile == "smoke" else "0")
    done = []
    for nb in notebook_paths(nb_dir):
        params = {"PROFILE": args.profile}
        param_file = nb_dir / "params" / f"{nb.stem}.{args.profile}.yaml"
        if param_file.is_file():
            params.update(yaml.safe_load(param_file.read_text()) or {})
        target = out / nb.name
        t0 = time.time()
        print(f"running {nb.name} ({args.profile}) ...", flush=True)
        pm.execute_notebook(str(nb), str(target), parameters=params, kernel_name="python3", cwd=str(nb_dir),
                            progress_bar=False, execution_timeout=args.timeout)
        done.append((target, time.time() - t0))
    print("\nexecuted notebooks:")
    for target, seconds in done:
        print(f"  {target}  ({seconds:.1f} s)")
    print(f"total {sum(s for _, s in done):.1f} s")
    results = REPO / "results" / "full"
    print(f"evaluation results (Tables 1 and 2, plots): {results}"
          + ("" if (results / "tables.md").is_file() else "  (not there yet: run `humous reproduce --profile full`)"))


def _reproduce(args):
    from .evaluation import evaluate
    results = evaluate(args.profile, out=args.out, data=args.data, device=args.device)
    out = Path(args.out) if args.out else REPO / "results" / args.profile
    print(f"\n{results['cases']} cases, {len(results['generation_seconds'])} methods, {results['wall_seconds']:.0f} s")
    for c in results["claims"]:
        print(f"  {c['verdict']:<32} {c['claim']}")
    print(f"results: {out}  (results.json, table1.csv, table2.csv, tables.md, error_vs_density.png, skating_vs_error.png)")
    if args.update_readme:
        from .evaluation import update_readme
        print("updated", update_readme(results))


def _zoo_train(args):
    from . import zoo
    if args.name == "evaluator":
        _, payload = zoo.train_evaluator(args.profile)
        print(f"trained the evaluator ({args.profile}): final loss {payload['history'][-1]['loss']:.4f} in {payload['seconds']} s")
        if args.export:
            print("exported", zoo.export_evaluator(payload, where=args.where))
        return
    out = Path(args.out or REPO / "build" / "zoo" / f"{args.name}-{args.profile}.pt")
    payload = zoo.train(args.name, args.profile, out=out, resume=out if args.resume and out.is_file() else None)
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
    p.set_defaults(func=_notebooks)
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
    p.add_argument("--data", default=None, help="split spec (default: the evaluator's training data)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--update-readme", action="store_true", help="write the tables into README.md's generated block")
    p.set_defaults(func=_reproduce)
    args = parser.parse_args(argv)
    args.func(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
