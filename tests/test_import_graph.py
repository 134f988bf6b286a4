"""The package's import graph, built from the sources with ``ast`` (imports inside functions included): no circles.

The layering it keeps: ``pipeline`` (sampling) < ``checkpoints`` (files to models) < ``zoo`` (the shipped
registry) < ``train`` < ``recipes`` (the shipped recipes, which train).
"""
import ast
from pathlib import Path

import networkx as nx

PACKAGE = Path(__file__).resolve().parents[1] / "humous_lite"


def _module(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_module(name: str) -> bool:
    p = PACKAGE.parent / name.replace(".", "/")
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def import_graph() -> nx.DiGraph:
    graph = nx.DiGraph()
    for path in PACKAGE.rglob("*.py"):
        me = _module(path)
        package = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
        graph.add_node(me)
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.ImportFrom):
                base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
                target = ".".join(base + ([node.module] if node.module else [])) if node.level else (node.module or "")
                targets = [f"{target}.{a.name}" if _is_module(f"{target}.{a.name}") else target for a in node.names]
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
