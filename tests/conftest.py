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


def comma_toml(group: str = "default") -> str:
    """A `givnav run` configuration over the real comma2k19 segment (real IMU and u-blox
    fixes, VO simulated along its reference pose), or skip when the data are absent."""
    seg = str(data_path("gins", "comma2k19_ex1"))
    return f"""
[run]
name = "comma"
group = "{group}"
[gnss]
format = "comma2k19"
segment = "{seg}"
default_std_m = [2.0, 2.0, 30.0]
[imu]
format = "comma2k19"
segment = "{seg}"
[vo]
simulate = "open"
seed = 1
[fusion]
mode = "both"
[truth]
format = "comma2k19"
segment = "{seg}"
"""
