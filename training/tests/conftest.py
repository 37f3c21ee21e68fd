import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures"


def data_dir() -> Path:
    """RSMT_DATA_DIR, default ../shared/data/mocap next to the repository."""
    return Path(os.environ.get("RSMT_DATA_DIR", ROOT.parent / "shared" / "data" / "mocap"))


@pytest.fixture
def mocap_dir():
    d = data_dir()
    if not d.is_dir():
        pytest.skip(f"motion capture not found at {d} (set RSMT_DATA_DIR)")
    return d


@pytest.fixture
def fixtures_dir():
    return FIXTURES
