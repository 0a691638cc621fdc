"""Raw-level smartphone GNSS: pseudoranges, Doppler and C/N0 of a GPS + Galileo + BeiDou
constellation seen from a moving antenna, with the errors a phone suffers, written as RINEX 3
observation and navigation files that the real readers and SPP then process.

Per observation (satellite s, epoch k), receiver time tag t_k + dt_r:
    P = rho + c (dt_r + isb_sys) - c dts + I + T + SIS_s + MP_s,k + NLOS_s,k + n,
rho with the Sagnac term as SPP models it; dts the broadcast clock (relativity, group delay);
I = Klobuchar (the coefficients in the navigation header) scaled by a run factor and a
per-satellite one, so the broadcast model removes only part of it; T = Saastamoinen with a
few per cent error; SIS a per-satellite orbit/clock error; MP first-order Gauss-Markov
multipath growing at low elevation; n white code noise from C/N0:
    sigma^2 = a^2 + b^2 10^(-C/N0 / 10).
Obstruction: building walls (azimuth sectors with an elevation mask) block satellites or,
with some probability, let them through as NLOS reflections with an excess delay and C/N0
loss; foliage attenuates every signal."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from givnav import geodesy
from givnav.gnss import corrections, ephemeris
from givnav.gnss.constants import C_LIGHT, OMEGA_E_GPS, carrier_frequency

#: Klobuchar coefficients of a moderately active day (alpha0..3, beta0..3)
IONO_GPS = np.array([1.1176e-08, 7.4506e-09, -5.9605e-08, -5.9605e-08, 9.0112e04, 4.9152e04, -1.9661e05, -1.3107e05])
TYPES = {"G": ["C1C", "D1C", "S1C"], "E": ["C1C", "D1C", "S1C"], "C": ["C2I", "D2I", "S2I"]}


@dataclass
class GnssErrorModel:
    elevation_mask_deg: float = 5.0
    #: C/N0 at zenith and at the horizon in the open [dB-Hz], its noise, extra attenuation
    cn0_zenith_dbhz: float = 40.0  # a phone's linearly polarised antenna, not a survey one
    cn0_horizon_dbhz: float = 22.0
    cn0_noise_db: float = 1.5
    attenuation_db: float = 0.0
    min_cn0_dbhz: float = 18.0
    #: code noise sigma^2 = a^2 + b^2 10^(-C/N0/10) [m]
    code_a_m: float = 0.5
    code_b_m: float = 250.0  # 7.9 m at 30 dB-Hz, 2.5 m at 40 dB-Hz
    #: multipath: Gauss-Markov, sigma at 90 deg elevation times 1/sin(el)^exp, correlation time
    multipath_m: float = 3.8  # the walker's body and the ground next to a hand-held phone
    multipath_el_exp: float = 1.0
    multipath_corr_s: float = 30.0
    #: ionosphere: run-wide and per-satellite scale errors of the Klobuchar delay
    iono_run_std: float = 0.5  # Klobuchar removes about half of the delay
    iono_sat_std: float = 0.1
    tropo_error_frac: float = 0.05
    #: signal-in-space range error per satellite (broadcast orbit and clock) [m]
    sis_m: float = 1.0
    #: receiver clock: initial bias [s] range, drift [s/s], random walk [s/sqrt(s)]
    clock_bias_s: float = 2e-4
    clock_drift: float = 5e-9
    clock_rw: float = 2e-10
    #: inter-system biases vs GPS [ns]
    isb_ns: dict = field(default_factory=lambda: {"G": 0.0, "E": 6.0, "C": 25.0})
    doppler_noise_mps: float = 0.08
    #: walls: (azimuth from, azimuth to, top elevation) [deg]; blocked satellites come
    #: through as NLOS with this probability per pass, delay excess mean [m], C/N0 loss [dB]
    walls: list = field(default_factory=list)
    nlos_probability: float = 0.0
    nlos_excess_m: float = 15.0
    nlos_cn0_loss_db: float = 8.0

    @staticmethod
    def open_sky() -> "GnssErrorModel":
        return GnssErrorModel()

    @staticmethod
    def obstructed() -> "GnssErrorModel":
        """A court between buildings and trees: walls to the east and west up to 35-45 deg,
        a lower block to the south, foliage loss, reflections let through."""
        return GnssErrorModel(attenuation_db=5.0,
                              walls=[(40.0, 140.0, 40.0), (220.0, 320.0, 35.0), (150.0, 210.0, 20.0)],
                              nlos_probability=0.35, nlos_excess_m=14.0)


@dataclass
class RawGnss:
    """What a phone logs: epoch tags (receiver time, GPS s), per-system (types, epoch, prn,
    values) blocks, and the simulator's truth for checks."""

    t_rx: np.ndarray
    blocks: dict
    tables: dict
    iono: np.ndarray
    clock_s: np.ndarray
    n_nlos: int = 0
    n_blocked: int = 0


def _wall_top(az_deg: np.ndarray, walls) -> np.ndarray:
    top = np.zeros_like(az_deg)
    for a0, a1, el in walls:
        inside = (az_deg >= a0) & (az_deg <= a1) if a0 <= a1 else (az_deg >= a0) | (az_deg <= a1)
        top = np.where(inside, np.maximum(top, el), top)
    return top


def simulate_raw(t_true: np.ndarray, rx_ecef: np.ndarray, rx_vel_ecef: np.ndarray, tables: dict,
                 model: GnssErrorModel, rng: np.random.Generator, iono=IONO_GPS) -> RawGnss:
    """Observations at true times ``t_true`` (E,) of an antenna at ``rx_ecef`` (E,3) moving at
    ``rx_vel_ecef`` (E,3), for the satellites of the broadcast ``tables``."""
    E = t_true.size
    dt = np.diff(t_true, prepend=t_true[0] - 1.0)
    clk = rng.uniform(-model.clock_bias_s, model.clock_bias_s) + model.clock_drift * (t_true - t_true[0])
    clk = clk + np.cumsum(rng.normal(0, model.clock_rw, E) * np.sqrt(dt))
    drift = np.gradient(clk, t_true) if E > 1 else np.zeros(E)
    llh = geodesy.ecef_to_llh(rx_ecef)
    iono_run = 1.0 + rng.normal(0, model.iono_run_std)
    blocks, n_nlos, n_blocked = {}, 0, 0
    for s, tab in tables.items():
        S = len(tab)
        ep = np.repeat(np.arange(E), S)
        si = np.tile(np.arange(S), E)
        prn = tab.prn[si]
        t = t_true[ep]
        rr = rx_ecef[ep]
        # transmit time by light-time iteration with the broadcast orbit (the truth here)
        tau = np.full(ep.size, 0.075)
        for _ in range(3):
            rs, dts = ephemeris.sat_state(tab, si, t - tau, prn)
            tau = np.linalg.norm(rs - rr, axis=1) / C_LIGHT
        rs, dts, vs, ddts = ephemeris.sat_state(tab, si, t - tau, prn, velocity=True)
        d = rs - rr
        geo = np.linalg.norm(d, axis=1)
        los = d / geo[:, None]
        rho = geo + OMEGA_E_GPS * (rs[:, 0] * rr[:, 1] - rs[:, 1] * rr[:, 0]) / C_LIGHT
        az, el = corrections.az_el(llh[ep], los)
        el_deg, az_deg = np.degrees(el), np.degrees(az)
        visible = el_deg >= model.elevation_mask_deg
        freq = carrier_frequency(s)
        # C/N0: elevation pattern, attenuation, noise
        sin_el = np.clip(np.sin(el), 0.02, 1.0)
        cn0 = model.cn0_horizon_dbhz + (model.cn0_zenith_dbhz - model.cn0_horizon_dbhz) * np.sqrt(sin_el)
        cn0 = cn0 - model.attenuation_db + rng.normal(0, model.cn0_noise_db, ep.size)
        # walls: blocked, or an NLOS reflection for a whole pass of that satellite
        behind = el_deg < _wall_top(az_deg, model.walls)
        nlos_sat = rng.random(S) < model.nlos_probability
        nlos = behind & nlos_sat[si]
        blocked = behind & ~nlos
        cn0 = np.where(nlos, cn0 - model.nlos_cn0_loss_db, cn0)
        ok = visible & ~blocked & (cn0 >= model.min_cn0_dbhz)
        n_blocked += int(np.sum(visible & blocked))
        n_nlos += int(np.sum(ok & nlos))
        # error terms
        klob = corrections.klobuchar(t, llh[ep], az, el, iono) * corrections.iono_scale(np.full(ep.size, freq))
        iono_sat = 1.0 + rng.normal(0, model.iono_sat_std, S)
        I = klob * iono_run * iono_sat[si]
        T = corrections.saastamoinen(llh[ep], np.maximum(el, 0.05)) * (1.0 + rng.normal(0, model.tropo_error_frac))
        sis = rng.normal(0, model.sis_m, S)[si]
        mp = np.zeros((E, S))
        phi = np.exp(-dt / model.multipath_corr_s)
        w = rng.normal(0, 1.0, (E, S))
        mp[0] = w[0]
        for k in range(1, E):  # a first-order recursion over epochs, vectorised over satellites
            mp[k] = phi[k] * mp[k - 1] + np.sqrt(1 - phi[k] ** 2) * w[k]
        mp = mp.reshape(-1) * model.multipath_m / sin_el**model.multipath_el_exp
        excess = np.where(nlos, rng.exponential(model.nlos_excess_m, S)[si] * (1 + 0.2 * np.sin(t / 7.0 + si)), 0.0)
        sigma = np.sqrt(model.code_a_m**2 + model.code_b_m**2 * 10.0 ** (-cn0 / 10.0))
        noise = rng.normal(0, 1.0, ep.size) * sigma
        isb = model.isb_ns.get(s, 0.0) * 1e-9 * C_LIGHT
        P = rho + C_LIGHT * clk[ep] + isb - C_LIGHT * dts + I + T + sis + mp + excess + noise
        rate = np.einsum("ij,ij->i", vs - rx_vel_ecef[ep], los)
        lam = C_LIGHT / freq
        D = -(rate + C_LIGHT * (drift[ep] - ddts)) / lam + rng.normal(0, model.doppler_noise_mps, ep.size) / lam
        vals = np.column_stack([P, D, cn0])[ok]
        blocks[s] = (TYPES[s], ep[ok], prn[ok], vals)
    return RawGnss(t_true + clk, blocks, tables, np.asarray(iono), clk, n_nlos, n_blocked)
