"""``humous wheelhouse DIR``: every package the project installs, downloaded once, for a room without network.

The pins are this environment's versions (the one ``make install`` built and ``make test`` passed): the
project's requirements with the extras ``make install`` asks for, followed through each package's own
requirements in the installed metadata (``importlib.metadata``), plus pip and the build backend that an
install from the checkout needs (setuptools). They go to ``DIR/requirements.txt`` and ``pip download``
fetches them into DIR; a laptop then installs with ``pip install --no-index --find-links DIR ...``.
Only wheels are fetched (``--only-binary :all:``), so that nothing is compiled offline; wheels are per
platform and Python, so the wheelhouse is built on a machine like the students' (same OS, CPU, Python).
"""
from __future__ import annotations

import datetime
import importlib.metadata
import json
import platform
import subprocess
import sys
from pathlib import Path

from ..atomic import write_text

PROJECT = "humous-lite"
EXTRAS = ("notebooks", "test", "scene")        # what `make install` installs (`pip install -e '.[notebooks,test,scene]'`)
TOOLS = ("pip", "setuptools")                  # `make install` upgrades pip; setuptools builds the checkout
REQUIREMENTS = "requirements.txt"
RECORD = "wheelhouse.json"
MARKER = ".humous-wheelhouse"                  # an earlier wheelhouse, which a second run completes


def _canonical(name: str) -> str:
    from packaging.utils import canonicalize_name  # pip's own dependency
    return canonicalize_name(name)


def pinned_requirements(extras=EXTRAS, project: str = PROJECT) -> list[str]:
    """``name==version`` for every distribution that ``project[extras]`` needs here, sorted, the project itself
    left out (it installs from the checkout), then :data:`TOOLS`."""
    from packaging.requirements import Requirement
    pins: dict[str, str] = {}
    todo = [(project, frozenset(extras), None)]
    seen = set()
    while todo:
        name, wanted, parent = todo.pop()
        if (_canonical(name), wanted) in seen:
            continue
        seen.add((_canonical(name), wanted))
        try:
            dist = importlib.metadata.distribution(name)
        except importlib.metadata.PackageNotFoundError:
            raise ValueError(f"{name}, which {parent} requires, is not installed in this environment ({sys.prefix}); "
                             "run `make install` first: the wheelhouse pins what that installed") from None
        if _canonical(name) != _canonical(project):
            pins[_canonical(name)] = dist.version
        for text in dist.requires or []:
            req = Requirement(text)
            if req.marker is None or any(req.marker.evaluate({"extra": e}) for e in ("", *sorted(wanted))):
                todo.append((req.name, frozenset(req.extras), name))
    for tool in TOOLS:
        pins.setdefault(tool, importlib.metadata.version(tool))
    return [f"{n}=={pins[n]}" for n in sorted(pins)]


def download_command(folder: Path, requirements: Path) -> list[str]:
    """The ``pip download`` that fills ``folder`` from ``requirements`` (run by this Python)."""
    return [sys.executable, "-m", "pip", "download", "--dest", str(folder), "--requirement", str(requirements),
            "--only-binary", ":all:"]


def build(folder, requirements: list[str] | None = None, quiet: bool = False) -> dict:
    """Download ``requirements`` (default :func:`pinned_requirements`) into ``folder``; returns and writes
    ``folder/wheelhouse.json``: the files, their total bytes, the pins and where they were fetched."""
    folder = Path(folder)
    pins = pinned_requirements() if requirements is None else list(requirements)
    if not pins:
        raise ValueError("requirements: expected at least one requirement such as tqdm==4.67.1, got none")
    from packaging.requirements import InvalidRequirement, Requirement
    for text in pins:
        try:
            req = Requirement(text)
        except InvalidRequirement as e:
            raise ValueError(f"requirements: expected pinned requirements such as tqdm==4.67.1, got {text!r} ({e})") from None
        if len(req.specifier) != 1 or next(iter(req.specifier)).operator != "==":
            raise ValueError(f"requirements: expected pinned requirements such as tqdm==4.67.1, got {text!r}")
    marker = folder / MARKER
    if marker.is_symlink() or (marker.exists() and not marker.is_file()):
        raise FileExistsError(f"folder: expected {MARKER} in {str(folder)!r} to be the plain file `humous wheelhouse` "
                              "writes, got a link or another kind of file: nothing was written")
    if folder.is_dir() and any(folder.iterdir()) and not marker.is_file():
        raise FileExistsError(f"folder: expected a new or empty folder, or an earlier wheelhouse, got {str(folder)!r}, "
                              "which holds other files")
    folder.mkdir(parents=True, exist_ok=True)
    write_text(marker, "written by `humous wheelhouse`\n")  # atomic: a rename, never a write through a link
    reqs = write_text(folder / REQUIREMENTS, "\n".join(pins) + "\n")
    try:
        subprocess.run(download_command(folder, reqs) + (["--quiet"] if quiet else []), check=True)
    except subprocess.CalledProcessError as e:
        raise ConnectionError(f"folder: pip download into {str(folder)!r} exited with {e.returncode} (its messages "
                              "are above); run `humous wheelhouse` again once the index is reachable: what is "
                              "there stays") from None
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.name not in (REQUIREMENTS, RECORD, MARKER))
    largest = sorted(files, key=lambda p: -p.stat().st_size)[:5]
    record = {"requirements": len(pins), "files": len(files), "bytes": sum(p.stat().st_size for p in files),
              "largest": [[p.name.split("-")[0], p.stat().st_size] for p in largest],
              "python": platform.python_version(), "platform": f"{platform.system()} {platform.machine()}",
              "date": datetime.date.today().isoformat(), "pins": pins}
    write_text(folder / RECORD, json.dumps(record, indent=2) + "\n")
    return record


def install_lines(folder) -> list[str]:
    """What a laptop runs, in a clone of the repository, to install from the wheelhouse with no network."""
    return [f"make install WHEELHOUSE={folder}",
            f"# or by hand, in a fresh venv: pip install --no-index --find-links {folder} -r {Path(folder) / REQUIREMENTS} "
            f"&& pip install --no-index --find-links {folder} --no-deps -e ."]
