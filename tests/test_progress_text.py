"""The text copy of an executed notebook's progress bars shows where each bar ended (tqdm's own widget state)."""
import json

import nbformat
import pytest

from humous_lite.workshop.progress_text import WIDGET_VIEW, bar_text, settle_progress_text

pm = pytest.importorskip("papermill")


def _plain(nb):
    return ["".join(o["data"]["text/plain"]) for c in nb["cells"] for o in c.get("outputs", [])
            if WIDGET_VIEW in o.get("data", {})]


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """A two-bar notebook run by papermill in a real kernel: tqdm.auto draws widgets, nbclient saves their state."""
    folder = tmp_path_factory.mktemp("bars")
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("from tqdm.auto import tqdm\nfor _ in tqdm(range(7), desc='steps'): pass"),
                nbformat.v4.new_code_cell("for _ in tqdm(range(5), desc='half', total=10): pass")]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    src, out = folder / "bars.ipynb", folder / "bars.out.ipynb"
    nbformat.write(nb, src)
    pm.execute_notebook(str(src), str(out), kernel_name="python3", progress_bar=False)
    return out


def test_a_real_run_draws_its_text_copy_at_zero(executed):
    texts = _plain(json.loads(executed.read_text()))
    assert len(texts) == 2 and all("0%|" in t for t in texts), texts


def test_the_text_copy_shows_where_each_bar_ended(executed, tmp_path):
    copy = tmp_path / "copy.ipynb"
    copy.write_text(executed.read_text())
    assert settle_progress_text(copy) == 2
    first, second = _plain(json.loads(copy.read_text()))
    assert first.startswith("steps: 100%|██████████| 7/7 ["), first
    assert second.startswith("half:  50%|█████     | 5/10 ["), second
    assert settle_progress_text(copy) == 0            # settled once: nothing left to rewrite


def test_other_widgets_and_unsaved_bars_are_left_alone(tmp_path):
    state = {"b": {"model_name": "HBoxModel", "state": {"children": ["IPY_MODEL_x"]}},
             "x": {"model_name": "ButtonModel", "state": {}}}
    nb = {"cells": [{"cell_type": "code", "outputs": [
        {"output_type": "display_data", "data": {WIDGET_VIEW: {"model_id": "b"}, "text/plain": "Button()"}},
        {"output_type": "display_data", "data": {WIDGET_VIEW: {"model_id": "gone"}, "text/plain": "x:   0%|"}}]}],
        "metadata": {"widgets": {"application/vnd.jupyter.widget-state+json": {"state": state}}}}
    path = tmp_path / "nb.ipynb"
    path.write_text(json.dumps(nb))
    before = path.read_text()
    assert bar_text(state, "b") is None and bar_text(state, "gone") is None
    assert settle_progress_text(path) == 0 and path.read_text() == before
