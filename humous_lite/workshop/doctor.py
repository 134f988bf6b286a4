"""``humous doctor``: a pre-flight check of one laptop before a workshop, and how long each notebook will take there.

Each check prints one line, ✅ (fine), ⚠️ (works, but read the advice) or ❌ (a notebook will fail), then the
expected time of every notebook in both profiles, a recommended profile, and "ready" or what to fix; the
command exits 1 when a check fails. The times scale those recorded by the last ``humous notebooks`` run
(:data:`TIMINGS`) by how long this machine takes for one small sampling with the shipped model (4 motions,
100 frames, DDIM-10 with guidance) against the recorded machine: the notebooks are mostly such forward
passes, so the ratio is a fair first guess.

The package's own modules are imported inside the checks (lazy imports), so that a broken install is
reported as a failed check rather than as an import error of the doctor itself.
"""
from __future__ import annotations

import datetime
import importlib
import json
import os
import platform
import re
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from ..machine import matmul_gflops
from .runner import NOTEBOOKS, REPO

TIMINGS = NOTEBOOKS / "params" / "timings.json"
PINNED_TORCH = "2.13.0"
DATA_BYTES = 290e6          # the notebooks' 2,000-motion dataset (``make data``)
OK, WARN, FAIL = "✅", "⚠️", "❌"


def sample_seconds(repeat: int = 2) -> float:
    """The best of ``repeat`` DDIM-10 samplings of 4 motions of 100 frames with the shipped ``mdm_t2m``."""
    from ..weights import zoo  # lazy: see the module docstring
    model = zoo.load("mdm_t2m")
    captions = ["a person walks forward"] * 4
    model.sample(captions, [100] * 4, steps=1)            # loads the text encoder
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        model.sample(captions, [100] * 4, steps=10)
        best = min(best, time.perf_counter() - t)
    return best


def speed() -> dict:
    """This machine's speed: the sampling probe (what the estimates scale by) and the matmul rate."""
    return {"sample_seconds": round(sample_seconds(), 3), "matmul_gflops": round(matmul_gflops(), 1)}


def record_timings(done: list[dict], timed: dict, profile: str = "full", *, complete: bool) -> Path | None:
    """Store the seconds of a run of ``profile`` (records of ``runner.run_notebooks``) with the machine's
    :func:`speed`; notebooks not run keep their earlier figure. Only runs without a failure count.

    A machine more than 25 % faster or slower than the recorded one (another machine, or a busy one: speed
    alone cannot tell) replaces the record only with a ``complete`` run of every notebook; a partial run
    there records nothing, so that one timed notebook never wipes the figures of the others."""

    from ..atomic import write_text  # lazy: see the module docstring
    if not done or any(r["error"] for r in done):
        return None
    old = json.loads(TIMINGS.read_text()) if TIMINGS.is_file() else {}
    if old.get("sample_seconds") and abs(old["sample_seconds"] / timed["sample_seconds"] - 1) > 0.25:
        if not complete:
            print(f"timings not recorded: this machine samples in {timed['sample_seconds']:.2f} s against the recorded "
                  f"{old['sample_seconds']:.2f} s (another machine or a busy one), and a partial run cannot replace the record")
            return None
        old = {}              # another machine: do not mix its figures with these
    entry = {k: old.get(k, {"seconds": {}}) for k in ("full", "smoke")}
    entry[profile] = {"seconds": dict(sorted({**entry[profile]["seconds"],
                                              **{r["notebook"].name: round(r["seconds"], 1) for r in done}}.items())),
                      "date": datetime.date.today().isoformat()}
    entry.update(timed, cores=os.cpu_count(),
                 machine=f"{platform.machine()} CPU ({os.cpu_count()} cores), torch {torch.__version__}, "
                         f"{torch.get_num_threads()} threads")
    return write_text(TIMINGS, json.dumps(entry, indent=2) + "\n")


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.1f} minutes"


def time_line(name: str) -> str | None:
    """The header line of notebook ``name`` from :data:`TIMINGS` (None until its full profile is recorded)."""
    if not TIMINGS.is_file():
        return None
    t = json.loads(TIMINGS.read_text())
    full, smoke = t.get("full", {}), t.get("smoke", {})
    if name not in full.get("seconds", {}):
        return None
    line = f"**Time:** full profile {_duration(full['seconds'][name])}"
    if name in smoke.get("seconds", {}):
        line += f", smoke profile {_duration(smoke['seconds'][name])}"
    cores = t.get("cores", "?")
    return line + f" on a {cores}-core CPU (stored figures of {full['date']}; `humous doctor` estimates them for your machine)."


def update_headers(paths=None) -> list[Path]:
    """Write each notebook's recorded times (:func:`time_line`) into its first cell, replacing an earlier
    ``**Time:**`` sentence; returns the notebooks changed."""

    from ..atomic import write_text  # lazy: see the module docstring
    from .runner import notebook_paths  # lazy: see the module docstring
    changed = []
    for path in paths or notebook_paths(NOTEBOOKS):
        line = time_line(path.name)
        if line is None:
            continue
        nb = json.loads(path.read_text())
        head = "".join(nb["cells"][0]["source"])
        new = re.sub(r"\*\*Time:\*\*.*?(?=\n\n|\Z)", lambda _: line, head, count=1, flags=re.S)
        if new == head and "**Time:**" not in head:
            new = head.rstrip("\n") + "\n\n" + line
        if new != head:
            parts = new.split("\n")
            nb["cells"][0]["source"] = [p + "\n" for p in parts[:-1]] + [parts[-1]]
            write_text(path, json.dumps(nb, indent=1, ensure_ascii=False) + "\n")
            changed.append(path)
    return changed


def readme_times(text: str) -> str:
    """``text`` (the README) with the time column of its notebook table, ``| `stem` | time | ... |``, written
    from :data:`TIMINGS` ("3.8 min / 33 s": full / smoke profile; "-" until recorded), and the date and core
    count of the sentence that follows the table."""
    t = json.loads(TIMINGS.read_text()) if TIMINGS.is_file() else {}
    full, smoke = t.get("full", {}).get("seconds", {}), t.get("smoke", {}).get("seconds", {})

    def cell(stem: str) -> str:
        f, s = full.get(f"{stem}.ipynb"), smoke.get(f"{stem}.ipynb")
        return " / ".join("-" if v is None else _duration(v).replace("minutes", "min") for v in (f, s))
    text = re.sub(r"^\| `(?P<stem>(?:\d\d|appendix)_\w+)` \| [^|]* \|",
                  lambda m: f"| `{m['stem']}` | {cell(m['stem'])} |", text, flags=re.M)
    date, cores = t.get("full", {}).get("date"), t.get("cores", "?")
    return text if date is None else re.sub(r"stored figures from the last recorded run(?: \([^)]*\d\d\))?(?: on a \S+-core CPU)?",
                                            f"stored figures from the last recorded run ({date}) on a {cores}-core CPU", text)


def update_readme_times(readme: Path | None = None) -> bool:
    """Rewrite the README's notebook times (:func:`readme_times`) in place; returns whether it changed."""
    from ..atomic import write_text  # lazy: see the module docstring
    readme = REPO / "README.md" if readme is None else readme
    old = readme.read_text()
    new = readme_times(old)
    if new != old:
        write_text(readme, new)
    return new != old


def _checks(timed: dict) -> list[tuple[str, str, str]]:
    """(status, what, advice) for each check."""
    out = []
    py = platform.python_version_tuple()
    out.append((OK if py[:2] == ("3", "11") else WARN, f"Python {platform.python_version()}",
                "" if py[:2] == ("3", "11") else "the package is tested on Python 3.11"))
    tv = torch.__version__.split("+")[0]
    out.append((OK if tv == PINNED_TORCH else WARN, f"torch {torch.__version__}",
                "" if tv == PINNED_TORCH else f"tested with torch=={PINNED_TORCH} (the CPU build `make` installs)"))
    threads = torch.get_num_threads()
    out.append((OK if threads >= 2 else WARN, f"{os.cpu_count()} CPU cores, torch uses {threads} threads",
                "" if threads >= 2 else "one thread: every notebook takes about twice as long"))
    out.append((OK, f"one small sampling (4 motions, DDIM-10) in {timed['sample_seconds']:.2f} s; float32 matrix "
                    f"multiply {timed['matmul_gflops']:.0f} GFLOP/s", ""))
    for module, why, want in [("jupyterlab", "make lab", None), ("jupyterlab_widgets", "the widgets in JupyterLab", None),
                              ("ipywidgets", "the 3D player", "8.1.1"), ("pythreejs", "the 3D player", "2.4.2"),
                              ("papermill", "make / humous notebooks", None), ("trimesh", "notebook 05", None),
                              ("networkx", "notebook 05", None), ("nbgrader", "humous handout", None)]:
        try:
            importlib.import_module(module)
            version = _installed_version(module)
        except ImportError:
            out.append((FAIL, f"{module} is missing", f"needed by {why}: run `make install`"))
            continue
        old = want is not None and (version == "?" or _version(version) < _version(want))
        out.append((WARN if old else OK, f"{module} {version}", f"{why} needs {want} or later" if old else ""))
    out.append(_text_encoder_check())
    out.append(_player_check())
    try:
        from jupyter_client.kernelspec import KernelSpecManager
        found = "python3" in KernelSpecManager().find_kernel_specs()
    except ImportError:
        found = False
    out.append((OK if found else FAIL, "Jupyter kernel 'python3'" + ("" if found else " not found"),
                "" if found else "run `make install` (it registers the kernel)"))
    out += _checkpoint_checks()
    data = sorted((REPO / "data").glob("synthetic-v*-n2000-s1"))
    free = shutil.disk_usage(REPO).free
    if data:
        out.append((OK, f"the notebooks' dataset is built ({data[-1].name})", ""))
    else:
        out.append((WARN if free > 2 * DATA_BYTES else FAIL, "the notebooks' 2,000-motion dataset is not built yet",
                    "run `make data` before the workshop (about 290 MB; `make` builds it before the notebooks); otherwise "
                    f"notebook {dataset_notebook()} builds it in the full profile, inside a timed cell"))
    out.append((OK if free > 1e9 else WARN, f"{free / 1e9:.1f} GB free on the disk of the checkout",
                "" if free > 1e9 else "keep at least 1 GB free (data, executed notebooks, results)"))
    return out


def dataset_notebook() -> str:
    """The key ("02") of the first notebook, in order, whose code builds the notebooks' dataset on first use
    (it calls ``resolve_data``); "-" when none does."""
    from .runner import notebook_key, notebook_paths  # lazy: see the module docstring
    for path in notebook_paths(NOTEBOOKS):
        cells = json.loads(path.read_text())["cells"]
        if any(c["cell_type"] == "code" and "resolve_data(" in "".join(c["source"]) for c in cells):
            return notebook_key(path)
    return "-"


def _installed_version(module: str) -> str:
    """The installed distribution's version from its metadata (a module's ``__version__`` can lag or be
    missing: pythreejs 2.4.2 reports none); "?" when the metadata is not there."""
    import importlib.metadata
    try:
        return importlib.metadata.version(module.replace("_", "-"))
    except importlib.metadata.PackageNotFoundError:
        try:
            return importlib.metadata.version(module)
        except importlib.metadata.PackageNotFoundError:
            return "?"


def _version(v: str) -> tuple:
    return tuple(int(x) for x in v.split(".")[:3] if x.isdigit())


def _text_encoder_check() -> tuple[str, str, str]:
    """The sentence encoder loads and encodes with the network switched off for Hugging Face."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    try:
        from ..text import get_text_encoder  # lazy: see the module docstring
        emb = get_text_encoder("minilm").encode(["a person walks"])
        return OK, f"the text encoder loads offline ({tuple(emb.shape)[-1]}-d)", ""
    except Exception as e:  # any failure here means notebook 01 fails the same way
        return FAIL, "the text encoder does not load offline", f"{type(e).__name__}: {e}"[:300]


def _player_check() -> tuple[str, str, str]:
    """One 3D player built and written to HTML with its widget state (what an exported notebook needs)."""

    try:
        from ipywidgets.embed import embed_minimal_html  # optional: widgets, in a notebook only

        from ..viz.player import build_player  # lazy: see the module docstring
        widget = build_player(np.zeros((4, 22, 3)) + np.linspace(0, 1, 22)[None, :, None])[0]
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "player.html"
            embed_minimal_html(str(path), views=[widget], title="player")
            ok = "jupyter-threejs" in path.read_text()
        return (OK, "the 3D player renders to HTML", "") if ok else \
            (FAIL, "the 3D player's HTML has no three.js widget", "reinstall pythreejs (make install)")
    except Exception as e:
        return FAIL, "the 3D player does not build", f"{type(e).__name__}: {e}"[:300]


def _checkpoint_checks() -> list[tuple[str, str, str]]:
    from ..weights import zoo  # lazy: see the module docstring
    try:
        names = sorted(zoo.manifest())
    except FileNotFoundError as e:
        return [(FAIL, "no shipped checkpoints", str(e))]
    bad = []
    for name in names:
        try:
            zoo._shipped(name)
        except (ValueError, FileNotFoundError) as e:
            bad.append(f"{name}: {e}")
    if bad:
        return [(FAIL, f"{len(bad)} of {len(names)} shipped checkpoints fail their sha256", "; ".join(bad))]
    return [(OK, f"{len(names)} shipped checkpoints, sha256 as in the manifest", "")]


def estimates(timed: dict) -> dict[str, dict[str, float]] | None:
    """Seconds each notebook should take here, ``{profile: {notebook: seconds}}``, from :data:`TIMINGS`;
    None until a run is recorded."""
    if not TIMINGS.is_file():
        return None
    t = json.loads(TIMINGS.read_text())
    scale = timed["sample_seconds"] / t["sample_seconds"]
    out = {p: {name: s * scale for name, s in t.get(p, {}).get("seconds", {}).items()} for p in ("full", "smoke")}
    return out if out["full"] or out["smoke"] else None


def report(timed: dict | None = None) -> tuple[str, int]:
    """The doctor's text and exit code (1 when a check fails)."""
    timed = speed() if timed is None else timed
    rows = _checks(timed)
    lines = [f"{status} {what}" + (f"\n     {advice}" if advice else "") for status, what, advice in rows]
    est = estimates(timed)
    if est:
        t = json.loads(TIMINGS.read_text())
        names = sorted(set(est["full"]) | set(est["smoke"]))
        lines.append(f"\nExpected time here (the recorded runs on {t['machine']}, scaled by this machine's sampling speed):")
        lines.append(f"  {'notebook':40s} {'full':>9s} {'smoke':>9s}")
        fmt = lambda d, n: f"{d[n] / 60:6.1f} min" if n in d else f"{'-':>9s}"
        lines += [f"  {n:40s} {fmt(est['full'], n)} {fmt(est['smoke'], n)}" for n in names]
        total = sum(est["full"].values()) / 60
        lines.append(f"  {'all of them':40s} {total:6.1f} min {sum(est['smoke'].values()) / 60:6.1f} min")
        if total > 40:
            lines.append(f"{WARN} recommended profile: smoke (the full one takes over 40 minutes here): "
                         "`make PROFILE=smoke`, and the smoke parameters in notebooks/params/*.smoke.yaml")
        else:
            lines.append(f"{OK} recommended profile: full")
    failed = [what for status, what, _ in rows if status == FAIL]
    lines.append("\nready" if not failed else f"\nnot ready: fix {len(failed)} problem(s) marked ❌ above")
    return "\n".join(lines), int(bool(failed))
