"""GNSS: observation readers (RINEX 2/3, Android GnssLogger, GSDC device_gnss), broadcast and
SP3 orbits, single point positioning (batched WLS at transmit time, RAIM, L1 + L5/E5a, robust
weights) with Doppler velocity, and the phone-log tools (carrier smoothing, PV smoother, writer)."""
from givnav.gnss.rinex_nav import NavData, read_nav
from givnav.gnss.rinex_obs import ObsData, read_obs
from givnav.gnss.spp import SppConfig, SppResult, solve_spp

__all__ = ["read_obs", "read_nav", "ObsData", "NavData", "SppConfig", "SppResult", "solve_spp"]
