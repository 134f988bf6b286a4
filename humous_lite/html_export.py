"""Executed notebooks as self-contained HTML handouts whose 3D players play offline.

nbconvert's HTML (lab template) keeps the widget state that the run saved; by default it then loads the
widget JavaScript from a CDN when the page is opened. Here that JavaScript is vendored beside the pages::

    OUT/NN_*.html                    one page per executed notebook
    OUT/widgets/require.js           npm "requirejs"
    OUT/widgets/embed-amd.js (+fonts) npm "@jupyter-widgets/html-manager" (renders the saved widget state)
    OUT/widgets/jupyter-threejs/     pythreejs' AMD bundle and three.js, as pip installed them
    OUT/widgets/jupyter-datawidgets/ the same for its array widgets

The two npm packages are fetched once, when exporting, with ``npm pack`` into a cache folder; nothing is
fetched when a page is viewed. The html-manager asks require.js for a widget module before it would try a
CDN, so a ``require.config`` naming the local bundles keeps it offline. Formulas are typeset by MathJax,
which nbconvert loads from its CDN: offline they show as TeX source.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

from .atomic import write_text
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


def export_html(notebooks: list[Path], out: Path, cache: Path = CACHE) -> list[Path]:
    """Write ``out/<name>.html`` for each executed notebook and the vendored ``out/widgets/``.

    ``out`` must be new, empty or an earlier export (marker ``.humous-html``), whose pages are replaced."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / MARKER).is_file())):
        raise FileExistsError(f"out: {out} is not empty and was not written by `humous export-html`; choose another folder")
    missing = [str(p) for p in notebooks if not Path(p).is_file()]
    if missing or not notebooks:
        raise FileNotFoundError(f"notebooks: expected executed notebooks (run `make` first), missing {missing or 'all'}")
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text("written by `humous export-html`\n")
    vendor_widgets(out / "widgets", cache)
    pages = []
    for nb in notebooks:
        pages.append(write_text(out / (Path(nb).stem + ".html"), to_html(Path(nb))))
    return pages
