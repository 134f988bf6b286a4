"""Train a recipe in this process, or as one rank of ``torchrun``:

    torchrun --nproc-per-node 2 -m humous_lite.train mdm_t2m_base --profile smoke --device cpu --out build/zoo/a.pt

Each rank joins the process group that torchrun describes (``train.ddp.init_from_env``), trains on its shard
of every batch, and rank 0 writes ``--out``. ``humous zoo-train NAME --nproc N`` launches this for you.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..weights import recipes
from . import ddp

PROFILES = ("smoke", "full", "paper")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m humous_lite.train", description=__doc__.splitlines()[0])
    p.add_argument("name", metavar="NAME", help="a recipe of humous_lite.weights.recipes.RECIPES")
    p.add_argument("--profile", choices=PROFILES, default="full")
    p.add_argument("--out", required=True, help="the training checkpoint (written by rank 0)")
    p.add_argument("--data", default=None, help="a HumanML3D folder to train on (default: the recipe's)")
    p.add_argument("--base", default=None, help="the model the recipe builds on (default: the shipped one)")
    p.add_argument("--steps", type=int, default=None, help="the run's length (default: the recipe's)")
    p.add_argument("--device", default="cpu", help="cpu, cuda (each rank takes the GPU of its local rank) or mps")
    p.add_argument("--resume", action="store_true", help="continue from --out if it exists")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        ranks, device = ddp.init_from_env(args.device)
    except ValueError as e:
        print(f"humous_lite.train: error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    try:
        resume = ddp.from_rank0(bool(args.resume and out.is_file()))  # one decision: every rank starts at the same step
        if resume and not out.is_file():
            raise FileNotFoundError(f"--resume: rank {ranks.rank} cannot read {out}, which rank 0 resumes from "
                                    "(resuming on several machines needs --out on a disk they share)")
        payload = recipes.train_recipe(args.name, args.profile, out=out, progress=not args.no_progress, data=args.data,
                                       steps=args.steps, base=args.base, device=device, resume=out if resume else None)
    except (ValueError, KeyError, OSError) as e:
        print(f"humous_lite.train: error (rank {ranks.rank}): {e}", file=sys.stderr)
        return 2
    finally:
        ddp.close()
    if ranks.main:
        print(f"trained {args.name} ({args.profile}, {ranks.world} process{'es' if ranks.world > 1 else ''} on "
              f"{device.type}): {payload['step']} steps, final loss {payload['history'][-1]['loss']:.4f}; {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
