"""Argument checks shared by the public entry points.

Each raises ``ValueError("name: expected ..., got ...")`` naming the argument, the form it must have and
what was given, so that a mistyped call fails at the call and not as a NaN or a shape error deep inside.
A valid argument comes back unchanged (or in the one canonical form said below), so checking never moves
a number of a valid call.
"""
from __future__ import annotations

import math
import numbers

import numpy as np
import torch


def _short(value, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def as_int(value, name: str, minimum: int | None = None) -> int:
    """An integer (a float only when it is integral, never a bool), at least ``minimum``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name}: expected an integer, got {_short(value)}")
    if not isinstance(value, numbers.Integral) and not (math.isfinite(value) and float(value).is_integer()):
        raise ValueError(f"{name}: expected an integer, got {_short(value)}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {_short(value)}")
    return int(value)


def finite_number(value, name: str) -> float:
    """A real, finite number (a bool is refused)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {_short(value)}")
    return value


def as_captions(captions, name: str = "captions") -> list[str]:
    """A non-empty list of strings; a single string is refused (it would be read as one caption per letter)."""
    if isinstance(captions, str):
        raise ValueError(f"{name}: expected a list of captions, got the string {_short(captions)}; wrap it: [{_short(captions)}]")
    try:
        captions = list(captions)
    except TypeError:
        raise ValueError(f"{name}: expected a list of captions, got {type(captions).__name__}") from None
    if not captions:
        raise ValueError(f"{name}: expected at least one caption, got an empty list")
    bad = [c for c in captions if not isinstance(c, str)]
    if bad:
        raise ValueError(f"{name}: expected strings, got {type(bad[0]).__name__} {_short(bad[0])}")
    return captions


def as_lengths(lengths, name: str = "lengths") -> torch.Tensor:
    """Frame counts as a ``(B,)`` long tensor: integers >= 1 (integral floats are accepted, 40.7 is not)."""
    try:
        t = torch.as_tensor(lengths)
    except (TypeError, ValueError, RuntimeError):
        raise ValueError(f"{name}: expected integers (frames), got {_short(lengths)}") from None
    t = t.reshape(-1) if t.ndim == 0 else t
    if t.dtype == torch.bool or t.is_complex() or t.ndim != 1:
        raise ValueError(f"{name}: expected a list of integers (frames), got {_short(lengths)}")
    if t.is_floating_point() and not (torch.isfinite(t) & (t == t.round())).all():
        raise ValueError(f"{name}: expected integers (frames), got {_short(t.tolist())}")
    t = t.to(torch.long)
    if not len(t):
        raise ValueError(f"{name}: expected at least one length, got an empty list")
    if (t < 1).any():
        raise ValueError(f"{name}: expected frames >= 1, got {_short(t.tolist())}")
    return t


def float_tensor(x, name: str, expected: str, keep_dtype: bool = False) -> torch.Tensor:
    """A torch tensor of real floats with finite values; float64 comes back as float32 (the models' dtype)
    unless ``keep_dtype``.

    ``expected`` describes the shape for the message, e.g. "(B, N, 22, 3) metres".
    """
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"{name}: expected a torch tensor {expected}, got {type(x).__name__}")
    if not x.is_floating_point():
        raise ValueError(f"{name}: expected a float tensor {expected}, got dtype {x.dtype}")
    if not torch.isfinite(x).all():
        bad = int((~torch.isfinite(x)).sum())
        raise ValueError(f"{name}: contains NaN or infinite values (expected finite ones; {bad} of {x.numel()}, "
                         f"first at {tuple(int(v) for v in (~torch.isfinite(x)).nonzero()[0])})")
    return x.float() if x.dtype == torch.float64 and not keep_dtype else x
