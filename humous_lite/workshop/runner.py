"""Execute the notebook sequence with papermill: in order, with a profile's parameters, on past a failure."""
from __future__ import annotations

import os
import time
from pathlib import Path

from ..paths import REPO
from .progress_text import settle_progress_text

NOTEBOOKS = REPO / "notebooks"


def notebook_key(path) -> str:
    """What ``--only`` calls a notebook: "03" for ``03_cycle_consistency.ipynb``, "a" for ``appendix_a_*.ipynb``."""
    name = Path(path).name
    return name.split("_")[1].lower() if name.startswith("appendix_") else name[:2]


def notebook_paths(folder: Path, only: str | None = None) -> list[Path]:
    """The numbered notebooks of ``folder`` in order, then the appendices (``appendix_<letter>_*.ipynb``);
    ``only``: a comma list of their keys (:func:`notebook_key`: "02,03,a")."""
    paths = sorted(folder.glob("[0-9][0-9]_*.ipynb")) + sorted(folder.glob("appendix_*_*.ipynb"))
    if not only:
        return paths
    wanted = [w.strip().lower() for w in only.split(",") if w.strip()]
    known = {notebook_key(p): p for p in paths}
    wanted = [w.zfill(2) if w.isdigit() else w for w in wanted]
    unknown = [w for w in wanted if w not in known]
    if unknown or not wanted:
        raise ValueError(f"only: expected a comma list of notebook keys from {', '.join(known)}, got {only!r}")
    return [known[w] for w in dict.fromkeys(wanted)]


def run_notebooks(profile: str, out: Path, only: str | None = None, timeout: int = 1800,
                  progress: bool = True) -> list[dict]:
    """Execute the notebooks with papermill, each with its ``params/<name>.<profile>.yaml``, going on past
    a failure; one record per notebook: path, seconds, and the failing cell's error (None when it ran)."""
    import papermill as pm  # the notebooks extra; the library itself does not need it
    import yaml  # optional: the notebooks extra

    nb_dir = NOTEBOOKS
    out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("TQDM_DISABLE", "1" if profile == "smoke" else "0")
    done = []
    for nb in notebook_paths(nb_dir, only):
        params = {"PROFILE": profile}
        param_file = nb_dir / "params" / f"{nb.stem}.{profile}.yaml"
        if param_file.is_file():
            params.update(yaml.safe_load(param_file.read_text()) or {})
        target = out / nb.name
        t0 = time.time()
        print(f"running {nb.name} ({profile}) ...", flush=True)
        error = None
        try:
            pm.execute_notebook(str(nb), str(target), parameters=params, kernel_name="python3", cwd=str(nb_dir),
                                progress_bar=progress, execution_timeout=timeout)
        except pm.PapermillExecutionError as e:  # cell_index counts papermill's injected parameters cell
            error = f"cell {e.cell_index} of the executed copy: {e.ename}: {e.evalue}".strip()
            print(f"  FAILED at {error}", flush=True)
        except Exception as e:  # a cell timeout or a dead kernel: record it and go on to the next notebook
            error = f"{type(e).__name__}: {e}".strip()
            print(f"  FAILED: {error}", flush=True)
        if target.is_file():
            settle_progress_text(target)   # the text copy of each progress bar shows where it ended, not 0 %
        done.append({"notebook": target, "seconds": time.time() - t0, "error": error})
    return done
