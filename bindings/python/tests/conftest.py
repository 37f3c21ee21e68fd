import os
import sys
from pathlib import Path

# Import the package from this checkout (bindings/python/rsmt) without installing it, unless
# RSMT_TEST_INSTALLED is set: then the installed one (`.ci/extended wheel` tests the wheel).
if not os.environ.get("RSMT_TEST_INSTALLED"):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pytest  # noqa: E402

import rsmt  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
TINY = ROOT / "tests" / "fixtures" / "tiny.rsmt"


@pytest.fixture(scope="module", autouse=True)
def lib():
    """The loaded library; the tests skip when it is not built."""
    try:
        return rsmt.library()
    except OSError as e:
        pytest.skip(f"the rsmt shared library is not built ({e}); run `cargo build` first")


@pytest.fixture(scope="module")
def model():
    """The tiny fixture model."""
    with rsmt.Model.load(TINY) as m:
        yield m
