"""Notebooks: committed clean, parameterised, and every one runs alone with its smoke profile."""
import json
import re
from pathlib import Path

import nbformat
import papermill as pm
import pytest
import yaml

from conftest import NOTEBOOKS, notebook_paths

NBS = notebook_paths()


def test_there_are_notebooks():
    assert [p.name for p in NBS][:1] == ["00_motion_representation.ipynb"]


@pytest.mark.parametrize("nb", NBS, ids=lambda p: p.stem)
def test_clean_and_parameterised(nb):
    data = json.loads(nb.read_text())
    outputs = sum(len(c.get("outputs", [])) for c in data["cells"] if c["cell_type"] == "code")
    assert outputs == 0, f"{nb.name} is committed with {outputs} outputs: clear them before committing"
    counts = [c.get("execution_count") for c in data["cells"] if c["cell_type"] == "code"]
    assert all(c is None for c in counts), f"{nb.name} has execution counts"
    tagged = [c for c in data["cells"] if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(tagged) == 1, f"{nb.name} needs exactly one cell tagged 'parameters', found {len(tagged)}"
    assert data["metadata"]["kernelspec"]["name"] == "python3"
    declared = pm.inspect_notebook(str(nb))
    assert "PROFILE" in declared and declared["PROFILE"]["default"] == '"full"'
    for profile in ("smoke", "full"):
        path = NOTEBOOKS / "params" / f"{nb.stem}.{profile}.yaml"
        assert path.is_file(), f"missing {path}"
        keys = set(yaml.safe_load(path.read_text()))
        assert keys <= set(declared), f"{path.name} sets unknown parameters {keys - set(declared)}"


def test_cleanliness_check_can_fail(tmp_path):
    nb = nbformat.read(NBS[0], as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    code[1].outputs = [nbformat.v4.new_output("stream", text="hi")]
    path = tmp_path / NBS[0].name
    nbformat.write(nb, path)
    with pytest.raises(AssertionError, match="committed with 1 outputs"):
        test_clean_and_parameterised(path)


@pytest.mark.slow
@pytest.mark.parametrize("nb", NBS, ids=lambda p: p.stem)
def test_smoke_run(nb, executed_notebooks):
    out = nbformat.read(executed_notebooks[nb.stem], as_version=4)
    errors = [o for c in out.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors, errors[:1]
    ran = [c for c in out.cells if c.cell_type == "code" and c.get("execution_count")]
    assert len(ran) == sum(c.cell_type == "code" for c in out.cells)
    injected = [c for c in out.cells if "injected-parameters" in c.metadata.get("tags", [])]
    assert injected and "PROFILE = \"smoke\"" in injected[0].source


@pytest.mark.slow
@pytest.mark.parametrize("nb", NBS, ids=lambda p: p.stem)
def test_every_self_check_passes_in_the_instructor_copy(nb, executed_notebooks):
    """The notebooks carry their solutions (the instructor copy): every self-check must say it matched."""
    out = nbformat.read(executed_notebooks[nb.stem], as_version=4)
    checks = [c for c in out.cells if c.cell_type == "code" and c.source.startswith("# Self-check")]
    assert checks, f"{nb.name}: no self-check cell"
    for c in checks:
        text = "".join(o.get("text", "") for o in c.get("outputs", []))
        assert "✅" in text and "Not attempted" not in text, (nb.name, text)


@pytest.mark.parametrize("nb", NBS, ids=lambda p: p.stem)
def test_defaults_are_the_full_profile(nb):
    """Opened in JupyterLab, a notebook runs what `make` runs: its parameter defaults equal its full profile."""
    import ast
    declared = pm.inspect_notebook(str(nb))
    full = yaml.safe_load((NOTEBOOKS / "params" / f"{nb.stem}.full.yaml").read_text())
    differ = {k: (declared[k]["default"], v) for k, v in full.items() if ast.literal_eval(declared[k]["default"]) != v}
    assert not differ, f"{nb.name}: defaults differ from the full profile: {differ}"


def sections_without_a_check(path: Path) -> list[str]:
    """The numbered sections ("## 3 · ...") of a notebook that hold no code cell with an ``assert``."""
    section, checked = None, {}
    for cell in json.loads(path.read_text())["cells"]:
        src = "".join(cell["source"])
        if cell["cell_type"] == "markdown":
            for line in src.splitlines():
                m = re.match(r"^## (\d+) ·", line)
                if m:
                    section = m.group(1)
                    checked.setdefault(section, False)
                elif line.startswith("## "):
                    section = None                      # Setup, an exercise, the Summary
        elif section is not None and re.search(r"^\s*assert ", src, re.M):
            checked[section] = True
    return [s for s, ok in checked.items() if not ok]


@pytest.mark.parametrize("nb", NBS, ids=lambda p: p.stem)
def test_every_section_ends_in_a_check(nb):
    assert sections_without_a_check(nb) == [], f"{nb.name}: sections without an assert: {sections_without_a_check(nb)}"


def test_the_section_check_can_fail(tmp_path):
    path = tmp_path / "x.ipynb"
    cells = [{"cell_type": "markdown", "source": ["## 1 · One\n"]}, {"cell_type": "code", "source": ["assert 1\n"]},
             {"cell_type": "markdown", "source": ["## 2 · Two\n"]}, {"cell_type": "code", "source": ["print(2)  # assert\n"]}]
    path.write_text(json.dumps({"cells": cells}))
    assert sections_without_a_check(path) == ["2"]
