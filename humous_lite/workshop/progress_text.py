"""Progress bars of an executed notebook, as text: the plain-text copy of each bar shows where it ended.

A notebook progress bar (``tqdm.auto`` in a kernel) is a widget: the executed notebook keeps its final
state in ``metadata.widgets``, but the output's ``text/plain`` copy, which GitHub, terminals and text
readers show, is the bar as it was drawn first, at 0 %. ``settle_progress_text`` rewrites that copy from
the saved state (tqdm's ``HBox(HTML, FloatProgress, HTML)``): "refining noise: 100%|██████████| 30/30 [...]".
Outputs that are not such a bar, and bars whose state was not saved, are left as they are.
"""
from __future__ import annotations

import html
import json
from pathlib import Path

WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
WIDGET_STATE = "application/vnd.jupyter.widget-state+json"
BAR_WIDTH = 10


def _text(model: dict) -> str:
    return html.unescape(str(model["state"].get("value", ""))).replace("\u2007", " ")


def bar_text(state: dict, model_id: str) -> str | None:
    """The text tqdm would print for the bar widget ``model_id`` of a saved widget ``state``, or None
    when ``model_id`` is not a tqdm bar (an HBox of HTML, FloatProgress or IntProgress, HTML)."""
    box = state.get(model_id)
    if not box or box.get("model_name") != "HBoxModel":
        return None
    children = [state.get(str(c).removeprefix("IPY_MODEL_")) for c in box["state"].get("children", [])]
    names = [c.get("model_name") if c else None for c in children]
    if names not in (["HTMLModel", "FloatProgressModel", "HTMLModel"], ["HTMLModel", "IntProgressModel", "HTMLModel"]):
        return None
    left, progress, right = children
    value, top = progress["state"].get("value") or 0, progress["state"].get("max") or 0
    filled = min(BAR_WIDTH, int(BAR_WIDTH * value / top)) if top else 0
    return f"{_text(left)}|{'█' * filled}{' ' * (BAR_WIDTH - filled)}|{_text(right)}"


def settle_progress_text(path: Path) -> int:
    """Rewrite, in the executed notebook at ``path``, the plain-text copy of every progress bar from its
    saved final state; returns how many were rewritten (the file is untouched when none was)."""
    path = Path(path)
    nb = json.loads(path.read_text())
    state = nb.get("metadata", {}).get("widgets", {}).get(WIDGET_STATE, {}).get("state", {})
    changed = 0
    for cell in nb.get("cells", []):
        for out in cell.get("outputs", []):
            data = out.get("data", {})
            view = data.get(WIDGET_VIEW)
            text = bar_text(state, view.get("model_id", "")) if isinstance(view, dict) else None
            if text is not None and data.get("text/plain") != text:
                data["text/plain"] = text
                changed += 1
    if changed:
        path.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n")
    return changed
