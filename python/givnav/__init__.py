"""givnav: GNSS / IMU / RGB-D visual fusion positioning with adaptive Kalman filtering.

Data flows one way: readers (``givnav.gnss``, ``givnav.io``) -> estimators (SPP, ``givnav.gins``,
``givnav.vo``) -> fusion (``givnav.fusion``) -> evaluation (``givnav.eval``). The numerics of the
inertial navigation, both filters and PnP run in the Rust core ``givnav._core``.
"""
from __future__ import annotations

from givnav import _core
from givnav.errors import ConfigError, DataError, DataWarning, FormatError, GivnavError, NumericalError
from givnav.trajectory import Frame, Trajectory

__version__ = _core.__version__

__all__ = [
    "_core",
    "GivnavError",
    "FormatError",
    "ConfigError",
    "DataError",
    "NumericalError",
    "DataWarning",
    "Frame",
    "Trajectory",
    "__version__",
]
