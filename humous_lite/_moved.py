"""Old import paths of modules that moved into the package's folders, kept working for one release.

``import humous_lite.refine`` still gives ``humous_lite.sampling.refine`` (the same module object, so
state and monkeypatches are shared) and warns once with the new path. A finder on ``sys.meta_path``
does it, rather than one stub file per old name, so the tree shows only the new layout.
"""
from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

MOVED = {  # old module (under humous_lite) -> its new place
    "pipeline": "sampling.pipeline", "guidance": "sampling.guidance", "omnicontrol": "sampling.omnicontrol",
    "foot_guidance": "sampling.foot_guidance", "refine": "sampling.refine", "refine_start": "sampling.refine_start",
    "baselines": "evaluation.methods", "departures": "evaluation.departures", "probes": "evaluation.probes",
    "evaluator": "models.evaluator", "zoo": "weights.zoo", "checkpoints": "weights.io", "recipes": "weights.recipes",
    "doctor": "workshop.doctor", "runner": "workshop.runner", "handout": "workshop.handout",
    "html_export": "workshop.html_export", "full_check": "workshop.full_check",
    "experiments_page": "workshop.experiments_page",
}


class _Alias(importlib.abc.Loader):
    def __init__(self, new: str):
        self.new = new

    def create_module(self, spec):
        return importlib.import_module(self.new)

    def exec_module(self, module):
        pass


class MovedFinder(importlib.abc.MetaPathFinder):
    """Resolves ``humous_lite.<old>`` to ``humous_lite.<new>`` with a DeprecationWarning."""

    def find_spec(self, fullname, path=None, target=None):
        prefix, _, old = fullname.partition(".")
        if prefix != "humous_lite" or old not in MOVED:
            return None
        new = f"humous_lite.{MOVED[old]}"
        warnings.warn(f"{fullname} moved to {new}; the old path goes in the next release", DeprecationWarning, stacklevel=3)
        return importlib.util.spec_from_loader(fullname, _Alias(new))


def install() -> None:
    if not any(isinstance(f, MovedFinder) for f in sys.meta_path):
        sys.meta_path.append(MovedFinder())

