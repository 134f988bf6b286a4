"""``humous grade FOLDER``: score the exercises students handed in, with the notebooks' own self-checks.

Each exercise is an nbgrader solution cell followed by its self-check, an nbgrader grade cell (``grade: true``
and ``points``). The instructor collects ``FOLDER/<student>/<notebook>.ipynb``, under the repository's notebook
names. Each copy runs in a temporary folder (the student's folder is only read) with a profile's parameters,
injected as ``humous notebooks`` does (papermill), and only up to its last self-check: later cells cannot
change a score. The self-checks' source and points come from the repository's notebook, never from the
copy (nbgrader's autograde restores its locked cells the same way). A self-check scores its points when it
ran without an error and printed a ✅ line; the student copy's "Not attempted yet" scores zero, where
nbgrader's own rule (no error, no stderr) would give full marks.
"""
from __future__ import annotations

import copy
import json
import os
import tempfile
from pathlib import Path

from tqdm.auto import tqdm

from .runner import NOTEBOOKS, notebook_key, notebook_paths

PASSED = "✅"
NOT_ATTEMPTED = "Not attempted yet"
MAX_BYTES = 100e6              # a notebook with its outputs; anything larger is not a handed-in copy
PARAMS_FOLDER = "params"       # what `humous handout` writes beside the notebooks (the repository's are used)


def graded_cells(nb: dict) -> list[dict]:
    """The grade cells of a notebook (as JSON): ``{grade_id, points, source, index}`` in order."""
    out = []
    for i, cell in enumerate(nb["cells"]):
        meta = cell.get("metadata", {}).get("nbgrader", {})
        if meta.get("grade") and not meta.get("solution"):
            out.append({"grade_id": meta["grade_id"], "points": float(meta["points"]), "index": i,
                        "source": "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]})
    return out


def _form(names) -> str:
    return (f"FOLDER/<student>/<notebook>.ipynb, each notebook named as in the repository "
            f"({', '.join(names)})")


def collect(folder, only: str | None = None) -> tuple[dict[str, dict[str, Path]], list[Path]]:
    """``({student: {notebook name: path}}, reference notebooks)`` of a collected folder, checked whole before any
    work; ``only``: notebook keys ("00,02") to grade. Hidden entries (``.ipynb_checkpoints``) and each student's
    ``params/`` folder are left out."""
    references = notebook_paths(NOTEBOOKS, only)
    known = {p.name for p in notebook_paths(NOTEBOOKS)}
    text = str(folder)
    root = Path(text).expanduser()
    if not text.strip():
        raise ValueError(f"folder: expected a folder laid out as {_form(sorted(known))}, got {text!r}")
    if not root.is_dir():
        found = "not there" if not root.exists() else "a file, not a folder"
        raise FileNotFoundError(f"folder: expected a folder laid out as {_form(sorted(known))}, got {text!r}, which is {found}")
    students: dict[str, dict[str, Path]] = {}
    for entry in sorted(root.iterdir()):
        if entry.name.startswith("."):
            continue
        if not entry.is_dir():
            raise ValueError(f"folder: expected one folder per student ({_form(sorted(known))}), got the file {str(entry)!r}")
        students[entry.name] = {}
        for f in sorted(entry.iterdir()):
            if f.name.startswith(".") or (f.name == PARAMS_FOLDER and f.is_dir()):
                continue
            if not f.is_file() or f.suffix != ".ipynb":
                raise ValueError(f"folder: expected only notebooks in each student's folder ({_form(sorted(known))}), "
                                 f"got {str(f)!r}")
            if f.name not in known:
                raise ValueError(f"folder: expected {_form(sorted(known))}, got {str(f)!r}, which is no notebook of the repository")
            _read_copy(f)   # refuses a file that is not a notebook, now rather than after hours of grading
            students[entry.name][f.name] = f
    if not students:
        raise ValueError(f"folder: expected a folder laid out as {_form(sorted(known))}, got {text!r}, which holds no student folder")
    wanted = {p.name for p in references}
    handed_in = {name for nbs in students.values() for name in nbs}
    if only is None:
        references = [p for p in references if p.name in handed_in]
        if not references:
            raise ValueError(f"folder: expected {_form(sorted(known))}, got {text!r}, whose student folders hold no notebook")
    return {s: {n: p for n, p in nbs.items() if n in wanted} for s, nbs in students.items()}, references


def _is_cell(c) -> bool:
    meta = c.get("metadata", {}) if isinstance(c, dict) else None
    source = c.get("source") if isinstance(c, dict) else None
    return (isinstance(meta, dict) and isinstance(meta.get("nbgrader", {}), dict)
            and c.get("cell_type") in ("code", "markdown", "raw")
            and (isinstance(source, str) or isinstance(source, list) and all(isinstance(x, str) for x in source)))


def _is_notebook(nb) -> bool:
    return (isinstance(nb, dict) and nb.get("nbformat") == 4 and isinstance(nb.get("metadata", {}), dict)
            and isinstance(nb.get("cells"), list) and all(_is_cell(c) for c in nb["cells"]))


def _read_copy(path: Path) -> dict:
    """A student's notebook as JSON (it is never written back)."""
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise ValueError(f"folder: expected a notebook of at most {MAX_BYTES / 1e6:.0f} MB, got {str(path)!r}, "
                         f"which is {size / 1e6:.0f} MB")
    try:
        nb = json.loads(path.read_bytes())
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise ValueError(f"folder: expected a Jupyter notebook, got {str(path)!r}, which is not JSON ({e})") from None
    if not _is_notebook(nb):
        raise ValueError(f"folder: expected a Jupyter notebook (nbformat 4), got {str(path)!r}, which is not one")
    return nb


def _prepared(reference: dict, student: dict, parameters: dict):
    """The copy to run: outputs cleared, each self-check as the reference has it, cut after the last one, the
    parameters injected; and the ids of the self-checks the copy no longer has."""
    from papermill.iorw import load_notebook_node  # optional: the notebooks extra
    from papermill.parameterize import parameterize_notebook
    checks = {g["grade_id"]: g for g in graded_cells(reference)}
    cells, missing, last = [], set(checks), -1
    for cell in student["cells"]:
        cell = copy.deepcopy(cell)
        if cell["cell_type"] == "code":
            cell.update(outputs=[], execution_count=None)
        gid = cell.get("metadata", {}).get("nbgrader", {}).get("grade_id")
        if gid in checks and gid in missing:
            ref = reference["cells"][checks[gid]["index"]]
            cell = {"cell_type": "code", "source": checks[gid]["source"], "metadata": copy.deepcopy(ref["metadata"]),
                    "outputs": [], "execution_count": None, **({"id": cell["id"]} if "id" in cell else {})}
            missing.discard(gid)
            last = len(cells)
        elif gid in checks:      # a second cell that claims a self-check's id scores nothing
            del cell["metadata"]["nbgrader"]
        cells.append(cell)
    metadata = {**student.get("metadata", {}),
                "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}}
    with tempfile.TemporaryDirectory(prefix="humous-grade-") as work:   # papermill's reader adds what it needs
        path = Path(work) / "copy.ipynb"
        path.write_text(json.dumps({**student, "metadata": metadata, "cells": cells[:last + 1]}))
        nb = load_notebook_node(str(path))
    return parameterize_notebook(nb, parameters, kernel_name="python3", language="python"), missing


def _status(cell) -> tuple[bool, str]:
    errors = [o for o in cell.get("outputs", []) if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in cell.get("outputs", []) if o.get("output_type") == "stream")
    if errors:
        first = (errors[0].get("evalue") or "").strip().splitlines()
        return False, f"failed: {errors[0].get('ename')}" + (f": {first[0][:120]}" if first else "")
    if NOT_ATTEMPTED in text:
        return False, "not attempted"
    if any(line.lstrip().startswith(PASSED) for line in text.splitlines()):
        return True, "passed"
    return False, f"ran, but printed no {PASSED} line"


def grade_copy(reference: Path, student: Path, profile: str = "smoke", timeout: int = 600) -> list[dict]:
    """Each self-check of ``reference`` scored on the student's copy: ``{grade_id, points, score, status}``."""
    import yaml  # optional: the notebooks extra
    from nbclient import NotebookClient
    ref = json.loads(Path(reference).read_text())
    checks = graded_cells(ref)
    if not checks:
        raise ValueError(f"{reference.name} has no self-check marked as an nbgrader grade cell")
    params = {"PROFILE": profile}
    param_file = NOTEBOOKS / "params" / f"{Path(reference).stem}.{profile}.yaml"
    if param_file.is_file():
        params.update(yaml.safe_load(param_file.read_text()) or {})
    nb, missing = _prepared(ref, _read_copy(Path(student)), params)
    failure = None
    os.environ.setdefault("TQDM_DISABLE", "1")   # the kernel inherits it: no progress bars in the graded outputs
    with tempfile.TemporaryDirectory(prefix="humous-grade-") as work:
        try:
            NotebookClient(nb, timeout=timeout, kernel_name="python3", allow_errors=True, interrupt_on_timeout=True,
                           resources={"metadata": {"path": work}}).execute()
        except Exception as e:  # a dead kernel (the student's code may exit): no self-check of this copy counts
            failure = f"not run: {type(e).__name__}: {str(e).strip().splitlines()[0][:120] if str(e).strip() else ''}"
    ran = {c.metadata.get("nbgrader", {}).get("grade_id"): c for c in nb.cells if c.cell_type == "code"}
    out = []
    for g in checks:
        if g["grade_id"] in missing:
            ok, status = False, "missing: the copy has no cell with this grade_id"
        elif failure is not None:
            ok, status = False, failure
        else:
            ok, status = _status(ran[g["grade_id"]])
        out.append({"grade_id": g["grade_id"], "points": g["points"], "score": g["points"] if ok else 0.0, "status": status})
    return out


def grade_folder(folder, profile: str = "smoke", only: str | None = None, timeout: int = 600,
                 progress: bool = True) -> dict:
    """Every student's copies scored: ``{"notebooks": [names], "points": {name: max}, "students": {student:
    {name: [self-check records] or None (not handed in)}}}``."""
    students, references = collect(folder, only)
    points = {p.name: sum(g["points"] for g in graded_cells(json.loads(p.read_text()))) for p in references}
    jobs = [(s, ref) for s in students for ref in references if ref.name in students[s]]
    graded: dict[str, dict] = {s: {ref.name: None for ref in references} for s in students}
    for s, ref in tqdm(jobs, desc="grading", unit="notebook", disable=not progress):
        graded[s][ref.name] = grade_copy(ref, students[s][ref.name], profile, timeout)
    return {"profile": profile, "notebooks": [p.name for p in references], "points": points, "students": graded}


def _num(x: float) -> str:
    return f"{x:g}"


def score_table(result: dict) -> str:
    """The scores as text: one row per student (each notebook's points and the total), then why each point
    was not given."""
    names, points = result["notebooks"], result["points"]
    keys = [notebook_key(n) for n in names]
    total_max = sum(points.values())
    width = max([7] + [len(s) for s in result["students"]])
    cols = [max(len(k), 2 * len(_num(points[n])) + 1) for k, n in zip(keys, names)]
    lines = [f"{'student':<{width}}  " + "  ".join(f"{k:>{c}}" for k, c in zip(keys, cols)) + "  total"]
    notes = []
    for student, nbs in result["students"].items():
        row, got = [], 0.0
        for name, c in zip(names, cols):
            records = nbs[name]
            if records is None:
                row.append(f"{'-':>{c}}")
                notes.append(f"  {student}/{name}: not handed in")
                continue
            score = sum(r["score"] for r in records)
            got += score
            row.append(f"{_num(score) + '/' + _num(points[name]):>{c}}")
            notes += [f"  {student}/{name} {r['grade_id']}: {r['status']}" for r in records if r["score"] < r["points"]]
        share = f" ({got / total_max:.0%})" if total_max else ""
        lines.append(f"{student:<{width}}  " + "  ".join(row) + f"  {_num(got)}/{_num(total_max)}{share}")
    head = (f"{len(result['students'])} student(s), {len(names)} notebook(s), self-checks run in the "
            f"{result['profile']} profile")
    return "\n".join([head, *lines] + (["points not given:", *notes] if notes else []))
