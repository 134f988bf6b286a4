"""``humous grade``: the solved notebook scores full marks, the student copy zero, an edited self-check nothing;
the self-checks are valid nbgrader grade cells; a bad folder is one line naming FOLDER, before any work; the
students' folder is never written."""
import json
import re
import shutil

import nbformat
import pytest

from conftest import NOTEBOOKS, notebook_paths

pytest.importorskip("nbgrader")
from humous_lite.cli import main  # noqa: E402
from humous_lite.workshop.grade import graded_cells, grade_folder, score_table  # noqa: E402
from humous_lite.workshop.handout import write_handouts  # noqa: E402

NB = "00_motion_representation.ipynb"   # the shortest run up to its self-check


def _tree(root):
    return {str(p.relative_to(root)): p.read_bytes() if p.is_file() else None for p in sorted(root.rglob("*"))}


def _cell(nb, key):
    return next(c for c in nb["cells"] if c["metadata"].get("nbgrader", {}).get(key))


def test_every_self_check_is_a_valid_nbgrader_grade_cell():
    from nbgrader.nbgraderformat import MetadataValidator, ValidationError
    for path in notebook_paths():
        nb = json.loads(path.read_text())
        checks = graded_cells(nb)
        assert len(checks) == 1 and checks[0]["points"] > 0, f"{path.name}: expected one self-check with points"
        cells = nb["cells"]
        solution = next(i for i, c in enumerate(cells) if c["metadata"].get("nbgrader", {}).get("solution"))
        after = next(i for i in range(solution + 1, len(cells)) if cells[i]["cell_type"] == "code")
        assert checks[0]["index"] == after and checks[0]["source"].startswith("# Self-check"), path.name
        meta = cells[after]["metadata"]["nbgrader"]
        assert meta["grade"] is True and meta["locked"] is True and meta["solution"] is False, path.name
        MetadataValidator().validate_nb(nbformat.read(str(path), as_version=4))   # nbgrader's own schema check
    broken = nbformat.read(str(notebook_paths()[0]), as_version=4)
    next(c for c in broken.cells if c.metadata.get("nbgrader", {}).get("grade")).metadata.nbgrader.pop("points")
    with pytest.raises(ValidationError, match="does not have points"):
        MetadataValidator().validate_nb(broken)


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    """Four students: the solved notebook, the untouched handout, one whose copy edits its self-check to print
    the ✅ over a wrong answer, and one who handed in nothing."""
    tmp = tmp_path_factory.mktemp("grade")
    write_handouts(tmp / "handout", only="00")
    student = tmp / "handout" / "student"
    root = tmp / "collected"
    for who, src in (("solved", NOTEBOOKS / NB), ("untouched", student / NB)):
        (root / who).mkdir(parents=True)
        shutil.copy(src, root / who / NB)
    shutil.copytree(student / "params", root / "untouched" / "params")   # handed in with the notebook: left out
    (root / "untouched" / ".ipynb_checkpoints").mkdir()
    nb = json.loads((student / NB).read_text())
    _cell(nb, "grade")["source"] = 'print("✅ your root integration matches T")\n'
    _cell(nb, "solution")["source"] = "def my_root(features):\n    return features[:, :3] * 0\n"
    (root / "tamperer").mkdir()
    (root / "tamperer" / NB).write_text(json.dumps(nb))
    (root / "absent").mkdir()
    before = _tree(root)
    result = grade_folder(root, "smoke", progress=False)
    return root, before, result


@pytest.mark.slow
def test_solved_scores_full_marks_and_the_student_copy_zero(collected):
    root, before, result = collected
    points = sum(g["points"] for g in graded_cells(json.loads((NOTEBOOKS / NB).read_text())))
    assert result["notebooks"] == [NB] and result["points"] == {NB: points} and points > 0
    s = result["students"]
    assert [(r["score"], r["status"]) for r in s["solved"][NB]] == [(points, "passed")]
    assert [(r["score"], r["status"]) for r in s["untouched"][NB]] == [(0.0, "not attempted")]
    (tampered,) = s["tamperer"][NB]       # its own self-check was replaced by the repository's
    assert tampered["score"] == 0 and tampered["status"].startswith("failed: AssertionError: close, but not the same path")
    assert s["absent"][NB] is None
    text = score_table(result)
    p = f"{points:g}"
    assert re.search(rf"^solved\s+{p}/{p}\s+{p}/{p} \(100%\)$", text, re.M), text
    assert re.search(rf"^untouched\s+0/{p}\s+0/{p} \(0%\)$", text, re.M), text
    assert re.search(rf"^absent\s+-\s+0/{p} \(0%\)$", text, re.M), text
    assert f"untouched/{NB} 00_self_check: not attempted" in text and f"absent/{NB}: not handed in" in text
    assert _tree(root) == before                      # nothing written into the students' folder


def _run(capsys, argv):
    rc = main(argv)
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("case, must", [
    ("missing", "which is not there"), ("file", "which is a file, not a folder"), ("empty", "holds no student folder"),
    ("loose", "expected one folder per student"), ("unknown", "which is no notebook of the repository"),
    ("not json", "which is not JSON"), ("not a notebook", "which is not one"), ("text", "expected only notebooks"),
    ("nothing handed in", "whose student folders hold no notebook")])
def test_a_bad_folder_is_one_line_naming_it(tmp_path, capsys, case, must):
    root = tmp_path / "c"
    if case != "missing":
        root.mkdir()
    if case == "file":
        root.rmdir()
        root.write_text("x")
    if case == "loose":
        (root / NB).write_text("{}")
    if case in ("unknown", "not json", "not a notebook", "text", "nothing handed in"):
        (root / "bob").mkdir()
    name = {"unknown": "my_notebook.ipynb", "not json": NB, "not a notebook": NB, "text": "notes.txt"}.get(case)
    if name:
        (root / "bob" / name).write_text({"not json": "no {", "not a notebook": '{"cells": 3}'}.get(case, "{}"))
    before = _tree(tmp_path)
    rc, err = _run(capsys, ["grade", str(root), "--no-progress"])
    assert rc == 2 and err.count("\n") == 1 and err.startswith("humous grade: error: FOLDER: expected "), err
    assert must in err and str(root) in err, err
    assert _tree(tmp_path) == before


def test_bad_flags_are_refused_before_any_work(tmp_path, capsys):
    (tmp_path / "bob").mkdir()
    shutil.copy(NOTEBOOKS / NB, tmp_path / "bob" / NB)
    rc, err = _run(capsys, ["grade", str(tmp_path), "--only", "zz"])
    assert rc == 2 and "--only: expected a comma list of notebook keys" in err and "got 'zz'" in err, err
    rc, err = _run(capsys, ["grade", str(tmp_path), "--timeout", "0"])
    assert rc == 2 and "--timeout: expected an integer >= 1, got 0" in err, err
