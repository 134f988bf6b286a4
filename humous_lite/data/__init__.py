"""Data: the synthetic HumanML3D-layout generator, the folder reader/writer, and control hints."""

from pathlib import Path as _Path

from ..paths import REPO as _REPO


def stub_path() -> _Path:
    """The committed synthetic HumanML3D folder ``data_stubs/humanml3d`` of a source checkout."""
    path = _REPO / "data_stubs" / "humanml3d"
    if not path.is_dir():
        raise FileNotFoundError(
            f"data stub not found at {path}: install humous_lite from a source checkout (pip install -e .), "
            "or build a dataset with `humous data --out DIR` and pass that folder instead")
    return path
