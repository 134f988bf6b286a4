"""docs/experiments.md's measured blocks come from the benchmarks' JSON (humous_lite.workshop.experiments_page)."""
import json

import pytest

from humous_lite.workshop import experiments_page as page

MACHINE = {"cpu_count": 2, "cpus_usable": 2, "torch": "2.13.0+cpu", "torch_threads": 2, "matmul_gflops_per_s": 60.0}
RECORD = {"command": "python benchmarks/bench_scene.py --astar-only", "date": "2000-01-01", "threads": 2,
          "astar": {"open_200x200": {"seconds_median": 0.0123, "seconds_max": 0.02, "cost_cells": 281.4, "blocked_fraction": 0.0}},
          "machine": MACHINE}


def test_the_shipped_page_matches_its_records():
    assert page.stale() == [], "run `humous experiments-page` and commit docs/experiments.md"
    assert list(page.BLOCK.finditer(page.PAGE.read_text())), "the page has no generated block"


def test_a_block_is_rewritten_from_its_record_and_prose_is_kept(tmp_path):
    (tmp_path / "scene.json").write_text(json.dumps(RECORD))
    doc = tmp_path / "page.md"
    doc.write_text("Prose before.\n<!-- record: scene.json -->\nold figure 99 ms\n<!-- end record -->\nProse after.\n")
    assert page.stale(doc, tmp_path) == ["scene.json"]
    assert page.update(doc, tmp_path) == ["scene.json"] and page.stale(doc, tmp_path) == []
    text = doc.read_text()
    assert text.startswith("Prose before.\n") and text.endswith("Prose after.\n") and "99 ms" not in text
    assert "| open 200x200 | 0% | 12 | 20 | 281.4 |" in text
    assert "Command: `python benchmarks/bench_scene.py --astar-only` (run 2000-01-01;" in text


def test_a_record_without_a_renderer_or_a_file_is_refused(tmp_path):
    with pytest.raises(ValueError, match="no renderer for 'bench_nothing.py'"):
        page.render({**RECORD, "command": "python benchmarks/bench_nothing.py"})
    doc = tmp_path / "page.md"
    doc.write_text("<!-- record: missing.json -->\n<!-- end record -->\n")
    with pytest.raises(FileNotFoundError, match="missing.json"):
        page.stale(doc, tmp_path)
