"""Shared pytest fixtures.

``shared_data`` is the one way tests reach the third-party ground-truth data (``../shared/data``
or ``$STROBOSTEREO_DATA``). It skips, saying what is missing, when the data is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

REPO = Path(__file__).resolve().parent


# CI runs the property tests on a fixed example sequence (derandomize), so a landing is not decided by
# the draw of the day; locally they keep exploring new examples. A counterexample found locally is
# kept as an explicit test (e.g. form/tests/test_cylinder.py::test_micy_known_uncertified_case).
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


def _data_root() -> Path | None:
    env = os.environ.get("STROBOSTEREO_DATA")
    candidates = [Path(env)] if env else []
    candidates += [REPO.parent / "shared" / "data", REPO / ".." / "shared" / "data"]
    for c in candidates:
        if c.is_dir():
            return c.resolve()
    return None


@pytest.fixture(scope="session")
def shared_data():
    """Return a function ``need(subpath) -> Path`` that skips when the data set is absent."""
    root = _data_root()

    def need(subpath: str = "") -> Path:
        if root is None:
            pytest.skip(
                "shared ground-truth data not found: set STROBOSTEREO_DATA or place the data "
                f"folder at {REPO.parent / 'shared' / 'data'}"
            )
        p = root / subpath
        if not p.exists():
            pytest.skip(f"shared data set '{subpath}' not found under {root}")
        return p

    return need


@pytest.fixture(scope="session")
def vendored_data() -> Path:
    """Small permissively licensed data vendored in the repo (see tests/data/LICENSES.md)."""
    return REPO / "tests" / "data"
