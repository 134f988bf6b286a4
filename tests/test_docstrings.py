"""Module docstrings state the idea: at most 15 lines each (the representation's format table may run longer),
and no library file keeps lab notes; measurements and their history live in docs/experiments.md and
docs/protocol.md."""
import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "humous_lite"
MAX_LINES = 15
LONGER = {"representation.py"}  # the 263-channel format table is the module's idea
LAB_NOTES = re.compile(r"\bmeasured\b", re.I)


def docstring_lines(path: Path) -> int:
    doc = ast.get_docstring(ast.parse(path.read_text()), clean=False)
    return len(doc.splitlines()) if doc else 0


def test_module_docstrings_are_at_most_15_lines():
    long = {str(p.relative_to(PACKAGE)): n for p in sorted(PACKAGE.rglob("*.py"))
            if (n := docstring_lines(p)) > MAX_LINES and str(p.relative_to(PACKAGE)) not in LONGER}
    assert not long, f"module docstrings over {MAX_LINES} lines (move history and figures to docs/): {long}"


def test_every_library_module_has_a_docstring():
    missing = [str(p.relative_to(PACKAGE)) for p in sorted(PACKAGE.rglob("*.py"))
               if docstring_lines(p) == 0 and p.read_text().strip()]
    assert not missing, f"modules without a docstring: {missing}"


def test_no_library_file_says_measured():
    hits = [f"{p.relative_to(PACKAGE)}:{i}" for p in sorted(PACKAGE.rglob("*.py"))
            for i, line in enumerate(p.read_text().splitlines(), 1) if LAB_NOTES.search(line)]
    assert not hits, f"lab notes in the library (figures go to docs/experiments.md): {hits}"


def test_the_rules_catch_what_they_forbid(tmp_path):
    long = tmp_path / "long.py"
    long.write_text('"""' + "\n".join(f"line {i}" for i in range(MAX_LINES + 1)) + '"""\n')
    assert docstring_lines(long) == MAX_LINES + 1
    assert LAB_NOTES.search("x = 1  # Measured on a 2-core CPU") and not LAB_NOTES.search("measure = 1")
