"""Per-sample random numbers: a sample's noise depends on its own seed and length, never on its batch.

A batch sampled with ``seed=s`` gives sample i the seed ``sample_seeds(s, B)[i]``, drawn from (s, i) by
numpy's ``SeedSequence``; each sample draws its noise from its own ``torch.Generator`` over its own frames:

    model.sample(captions, lengths, seed=0)[1][3]
    model.sample([captions[3]], [lengths[3]], seed=sample_seeds(0, len(captions))[3:4])[1][0]

are the same motion (to float tolerance). A list of seeds (one per sample) is used as it is.
Why a hash of (s, i), not ``s + i``: the batches of seeds 0 and 1 would share all but one noise. Why each
sample's own length: a draw over the batch's longest clip would move the generator by an amount that
depends on the other clips. Padding frames get zeros; the models mask them.
``randn_tensor`` follows diffusers': a list of generators draws one row each, one generator (or None) all.
"""
from __future__ import annotations

import numbers

import numpy as np
import torch

from .checks import _short, as_int


def sample_seeds(seed: int, n: int) -> list[int]:
    """The seeds of the ``n`` samples of a batch drawn with ``seed`` (>= 0): sample i's from (seed, i)."""
    seed, n = as_int(seed, "seed", minimum=0), as_int(n, "n", minimum=0)
    return [int(np.random.SeedSequence([seed, i]).generate_state(1, dtype=np.uint64)[0]) for i in range(n)]


#: a per-sample seed seeds a ``torch.Generator``, which takes 64 bits
MAX_SEED = 2 ** 64 - 1


def as_seeds(seed, n: int, name: str = "seed") -> list[int]:
    """``seed`` as one seed per sample: an int (or a 0-d integer tensor or array) expands with
    :func:`sample_seeds`, a list (or a 1-D integer tensor or array) of ``n`` seeds in 0..2^64 - 1 is taken
    as it is."""
    if isinstance(seed, (torch.Tensor, np.ndarray)):
        integral = seed.dtype.kind in "iu" if isinstance(seed, np.ndarray) else \
            not (seed.dtype == torch.bool or seed.is_floating_point() or seed.is_complex())
        if not integral or seed.ndim > 1:
            raise ValueError(f"{name}: expected an integer >= 0 or a list of {n} of them (one per sample), got "
                             f"{_short(seed)} (dtype {seed.dtype}, shape {tuple(seed.shape)})")
        seed = seed.tolist()  # a 0-d one gives a Python int, a 1-D one a list
    if isinstance(seed, (numbers.Number, np.bool_)):
        return sample_seeds(as_int(seed, name, minimum=0), n)  # as_int refuses bools and 2.5
    if isinstance(seed, (str, bytes, dict, set, frozenset)) or not hasattr(seed, "__len__"):
        raise ValueError(f"{name}: expected an integer >= 0 or a list of {n} of them (one per sample), got {_short(seed)}")
    seeds = [as_int(s, f"{name}[{i}]", minimum=0) for i, s in enumerate(seed)]
    if len(seeds) != n:
        raise ValueError(f"{name}: expected {n} seeds (one per sample), got {len(seeds)}")
    big = [i for i, s in enumerate(seeds) if s > MAX_SEED]
    if big:
        raise ValueError(f"{name}[{big[0]}]: expected a seed in 0..2^64 - 1 (a torch.Generator's), got {seeds[big[0]]}")
    return seeds


def generators(seed, n: int, name: str = "seed") -> list[torch.Generator]:
    """One ``torch.Generator`` per sample, seeded from ``seed`` (see :func:`as_seeds`)."""
    return [torch.Generator().manual_seed(s) for s in as_seeds(seed, n, name)]


def randn_tensor(shape, generator=None, lengths=None, dtype=torch.float32, device=None) -> torch.Tensor:
    """Standard normal noise of ``shape`` ``(B, N, ...)``, drawn on the generators' device (the CPU) and
    moved to ``device`` (None: left there), so that a seed gives the same numbers on every device.

    ``generator``: None or one ``torch.Generator`` draws the whole tensor (as ``torch.randn``); a list of
    B generators draws row i from generator i. ``lengths`` (with a list): row i draws only its first
    ``lengths[i]`` frames and is zero past them, so that its numbers do not depend on N.
    """
    shape = tuple(int(s) for s in shape)
    if not isinstance(generator, (list, tuple)):
        out = torch.randn(shape, generator=generator, dtype=dtype)
        return out if device is None else out.to(device)
    if len(generator) != shape[0]:
        raise ValueError(f"generator: expected {shape[0]} generators (one per sample), got {len(generator)}")
    out = torch.zeros(shape, dtype=dtype)
    for i, g in enumerate(generator):
        m = shape[1] if lengths is None else int(lengths[i])
        if not 0 <= m <= shape[1]:
            raise ValueError(f"lengths[{i}]: expected 0..{shape[1]} frames, got {m}")
        out[i, :m] = torch.randn((m, *shape[2:]), generator=g, dtype=dtype)
    return out if device is None else out.to(device)
