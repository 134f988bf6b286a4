"""The learning-rate schedule of every optimiser in the package: a linear warm-up and a cosine, as the rate
at a step (a pure function of the step, so a resumed run continues on the same curve).

Two shapes are in use, and :func:`warmup_cosine` gives both (``cosine_from``):

- ``"warmup_end"`` (training the denoisers): linear warm-up to the peak, then a cosine from the peak down
  to ``floor`` over the remaining steps.
- ``"start"`` (motion DNO's, for the refinement and the evaluator): the linear warm-up multiplied by one
  cosine over all the steps, which reaches zero at the end (``floor`` must be 0).

Why both: shipped recipes were trained with each, and the arithmetic is in the order those runs used, so a
recipe retrains to the same numbers.
"""
from __future__ import annotations

import math

SHAPES = ("warmup_end", "start")


def warmup_cosine(step: int, total: int, warmup: int, peak: float, floor: float = 0.0,
                  cosine_from: str = "warmup_end") -> float:
    """The rate at ``step`` of ``total``.

    ``"warmup_end"``: ``peak (step + 1) / warmup`` during the warm-up, then
    ``peak (floor + (1 - floor) (1 + cos(pi u)) / 2)`` with ``u`` going from 0 to 1 over the remaining steps
    (and staying at 1 past ``total``). ``"start"``: ``peak min((step + 1) / warmup, 1) (1 + cos(pi step / total)) / 2``."""
    if cosine_from == "start":
        if floor != 0.0:
            raise ValueError(f"floor: expected 0 with cosine_from='start' (its cosine ends at zero), got {floor}")
        warm = min((step + 1) / max(warmup, 1), 1.0)
        return peak * warm * 0.5 * (1 + math.cos(math.pi * step / max(total, 1)))
    if cosine_from != "warmup_end":
        raise ValueError(f"cosine_from: expected one of {SHAPES}, got {cosine_from!r}")
    if step < warmup:
        return peak * (step + 1) / warmup
    u = (step - warmup) / max(total - warmup, 1)
    return peak * (floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * min(u, 1.0))))
