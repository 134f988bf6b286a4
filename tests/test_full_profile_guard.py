"""The guard on the full profile: a shipped checkpoint that changes must still pass notebooks 02, 03, 04 and 05's
full-profile checks, and appendix A's (CI otherwise runs only the smoke profile).

When the tree matches the record of the last full-profile passes this costs nothing. When a checkpoint
or a guarded notebook's code changed, the notebooks it affects run here in the full profile (all of them:
about 15 minutes on 2 cores) and the test fails if any of their checks fails; refresh the record with
``make verify-full`` once they pass.
"""
import json

import pytest

from humous_lite.workshop import full_check


def _passes(tmp_path, keys):
    names = {full_check.notebook_key(p): p.name for p in full_check.notebook_paths(full_check.NOTEBOOKS)}
    return [{"notebook": tmp_path / names[k], "seconds": 1.0, "error": None} for k in keys]


def test_stale_names_each_notebook_and_what_changed(monkeypatch, tmp_path):
    path = tmp_path / "record.json"
    monkeypatch.setattr(full_check, "RECORD", path)
    assert all(s.endswith("no recorded pass") for s in full_check.stale())
    assert full_check.record(_passes(tmp_path, full_check.GUARDED)) and full_check.stale() == []
    entry = json.loads(path.read_text())
    first, last = sorted(entry["notebooks"])[0], sorted(entry["notebooks"])[-1]
    ckpt = sorted(entry["notebooks"][last]["checkpoints"])[-1]
    entry["notebooks"][first]["digest"] = "f" * 64
    entry["notebooks"][last]["checkpoints"][ckpt] = "0" * 64
    path.write_text(json.dumps(entry))
    assert full_check.stale() == [f"{first}: code changed", f"{last}: {ckpt} changed"]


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
    # a checkpoint that only one guarded notebook loads: the others keep their pass, that one must run again
    only, name1 = next((c, k) for k, cs in full_check.GUARDED.items() for c in cs
                       if sum(c in other for other in full_check.GUARDED.values()) == 1)
    assert full_check.record(ok)
    entry = json.loads(path.read_text())
    one = next(r for r in ok if r["notebook"].name.startswith(name1))
    entry["notebooks"][one["notebook"].name]["checkpoints"][only] = "0" * 64
    path.write_text(json.dumps(entry))
    assert not full_check.record([])                        # nothing rerun: that notebook's pass is gone
    assert full_check.stale() == [f"{one['notebook'].name}: no recorded pass"]
    assert full_check.record([one])
    # spatial_cycle is loaded by every guarded notebook: all of them must run again
    entry = json.loads(path.read_text())
    for e in entry["notebooks"].values():
        e["checkpoints"]["spatial_cycle"] = "0" * 64
    path.write_text(json.dumps(entry))
    assert not full_check.record(ok[:1]) and len(full_check.stale()) == len(ok) - 1


@pytest.mark.slow
def test_guarded_notebooks_pass_in_the_full_profile(tmp_path):
    changed = full_check.stale()
    if not changed:
        return  # the shipped checkpoints and checks are the ones the recorded full run passed
    print("full-profile record is stale:", ", ".join(changed), "- running the guarded notebooks")
    only = ",".join(sorted({full_check.notebook_key(s.split(":")[0]) for s in changed}))
    done = full_check.run_notebooks("full", tmp_path, only, progress=False)
    failed = [f"{r['notebook'].name}: {r['error']}" for r in done if r["error"]]
    if failed:
        pytest.fail("full-profile checks fail with the shipped checkpoints: " + "; ".join(failed))
    pytest.fail(f"the guarded notebooks pass, but the record is stale ({', '.join(changed)}): "
                "run `make verify-full` and commit notebooks/params/full_verified.json")
