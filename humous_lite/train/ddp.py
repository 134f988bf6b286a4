"""Data-parallel training through ``torch.distributed``: W processes, one shard of every batch each.

Every rank draws the whole global batch ``B`` from the same generator (indices, timesteps, noise, hints),
so the draws and the generator's state are the same on every rank and for every W; rank r computes
samples ``[r B/W, (r+1) B/W)``. A loss normalised by a count over the batch (frames, gated samples) is
divided by the global count, so that the mean of the ranks' gradients, which is what one all-reduce of
the gradients gives (DDP's rule), is the gradient of the one-process loss. Backend: gloo on CPU, nccl on
CUDA. Only rank 0 writes checkpoints (atomically), so a rank that dies leaves the last complete one;
every rank waits for the last write before ``train`` returns.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

from ..checks import as_device


@dataclass(frozen=True)
class Ranks:
    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0

    def shard(self, batch_size: int) -> slice:
        """This rank's samples of a global batch."""
        per = batch_size // self.world
        return slice(self.rank * per, (self.rank + 1) * per)


def current() -> Ranks:
    """This process's rank and the world size (0 of 1 without an initialised process group)."""
    if dist.is_available() and dist.is_initialized():
        return Ranks(dist.get_rank(), dist.get_world_size())
    return Ranks()


def check_world(batch_size: int, world: int, name: str = "world size"):
    """The global batch must split evenly: one clear error naming ``name`` otherwise."""
    if batch_size % world:
        raise ValueError(f"{name}: expected a divisor of the batch size {batch_size} (each process gets batch_size / "
                         f"world size samples of every batch), got {world}")


def from_rank0(value):
    """Rank 0's ``value`` (a small picklable object) on every rank; ``value`` itself outside a process group."""
    if not (dist.is_available() and dist.is_initialized()):
        return value
    box = [value]
    dist.broadcast_object_list(box, src=0)
    return box[0]


def init_from_env(device: str = "cpu") -> tuple[Ranks, torch.device]:
    """Join the process group that ``torchrun`` describes in the environment (gloo on CPU, nccl on CUDA);
    each CUDA rank takes the GPU of its local rank. Without torchrun's variables: one process."""
    dev = as_device(device, "--device")
    if "WORLD_SIZE" not in os.environ or dist.is_initialized():
        return current(), dev
    if dev.type == "cuda":
        dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
        as_device(dev, "--device")  # a rank without its GPU says so
        torch.cuda.set_device(dev)
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"--device: expected 'cpu' or 'cuda' for several processes (gloo or nccl), got {device!r}")
    dist.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    return current(), dev


def average_gradients(params: list[torch.Tensor], ranks: Ranks):
    """Every parameter's gradient replaced by its mean over the ranks: one all-reduce of the flat gradients."""
    if ranks.world == 1:
        return
    # every rank sends every parameter (zeros where it has no gradient), and a flag per parameter, so that
    # the layouts agree; a parameter no rank has a gradient for keeps None, as in one process
    flat = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in params])
    has = torch.tensor([p.grad is not None for p in params], dtype=flat.dtype, device=flat.device)
    dist.all_reduce(flat, op=dist.ReduceOp.SUM)
    dist.all_reduce(has, op=dist.ReduceOp.SUM)
    flat /= ranks.world
    offset = 0
    for p, n in zip(params, has.tolist()):
        if n > 0:
            if p.grad is None:
                p.grad = torch.zeros_like(p)
            p.grad.copy_(flat[offset:offset + p.numel()].view_as(p))
        offset += p.numel()


def sum_over_ranks(x: torch.Tensor, ranks: Ranks) -> torch.Tensor:
    """``x`` summed over the ranks (``x`` itself for one process)."""
    if ranks.world == 1:
        return x
    x = x.clone()
    dist.all_reduce(x, op=dist.ReduceOp.SUM)
    return x


def wait_for_everyone(ranks: Ranks):
    """Return on every rank only when all have arrived (accelerate's name): after rank 0 writes a
    checkpoint, no rank goes on to read it (a resume in the same script) before it is on disk."""
    if ranks.world > 1:
        dist.barrier()


def close():
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()
