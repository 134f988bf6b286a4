"""Executed notebooks as self-contained HTML handouts whose 3D players play offline.

nbconvert's HTML (lab template) keeps the widget state the run saved, and would load the widget
JavaScript from a CDN; here that JavaScript is vendored beside the pages::

    OUT/NN_*.html                     one page per executed notebook
    OUT/widgets/require.js            npm "requirejs"
    OUT/widgets/embed-amd.js (+fonts) npm "@jupyter-widgets/html-manager" (renders the saved widget state)
    OUT/widgets/jupyter-threejs/, jupyter-datawidgets/   pythreejs' AMD bundles and three.js, as pip installed

The npm packages are fetched once, at export, with ``npm pack`` into a cache; a ``require.config`` naming
the local bundles keeps the html-manager offline. MathJax comes from nbconvert's CDN (offline: TeX source).
The export is staged beside ``OUT`` and swapped in whole, under a lock, so a failure leaves what was there;
``OUT/.humous-html`` lists the files it wrote, and a re-export replaces only a folder holding nothing else.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

from ..atomic import lock, staged, sweep, temp_path
from .runner import REPO

NPM_PACKAGES = {"requirejs": "2.3.7", "@jupyter-widgets/html-manager": "1.0.15"}
NBEXTENSIONS = Path(sys.prefix) / "share" / "jupyter" / "nbextensions"
CACHE = REPO / "build" / "widget-js"
MARKER = ".humous-html"
_CONFIG = """<script>
window.__jupyter_widgets_assets_path__ = "widgets/";
require.config({paths: {"jupyter-threejs": "widgets/jupyter-threejs/index", "three": "widgets/jupyter-threejs/three",
                        "jupyter-datawidgets": "widgets/jupyter-datawidgets/index"}});
</script>
"""


def _tarball(name: str, version: str, cache: Path) -> Path:
    """The npm tarball of ``name@version`` in ``cache``, fetched with ``npm pack`` if it is not there yet."""
    stem = name.lstrip("@").replace("/", "-")
    path = cache / f"{stem}-{version}.tgz"
    if not path.is_file():
        if shutil.which("npm") is None:
            raise FileNotFoundError(f"npm: needed once to vendor {name}@{version} into {cache} (Debian: apt install npm); "
                                    "or copy its tarball there")
        cache.mkdir(parents=True, exist_ok=True)
        done = subprocess.run(["npm", "pack", f"{name}@{version}", "--silent"], cwd=cache, capture_output=True, text=True)
        if done.returncode != 0 or not path.is_file():
            raise RuntimeError(f"npm pack {name}@{version} failed: {done.stderr.strip()[-500:]}")
    return path


def vendor_widgets(target: Path, cache: Path = CACHE) -> Path:
    """Copy the widget JavaScript into ``target`` (a ``widgets/`` folder); returns it."""
    target.mkdir(parents=True, exist_ok=True)
    with tarfile.open(_tarball("requirejs", NPM_PACKAGES["requirejs"], cache)) as t:
        (target / "require.js").write_bytes(t.extractfile("package/require.js").read())
    with tarfile.open(_tarball("@jupyter-widgets/html-manager", NPM_PACKAGES["@jupyter-widgets/html-manager"], cache)) as t:
        for member in t.getmembers():
            name = member.name.removeprefix("package/dist/")
            if member.isfile() and member.name.startswith("package/dist/") and "/" not in name and not name.endswith(".map") \
                    and (name == "embed-amd.js" or name.rsplit(".", 1)[-1] in ("woff", "woff2", "ttf", "eot", "svg")):
                (target / name).write_bytes(t.extractfile(member).read())
    for pkg, files in (("jupyter-threejs", ("index.js", "three.js")), ("jupyter-datawidgets", ("index.js",))):
        src = NBEXTENSIONS / pkg
        if not (src / files[0]).is_file():
            raise FileNotFoundError(f"{src}: the {pkg} bundle is missing; reinstall pythreejs (make install)")
        (target / pkg).mkdir(exist_ok=True)
        for f in files:
            shutil.copy2(src / f, target / pkg / f)
    return target


def to_html(notebook: Path) -> str:
    """One executed notebook as an HTML page that loads its widget JavaScript from ``widgets/``."""
    import nbformat  # optional: the notebooks extra
    from nbconvert import HTMLExporter
    exporter = HTMLExporter(template_name="lab")
    exporter.require_js_url = "widgets/require.js"
    exporter.widget_renderer_url = "widgets/embed-amd.js"
    body, _ = exporter.from_notebook_node(nbformat.read(str(notebook), as_version=4))
    tag = '<script src="widgets/require.js"></script>'
    if tag not in body:
        raise RuntimeError(f"{notebook}: nbconvert's page has no {tag}; the widget loader cannot be configured")
    return body.replace(tag, tag + "\n" + _CONFIG, 1)


_LEGACY_WIDGETS = {"require.js", "embed-amd.js", "jupyter-threejs/index.js", "jupyter-threejs/three.js",
                   "jupyter-datawidgets/index.js"}
_FONTS = (".woff", ".woff2", ".ttf", ".eot", ".svg")


def _tree(out: Path) -> list[str]:
    """Every entry under ``out`` (files, links and folders), relative, without following links."""
    found = []
    for top, dirs, files in os.walk(out):
        rel = Path(top).relative_to(out)
        found += [(rel / d).as_posix() + "/" for d in dirs] + [(rel / f).as_posix() for f in files]
    return sorted(found)


def _export_shaped(e: str) -> bool:
    """True for a relative entry of the kind :func:`export_html` writes: a page, the marker, a vendored file."""
    widget = e.removeprefix("widgets/")
    return (e == MARKER or ("/" not in e and e.endswith(".html")) or e in ("widgets/", "widgets/jupyter-threejs/",
            "widgets/jupyter-datawidgets/") or (e.startswith("widgets/") and (widget in _LEGACY_WIDGETS or
            ("/" not in widget and widget.endswith(_FONTS)))))


def _strangers(out: Path) -> list[str]:
    """What under an earlier export ``out`` this package did not write: what its marker does not list (an
    older marker lists nothing) or what export_html never writes, whatever the marker says."""
    try:
        recorded = set(json.loads((out / MARKER).read_text())["files"])
    except (OSError, ValueError, KeyError, TypeError):
        recorded = None
    return [e for e in _tree(out) if not (_export_shaped(e) and (recorded is None or e.endswith("/") or e == MARKER
                                                                  or e in recorded))]


def _check_out(out: Path) -> None:
    if out.is_symlink():
        raise FileExistsError(f"out: expected a real folder (the export replaces it whole), got {out}, a symbolic link "
                              f"to {os.readlink(out)}; pass the folder itself, e.g. {out.resolve()}")
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"out: expected a folder for the HTML pages, got the file {out}")
    above = next((a for a in out.parents if a.exists()), None)
    if above is not None and not above.is_dir():
        raise FileExistsError(f"out: expected a folder path, got {out}, below the file {above}")
    if out.is_dir() and any(out.iterdir()):
        if not (out / MARKER).is_file():
            raise FileExistsError(f"out: {out} is not empty and was not written by `humous export-html`; choose another folder")
        strangers = _strangers(out)
        if strangers:
            raise FileExistsError(f"out: {out} is an earlier export that now holds files `humous export-html` did not "
                                  f"write: {strangers[:5]}; move them away or choose another folder")


def export_html(notebooks: list[Path], out: Path, cache: Path = CACHE) -> list[Path]:
    """Write ``out/<name>.html`` for each executed notebook and the vendored ``out/widgets/``.

    ``out`` must be new, empty or an earlier export (marker ``.humous-html``) holding only what it wrote;
    every check runs before any work, and the folder is replaced whole."""
    out = Path(out)
    _check_out(out)
    missing = [str(p) for p in notebooks if not Path(p).is_file()]
    if missing or not notebooks:
        raise FileNotFoundError(f"notebooks: expected executed notebooks (run `make` first), missing {missing or 'all'}")
    import nbformat  # optional: the notebooks extra (after the checks above: it takes seconds)
    for nb in notebooks:
        try:
            nbformat.read(str(nb), as_version=4)
        except Exception as e:  # nbformat's JSON and schema errors
            raise ValueError(f"notebooks: expected executed .ipynb notebooks, got {nb}, which nbformat cannot read "
                             f"({str(e).splitlines()[0][:200] if str(e) else type(e).__name__})") from None
    with lock(out, "out"), staged([temp_path(out, folder=True), temp_path(out.with_name(out.name + "-old"), folder=True)],
                                  what="out") as (tmp, old):
        _check_out(out)  # again, now that no other writer can change it
        out.parent.mkdir(parents=True, exist_ok=True)
        sweep(out.parent)
        tmp.mkdir()
        vendor_widgets(tmp / "widgets", cache)
        names = []
        for nb in notebooks:
            try:
                page = to_html(Path(nb))
            except Exception as e:
                raise ValueError(f"notebooks: {nb} could not be converted to HTML "
                                 f"({str(e).splitlines()[0][:200] if str(e) else type(e).__name__})") from None
            (tmp / (Path(nb).stem + ".html")).write_text(page)
            names.append(Path(nb).stem + ".html")
        files = [e for e in _tree(tmp) if not e.endswith("/")]
        (tmp / MARKER).write_text(json.dumps({"written_by": "humous export-html", "files": files}, indent=1) + "\n")
        if out.exists():
            os.replace(out, old)  # the earlier export goes only once the new one is complete
        os.replace(tmp, out)
    return [out / n for n in names]
