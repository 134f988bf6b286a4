import os
import sys
import threading
from pathlib import Path

import pytest
import torch

from humous_lite.weights import zoo

# the benchmarks' shared harness (benchmarks/benchlib.py) and the chain diagnostic are scripts' modules, not the library's
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

ROOT = Path(__file__).resolve().parents[1]
CONFORMANCE = Path(os.environ.get("HUMOUS_CONFORMANCE", ROOT.parent / "shared" / "conformance" / "humanml3d"))


@pytest.fixture(scope="session")
def conformance_dir() -> Path:
    if not CONFORMANCE.is_dir():
        pytest.skip(f"real HumanML3D conformance files not found at {CONFORMANCE} "
                    "(set HUMOUS_CONFORMANCE to the folder that holds official/, reproduction/ and stats/)")
    return CONFORMANCE


NOTEBOOKS = ROOT / "notebooks"
EXECUTED = ROOT / "build" / "test-notebooks"


def notebook_paths():
    from humous_lite.workshop.runner import notebook_paths as paths
    return paths(NOTEBOOKS)


def execute_smoke(nb: Path, out_dir: Path = EXECUTED, params_of: Path | None = None, threads: int | None = None,
                  env: dict | None = None) -> Path:
    """Run a notebook with its smoke parameters (those of ``params_of``, default ``nb`` itself) into
    ``out_dir`` (build/test-notebooks/, kept as a test artifact), in a papermill process of its own
    (``threads``: torch threads of its kernel, default the machine's; ``env``: its environment, default
    this process's now), so that runs side by side share neither a working directory nor an environment.
    A failing cell raises, with papermill's message."""
    import subprocess

    params = NOTEBOOKS / "params" / f"{(params_of or nb).stem}.smoke.yaml"
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / nb.name
    env = {**(dict(os.environ) if env is None else env), "TQDM_DISABLE": "1",
           **({"OMP_NUM_THREADS": str(threads)} if threads else {})}
    with _STARTING:
        if _STOPPED.is_set():
            raise RuntimeError(f"{nb.name}: not run, the test session has ended")
        proc = subprocess.Popen([sys.executable, "-m", "papermill", str(nb), str(out), "-f", str(params), "-k", "python3",
                                 "--cwd", str(NOTEBOOKS), "--no-progress-bar", "--execution-timeout", "600"],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        _RUNNING.add(proc)
    try:
        _, err = proc.communicate()
    finally:
        _RUNNING.discard(proc)
    if proc.returncode != 0:
        raise RuntimeError(f"{nb.name} failed in the smoke profile (executed copy: {out}):\n{err[-4000:]}")
    return out


#: papermill processes running now, started under ``_STARTING`` unless ``_STOPPED`` (a session that ends
#: early stops them, and no run starts after that)
_RUNNING: set = set()
_STARTING, _STOPPED = threading.Lock(), threading.Event()


def kernels_at_once() -> int:
    """How many notebooks run at once: one single-thread kernel per core, at most 4. On these small models
    two one-thread kernels get more done per second than one kernel with both threads."""
    return max(1, min(len(os.sched_getaffinity(0)), 4))


def submit_all(pool, notebooks: list[Path], out_dir: Path = EXECUTED, params_of=None, env: dict | None = None) -> dict:
    """:func:`execute_smoke` of every notebook submitted to ``pool``, longest first (by the recorded
    full-profile times), each kernel with one torch thread when :func:`kernels_at_once` is above one, all
    in the environment ``env``; ``{stem: future}``."""
    import json

    recorded = json.loads((NOTEBOOKS / "params" / "timings.json").read_text())["full"]["seconds"]
    threads = 1 if kernels_at_once() > 1 else None
    order = sorted(notebooks, key=lambda nb: -recorded.get(nb.name, 0.0))
    runs = {nb: pool.submit(execute_smoke, nb, out_dir, params_of and params_of(nb), threads, env) for nb in order}
    return {nb.stem: runs[nb] for nb in notebooks}


#: the fixtures whose notebook runs start with the session, in the background (the tests that use them run last)
NOTEBOOK_FIXTURES = ("executed_notebooks", "executed_student_copies")


def pytest_collection_modifyitems(config, items):
    """The modules that use the executed notebooks run last, so that the rest of the suite runs while the
    notebooks execute (:func:`notebook_runs`); their own order is kept."""
    module = lambda item: getattr(getattr(item, "module", None), "__name__", None)
    late = {module(item) for item in items if set(NOTEBOOK_FIXTURES) & set(getattr(item, "fixturenames", ()))}
    items[:] = [i for i in items if module(i) not in late] + [i for i in items if module(i) in late]


@pytest.fixture(scope="session", autouse=True)
def notebook_runs(request, private_state_dir, tmp_path_factory):
    """The smoke runs of every notebook (and of every student copy, when a collected test needs them),
    started on the session's first test and executed beside the rest of the suite, :func:`kernels_at_once`
    papermill kernels at a time; a session that ends before they do stops them. The suite's own process
    then runs torch on one thread: beside the kernels, a second thread would only spin-wait for a core."""
    from concurrent.futures import ThreadPoolExecutor

    needed = {name for item in request.session.items for name in getattr(item, "fixturenames", ()) if name in NOTEBOOK_FIXTURES}
    runs = {}
    if not needed:
        yield runs
        return
    threads = torch.get_num_threads()
    env = dict(os.environ)   # now, with the session's private state folder: later tests may change os.environ
    pool = ThreadPoolExecutor(kernels_at_once())
    _STOPPED.clear()
    try:
        torch.set_num_threads(1)
        try:
            if "executed_notebooks" in needed:
                runs["instructor"] = submit_all(pool, notebook_paths(), env=env)
            if "executed_student_copies" in needed:
                from humous_lite.workshop.handout import write_handouts
                runs["handout"] = write_handouts(tmp_path_factory.mktemp("handout") / "h")
                by_name = {nb.name: nb for nb in notebook_paths()}
                runs["student"] = submit_all(pool, list(runs["handout"]["student"]), tmp_path_factory.mktemp("student-runs"),
                                             params_of=lambda copy: by_name[copy.name], env=env)
        except Exception as e:  # noqa: BLE001  raised by the fixtures that need the runs, not by every test
            runs["failed"] = e
        yield runs
    finally:
        with _STARTING:
            _STOPPED.set()
            for proc in list(_RUNNING):
                proc.kill()
        pool.shutdown(wait=True, cancel_futures=True)
        torch.set_num_threads(threads)


def _results(runs: dict, kind: str) -> dict:
    """``{stem: executed copy}`` of the background runs ``kind`` (:func:`notebook_runs`), waiting for them."""
    if "failed" in runs:
        raise RuntimeError("the notebooks' smoke runs could not start") from runs["failed"]
    if kind not in runs:
        raise RuntimeError(f"no {kind} runs were started: request the fixture as a test argument, so that "
                           "notebook_runs sees it at collection")
    return {stem: run.result() for stem, run in runs[kind].items()}


@pytest.fixture(scope="session")
def executed_notebooks(notebook_runs):
    """Smoke runs of every notebook, executed once per test session (started in the background)."""
    return _results(notebook_runs, "instructor")


@pytest.fixture(scope="session")
def handout(notebook_runs, tmp_path_factory):
    """The student and instructor copies of every notebook (``humous handout``), written once per session."""
    if "handout" not in notebook_runs:
        from humous_lite.workshop.handout import write_handouts
        notebook_runs["handout"] = write_handouts(tmp_path_factory.mktemp("handout") / "h")
    return notebook_runs["handout"]


@pytest.fixture(scope="session")
def executed_student_copies(notebook_runs):
    """Smoke runs of every student copy, with the parameters of the notebook it was made from (started in
    the background)."""
    return _results(notebook_runs, "student")


@pytest.fixture(scope="session", autouse=True)
def private_state_dir(tmp_path_factory):
    """The package's private state (journal key, temporaries' registry, locks) in a folder of this session,
    never in the user's ~/.local/state; subprocesses inherit it."""
    before = os.environ.get("HUMOUS_STATE_DIR")
    os.environ["HUMOUS_STATE_DIR"] = str(tmp_path_factory.mktemp("humous-state"))
    yield Path(os.environ["HUMOUS_STATE_DIR"])
    if before is None:
        os.environ.pop("HUMOUS_STATE_DIR", None)
    else:
        os.environ["HUMOUS_STATE_DIR"] = before


# the shipped models, one instance per test module (a module may change its copy's flags)
@pytest.fixture(scope="module")
def t2m():
    return zoo.load("mdm_t2m")


@pytest.fixture(scope="module")
def spatial():
    return zoo.load("spatial_cycle")


@pytest.fixture
def meta_device(monkeypatch):
    """Let the value checks through for meta tensors, and give the spatial branch all its keys there
    (why each is needed: tests/test_device_sampling.py's docstring)."""
    import humous_lite.diffusion as diffusion
    import humous_lite.representation as representation
    from humous_lite.models.controlnet import SpatialMDM
    from humous_lite.sampling.pipeline import TextToMotion
    for module in (diffusion, representation):
        checked = module.float_tensor
        monkeypatch.setattr(module, "float_tensor", lambda x, *a, f=checked, **k: x if x.is_meta else f(x, *a, **k))
    weights = TextToMotion.check_weights
    monkeypatch.setattr(TextToMotion, "check_weights", lambda self: None if self.device.type == "meta" else weights(self))
    keys = SpatialMDM.key_tokens
    monkeypatch.setattr(SpatialMDM, "key_tokens", staticmethod(
        lambda key_off: (torch.arange(key_off.shape[1], device=key_off.device).expand(key_off.shape[0], -1), key_off)
        if key_off.is_meta else keys(key_off)))
