"""The full-profile checks that the shipped checkpoints decide, and the record of the last run that passed.

CI executes the notebooks with their smoke parameters only. The full profile's Check cells of the
notebooks in :data:`GUARDED` assert what the *shipped* checkpoints do (a branch beats the text-only
model, the cycle loss beats its absence, a chained motion has no pops), so a retrained
checkpoint can break them while CI stays green. :func:`verify_full` runs those notebooks in the full
profile (any full run of ``humous notebooks`` that includes them does too) and, when every one passes,
records the fingerprint (:func:`fingerprint`) of what decided them:
the checkpoints' sha256 from the zoo's manifest, and the notebooks' code cells with their full
parameters. ``tests/test_full_profile_guard.py`` compares the record with the tree and, when they
differ, runs the guarded notebooks itself, so a changed checkpoint whose full-profile checks no longer
hold fails the test suite.
"""
from __future__ import annotations

import datetime
import hashlib
import json
from pathlib import Path

from .atomic import write_text
from .runner import NOTEBOOKS, REPO, run_notebooks

#: the notebooks whose full-profile checks depend on the shipped checkpoints
GUARDED = ("02", "03", "05")
#: the checkpoints they load
CHECKPOINTS = ("mdm_t2m", "spatial_cycle", "spatial_nocycle")
RECORD = NOTEBOOKS / "params" / "full_verified.json"


def _notebook_digest(path: Path) -> str:
    """sha256 of the code cells' sources (the prose does not decide a check) and the full parameters."""
    cells = json.loads(path.read_text())["cells"]
    code = "\n\0".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
    params = NOTEBOOKS / "params" / f"{path.stem}.full.yaml"
    blob = code + "\n\0params\0" + (params.read_text() if params.is_file() else "")
    return hashlib.sha256(blob.encode()).hexdigest()


def fingerprint() -> dict:
    """What decides the guarded checks: checkpoint sha256s and notebook digests."""
    manifest = json.loads((REPO / "humous_lite" / "checkpoints" / "manifest.json").read_text())
    paths = {p.name[:2]: p for p in NOTEBOOKS.glob("[0-9][0-9]_*.ipynb")}
    return {"checkpoints": {name: manifest[name]["sha256"] for name in CHECKPOINTS},
            "notebooks": {paths[k].name: _notebook_digest(paths[k]) for k in GUARDED}}


def stale() -> list[str]:
    """What changed since the last passing :func:`verify_full` (empty: the record holds)."""
    if not RECORD.is_file():
        return [f"no record at {RECORD}"]
    recorded, now = json.loads(RECORD.read_text()), fingerprint()
    return [f"{kind} {name}" for kind in now for name in now[kind]
            if recorded.get(kind, {}).get(name) != now[kind][name]]


def record(done: list[dict], before: dict | None = None) -> bool:
    """Write the record if every guarded notebook passed: in ``done`` (records of
    :func:`~humous_lite.runner.run_notebooks`, full profile), or, for one not run, in the previous record
    with the same checkpoints and the same code. ``before``: the fingerprint taken when the run started;
    if anything changed during the run, nothing is recorded. Returns whether it wrote."""
    now = fingerprint()
    if before is not None and before != now:
        return False
    ran = {r["notebook"].name[:2]: r for r in done}
    previous = json.loads(RECORD.read_text()) if RECORD.is_file() else {}
    same_checkpoints = previous.get("checkpoints") == now["checkpoints"]
    seconds = dict(previous.get("seconds", {})) if same_checkpoints else {}
    for name, digest in now["notebooks"].items():
        r = ran.get(name[:2])
        if r is not None and r["error"] is None:
            seconds[name] = round(r["seconds"], 1)
        elif r is not None or not (same_checkpoints and previous.get("notebooks", {}).get(name) == digest):
            return False
    entry = now | {"seconds": seconds, "date": datetime.date.today().isoformat()}
    write_text(RECORD, json.dumps(entry, indent=2, sort_keys=True) + "\n")
    return True


def verify_full(out: Path, timeout: int = 1800) -> int:
    """Run the guarded notebooks in the full profile; record the fingerprint when all pass (exit code)."""
    before = fingerprint()
    done = run_notebooks("full", out, ",".join(GUARDED), timeout)
    for r in done:
        print(f"  {'FAILED' if r['error'] else 'ok':6s} {r['notebook'].name} ({r['seconds']:.0f} s)"
              + (f": {r['error']}" if r["error"] else ""))
    if not record(done, before):
        print("not recorded: a guarded notebook fails its full-profile checks")
        return 1
    print(f"recorded {RECORD}")
    return 0
