"""Loosely coupled GNSS/IMU integration (paper §3, eq. 7-11): INS mechanization and the
21-state adaptive error-state Kalman filter run in the Rust core; this package prepares the
logs (units, mounting, alignment) and shapes the result."""
from givnav.gins.alignment import Alignment, align
from givnav.gins.config import GinsConfig, ImuSpec
from givnav.fixes import GnssFixes
from givnav.gins.engine import GinsResult, run, run_many
from givnav.imulog import ImuLog
from givnav.gins.stream import GinsStream, StreamState

__all__ = ["GinsConfig", "ImuSpec", "ImuLog", "GnssFixes", "GinsResult", "Alignment", "align", "run", "run_many", "GinsStream", "StreamState"]
