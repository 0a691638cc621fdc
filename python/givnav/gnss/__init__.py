"""GNSS: RINEX 2/3 observation and navigation reading, broadcast ephemerides, single point
positioning (iterative WLS at transmit time with RTKLIB-grade corrections) and Doppler velocity."""
from givnav.gnss.rinex_nav import NavData, read_nav
from givnav.gnss.rinex_obs import ObsData, read_obs
from givnav.gnss.spp import SppConfig, SppResult, solve_spp

__all__ = ["read_obs", "read_nav", "ObsData", "NavData", "SppConfig", "SppResult", "solve_spp"]
