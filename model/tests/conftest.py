import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def data_dir() -> Path:
    """The real test data: $RIG_DATA_DIR, else ../shared/data beside the checkout (as the Rust
    tests find it, rig_diligent::testdata)."""
    d = os.environ.get("RIG_DATA_DIR")
    return Path(d) if d else Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def require_data(name: str) -> Path:
    """data_dir()/name, or skip the test; with RIG_REQUIRE_DATA set (as .ci/run does) a
    missing folder fails it instead."""
    p = data_dir() / name
    if p.is_dir():
        return p
    msg = f"needs {p} (set RIG_DATA_DIR; see the README's \"Test data\")"
    if os.environ.get("RIG_REQUIRE_DATA", "") not in ("", "0"):
        pytest.fail(msg + "; RIG_REQUIRE_DATA is set, so missing data is a failure")
    pytest.skip(msg)
