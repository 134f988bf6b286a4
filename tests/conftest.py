import os
import sys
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


def execute_smoke(nb: Path) -> Path:
    """Run a notebook with its smoke parameters into build/test-notebooks/ (kept as a test artifact)."""
    import papermill as pm
    import yaml

    params = yaml.safe_load((NOTEBOOKS / "params" / f"{nb.stem}.smoke.yaml").read_text())
    EXECUTED.mkdir(parents=True, exist_ok=True)
    out = EXECUTED / nb.name
    os.environ.setdefault("TQDM_DISABLE", "1")
    pm.execute_notebook(str(nb), str(out), parameters=params, kernel_name="python3", cwd=str(NOTEBOOKS),
                        progress_bar=False, execution_timeout=600)
    return out


@pytest.fixture(scope="session")
def executed_notebooks():
    """Smoke runs of every notebook, executed once per test session."""
    return {nb.stem: execute_smoke(nb) for nb in notebook_paths()}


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
