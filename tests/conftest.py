"""Shared fixtures. Real data lives in ../shared/data beside the checkout (never copied in)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("GIVNAV_SHARED", ROOT.parent / "shared"))
DATA = SHARED / "data"


def data_path(*parts) -> Path:
    """A path under ../shared/data, or skip the test saying what is missing."""
    p = DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real data not available: {p} (../shared/data is absent beside the checkout)")
    return p
