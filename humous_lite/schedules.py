"""Learning-rate schedules: the two shapes the package's optimisers use, as the rate at a step.

- :func:`warmup_then_cosine` (training the denoisers): linear warm-up to the peak, then a cosine from the
  peak down to ``floor`` over the remaining steps.
- :func:`warmup_times_cosine` (motion DNO's, for the refinement and the evaluator): a linear warm-up
  multiplied by one cosine over all the steps, which reaches zero at the end.

They stay two because shipped recipes were trained with each (the arithmetic is in the order those runs
used, so a recipe retrains to the same numbers); both are pure functions of the step, so a resumed run
continues on the same curve.
"""
from __future__ import annotations

import math


def warmup_then_cosine(step: int, total: int, warmup: int, peak: float, floor: float = 0.1) -> float:
    """``peak (step + 1) / warmup`` during the warm-up, then ``peak (floor + (1 - floor) (1 + cos(pi u)) / 2``
    with ``u`` going from 0 to 1 over the remaining steps (and staying at 1 past ``total``)."""
    if step < warmup:
        return peak * (step + 1) / warmup
    u = (step - warmup) / max(total - warmup, 1)
    return peak * (floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * min(u, 1.0))))


def warmup_times_cosine(step: int, total: int, warmup: int, peak: float) -> float:
    """``peak min((step + 1) / warmup, 1) (1 + cos(pi step / total)) / 2``."""
    warm = min((step + 1) / max(warmup, 1), 1.0)
    return peak * warm * 0.5 * (1 + math.cos(math.pi * step / max(total, 1)))
