"""The guard on the full profile: a shipped checkpoint that changes must still pass notebooks 02, 03, 05 and 07's
full-profile checks (CI otherwise runs only the smoke profile).

When the tree matches the record of the last full-profile passes this costs nothing. When a checkpoint
or a guarded notebook's code changed, the notebooks it affects run here in the full profile (all of them:
about 15 minutes on 2 cores) and the test fails if any of their checks fails; refresh the record with
``make verify-full`` once they pass.
"""
import json

import pytest

from humous_lite import full_check


def _passes(tmp_path, keys):
    names = {p.name[:2]: p.name for p in full_check.NOTEBOOKS.glob("[0-9][0-9]_*.ipynb")}
    return [{"notebook": tmp_path / names[k], "seconds": 1.0, "error": None} for k in keys]


def test_stale_names_each_notebook_and_what_changed(monkeypatch, tmp_path):
    path = tmp_path / "record.json"
    monkeypatch.setattr(full_check, "RECORD", path)
    assert all(s.endswith("no recorded pass") for s in full_check.stale())
    assert full_check.record(_passes(tmp_path, full_check.GUARDED)) and full_check.stale() == []
    entry = json.loads(path.read_text())
    n02, n07 = sorted(entry["notebooks"])[0], sorted(entry["notebooks"])[-1]
    entry["notebooks"][n02]["digest"] = "f" * 64
    entry["notebooks"][n07]["checkpoints"]["abs_spatial"] = "0" * 64
    path.write_text(json.dumps(entry))
    assert full_check.stale() == [f"{n02}: code changed", f"{n07}: abs_spatial changed"]


def test_a_pass_is_kept_only_while_its_code_and_its_checkpoints_are_unchanged(monkeypatch, tmp_path):
    path = tmp_path / "record.json"
    monkeypatch.setattr(full_check, "RECORD", path)
    ok = _passes(tmp_path, full_check.GUARDED)
    assert not full_check.record(ok[:-1])                                 # one guarded notebook never passed
    assert len(json.loads(path.read_text())["notebooks"]) == len(ok) - 1   # ... the others are recorded
    failed = [dict(ok[-1], error="cell 3: AssertionError")]
    assert not full_check.record(failed)
    assert not full_check.record(ok, before={})                          # something changed during the run
    assert full_check.record(ok) and full_check.stale() == []
    assert full_check.record(ok[:1])                                      # the others' passes still hold
    # a failing rerun drops that notebook's pass
    assert not full_check.record([dict(ok[0], error="cell 9: AssertionError")])
    assert len(full_check.stale()) == 1
    # a checkpoint that only notebook 07 loads: 02, 03 and 05 keep their pass, 07 must run again
    assert full_check.record(ok)
    entry = json.loads(path.read_text())
    name07 = ok[-1]["notebook"].name
    entry["notebooks"][name07]["checkpoints"]["abs_spatial"] = "0" * 64
    path.write_text(json.dumps(entry))
    assert not full_check.record(ok[:1])
    assert full_check.stale() == [f"{name07}: no recorded pass"]
    assert full_check.record(ok[-1:])
    # spatial_cycle is loaded by every guarded notebook: all of them must run again
    entry = json.loads(path.read_text())
    for e in entry["notebooks"].values():
        e["checkpoints"]["spatial_cycle"] = "0" * 64
    path.write_text(json.dumps(entry))
    assert not full_check.record(ok[:1]) and len(full_check.stale()) == len(ok) - 1


def test_guarded_notebooks_pass_in_the_full_profile(tmp_path):
    changed = full_check.stale()
    if not changed:
        return  # the shipped checkpoints and checks are the ones the recorded full run passed
    print("full-profile record is stale:", ", ".join(changed), "- running the guarded notebooks")
    only = ",".join(sorted({s[:2] for s in changed}))
    done = full_check.run_notebooks("full", tmp_path, only, progress=False)
    failed = [f"{r['notebook'].name}: {r['error']}" for r in done if r["error"]]
    if failed:
        pytest.fail("full-profile checks fail with the shipped checkpoints: " + "; ".join(failed))
    pytest.fail(f"the guarded notebooks pass, but the record is stale ({', '.join(changed)}): "
                "run `make verify-full` and commit notebooks/params/full_verified.json")
