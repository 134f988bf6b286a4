import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFORMANCE = Path(os.environ.get("HUMOUS_CONFORMANCE", ROOT.parent / "shared" / "conformance" / "humanml3d"))


@pytest.fixture(scope="session")
def conformance_dir() -> Path:
    if not CONFORMANCE.is_dir():
        pytest.skip(f"real HumanML3D conformance files not found at {CONFORMANCE} "
                    "(set HUMOUS_CONFORMANCE to the folder that holds official/, reproduction/ and stats/)")
    return CONFORMANCE
