"""GNSS physical constants and signal frequencies (SI units)."""
import numpy as np

C_LIGHT = 299_792_458.0
OMEGA_E_GPS = 7.2921151467e-5  # rad/s, IS-GPS-200 / Galileo
OMEGA_E_BDS = 7.292115e-5  # rad/s, BDS-SIS-ICD
MU_GPS = 3.986005e14  # m^3/s^2
MU_GAL = 3.986004418e14
MU_BDS = 3.986004418e14
# PZ-90.11 (GLONASS ICD)
MU_GLO = 3.9860044e14
AE_GLO = 6_378_136.0
J2_GLO = 1.0826257e-3
OMEGA_E_GLO = 7.292115e-5

FREQ_L1 = 1575.42e6
FREQ_B1I = 1561.098e6
FREQ_G1 = 1602.0e6
FREQ_L5 = 1176.45e6  # GPS L5, Galileo E5a, QZSS L5
DFREQ_G1 = 0.5625e6

#: pseudorange / Doppler / C/N0 observation codes, in order of preference, per system
CODE_PRIORITY = {
    "G": (["C1C", "C1", "C1X", "P1", "C1W", "C1P"], ["D1C", "D1", "D1X"], ["S1C", "S1", "S1X"]),
    "E": (["C1C", "C1X", "C1B", "C1"], ["D1C", "D1X", "D1B", "D1"], ["S1C", "S1X", "S1B", "S1"]),
    "C": (["C2I", "C1I", "C2X", "C2"], ["D2I", "D1I", "D2X", "D2"], ["S2I", "S1I", "S2X", "S2"]),
    "R": (["C1C", "C1", "C1P", "P1"], ["D1C", "D1", "D1P"], ["S1C", "S1", "S1P"]),
    "J": (["C1C", "C1X", "C1"], ["D1C", "D1X", "D1"], ["S1C", "S1X", "S1"]),
}

#: the second band's (L5 / E5a) pseudorange / Doppler / C/N0 codes, in order of preference
L5_CODES = {
    "G": (["C5Q", "C5X", "C5I"], ["D5Q", "D5X", "D5I"], ["S5Q", "S5X", "S5I"]),
    "E": (["C5Q", "C5X", "C5I"], ["D5Q", "D5X", "D5I"], ["S5Q", "S5X", "S5I"]),
    "J": (["C5Q", "C5X", "C5I"], ["D5Q", "D5X", "D5I"], ["S5Q", "S5X", "S5I"]),
}

#: longest |t - toe| for which a broadcast ephemeris is used [s] (RTKLIB's MAXDTOE family)
MAX_EPH_AGE = {"G": 7200.0, "J": 7200.0, "E": 10800.0, "C": 21600.0, "R": 1800.0}

SYSTEM_INDEX = {"G": 0, "R": 1, "E": 2, "C": 3, "J": 4}


def carrier_frequency(system: str, glo_k=None):
    """Carrier of the single-frequency signal used per system [Hz] (GLONASS: per channel k)."""
    if system == "R":
        return FREQ_G1 + DFREQ_G1 * np.asarray(glo_k, dtype=float)
    if system == "C":
        return FREQ_B1I
    return FREQ_L1
