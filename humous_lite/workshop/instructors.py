"""``docs/instructors.md``'s generated blocks: the workshop plan and every figure it quotes, from the record.

The page's prose is the author's; a block between ``<!-- generated: NAME -->`` and ``<!-- end generated -->``
is written by ``humous instructors-page`` (``--check`` only says which are stale; the test suite runs it):

    times     the notebooks' recorded run times, their sums, date and machine (notebooks/params/timings.json)
    plan      the 3-hour plan: :data:`PLAN`'s slots, each notebook's title and exercise read from the
              notebook itself, its recorded run time beside it
    download  the wheelhouse's size and what it holds (docs/records/wheelhouse.json, from ``humous wheelhouse``)
    points    each exercise's self-check and its points (the notebooks' nbgrader metadata)

so that a time or a size on the page is the one in the record. :data:`PLAN` fills exactly
:data:`WORKSHOP_MINUTES`, with notebook 07 and a slot of slack for the laptop that stalls.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

from ..atomic import write_text
from ..paths import REPO
from . import doctor
from .runner import NOTEBOOKS, notebook_key, notebook_paths

PAGE = REPO / "docs" / "instructors.md"
WHEELHOUSE_RECORD = REPO / "docs" / "records" / "wheelhouse.json"
BLOCK = re.compile(r"(<!-- generated: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- end generated -->)", re.S)
WORKSHOP_MINUTES = 180
SLACK = "slack"

#: (minutes, notebook key or a label, how the slot is run); the notebooks' titles and exercises come from them
PLAN = [
    (10, "welcome", "everyone opens `student/00_motion_representation.ipynb` in `make lab`; `humous doctor` is already green"),
    (20, "00", "hands-on"),
    (25, "01", "Run All first, then read; own prompts; BVH / glTF export"),
    (20, "02", "hands-on"),
    (10, "break", ""),
    (20, "03", "Run All at the start (it trains two branches live), explain while it runs"),
    (20, "04", "hands-on"),
    (10, "05", "demo from the offline page in `build/html/`; the exercise needs the plan and a few seconds of refinement (run the cells from its setup on)"),
    (10, "06", "demo: the stored tables, the paper's claims and where they do not hold"),
    (15, "07", "Run All at the start, then read"),
    (20, SLACK, "for the laptop that stalls, questions, and the exercises not finished; or appendix A"),
]


def _duration(seconds: float | None) -> str:
    return "-" if seconds is None else doctor._duration(seconds).replace("minutes", "min")


def _clock(minutes: int) -> str:
    return f"{minutes // 60}:{minutes % 60:02d}"


def _timings() -> dict:
    path = doctor.TIMINGS
    if not path.is_file():
        raise FileNotFoundError(f"{PAGE.name}: its times come from {path}, which is not there; run `humous notebooks` first")
    return json.loads(path.read_text())


def notebook_facts(path: Path) -> dict:
    """A notebook's title (its first heading, after the number) and its exercise (the heading of the markdown
    cell before its nbgrader solution cell)."""
    cells = json.loads(Path(path).read_text())["cells"]
    first = "".join(cells[0]["source"]).splitlines()[0]
    title = re.sub(r"^#+\s*(?:\d\d|Appendix \w+)\s*·\s*", "", first).strip()
    exercise = None
    for i, c in enumerate(cells):
        if c.get("metadata", {}).get("nbgrader", {}).get("solution"):
            for prev in reversed(cells[:i]):
                m = re.search(r"^#+\s*(?:🧪\s*)?Exercise:\s*(.+)$", "".join(prev["source"]), re.M)
                if prev["cell_type"] == "markdown" and m:
                    exercise = m[1].strip()
                    break
            break
    return {"title": title, "exercise": exercise}


def _times_block(t: dict) -> str:
    full, smoke = t.get("full", {}), t.get("smoke", {})
    names = [p.name for p in notebook_paths(NOTEBOOKS)]
    f_sec, s_sec = full.get("seconds", {}), smoke.get("seconds", {})
    lacking = [notebook_key(n) for n in names if n not in s_sec]
    return (f"Run times are the record's (`notebooks/params/timings.json`: {t.get('machine', '?')}; the full profile "
            f"run on {full.get('date', '-')}, the smoke profile on {smoke.get('date', '-')}). All {len(names)} notebooks take "
            f"{_duration(sum(f_sec.get(n, 0) for n in names))} in the full profile and "
            f"{_duration(sum(s_sec.get(n, 0) for n in names))} in the smoke profile"
            + (f" (which has no recorded time for {', '.join(lacking)})" if lacking else "")
            + "; `humous doctor` scales them to each laptop. Reading, talking and the exercises take the rest.\n")


def _plan_block(t: dict) -> str:
    paths = {notebook_key(p): p for p in notebook_paths(NOTEBOOKS)}
    f_sec, s_sec = t.get("full", {}).get("seconds", {}), t.get("smoke", {}).get("seconds", {})
    rows = ["| time | what | how | runs in (full / smoke) |", "|---|---|---|---|"]
    start = 0
    for minutes, key, how in PLAN:
        slot = f"{_clock(start)}-{_clock(start + minutes)}"
        start += minutes
        if key not in paths:
            rows.append(f"| {slot} | {key} ({minutes} min) | {how or '-'} | |")
            continue
        facts, name = notebook_facts(paths[key]), paths[key].name
        what = f"{key} · {facts['title']}"
        how = "; ".join(x for x in (how, f"exercise: {facts['exercise']}" if facts["exercise"] else None) if x)
        rows.append(f"| {slot} | {what} | {how} | {_duration(f_sec.get(name))} / {_duration(s_sec.get(name))} |")
    return "\n".join(rows) + "\n"


def _download_block(path: Path = WHEELHOUSE_RECORD) -> str:
    if not path.is_file():
        return ("No wheelhouse is recorded yet: run `humous wheelhouse DIR` and copy `DIR/wheelhouse.json` to "
                "`docs/records/wheelhouse.json`.\n")
    r = json.loads(path.read_text())
    return (f"The download, every pinned requirement of `make install` as wheels (`humous wheelhouse DIR`, run "
            f"{r['date']} for {r['platform']}, Python {r['python']}): **{r['bytes'] / 1e9:.2f} GB** in {r['files']} "
            f"files for {r['requirements']} pins, the largest "
            + ", ".join(f"`{n}` {b / 1e6:.0f} MB" for n, b in r.get("largest", [])[:3]) + ".\n")


def _points_block() -> str:
    from .grade import graded_cells  # lazy: grading imports tqdm
    rows = ["| notebook | exercise | self-check (`grade_id`) | points |", "|---|---|---|---|"]
    total = 0.0
    for path in notebook_paths(NOTEBOOKS):
        facts = notebook_facts(path)
        for g in graded_cells(json.loads(path.read_text())):
            total += g["points"]
            rows.append(f"| {notebook_key(path)} | {facts['exercise'] or '-'} | `{g['grade_id']}` | {g['points']:g} |")
    return "\n".join(rows + [f"| | | **all** | **{total:g}** |"]) + "\n"


RENDERERS = {"times": lambda: _times_block(_timings()), "plan": lambda: _plan_block(_timings()),
             "download": _download_block, "points": _points_block}


def rendered(page: str) -> str:
    """``page`` with every generated block rewritten from the record."""
    def block(m: re.Match) -> str:
        if m["name"] not in RENDERERS:
            raise ValueError(f"{PAGE.name}: block {m['name']!r} is not one of {', '.join(RENDERERS)}")
        return m.group(1) + RENDERERS[m["name"]]() + m.group(4)
    return BLOCK.sub(block, page)


def stale(page_path: Path = PAGE) -> list[str]:
    """The names of the blocks whose text differs from what the record renders (empty: the page is current)."""
    page = page_path.read_text()
    old = {m["name"]: m["body"] for m in BLOCK.finditer(page)}
    return [m["name"] for m in BLOCK.finditer(rendered(page)) if old.get(m["name"]) != m["body"]]


def update(page_path: Path = PAGE) -> list[str]:
    """Rewrite the stale blocks in place (one atomic write); returns their names."""
    names = stale(page_path)
    if names:
        write_text(page_path, rendered(page_path.read_text()))
    return names
