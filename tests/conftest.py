"""Shared fixtures. ``shared_data`` points at ../shared/data, or skips with the reason."""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture
def shared_data() -> Path:
    """../shared/data, the real recordings and the paper's arena (never copied into the repo)."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"{SHARED_DATA} is absent: the shared real data is not on this machine")
    return SHARED_DATA
