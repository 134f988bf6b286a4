"""Prose that cannot go stale: a decimal figure in a notebook's markdown is rendered by code, marked as stored, or a constant.

Figures a run can change belong in a code cell's output (``display(Markdown(f"..."))``) or in a paragraph
that marks them as stored with the date they were measured ("(stored figures, ..., measured 2026-12-17)").
What may stand in the prose unmarked is listed in :data:`CONSTANTS`, each with the reason no run changes it.
Maths (``$...$``), code spans and section or equation numbers are not figures.
"""
import json
import re

import pytest

from conftest import notebook_paths

FIGURE = re.compile(r"(?<![\w.])\d+\.\d+(?![\w.])")
MARKED = re.compile(r"(stored figures?|measured)\b.{0,100}?20\d\d-\d\d-\d\d", re.S)
NOT_FIGURES = [re.compile(p, re.S) for p in (r"\$\$.*?\$\$", r"\$[^$]*\$", r"`[^`]*`", r"\b(Sec|Secs|Section|Eq|Eqs|Table)\.? ?\d+(\.\d+)*((, | and | or |-)\d+(\.\d+)*)*")]

#: figures that no run changes, with why
CONSTANTS = {
    "0.002": "HumanML3D's foot-contact threshold (m^2 per frame^2)",
    "0.5": "the metrics' 50 cm and 0.5 m/s thresholds, and the exercise's definition",
    "1.0": "an exercise's definition (1.0 when the true motion is nearest)",
    "1.5": "the chain's no-pop threshold (a junction ratio)",
    "1.8": "the occupancy grid's head height (m), a parameter of the room",
    "2.77": "4 ln 2, the probability regulariser's minimum",
    "0.41": "OmniControl's published average error of its branch alone (m)",
    "0.60": "MDM's published average error in OmniControl's ablation (m)",
    "9.5": "the paper's diversity figure",
    "2.5": "the classifier-free guidance scale every sample uses (a setting)",
    "0.136": "the foot-skating ratio of the real HumanML3D clip 012314 (a fixed file; a conformance test checks it)",
    "2.0": "the exercise's target position", "1.65": "the exercise's target position", "2.2": "the exercise's target position",
}


def unmarked_figures(path) -> list[str]:
    found = []
    for i, cell in enumerate(json.loads(path.read_text())["cells"]):
        if cell["cell_type"] != "markdown":
            continue
        for para in re.split(r"\n\s*\n|\n(?=\s*[*-] )", "".join(cell["source"])):
            if MARKED.search(para):
                continue
            for pattern in NOT_FIGURES:
                para = pattern.sub(" ", para)
            found += [f"{path.name} cell {i}: {m.group(0)} in {para.strip()[:90]!r}"
                      for m in FIGURE.finditer(para) if m.group(0) not in CONSTANTS]
    return found


@pytest.mark.parametrize("nb", notebook_paths(), ids=lambda p: p.stem)
def test_no_unmarked_figure_in_the_prose(nb):
    found = unmarked_figures(nb)
    assert not found, "render these with the code beside them, or mark them '(stored figure, <profile>, measured <date>)':\n" + "\n".join(found)


def test_the_prose_check_can_fail(tmp_path):
    nb = json.loads(notebook_paths()[0].read_text())
    nb["cells"].append({"cell_type": "markdown", "id": "x", "metadata": {}, "source": ["The error fell to 0.123 m."]})
    nb["cells"].append({"cell_type": "markdown", "id": "y", "metadata": {},
                        "source": ["It was 0.321 m (stored figure, full profile, measured 2026-12-17); $x = 0.7$, Sec. 3.3."]})
    path = tmp_path / notebook_paths()[0].name
    path.write_text(json.dumps(nb))
    found = unmarked_figures(path)
    assert len(found) == 1 and "0.123" in found[0]


#: a comparison a run decides: in a promise or a Summary it must be rendered from the run (a code cell's
#: ``display(Markdown(f"..."))``) or stand in a paragraph marked as stored figures with their date
COMPARATIVE = re.compile(r"\b(better|worse|lower|higher|beats?|wins?|loses?|closer|farther|outperforms?|improves?|"
                         r"improved|reduces|removes?|halves|more accurate|less accurate|onto|stays?|stayed|falls?|rises?|"
                         r"shrinks?|grows?|fewer|faster|slower|increases|drops|than)\b", re.I)

#: comparisons no run changes, with why
FACTS = {
    "shrinks the motion and adds noise": "the forward process's definition, Eq. 1",
}


def static_comparisons(path) -> list[str]:
    """The sentences of a notebook's promise and Summary (static markdown) that state a comparison."""
    found = []
    for i, cell in enumerate(json.loads(path.read_text())["cells"]):
        src = "".join(cell["source"])
        if cell["cell_type"] != "markdown":
            continue
        paras = [p for p in re.split(r"\n\s*\n", src) if p.lstrip().startswith("**Promise:**")]
        if re.match(r"\s*## Summary", src):
            paras += re.split(r"\n(?=\s*[*-] )|\n\s*\n", src)
        for para in paras:
            if MARKED.search(para):
                continue
            for sentence in re.split(r"(?<=[.;:])\s+", para):
                m = COMPARATIVE.search(sentence)
                if m and not any(fact in " ".join(sentence.split()) for fact in FACTS):
                    found.append(f"{path.name} cell {i}: {m.group(0)!r} in {' '.join(sentence.split())[:120]!r}")
    return found


@pytest.mark.parametrize("nb", notebook_paths(), ids=lambda p: p.stem)
def test_no_static_comparison_in_a_promise_or_summary(nb):
    found = static_comparisons(nb)
    assert not found, ("a promise or Summary states a result the run decides: render it from the run's variables "
                       "(display(Markdown(f'...'))), phrase it so any profile's outputs bear it out, or mark it stored with its date:\n"
                       + "\n".join(found))


def test_the_comparison_check_can_fail(tmp_path):
    def md(i, text):
        return {"cell_type": "markdown", "id": f"c{i}", "metadata": {}, "source": [text]}
    nb = {"cells": [md(0, "# T\n\n**Promise:** you will see the branch pull motions onto the targets.\n"),
                    md(1, "## Summary\n\n* The cycle branch follows the hints better.\n"
                          "* The forward process shrinks the motion and adds noise.\n"
                          "* Ours skates less than DNO.\n"
                          "* It was lower (stored figures, full profile, measured 2026-12-17).\n")]}
    path = tmp_path / "x.ipynb"
    path.write_text(json.dumps(nb))
    found = static_comparisons(path)
    assert len(found) == 3 and "'onto'" in found[0] and "'better'" in found[1] and "'than'" in found[2], found
