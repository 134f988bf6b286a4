"""Student and instructor copies of the notebooks, with nbgrader's solution markers and preprocessors.

In the notebooks every exercise's solution sits between ``### BEGIN SOLUTION`` and ``### END SOLUTION``, in a
cell that nbgrader's metadata marks as a solution cell; the notebooks themselves are the instructor's
version (and CI runs the solutions). :func:`write_handouts` writes::

    OUT/student/NN_*.ipynb      nbgrader's ClearSolutions: each solution becomes "# YOUR CODE HERE /
                                raise NotImplementedError()"; the self-checks then say "Not attempted yet"
    OUT/instructor/NN_*.ipynb   the notebooks with their solutions
    OUT/*/params/               the smoke and full profiles, so that papermill runs either copy

Every copy is committed-clean (no outputs). The folder must be new or empty: an earlier handout may hold a
student's work, so it is never overwritten. It is written whole (staged beside it, then renamed), under a lock,
so a full or read-only disk, or a second writer, leaves what was there.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

from ..atomic import atomic_paths, lock
from .runner import NOTEBOOKS, notebook_paths

MARKER = ".humous-handout"


def student_copy(path):
    """The notebook at ``path`` with its outputs and solutions cleared (nbgrader's ClearSolutions), and its
    self-checks (nbgrader's grade cells) read-only and undeletable in JupyterLab (nbgrader's LockCells)."""
    import nbformat  # optional: the notebooks extra
    from nbconvert.preprocessors import ClearOutputPreprocessor
    from nbgrader.preprocessors import ClearSolutions, LockCells
    nb = nbformat.read(str(path), as_version=4)
    nb, resources = ClearOutputPreprocessor().preprocess(nb, {})
    nb, resources = ClearSolutions().preprocess(nb, resources)
    nb, _ = LockCells().preprocess(nb, resources)
    return nb


def _check_target(out: Path) -> None:
    if out.is_symlink():
        raise FileExistsError(f"out: expected a real folder (the handout replaces it whole), got {out}, a symbolic link "
                              f"to {os.readlink(out)}; pass the folder itself, e.g. {out.resolve()}")
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"out: {out} exists and is not a folder")
    above = next((a for a in out.parents if a.exists()), None)
    if above is not None and not above.is_dir():
        raise FileExistsError(f"out: expected a folder path, got {out}, below the file {above}")
    if out.is_dir() and any(out.iterdir()):
        what = "an earlier handout (students may have worked in it)" if (out / MARKER).is_file() else "not empty"
        raise FileExistsError(f"out: {out} is {what}; choose a new or empty folder")


def write_handouts(out, only: str | None = None) -> dict[str, list[Path]]:
    """Write the student and instructor copies of the notebooks (``only``: e.g. "02,03") into ``out``."""
    out = Path(out)
    if str(out).strip() in ("", "."):
        raise ValueError(f"out: expected a folder for the handout, got {str(out)!r}")
    _check_target(out)
    paths = notebook_paths(NOTEBOOKS, only)
    written: dict[str, list[Path]] = {"student": [], "instructor": []}
    with lock(out, "out"), atomic_paths(out, folder=True, what="out") as (tmp,):
        _check_target(out)  # again, now that no other writer can fill it
        for kind in written:
            (tmp / kind / "params").mkdir(parents=True)
            for p in paths:
                nb = student_copy(p) if kind == "student" else _without_outputs(p)
                _write(nb, tmp / kind / p.name)
                for params in sorted((NOTEBOOKS / "params").glob(f"{p.stem}.*.yaml")):
                    shutil.copy2(params, tmp / kind / "params" / params.name)
                written[kind].append(out / kind / p.name)
        (tmp / MARKER).write_text("written by `humous handout`\n")
    return written


def _write(nb, path: Path):
    import nbformat  # optional: the notebooks extra (imported where it is used: it takes seconds)
    nbformat.write(nb, str(path))


def _without_outputs(path):
    import nbformat  # optional: the notebooks extra
    from nbconvert.preprocessors import ClearOutputPreprocessor
    nb, _ = ClearOutputPreprocessor().preprocess(nbformat.read(str(path), as_version=4), {})
    return nb
