"""``humous doctor``: a pre-flight check of one laptop before a workshop, and how long each notebook will take there.

Each check prints one line, ✅ (fine), ⚠️ (works, but read the advice) or ❌ (a notebook will fail); the
command exits 1 when any check fails. The time estimate scales the full-profile times recorded by the last
full ``humous notebooks`` run (:data:`TIMINGS`, with the float32 matrix-multiply rate of the machine that
ran it) by this machine's own rate: the notebooks are dominated by small matrix products, so the ratio of
the rates is a fair first guess (it ignores memory bandwidth and the number of cores).
"""
from __future__ import annotations

import importlib
import json
import os
import platform
import shutil
import time
from pathlib import Path

import torch

from .runner import NOTEBOOKS, REPO

TIMINGS = NOTEBOOKS / "params" / "timings.json"
PINNED_TORCH = "2.13.0"
DATA_BYTES = 290e6          # the notebooks' 2,000-motion dataset (``make data``)
OK, WARN, FAIL = "✅", "⚠️", "❌"


def matmul_gflops(size: int = 1024, repeat: int = 5) -> float:
    """The best of ``repeat`` float32 ``size`` x ``size`` matrix products, in GFLOP/s (2 n^3 per product)."""
    a = torch.randn(size, size, generator=torch.Generator().manual_seed(0))
    a @ a
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        a @ a
        best = min(best, time.perf_counter() - t)
    return 2 * size ** 3 / best / 1e9


def record_timings(done: list[dict], gflops: float, profile: str = "full") -> Path | None:
    """Store the seconds of a run of ``profile`` (records of ``runner.run_notebooks``) with the machine's
    matrix-multiply rate; notebooks not run keep their earlier figure. Only runs without a failure count."""
    import datetime

    from .atomic import write_text
    if not done or any(r["error"] for r in done):
        return None
    old = json.loads(TIMINGS.read_text()) if TIMINGS.is_file() else {}
    if old.get("matmul_gflops") and abs(old["matmul_gflops"] / gflops - 1) > 0.25:
        old = {}              # another machine: do not mix its figures with these
    entry = {k: old.get(k, {"seconds": {}}) for k in ("full", "smoke")}
    entry[profile] = {"seconds": dict(sorted({**entry[profile]["seconds"],
                                              **{r["notebook"].name: round(r["seconds"], 1) for r in done}}.items())),
                      "date": datetime.date.today().isoformat()}
    entry.update(matmul_gflops=round(gflops, 1), machine=f"{platform.machine()} CPU ({os.cpu_count()} cores), "
                                                         f"torch {torch.__version__}, {torch.get_num_threads()} threads")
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
    cores = os.cpu_count()
    return line + f" on a {cores}-core CPU (stored figures, measured {full['date']}; `humous doctor` estimates them for your machine)."


def update_headers(paths=None) -> list[Path]:
    """Write each notebook's measured times (:func:`time_line`) into its first cell, replacing an earlier
    ``**Time:**`` sentence; returns the notebooks changed."""
    import re

    from .atomic import write_text
    from .runner import notebook_paths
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


def _checks(gflops: float) -> list[tuple[str, str, str]]:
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
    out.append((OK, f"float32 matrix multiply: {gflops:.0f} GFLOP/s", ""))
    for module, why in [("jupyterlab", "make lab"), ("ipywidgets", "the 3D player"), ("pythreejs", "the 3D player"),
                        ("papermill", "make / humous notebooks"), ("trimesh", "notebook 05"), ("networkx", "notebook 05")]:
        try:
            importlib.import_module(module)
            out.append((OK, f"{module} imports", ""))
        except ImportError:
            out.append((FAIL, f"{module} is missing", f"needed by {why}: run `make install`"))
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
                    "run `make data` before the workshop (about 290 MB); otherwise notebook 01 builds it on first use"))
    out.append((OK if free > 1e9 else WARN, f"{free / 1e9:.1f} GB free on the disk of the checkout",
                "" if free > 1e9 else "keep at least 1 GB free (data, executed notebooks, results)"))
    return out


def _checkpoint_checks() -> list[tuple[str, str, str]]:
    from . import zoo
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


def estimates(gflops: float) -> dict[str, float] | None:
    """Seconds each notebook's full profile should take here, from :data:`TIMINGS`; None if nothing is recorded."""
    if not TIMINGS.is_file():
        return None
    t = json.loads(TIMINGS.read_text())
    scale = t["matmul_gflops"] / gflops
    return {name: s * scale for name, s in t.get("full", {}).get("seconds", {}).items()} or None


def report(gflops: float | None = None) -> tuple[str, int]:
    """The doctor's text and exit code (1 when a check fails)."""
    gflops = matmul_gflops() if gflops is None else gflops
    rows = _checks(gflops)
    lines = [f"{status} {what}" + (f"\n     {advice}" if advice else "") for status, what, advice in rows]
    est = estimates(gflops)
    if est:
        t = json.loads(TIMINGS.read_text())
        lines.append(f"\nFull-profile time per notebook here (the recorded run on {t['machine']}, "
                     f"{t['matmul_gflops']:.0f} GFLOP/s, scaled by this machine's rate):")
        lines += [f"  {name:40s} {s / 60:5.1f} min" for name, s in est.items()]
        total = sum(est.values()) / 60
        lines.append(f"  {'all of them (make)':40s} {total:5.1f} min")
        if total > 40:
            lines.append(f"{WARN} slow machine: run `make PROFILE=smoke` to check it works, and open the notebooks "
                         "with their smoke parameters (notebooks/params/*.smoke.yaml) during the workshop")
    return "\n".join(lines), int(any(status == FAIL for status, _, _ in rows))
