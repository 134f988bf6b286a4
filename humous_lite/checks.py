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
    """A non-empty list (or tuple, or 1-D array) of strings. Refused: a single string (it would be read as
    one caption per letter), a dict or a set (their keys would be taken as captions, a set's in no order),
    an iterator and a tensor."""
    if isinstance(captions, str):
        raise ValueError(f"{name}: expected a list of captions, got the string {_short(captions)}; wrap it: [{_short(captions)}]")
    if isinstance(captions, np.ndarray) and captions.ndim == 1:
        captions = captions.tolist()
    if not isinstance(captions, (list, tuple)):
        raise ValueError(f"{name}: expected a list of strings (one caption per sample), got {type(captions).__name__} "
                         f"{_short(captions)}")
    captions = list(captions)
    if not captions:
        raise ValueError(f"{name}: expected at least one caption, got an empty list")
    bad = [c for c in captions if not isinstance(c, str)]
    if bad:
        raise ValueError(f"{name}: expected strings, got {type(bad[0]).__name__} {_short(bad[0])}")
    return captions


def as_bool(value, name: str) -> bool:
    """True or False (a numpy bool too); 0, 1, "no" and None are refused: "no" would be read as True."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: expected True or False, got {_short(value)}")
    return bool(value)


#: the largest |scale| of classifier-free guidance. Published settings are 1 to 10 (MDM and OmniControl 2.5);
#: at 1e3 the shipped models' joints leave the scene by tens of metres, at 1e6 by kilometres, and at 1e30
#: the features overflow.
MAX_GUIDANCE_SCALE = 100.0


def guidance_scale(value, name: str) -> float:
    """A classifier-free guidance scale: a finite number in [-MAX_GUIDANCE_SCALE, MAX_GUIDANCE_SCALE]."""
    finite_number(value, name)
    if abs(value) > MAX_GUIDANCE_SCALE:
        raise ValueError(f"{name}: expected a guidance scale in [-{MAX_GUIDANCE_SCALE:g}, {MAX_GUIDANCE_SCALE:g}] "
                         f"(1: the conditional model, 2.5: MDM's), got {_short(value)}")
    return value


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


def float_tensor(x, name: str, expected: str, keep_dtype: bool = False, bound: float | None = None) -> torch.Tensor:
    """A torch tensor of real floats with finite values. Unless ``keep_dtype`` it comes back as float32,
    the models' dtype: float16 and bfloat16 exactly, float64 rounded (a value beyond float32's range is
    refused rather than made infinite). ``bound``: the largest |value| allowed.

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
    convert = not keep_dtype and x.dtype != torch.float32
    if bound is None and not convert:
        return x
    top = float(x.detach().abs().max()) if x.numel() else 0.0
    if bound is not None and top > bound:
        raise ValueError(f"{name}: expected values within +-{bound:g} for {expected}, got one of {top:.3g}")
    if not convert:
        return x
    if top > torch.finfo(torch.float32).max:
        raise ValueError(f"{name}: expected values within float32's range (+-3.4e38) for {expected}, got one of {top:.3g}")
    return x.float()


#: the largest |x_T| accepted: the starting noise is a standard normal draw, which never comes near 1000
#: (1e30 overflows the features)
MAX_NOISE = 1e3
#: the largest |hint position| accepted, metres from the motion's start: a motion of at most 196 frames
#: covers under 100 m, and positions near float32's range overflow the hint's normalisation
MAX_HINT_METRES = 1e3


def check_hint_range(hint, name: str = "hint.positions") -> None:
    """Refuse a hint's positions ``(B, N, 22, 3)`` (on or off the mask) beyond ``MAX_HINT_METRES``: the
    spatial branch normalises every entry before masking, so a huge one off the mask still turns into
    inf * 0 = NaN."""
    top = float(hint.positions.abs().max()) if hint.positions.numel() else 0.0
    if top > MAX_HINT_METRES:
        b, f, j = (int(v) for v in (hint.positions.abs() > MAX_HINT_METRES).any(-1).nonzero()[0])
        raise ValueError(f"{name}: expected metres within +-{MAX_HINT_METRES:g} of the motion's start, got {top:.3g} "
                         f"(first at motion {b}, frame {f}, joint {j})")


def as_device(device, name: str = "device") -> torch.device:
    """``device`` ("cpu", "cuda", "cuda:N", "mps", "meta" or a ``torch.device``) as a ``torch.device`` that
    exists on this machine; anything else is refused, naming ``name``."""
    if not isinstance(device, (str, torch.device)):
        raise ValueError(f"{name}: expected cpu, cuda, cuda:N, mps or meta, got {device!r}")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise ValueError(f"{name}: expected cpu, cuda, cuda:N, mps or meta, got {device!r}") from None
    if dev.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise ValueError(f"{name}: {device!r} asked for, but this machine has no CUDA device (use 'cpu')")
        if dev.index is not None and dev.index >= count:
            raise ValueError(f"{name}: {device!r} asked for, but this machine has {count} CUDA device(s): cuda:0..cuda:{count - 1}")
    elif dev.type == "mps":
        if not (getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()):
            raise ValueError(f"{name}: {device!r} asked for, but this machine has no MPS device (use 'cpu')")
    elif dev.type not in ("cpu", "meta") or (dev.type == "cpu" and dev.index not in (None, 0)):
        raise ValueError(f"{name}: expected cpu, cuda, cuda:N, mps or meta, got {device!r}")
    return dev
