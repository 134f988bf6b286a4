"""The full-profile checks that the shipped checkpoints decide, and the record of the last run that passed.

CI executes the notebooks with their smoke parameters only. The full profile's Check cells of the
notebooks in :data:`GUARDED` assert what the *shipped* checkpoints do (a branch beats the text-only
model, the cycle loss beats its absence, a chained motion has no pops), so a retrained
checkpoint can break them while CI stays green. :func:`verify_full` runs those notebooks in the full
profile (any full run of ``humous notebooks`` that includes them does too) and records, for each one that
passes, the fingerprint (:func:`fingerprint`) of what decided it: its code cells with their full
parameters, and the sha256 of the checkpoints it loads. ``tests/test_full_profile_guard.py`` compares
the record with the tree and runs the notebooks whose pass no longer holds, so a changed checkpoint
whose full-profile checks fail breaks the test suite.
"""
from __future__ import annotations

import datetime
import hashlib
import json
from pathlib import Path

from ..atomic import write_text
from .runner import NOTEBOOKS, REPO, notebook_key, notebook_paths, run_notebooks

#: the notebooks whose full-profile checks depend on the shipped checkpoints, and the checkpoints each loads
GUARDED: dict[str, tuple[str, ...]] = {
    "02": ("mdm_t2m", "spatial_cycle"),
    "03": ("mdm_t2m", "spatial_cycle", "spatial_nocycle"),
    "a": ("mdm_t2m", "spatial_cycle"),
    "04": ("spatial_cycle",),
    "05": ("mdm_t2m", "spatial_cycle"),
    "07": ("mdm_t2m", "spatial_cycle", "spatial_nocycle", "abs_t2m", "abs_spatial", "evaluator"),
}
#: every checkpoint that some guarded notebook loads
CHECKPOINTS = tuple(sorted({c for names in GUARDED.values() for c in names}))
RECORD = NOTEBOOKS / "params" / "full_verified.json"


def _notebook_digest(path: Path) -> str:
    """sha256 of the code cells' sources (the prose does not decide a check) and the full parameters."""
    cells = json.loads(path.read_text())["cells"]
    code = "\n\0".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
    params = NOTEBOOKS / "params" / f"{path.stem}.full.yaml"
    blob = code + "\n\0params\0" + (params.read_text() if params.is_file() else "")
    return hashlib.sha256(blob.encode()).hexdigest()


def fingerprint() -> dict:
    """What decides each guarded notebook's checks: its code digest and the sha256 of the checkpoints it loads
    (None for one the manifest lacks). ``{notebook file: {"digest": ..., "checkpoints": {name: sha256}}}``."""
    manifest = json.loads((REPO / "humous_lite" / "weights" / "checkpoints" / "manifest.json").read_text())
    paths = {notebook_key(p): p for p in notebook_paths(NOTEBOOKS)}
    return {paths[k].name: {"digest": _notebook_digest(paths[k]),
                            "checkpoints": {c: manifest.get(c, {}).get("sha256") for c in GUARDED[k]}}
            for k in GUARDED}


def _recorded() -> dict:
    return json.loads(RECORD.read_text()).get("notebooks", {}) if RECORD.is_file() else {}


def stale() -> list[str]:
    """The guarded notebooks whose last full-profile pass no longer holds, with what changed (empty: all hold)."""
    recorded, out = _recorded(), []
    for name, now in fingerprint().items():
        then = recorded.get(name)
        if then is None:
            out.append(f"{name}: no recorded pass")
            continue
        changed = (["code"] if then.get("digest") != now["digest"] else []) + \
            [c for c, sha in now["checkpoints"].items() if then.get("checkpoints", {}).get(c) != sha]
        if changed:
            out.append(f"{name}: {', '.join(changed)} changed")
    return out


def record(done: list[dict], before: dict | None = None) -> bool:
    """Record the guarded notebooks that passed in ``done`` (records of
    :func:`~humous_lite.workshop.runner.run_notebooks`, full profile) with what decided them, keep the earlier passes
    of those not run whose code and checkpoints are unchanged, and drop the rest. ``before``: the
    fingerprint taken when the run started; if anything changed during the run, nothing is recorded.
    Returns whether every guarded notebook now holds a pass."""
    now = fingerprint()
    if before is not None and before != now:
        return False
    ran = {notebook_key(r["notebook"]): r for r in done}
    recorded, kept = _recorded(), {}
    for name, fp in now.items():
        r = ran.get(notebook_key(name))
        if r is not None:
            if r["error"] is None:
                kept[name] = {**fp, "seconds": round(r["seconds"], 1), "date": datetime.date.today().isoformat()}
        elif name in recorded and all(recorded[name].get(k) == fp[k] for k in ("digest", "checkpoints")):
            kept[name] = recorded[name]
    if kept != recorded:
        write_text(RECORD, json.dumps({"notebooks": kept}, indent=2, sort_keys=True) + "\n")
    return len(kept) == len(now)


def verify_full(out: Path, timeout: int = 1800, every: bool = False) -> int:
    """Run, in the full profile, the guarded notebooks whose recorded pass no longer holds (``every``: all of
    them) and record those that pass. Exit code 0 when every guarded notebook holds a pass."""
    todo = sorted(GUARDED) if every else sorted({notebook_key(s.split(":")[0]) for s in stale()})
    if not todo:
        print(f"every guarded notebook's full-profile pass holds ({RECORD})")
        return 0
    before = fingerprint()
    done = run_notebooks("full", out, ",".join(todo), timeout)
    for r in done:
        print(f"  {'FAILED' if r['error'] else 'ok':6s} {r['notebook'].name} ({r['seconds']:.0f} s)"
              + (f": {r['error']}" if r["error"] else ""))
    if not record(done, before):
        print("not every guarded notebook holds a full-profile pass:", "; ".join(stale()) or "changed during the run")
        return 1
    print(f"recorded {RECORD}")
    return 0
