"""Shared fixtures. ``shared_data`` is the CMU clip folder beside the repository (CI has it; a
user's clone does not, and tests that need it skip with a reason)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = (REPO / ".." / "shared" / "data").resolve()


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The ``../shared/data`` folder, or skip: it holds the CMU mocap clips, never copied here."""
    if not (SHARED_DATA / "cmu").is_dir():
        pytest.skip(f"needs the shared mocap clips at {SHARED_DATA} (present in CI, absent in a user's clone)")
    return SHARED_DATA


@pytest.fixture(scope="session", autouse=True)
def _private_verdict_cache(tmp_path_factory):
    """Qualifying-rally verdicts go to a per-session folder, never the user's ~/.cache (the
    variable reaches the subprocesses that CLI tests start)."""
    import os

    old = os.environ.get("LMA_CACHE_DIR")
    os.environ["LMA_CACHE_DIR"] = str(tmp_path_factory.mktemp("lma_cache"))
    yield
    if old is None:
        os.environ.pop("LMA_CACHE_DIR", None)
    else:
        os.environ["LMA_CACHE_DIR"] = old
