"""One place per idea: each constant, path, schedule, loss, hook and writer on the list is defined in one
module of the package, and the contact, toe and controllable joints and the contact and root channels are
not written out again outside ``skeleton`` and ``representation`` (tuples, lists, slices and ``slice()``)."""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "humous_lite"
BENCHMARKS = PACKAGE.parent / "benchmarks"  # their shared harness counts: an idea there is not typed again in the library

IDEAS = ("FPS", "CONTACT_JOINTS", "TOE_JOINTS", "CONTROLLABLE_JOINTS", "JOINT_NAMES", "FEATURE_BLOCKS", "CONTACT_THRESHOLD",
         "CHAIN_COLORS", "METHODS", "TABLE1", "warmup_cosine", "foot_contact_loss", "planted_labels", "with_guidance",
         "gradient_steps", "guided", "resolve_data", "atomic_path", "atomic_paths", "write_text", "TextToMotion",
         "model_from_checkpoint", "load_checkpoint", "save_checkpoint", "bootstrap_ci", "test_batch", "REPO", "PACKAGE", "CFG_SCALE", "machine", "as_device",
         "matmul_gflops")


def _top_level(body):
    """The statements of a module, those inside its ``if`` / ``try`` blocks included."""
    for node in body:
        if isinstance(node, (ast.If, ast.Try)):
            yield from _top_level(node.body + node.orelse + getattr(node, "finalbody", [])
                                  + [s for h in getattr(node, "handlers", []) for s in h.body])
        else:
            yield node


def _definitions(tree: ast.Module) -> set[str]:
    """Module-level names a module defines itself (a re-export ``X = module.X`` does not count)."""
    out = set()
    for node in _top_level(tree.body):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            value = node.value
            names = [e for t in targets for e in (t.elts if isinstance(t, ast.Tuple) else [t])]
            for t in names:
                if isinstance(t, ast.Name) and not (isinstance(value, ast.Attribute) and value.attr == t.id):
                    out.add(t.id)
    return out


def where_defined(roots=(PACKAGE, BENCHMARKS)) -> dict[str, list[str]]:
    found = {}
    for root in roots:
        for path in sorted(root.rglob("*.py")):
            for name in _definitions(ast.parse(path.read_text())):
                found.setdefault(name, []).append(str(path.relative_to(root.parent)))
    return found


def test_each_idea_is_defined_once():
    found = where_defined()
    twice = {k: found.get(k, []) for k in IDEAS if len(found.get(k, [])) != 1}
    assert not twice, f"defined in more or fewer than one module: {twice}"


def _int_sequences(tree):
    for node in ast.walk(tree):
        if isinstance(node, (ast.List, ast.Tuple)) and node.elts and all(
                isinstance(e, ast.Constant) and type(e.value) is int for e in node.elts):
            yield node.lineno, tuple(e.value for e in node.elts)
        if isinstance(node, ast.Slice) and all(isinstance(b, ast.Constant) for b in (node.lower, node.upper)):
            yield node.lineno, ("slice", node.lower.value, node.upper.value)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "slice" and \
                len(node.args) == 2 and all(isinstance(a, ast.Constant) for a in node.args):
            yield node.lineno, ("slice", node.args[0].value, node.args[1].value)


def test_joint_and_channel_numbers_come_from_skeleton_and_representation():
    spelled = {(7, 10, 8, 11): "skeleton.CONTACT_JOINTS", (10, 11): "skeleton.TOE_JOINTS",
               (0, 10, 11, 15, 20, 21): "skeleton.CONTROLLABLE_JOINTS",
               ("slice", 259, 263): "representation.FEATURE_BLOCKS['foot_contacts']",
               ("slice", 0, 4): "representation.FEATURE_BLOCKS' root blocks"}
    hits = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name in ("skeleton.py", "representation.py"):
            continue
        for line, seq in _int_sequences(ast.parse(path.read_text())):
            if seq in spelled:
                hits.append(f"{path.relative_to(PACKAGE)}:{line} spells {seq}: import {spelled[seq]}")
    assert not hits, hits


def test_the_scan_sees_a_second_definition_and_a_spelled_constant(tmp_path):
    (tmp_path / "a.py").write_text("FPS = 20\nfrom b import x\nALIAS = b.FPS\n")
    (tmp_path / "b.py").write_text("FPS: int = 20\ndef warmup_cosine():\n    return [7, 10, 8, 11]\nR = slice(0, 4)\n"
                                   "try:\n    REPO, PACKAGE = 1, 2\nexcept ImportError:\n    pass\n")
    found = where_defined((tmp_path,))
    found = {k: [Path(v).name for v in vs] for k, vs in found.items()}
    assert found["FPS"] == ["a.py", "b.py"] and "ALIAS" in found and found["warmup_cosine"] == ["b.py"]
    assert found["REPO"] == found["PACKAGE"] == ["b.py"]                 # inside try, unpacked
    seqs = list(_int_sequences(ast.parse((tmp_path / "b.py").read_text())))
    assert (3, (7, 10, 8, 11)) in seqs and (4, ("slice", 0, 4)) in seqs
