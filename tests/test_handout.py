"""Student and instructor copies: nbgrader clears every solution, the student copy still runs, nothing is overwritten."""
import json
import re

import nbformat
import pytest

from conftest import notebook_paths

pytest.importorskip("nbgrader")
from humous_lite.workshop.handout import MARKER, write_handouts  # noqa: E402

SOLUTION = re.compile(r"### BEGIN SOLUTION\n(.*?)### END SOLUTION", re.S)


def solutions(path) -> list[str]:
    cells = json.loads(path.read_text())["cells"]
    return [m.group(1) for c in cells if c["cell_type"] == "code" for m in SOLUTION.finditer("".join(c["source"]))]


def test_every_notebook_has_a_marked_exercise_in_a_solution_cell():
    for nb in notebook_paths():
        cells = json.loads(nb.read_text())["cells"]
        marked = [c for c in cells if "### BEGIN SOLUTION" in "".join(c["source"])]
        assert marked, f"{nb.name}: no exercise marked with ### BEGIN SOLUTION / ### END SOLUTION"
        for c in marked:
            assert c["metadata"].get("nbgrader", {}).get("solution") is True, f"{nb.name}: a solution outside a solution cell"


def test_student_copies_hold_no_solution_line(tmp_path):
    written = write_handouts(tmp_path / "h")
    assert (tmp_path / "h" / MARKER).is_file()
    for src, student, instructor in zip(notebook_paths(), written["student"], written["instructor"]):
        assert student.name == instructor.name == src.name
        text = student.read_text()
        assert "### BEGIN SOLUTION" not in text and "raise NotImplementedError()" in text
        for body in solutions(src):
            for line in body.strip().splitlines():
                if len(line.strip()) > 12:      # a solution's real lines, not "return avg, traj"-sized fragments
                    assert json.dumps(line)[1:-1] not in text, f"{student.name} still shows {line.strip()!r}"
        assert solutions(instructor) == solutions(src)
        for copy in (student, instructor):
            assert all(not c.get("outputs") for c in json.loads(copy.read_text())["cells"] if c["cell_type"] == "code")
            assert (copy.parent / "params" / f"{src.stem}.smoke.yaml").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("nb", notebook_paths(), ids=lambda p: p.stem)
def test_every_student_copy_runs_and_says_not_attempted(nb, executed_student_copies):
    """CI's other half: the instructor copies are the notebooks themselves (test_notebooks runs them and
    checks that every self-check passes); the student copies must run too, and say "Not attempted yet"."""
    cells = nbformat.read(str(executed_student_copies[nb.stem]), as_version=4).cells   # a failing cell raised there
    checks = [c for c in cells if c.cell_type == "code" and c.source.startswith("# Self-check")]
    assert checks, f"{nb.name}: no self-check cell"
    for c in checks:
        text = "".join(o.get("text", "") for o in c.get("outputs", []))
        assert "Not attempted yet" in text, (nb.name, text)


def test_nothing_is_overwritten(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("x")
    with pytest.raises(FileExistsError, match="is not empty; choose a new or empty folder"):
        write_handouts(tmp_path / "mine")
    write_handouts(tmp_path / "h", only="02")
    with pytest.raises(FileExistsError, match="an earlier handout"):
        write_handouts(tmp_path / "h", only="02")
    assert (tmp_path / "mine" / "thesis.tex").read_text() == "x"
    with pytest.raises(ValueError, match="out: expected a folder"):
        write_handouts("")


def test_the_student_copy_is_what_nbgrader_itself_produces(handout):
    """Conformance: the same notebook through nbgrader's ClearSolutions and LockCells (and nbconvert's
    ClearOutput) directly."""
    from nbconvert.preprocessors import ClearOutputPreprocessor
    from nbgrader.preprocessors import ClearSolutions, LockCells
    for src, student in zip(notebook_paths(), handout["student"]):
        nb = nbformat.read(str(src), as_version=4)
        nb, res = ClearOutputPreprocessor().preprocess(nb, {})
        nb, res = ClearSolutions().preprocess(nb, res)
        nb, _ = LockCells().preprocess(nb, res)
        ours = nbformat.read(str(student), as_version=4)
        assert [c.source for c in ours.cells] == [c.source for c in nb.cells], student.name
        assert [c.metadata for c in ours.cells] == [c.metadata for c in nb.cells], student.name


def test_the_student_copy_locks_its_self_checks(handout):
    """The graded cells cannot be edited or deleted in JupyterLab; the cells the students write in stay editable."""
    for student in handout["student"]:
        cells = nbformat.read(str(student), as_version=4).cells
        checks = [c for c in cells if c.metadata.get("nbgrader", {}).get("grade")]
        assert checks and all(c.metadata.get("editable") is False and c.metadata.get("deletable") is False
                              for c in checks), student.name
        answers = [c for c in cells if c.metadata.get("nbgrader", {}).get("solution")]
        assert answers and all(c.metadata.get("editable", True) for c in answers), student.name
