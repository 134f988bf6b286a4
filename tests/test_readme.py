"""The README is a front door: at most 150 lines, the two commands, the reading order, the verdicts (the tables
live in RESULTS.md), where to go next, and links that resolve."""
import re

from humous_lite.evaluation import reports
from humous_lite.paths import REPO

README = REPO / "README.md"
MAX_LINES = 150


def test_the_readme_is_at_most_150_lines():
    n = len(README.read_text().splitlines())
    assert n <= MAX_LINES, f"README.md has {n} lines; move detail to docs/ (the limit is {MAX_LINES})"


def test_the_readme_holds_the_front_doors_parts():
    text = README.read_text()
    for part in ("make            #", "make test       #", "## The notebooks, in reading order", "## At the paper's scale",
                 "## Where to go next", "docs/instructors.md", "docs/design.md", "docs/scale.md", "RESULTS.md"):
        assert part in text, part
    for cmd in ("humous zoo-train NAME --data PATH --device cuda --nproc N --out ckpt/NAME.pt",
                "torchrun --nproc-per-node N -m humous_lite.train NAME", "humous reproduce --checkpoints ckpt --device cuda"):
        assert cmd in text, cmd


def test_every_local_link_of_the_readme_resolves():
    text = README.read_text()
    links = set(re.findall(r"\]\(([^)#]+)\)", text)) | set(re.findall(r"\b(docs/[\w-]+\.md)\b", text))
    missing = sorted(link for link in links if "://" not in link and not (REPO / link).exists())
    assert not missing, f"README links to files that are not there: {missing}"


def test_the_block_states_each_verdict_once_and_no_table():
    results = {"profile": {"name": "full", "joints": ["pelvis", "head", "all"]}, "claims": [
        {"claim": "A beats B", "verdict": "holds"}, {"claim": "A skates less", "verdict": "reversed"},
        {"claim": "C helps", "verdict": "holds"}]}
    lines = reports.verdicts(results)
    assert lines == ["- **holds** (2): A beats B; C helps.", "- **reversed** (1): A skates less."]
    block = README.read_text().split(reports.README_BEGIN)[1].split(reports.README_END)[0]
    assert "| Method |" not in block and "| Claim |" not in block, "the tables belong in RESULTS.md"
    assert "![The budget curve]" in block and "Departures from the paper's protocol: " in block
