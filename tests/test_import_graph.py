"""The package's import graph, built from the sources with ``ast`` (imports inside functions included).

The tree shows four kinds, and no arrow (import) points up the list:

    cli, workshop/  the tutorial's tooling: may import anything
    evaluation/     the paper's Sec. 4: imports weights/ and the maths
    weights/        the shipped models (io: files to models, zoo: the registry, recipes: how they were trained)
    the maths       top-level modules, data/, models/, sampling/ (scene/ and viz/ build on them)

weights/ and the maths interleave, in one line: ``sampling.pipeline`` < ``weights.io`` < ``weights.zoo``
< ``train`` < ``weights.recipes``. No circles anywhere.
"""
import ast
from pathlib import Path

import networkx as nx

PACKAGE = Path(__file__).resolve().parents[1] / "humous_lite"


def _module(path: Path, package: Path = PACKAGE) -> str:
    parts = path.relative_to(package.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_module(name: str, package: Path = PACKAGE) -> bool:
    p = package.parent / name.replace(".", "/")
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def import_graph(root: Path = PACKAGE) -> nx.DiGraph:
    """Rooms (modules) and arrows (imports) of the package folder ``root`` (another checkout's too)."""
    graph = nx.DiGraph()
    for path in root.rglob("*.py"):
        me = _module(path, root)
        package = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
        graph.add_node(me)
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.ImportFrom):
                base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
                target = ".".join(base + ([node.module] if node.module else [])) if node.level else (node.module or "")
                targets = [f"{target}.{a.name}" if _is_module(f"{target}.{a.name}", root) else target
                           for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            graph.add_edges_from((me, t) for t in targets if t.startswith("humous_lite") and t != me)
    return graph


def test_no_import_circles():
    cycles = [set(c) for c in nx.simple_cycles(import_graph())]
    assert not cycles, f"import circles: {cycles}"


def test_the_graph_sees_function_level_imports():
    g = import_graph()
    assert g.has_edge("humous_lite.cli", "humous_lite.weights.recipes")        # `from . import recipes, zoo` inside _zoo_train
    assert g.has_edge("humous_lite.weights.recipes", "humous_lite.train")
    assert not g.has_edge("humous_lite.weights.zoo", "humous_lite.train")
    assert g.has_edge("humous_lite.scene.plan", "humous_lite.scene.occupancy")


# the maths at the top level of the package (a module, or for ``train`` a small package); everything else
# lives in a folder of its kind
MATHS_MODULES = {"skeleton", "rotations", "representation", "representation_abs", "diffusion", "schedules", "losses",
                 "metrics", "text", "seeding", "checks", "atomic", "paths", "machine", "export", "train"}
MATHS_FOLDERS = {"data", "models", "sampling"}
FOLDERS = MATHS_FOLDERS | {"weights", "evaluation", "workshop", "scene", "viz"}


def _room(module: str) -> str:
    """The folder a module lives in ("data", "workshop", ...), or its own name for a top-level module."""
    return module.split(".")[1] if module.count(".") else "__init__"


def _arrows(graph: nx.DiGraph, sources: set[str], targets: set[str]) -> list[tuple[str, str]]:
    return sorted((a, b) for a, b in graph.edges if _room(a) in sources and _room(b) in targets)


def test_the_maths_import_nothing_above_them():
    # scene/ and viz/ build on the maths and are held to the same rule
    lower = MATHS_MODULES | MATHS_FOLDERS | {"scene", "viz"}
    up = _arrows(import_graph(), lower, {"workshop", "evaluation", "cli"})
    assert not up, f"arrows from the maths up to the workshop, the evaluation or the CLI: {up}"


def test_weights_and_evaluation_do_not_import_the_workshop():
    g = import_graph()
    assert not _arrows(g, {"weights"}, {"workshop", "evaluation", "cli"})
    assert not _arrows(g, {"evaluation"}, {"workshop", "cli"})


def test_the_layering_rule_sees_an_arrow_that_breaks_it(tmp_path):
    # the same graph code on a copy of the package in which the maths import the workshop
    import shutil
    copy = tmp_path / "humous_lite"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("*.pt", "__pycache__"))
    (copy / "metrics.py").write_text((copy / "metrics.py").read_text() + "\nfrom .workshop import doctor\n")
    g = import_graph(copy)
    assert _arrows(g, {"metrics"}, {"workshop"}) == [("humous_lite.metrics", "humous_lite.workshop.doctor")]


def test_the_tree_shows_the_four_kinds():
    folders = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    top = {p.stem for p in PACKAGE.glob("*.py")} | (folders - FOLDERS)
    assert top == MATHS_MODULES | {"__init__", "_moved", "cli"}, (
        f"top-level modules that are not the maths: {sorted(top - MATHS_MODULES - {'__init__', '_moved', 'cli'})}; "
        f"missing: {sorted(MATHS_MODULES - top)}")
    assert FOLDERS <= folders
    members = {
        "sampling": {"setup", "pipeline", "guidance", "omnicontrol", "foot_guidance", "refine", "refine_start"},
        "weights": {"zoo", "io", "recipes"},
        "workshop": {"doctor", "runner", "handout", "html_export", "full_check", "experiments_page"},
        "evaluation": {"protocol", "generation", "methods", "departures", "probes", "statistics", "reports"},
        "models": {"mdm", "controlnet", "evaluator"},
    }
    for folder, names in members.items():
        have = {p.stem for p in (PACKAGE / folder).glob("*.py")}
        assert names <= have, f"{folder}/ lacks {sorted(names - have)}"
    assert (PACKAGE / "weights" / "checkpoints" / "manifest.json").is_file()


def test_every_moved_name_is_gone_from_the_top_level():
    from humous_lite import _moved

    for old, new in _moved.MOVED.items():
        assert not (PACKAGE / f"{old}.py").exists(), old
        assert _is_module(f"humous_lite.{new}"), new


def test_an_old_path_is_the_new_module_with_a_warning(monkeypatch):
    import importlib
    import sys

    import pytest

    from humous_lite.sampling import refine

    monkeypatch.delitem(sys.modules, "humous_lite.refine", raising=False)
    with pytest.warns(DeprecationWarning, match="humous_lite.sampling.refine"):
        old = importlib.import_module("humous_lite.refine")
    assert old is refine
