"""``humous doctor``: each check can fail, and the time estimate scales the recorded run by the matmul rate."""
import json
import os
from pathlib import Path

from humous_lite.workshop import doctor
from humous_lite.weights import zoo

SPEED = {"sample_seconds": 1.0, "matmul_gflops": 50.0}


def test_report_on_this_machine_and_a_broken_checkpoint(monkeypatch):
    text, code = doctor.report(SPEED)
    assert code == 0, text
    assert "shipped checkpoints, sha256 as in the manifest" in text and "50 GFLOP/s" in text
    assert "the text encoder loads offline" in text and "the 3D player renders to HTML" in text
    assert text.rstrip().endswith("ready")
    real = zoo._shipped

    def broken(name):
        if name == "spatial_cycle":
            raise ValueError("sha256 differs from the manifest")
        return real(name)
    monkeypatch.setattr(zoo, "_shipped", broken)
    text, code = doctor.report(SPEED)
    assert code == 1 and "❌ 1 of" in text and "spatial_cycle: sha256 differs" in text
    assert text.rstrip().endswith("not ready: fix 1 problem(s) marked ❌ above")


def test_a_missing_package_fails(monkeypatch):
    import importlib
    real = importlib.import_module

    def no_trimesh(name, *a):
        if name == "trimesh":
            raise ImportError(name)
        return real(name, *a)
    monkeypatch.setattr(importlib, "import_module", no_trimesh)
    text, code = doctor.report(SPEED)
    assert code == 1 and "❌ trimesh is missing" in text and "notebook 05" in text


def test_timings_are_recorded_and_scaled(monkeypatch, tmp_path):
    monkeypatch.setattr(doctor, "TIMINGS", tmp_path / "timings.json")
    assert doctor.estimates(SPEED) is None
    here = {"sample_seconds": 2.0, "matmul_gflops": 100.0}
    run = [{"notebook": Path("01_x.ipynb"), "seconds": 60.0, "error": None}]
    assert doctor.record_timings(run + [{"notebook": Path("02_y.ipynb"), "seconds": 1.0, "error": "boom"}], here, complete=True) is None
    doctor.record_timings(run, here, complete=True)
    doctor.record_timings([{"notebook": Path("02_y.ipynb"), "seconds": 30.0, "error": None}], {**here, "sample_seconds": 2.2}, complete=True)
    doctor.record_timings([{"notebook": Path("01_x.ipynb"), "seconds": 6.0, "error": None}], here, "smoke", complete=True)
    t = json.loads((tmp_path / "timings.json").read_text())
    assert t["full"]["seconds"] == {"01_x.ipynb": 60.0, "02_y.ipynb": 30.0} and t["smoke"]["seconds"] == {"01_x.ipynb": 6.0}
    est = doctor.estimates({"sample_seconds": 4.0, "matmul_gflops": 1.0})   # twice the recorded 2.0 s: twice the time
    assert abs(est["full"]["01_x.ipynb"] - 120.0) < 1e-9 and abs(est["smoke"]["01_x.ipynb"] - 12.0) < 1e-9
    fast = {"sample_seconds": 0.5, "matmul_gflops": 400.0}                 # another machine (or this one, busy before)
    assert doctor.record_timings([{"notebook": Path("02_y.ipynb"), "seconds": 5.0, "error": None}], fast, complete=False) is None
    assert json.loads((tmp_path / "timings.json").read_text())["full"]["seconds"] == {"01_x.ipynb": 60.0, "02_y.ipynb": 30.0}
    doctor.record_timings([{"notebook": Path("02_y.ipynb"), "seconds": 5.0, "error": None}], fast, complete=True)
    assert json.loads((tmp_path / "timings.json").read_text())["full"]["seconds"] == {"02_y.ipynb": 5.0}   # a whole run replaces it
    text, _ = doctor.report({"sample_seconds": 5.0, "matmul_gflops": 40.0})
    assert "all of them" in text and "0.8 min" in text and "recommended profile: full" in text   # 5 s x 10
    text, _ = doctor.report({"sample_seconds": 300.0, "matmul_gflops": 1.0})
    assert "recommended profile: smoke" in text


def test_matmul_rate_is_positive():
    assert doctor.matmul_gflops(size=128, repeat=2) > 0


def test_headers_carry_the_recorded_times(monkeypatch, tmp_path):
    import shutil

    from conftest import notebook_paths
    monkeypatch.setattr(doctor, "TIMINGS", tmp_path / "timings.json")
    src = notebook_paths()[2]                       # a header with a Time sentence
    nb = tmp_path / src.name
    shutil.copy(src, nb)
    assert doctor.update_headers([nb]) == []       # nothing recorded yet
    doctor.record_timings([{"notebook": Path(src.name), "seconds": 150.0, "error": None}], SPEED, "full", complete=True)
    doctor.record_timings([{"notebook": Path(src.name), "seconds": 21.0, "error": None}], SPEED, "smoke", complete=True)
    assert doctor.update_headers([nb]) == [nb]
    head = "".join(json.loads(nb.read_text())["cells"][0]["source"])
    assert head.count("**Time:**") == 1 and "full profile 2.5 minutes, smoke profile 21 s" in head
    assert "**Prerequisites:**" in head and doctor.update_headers([nb]) == []   # idempotent


def test_sampling_probe_is_quick():
    assert 0 < doctor.sample_seconds(repeat=1) < 60


def test_the_readme_time_column_is_written_from_the_record(monkeypatch, tmp_path):
    monkeypatch.setattr(doctor, "TIMINGS", tmp_path / "timings.json")
    readme = tmp_path / "README.md"
    readme.write_text("| notebook | time | what |\n|---|---|---|\n| `01_x` | old | a |\n| `appendix_a_y` | old | b |\n"
                      "Times are stored figures from the last recorded run on a 64-core CPU.\n")
    doctor.record_timings([{"notebook": Path("01_x.ipynb"), "seconds": 150.0, "error": None}], SPEED, "full", complete=True)
    doctor.record_timings([{"notebook": Path("01_x.ipynb"), "seconds": 21.0, "error": None}], SPEED, "smoke", complete=True)
    assert doctor.update_readme_times(readme) and not doctor.update_readme_times(readme)
    text = readme.read_text()
    assert "| `01_x` | 2.5 min / 21 s | a |" in text and "| `appendix_a_y` | - / - | b |" in text
    assert "last recorded run (20" in text and f") on a {os.cpu_count()}-core CPU." in text
    assert doctor.readme_times(text) == text                                  # idempotent


def test_the_shipped_readme_shows_the_recorded_times():
    readme = doctor.REPO / "README.md"
    assert doctor.readme_times(readme.read_text()) == readme.read_text(), "run `humous headers` and commit README.md"


def test_no_package_warning_on_the_project_environment():
    """Every version comes from the installed metadata, so nothing the project pins is reported as old or unknown."""
    text, _ = doctor.report(SPEED)
    package_lines = [line for line in text.splitlines() if any(m in line for m in ("ipywidgets", "pythreejs", "papermill",
                                                                                   "trimesh", "networkx", "nbgrader"))]
    assert len(package_lines) >= 6, text
    assert not [line for line in package_lines if "⚠" in line or " ?" in line], text
    assert doctor._installed_version("pythreejs") != "?"


def test_doctor_names_the_notebook_that_builds_the_dataset(monkeypatch, tmp_path):
    """With no dataset built, doctor names the first notebook whose code builds it (``resolve_data``), and
    ``make`` builds it before the full profile's notebooks."""
    import re
    import subprocess

    from conftest import notebook_paths
    from humous_lite.workshop.runner import notebook_key
    builds = [p for p in notebook_paths() if re.search(r"resolve_data\(", "".join(
        "".join(c["source"]) for c in json.loads(p.read_text())["cells"] if c["cell_type"] == "code"))]
    assert builds and doctor.dataset_notebook() == notebook_key(builds[0])
    monkeypatch.setattr(doctor, "REPO", tmp_path)           # a checkout with no data/ yet
    text, _ = doctor.report(SPEED)
    assert "⚠️ the notebooks' 2,000-motion dataset is not built yet" in text
    assert f"otherwise notebook {notebook_key(builds[0])} builds it in the full profile" in text, text
    plan = subprocess.run(["make", "-n", "-W", "pyproject.toml", "notebooks"], cwd=doctor.NOTEBOOKS.parent,
                          capture_output=True, text=True, check=True).stdout.splitlines()
    data = next(i for i, line in enumerate(plan) if "resolve_data('synthetic:2000:1')" in line)
    run = next(i for i, line in enumerate(plan) if "humous notebooks --profile full" in line)
    assert data < run, plan
    smoke = subprocess.run(["make", "-n", "-W", "pyproject.toml", "notebooks", "PROFILE=smoke"], cwd=doctor.NOTEBOOKS.parent,
                           capture_output=True, text=True, check=True).stdout
    assert "resolve_data" not in smoke and "humous notebooks --profile smoke" in smoke   # the smoke profile uses the stub


def test_doctor_warns_of_nothing_on_the_project_environment():
    """The whole report, run as a laptop runs it (its own process, torch's default threads), at the recorded
    speed: not one ⚠️ or ❌, except a warning whose cause this test finds true on its own."""
    import platform
    import subprocess
    import sys
    recorded = json.loads(doctor.TIMINGS.read_text())
    speed = {k: recorded[k] for k in ("sample_seconds", "matmul_gflops")}
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    code = f"from humous_lite.workshop.doctor import report; print(report({speed!r})[0])"
    text = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True,
                          timeout=300).stdout
    true_causes = []
    if not sorted((doctor.REPO / "data").glob("synthetic-v*-n2000-s1")):
        true_causes.append("dataset is not built yet")
    if platform.python_version_tuple()[:2] != ("3", "11"):
        true_causes.append(f"Python {platform.python_version()}")
    if (os.cpu_count() or 1) < 2:
        true_causes.append("threads")
    flagged = [line for line in text.splitlines() if line.startswith(("⚠", "❌"))]
    assert [line for line in flagged if not any(c in line for c in true_causes)] == [], text
    assert text.rstrip().endswith("ready") and "recommended profile: full" in text, text
