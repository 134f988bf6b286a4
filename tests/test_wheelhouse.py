"""``humous wheelhouse``: the pins are this environment's closure of the project's requirements, and a folder
built from them installs into a fresh venv with no index at all (a small pure-Python pin; the whole set is
checked by hand, see docs/instructors.md)."""
import importlib.metadata
import json
import os
import re
import subprocess
import sys

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from humous_lite.cli import main
from humous_lite.paths import REPO
from humous_lite.workshop import wheelhouse


def _pins():
    return {canonicalize_name(p.split("==")[0]): p.split("==")[1] for p in wheelhouse.pinned_requirements()}


def test_the_pins_are_the_installed_closure_of_the_project():
    pins = _pins()
    assert canonicalize_name(wheelhouse.PROJECT) not in pins
    for name, version in pins.items():
        assert importlib.metadata.version(name) == version, name
    project = importlib.metadata.distribution(wheelhouse.PROJECT)
    wanted = [Requirement(r) for r in project.requires
              if Requirement(r).marker is None or any(Requirement(r).marker.evaluate({"extra": e}) for e in wheelhouse.EXTRAS)]
    assert {canonicalize_name(r.name) for r in wanted} <= set(pins)
    assert all(r.specifier.contains(pins[canonicalize_name(r.name)], prereleases=True) for r in wanted)
    for name in pins:                                 # closed: every pinned package's own requirements are pinned too
        for text in importlib.metadata.distribution(name).requires or []:
            r = Requirement(text)
            if r.marker is None or r.marker.evaluate({"extra": ""}):
                assert canonicalize_name(r.name) in pins, f"{name} needs {r.name}, which is not pinned"
    assert pins["torch"].split("+")[0] == "2.13.0" and {"pip", "setuptools"} <= set(pins)


def test_make_install_and_the_wheelhouse_ask_for_the_same_extras():
    extras = re.search(r"pip install --quiet \$\(PIP_FROM\) -e '\.\[([\w,]+)\]'", (REPO / "Makefile").read_text())
    assert extras and set(extras[1].split(",")) == set(wheelhouse.EXTRAS)
    assert f"-e .[{','.join(wheelhouse.EXTRAS)}]" in (REPO / "environment.yml").read_text()


def _offline_env():
    """pip with no configuration file and no index settings: only what the command line names."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PIP_")}
    return {**env, "PIP_CONFIG_FILE": os.devnull, "PIP_DISABLE_PIP_VERSION_CHECK": "1"}


def test_a_wheelhouse_installs_into_a_fresh_venv_with_no_index(tmp_path):
    version = importlib.metadata.version("tqdm")          # pure Python, no requirements on Linux
    record = wheelhouse.build(tmp_path / "wh", [f"tqdm=={version}"], quiet=True)
    files = sorted(p.name for p in (tmp_path / "wh").iterdir() if p.suffix == ".whl")
    assert record["files"] == len(files) == 1 and files[0].startswith(f"tqdm-{version}-"), files
    assert json.loads((tmp_path / "wh" / wheelhouse.RECORD).read_text())["bytes"] == (tmp_path / "wh" / files[0]).stat().st_size
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(tmp_path / "venv")], check=True)
    fresh = str(tmp_path / "venv" / "bin" / "python")
    pip = [sys.executable, "-m", "pip", "--python", fresh, "install", "--quiet", "--no-index", "--find-links",
           str(tmp_path / "wh")]
    subprocess.run(pip + ["-r", str(tmp_path / "wh" / wheelhouse.REQUIREMENTS)], check=True, env=_offline_env(), timeout=120)
    out = subprocess.run([fresh, "-c", "import tqdm; print(tqdm.__version__)"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == version
    missing = subprocess.run(pip + ["six"], capture_output=True, text=True, env=_offline_env(), timeout=120)
    assert missing.returncode != 0 and "six" in missing.stderr     # nothing else to install from: no index reached


def test_bad_folders_and_pins_are_refused(tmp_path, capsys):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("x")
    assert main(["wheelhouse", str(tmp_path / "mine")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "DIR: expected a new or empty folder, or an earlier wheelhouse" in err, err
    (tmp_path / "file").write_text("x")
    assert main(["wheelhouse", str(tmp_path / "file" / "wh")]) == 2
    assert "DIR: expected a folder path" in capsys.readouterr().err
    for bad in (["tqdm>=4"], ["not a requirement!"], []):
        with pytest.raises(ValueError, match="requirements: expected"):
            wheelhouse.build(tmp_path / "wh", bad)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "mine"]


def test_a_planted_marker_link_is_refused_and_its_target_left_alone(tmp_path):
    from humous_lite.workshop.wheelhouse import MARKER, build
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me\n")
    folder = tmp_path / "wh"
    folder.mkdir()
    (folder / MARKER).symlink_to(victim)
    with pytest.raises(FileExistsError, match="a link or another kind of file"):
        build(folder)
    assert victim.read_text() == "keep me\n" and sorted(p.name for p in folder.iterdir()) == [MARKER]
