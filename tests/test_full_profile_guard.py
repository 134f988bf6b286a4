"""The guard on the full profile: a shipped checkpoint that changes must still pass notebooks 02, 03 and 05's
full-profile checks (CI otherwise runs only the smoke profile).

When the tree matches the record of the last passing ``humous verify-full`` this costs nothing. When a
checkpoint or a guarded notebook's code changed, the guarded notebooks run here in the full profile
(about 14 minutes on 2 cores) and the test fails if any of their checks fails; refresh the record with
``make verify-full`` once they pass.
"""
import json

import pytest

from humous_lite import full_check


def test_fingerprint_sees_a_changed_checkpoint_and_a_changed_check(monkeypatch, tmp_path):
    record = full_check.fingerprint()
    path = tmp_path / "record.json"
    path.write_text(json.dumps(record))
    monkeypatch.setattr(full_check, "RECORD", path)
    assert full_check.stale() == []
    changed = json.loads(json.dumps(record))
    changed["checkpoints"]["spatial_cycle"] = "0" * 64
    name = next(iter(changed["notebooks"]))
    changed["notebooks"][name] = "f" * 64
    path.write_text(json.dumps(changed))
    assert full_check.stale() == ["checkpoints spatial_cycle", f"notebooks {name}"]
    monkeypatch.setattr(full_check, "RECORD", tmp_path / "absent.json")
    assert full_check.stale()[0].startswith("no record")


def test_record_is_written_only_when_every_guarded_notebook_passed(monkeypatch, tmp_path):
    path = tmp_path / "record.json"
    monkeypatch.setattr(full_check, "RECORD", path)
    names = {p.name[:2]: p.name for p in full_check.NOTEBOOKS.glob("[0-9][0-9]_*.ipynb")}
    ok = [{"notebook": tmp_path / names[k], "seconds": 1.0, "error": None} for k in full_check.GUARDED]
    assert not full_check.record(ok[:-1]) and not path.exists()          # one guarded notebook missing
    failed = ok[:-1] + [dict(ok[-1], error="cell 3: AssertionError")]
    assert not full_check.record(failed) and not path.exists()
    assert not full_check.record(ok, before={"checkpoints": {}, "notebooks": {}})   # changed during the run
    assert full_check.record(ok) and full_check.stale() == []
    assert json.loads(path.read_text())["checkpoints"] == full_check.fingerprint()["checkpoints"]
    # with that record, rerunning one guarded notebook is enough; a different checkpoint is not
    assert full_check.record(ok[:1])
    entry = json.loads(path.read_text())
    entry["checkpoints"]["spatial_cycle"] = "0" * 64
    path.write_text(json.dumps(entry))
    assert not full_check.record(ok[:1])


def test_guarded_notebooks_pass_in_the_full_profile(tmp_path):
    changed = full_check.stale()
    if not changed:
        return  # the shipped checkpoints and checks are the ones the recorded full run passed
    print("full-profile record is stale:", ", ".join(changed), "- running the guarded notebooks")
    done = full_check.run_notebooks("full", tmp_path, ",".join(full_check.GUARDED), progress=False)
    failed = [f"{r['notebook'].name}: {r['error']}" for r in done if r["error"]]
    if failed:
        pytest.fail("full-profile checks fail with the shipped checkpoints: " + "; ".join(failed))
    pytest.fail(f"the guarded notebooks pass, but the record is stale ({', '.join(changed)}): "
                "run `make verify-full` and commit notebooks/params/full_verified.json")
