"""Pseudorange single point positioning: iterative weighted least squares at transmit time,
batched over all epochs at once (no per-epoch or per-satellite Python loops).

Model per observation i of epoch k (RTKLIB's pntpos model):
    P_i = |r_s - r_k| + Sagnac_i + c*dt_k,sys(i) - c*dts_i + I_i + T_i + e_i,
    var(e_i) = f_sys^2 (a^2 + b^2 / sin^2 el_i)            (elevation weighting), or
    var(e_i) = f_sys^2 (a^2 + c_cn0^2 * 10^(-C/N0_i / 10))  (C/N0 weighting, phones).
One receiver clock per constellation absorbs the inter-system biases. RAIM/FDE: a chi-square
test on the weighted residuals, excluding the worst satellite and re-solving while it fails.
Receiver velocity follows from Doppler with one common clock drift.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from givnav import geodesy
from givnav.errors import ConfigError, DataError, DataWarning
from givnav.gnss import corrections, ephemeris
from givnav.gnss.constants import C_LIGHT, CODE_PRIORITY, FREQ_L1, FREQ_L5, L5_CODES, OMEGA_E_GPS, carrier_frequency
from givnav.gnss.rinex_nav import NavData
from givnav.gnss.rinex_obs import ObsData
from givnav.trajectory import Frame, Trajectory

STATUS_UNSOLVED, STATUS_OK, STATUS_CHI2_FAILED = 0, 1, 2
REASONS = {0: "", 1: "too few satellites", 2: "geometry (GDOP too large)", 3: "no convergence",
           4: "chi-square test failed after exclusions (kept, flagged)"}


@dataclass
class SppConfig:
    systems: str = "GREC J".replace(" ", "")
    elevation_mask_deg: float = 10.0
    weighting: str = "elevation"  # or "cn0"
    code_sigma_a_m: float = 0.3
    code_sigma_b_m: float = 0.3
    cn0_sigma_m: float = 150.0  # sigma^2 term c^2 10^(-C/N0/10): ~3.0 m at 34 dB-Hz
    system_factor: dict = field(default_factory=lambda: {"G": 1.0, "E": 1.0, "C": 1.0, "J": 1.0, "R": 1.5})
    min_cn0_dbhz: float = 0.0
    ionosphere: bool = True
    troposphere: bool = True
    raim: bool = True
    chi2_alpha: float = 1e-3
    max_exclusions: int = 6
    max_gdop: float = 30.0
    max_iterations: int = 12
    doppler_sigma_mps: float = 0.1
    keep_chi2_failures: bool = True
    #: robust re-weighting after RAIM: "none", "huber" (k = 1.5) or "igg3" (Yang's IGG-III,
    #: k0 = 1.5, k1 = 3.0: full weight, down-weighted, zero weight), on residuals
    #: standardised by their own a-priori sigma
    robust: str = "none"
    #: also the L5 / E5a pseudoranges where logged, each band with its own receiver clock
    #: (the inter-frequency bias) and the ionosphere scaled to its frequency
    dual_frequency: bool = False
    #: Hatch-filter the code with the carrier phase first (`carrier_smoothing.hatch_smooth`,
    #: 100 s window). Off: on the Pixel 5 drive its code-minus-carrier drifts up to ~1 m/s
    #: per satellite, and smoothing made the solution worse (L1: 6.21 -> 15.9 m RMSE)
    carrier_smoothing: bool = False
    #: state each Doppler velocity's std from the log's own range-rate residuals
    #: (`doppler_variance_factor`) instead of `doppler_sigma_mps`, and write it with the fixes
    #: (vel_std_e/n/u), where the GNSS/IMU filter takes it as the velocity's std. Off: the
    #: velocity carries no std and the filter assumes 0.3 m/s. On the Pixel 5 drive it states
    #: the realised error to 0.9-1.2x (0.3 m/s is 2-3x too loose); on simulated walks it lowers
    #: the GNSS/IMU error on some walks and raises it on others (issue #24). Not the default:
    #: it moves the visual fusion's likelihood fit, and two of the six demo runs then fuse
    #: worse than GNSS/IMU (issue #26). The PV smoother (`--phone`) weighs the Doppler by it too
    doppler_sigma_from_data: bool = False

    def validate(self):
        if not set(self.systems) <= set("GRECJ"):
            raise ConfigError(f"systems: {self.systems!r} has letters outside G R E C J")
        if self.weighting not in ("elevation", "cn0"):
            raise ConfigError(f"weighting: expected 'elevation' or 'cn0', got {self.weighting!r}")
        if not 0 <= self.elevation_mask_deg < 90:
            raise ConfigError(f"elevation_mask_deg: {self.elevation_mask_deg} is not in [0, 90)")
        if min(self.code_sigma_a_m, self.code_sigma_b_m) < 0:
            raise ConfigError("code_sigma_a_m / code_sigma_b_m must be >= 0")
        if self.robust not in ("none", "huber", "igg3"):
            raise ConfigError(f"robust: expected 'none', 'huber' or 'igg3', got {self.robust!r}")
        if not isinstance(self.doppler_sigma_from_data, bool):
            raise ConfigError(f"doppler_sigma_from_data: expected true or false, got {self.doppler_sigma_from_data!r}")

    @staticmethod
    def smartphone(**kw) -> "SppConfig":
        """Defaults for phone pseudoranges: C/N0 weighting, looser code noise, and L5/E5a where
        the phone logs it (its wider-band code has far less multipath than L1's)."""
        base = dict(weighting="cn0", code_sigma_a_m=1.0, cn0_sigma_m=300.0, min_cn0_dbhz=18.0, max_exclusions=8,
                    doppler_sigma_mps=0.3, dual_frequency=True)
        base.update(kw)
        return SppConfig(**base)


@dataclass
class SppResult:
    t: np.ndarray  # (E,) GPS s, every epoch of the file
    ecef: np.ndarray  # (E,3) m (NaN where unsolved)
    cov_ecef: np.ndarray  # (E,3,3) m^2
    clock_m: np.ndarray  # (E, n_sys) receiver clock per system [m]
    systems: str
    n_sat: np.ndarray
    gdop: np.ndarray
    pdop: np.ndarray
    hdop: np.ndarray
    vdop: np.ndarray
    status: np.ndarray  # 0 unsolved, 1 ok, 2 chi-square failed (kept)
    reason: np.ndarray  # code into REASONS
    vel_ecef: np.ndarray  # (E,3) m/s, NaN without Doppler
    vel_cov_ecef: np.ndarray
    n_excluded: np.ndarray
    missing_nav: dict = field(default_factory=dict)  # system -> observations without ephemeris
    #: the trajectory carries the velocity std (`SppConfig.doppler_sigma_from_data`), and the
    #: log's Doppler range-rate noise it was stated from [m/s] (NaN when not estimated)
    velocity_std_stated: bool = False
    doppler_sigma_estimated_mps: float = float("nan")

    @property
    def solved(self) -> np.ndarray:
        return self.status > 0

    def to_trajectory(self, include_unsolved: bool = False) -> Trajectory:
        m = np.ones(self.t.size, bool) if include_unsolved else self.solved
        has_vel = np.isfinite(self.vel_ecef[m]).all(axis=1)
        vel = self.vel_ecef[m] if has_vel.any() else None
        extra = {"n_sat": self.n_sat[m], "pdop": self.pdop[m], "hdop": self.hdop[m], "gdop": self.gdop[m],
                 "status": self.status[m], "n_excluded": self.n_excluded[m]}
        if vel is not None and self.velocity_std_stated:
            extra.update(self._velocity_std_enu(m))
        return Trajectory(self.t[m], self.ecef[m], Frame.ecef(), vel=vel, cov=self.cov_ecef[m], extra=extra, name="spp",
                          epochs_given=int(self.t.size))

    def _velocity_std_enu(self, m: np.ndarray) -> dict:
        """vel_std_e/n/u [m/s] of the Doppler velocities (their covariance turned to the local
        ENU axes), NaN where an epoch has none."""
        llh = geodesy.ecef_to_llh(np.where(np.isfinite(self.ecef[m]), self.ecef[m], 0.0))
        r = geodesy.enu_rotation(llh)
        c = np.einsum("nij,njk,nlk->nil", r, self.vel_cov_ecef[m], r)
        std = np.sqrt(np.maximum(np.diagonal(c, axis1=1, axis2=2), 0.0))
        return {"vel_std_e": std[:, 0], "vel_std_n": std[:, 1], "vel_std_u": std[:, 2]}

    def summary(self) -> str:
        n = self.t.size
        s = int(self.solved.sum())
        parts = [f"{s}/{n} epochs solved ({100.0 * s / max(n, 1):.1f}%)"]
        for code, text in REASONS.items():
            k = int(np.sum(self.reason == code))
            if code and k:
                parts.append(f"{k} {text}")
        for sys_, k in self.missing_nav.items():
            if k:
                parts.append(f"{k} {sys_} observations without a usable ephemeris")
        if self.velocity_std_stated and np.isfinite(self.doppler_sigma_estimated_mps):
            parts.append(f"Doppler range-rate noise {self.doppler_sigma_estimated_mps:.3f} m/s from the log's own residuals "
                         "(the velocity std written with the fixes)")
        elif self.velocity_std_stated:
            parts.append(f"Doppler range-rate noise not estimated (fewer than {MIN_DOPPLER_EPOCHS} velocity epochs): the "
                         "velocity std written with the fixes is from the configured doppler_sigma_mps")
        return "; ".join(parts)


def _chi2_quantile(dof: np.ndarray, alpha: float) -> np.ndarray:
    """Upper-tail chi-square quantile (Wilson-Hilferty; within 1% of the exact value here)."""
    from statistics import NormalDist

    z = NormalDist().inv_cdf(1.0 - alpha)
    d = np.maximum(dof, 1).astype(float)
    return d * (1.0 - 2.0 / (9.0 * d) + z * np.sqrt(2.0 / (9.0 * d))) ** 3


def _pick(block, codes):
    out = None
    for c in codes:
        col = block.column(c)
        if col is None:
            continue
        out = col.copy() if out is None else np.where(np.isfinite(out), out, col)
    return out


@dataclass
class _Obs:
    ep: np.ndarray
    sysi: np.ndarray
    P: np.ndarray
    D: np.ndarray
    cn0: np.ndarray
    freq: np.ndarray
    rs: np.ndarray
    vs: np.ndarray
    dts: np.ndarray
    ddts: np.ndarray
    sys_factor: np.ndarray


def _gather(obs: ObsData, nav: NavData, cfg: SppConfig, precise=None):
    have_orbits = lambda s: s in nav.tables or (precise is not None and precise.covers(s))
    systems = [s for s in "GRECJ" if s in cfg.systems and s in obs.blocks and have_orbits(s)]
    if not systems:
        have_o = "".join(obs.blocks) or "none"
        have_n = ("".join(nav.tables) or "none") + (f" + precise {precise.systems}" if precise is not None else "")
        nav_files = ", ".join(str(p) for p in nav.paths) or "no file"
        empty = " (it holds no ephemeris record)" if not nav.tables else ""
        raise DataError(f"no constellation in common: observations {have_o} in {obs.path}, navigation {have_n} in "
                        f"{nav_files}{empty}, requested {cfg.systems}")
    parts, missing = [], {}
    # one clock per system and, with dual_frequency, per second band (its inter-frequency bias)
    signals = [(s, CODE_PRIORITY[s], None) for s in systems]
    if cfg.dual_frequency:
        for s in systems:
            if s in L5_CODES and _pick(obs.blocks[s], L5_CODES[s][0]) is not None:
                signals.append((s, L5_CODES[s], FREQ_L5))
    clocks = []
    for si, (s, (pcodes, dcodes, scodes), f_band) in enumerate(signals):
        clocks.append(s if f_band is None else s + "5")
        b = obs.blocks[s]
        P = _pick(b, pcodes)
        if P is None:
            continue
        D = _pick(b, dcodes)
        S = _pick(b, scodes)
        D = np.full(P.shape, np.nan) if D is None else D
        S = np.full(P.shape, np.nan) if S is None else S
        ok = np.isfinite(P) & (P > 1.0e7) & (P < 6.0e7)
        implausible = int(np.sum(np.isfinite(P) & ~ok))
        if implausible:
            warnings.warn(f"{obs.path}: {implausible} of {int(np.isfinite(P).sum())} {s} pseudoranges lie outside "
                          "10,000-60,000 km and are not used (a clock or group-delay error of the file's writer?)",
                          DataWarning, stacklevel=3)
        if cfg.min_cn0_dbhz > 0:
            ok &= ~(S < cfg.min_cn0_dbhz)
        ep, prn = b.epoch[ok], b.prn[ok]
        P, D, S = P[ok], D[ok], S[ok]
        t_rx = obs.t[ep]
        t_tx = t_rx - P / C_LIGHT
        tab = None
        if precise is not None and precise.covers(s):
            _, dts0, _, _, have = precise.state(s, prn, t_tx)
            t_tx = t_tx - np.where(have, dts0, 0.0)
            rs, dts, vs, ddts, have2 = precise.state(s, prn, t_tx)
            have &= have2
            if s in nav.tables:  # the single-frequency group delay from the broadcast record
                idx_b, tab = ephemeris.select(nav.tables[s], prn, t_tx)
                gd = np.zeros(prn.shape)
                gd[idx_b >= 0] = ephemeris.group_delay(tab, idx_b[idx_b >= 0])
                # L1's group delay scaled to the second band; the rest is that band's clock
                dts = dts - gd * (1.0 if f_band is None else (FREQ_L1 / f_band) ** 2)
            missing[s] = int(np.sum(~have))
            ep, prn, P, D, S, t_tx = ep[have], prn[have], P[have], D[have], S[have], t_tx[have]
            rs, dts, vs, ddts = rs[have], dts[have], vs[have], ddts[have]
        else:
            idx, tab = ephemeris.select(nav.tables[s], prn, t_tx)
            have = idx >= 0
            missing[s] = int(np.sum(~have))
            ep, prn, P, D, S, t_tx, idx = ep[have], prn[have], P[have], D[have], S[have], t_tx[have], idx[have]
            _, dts0 = ephemeris.sat_state(tab, idx, t_tx, prn)
            t_tx = t_tx - dts0
            rs, dts, vs, ddts = ephemeris.sat_state(tab, idx, t_tx, prn, velocity=True)
        if s == "R":
            slots = obs.glonass_slots or {}
            k = np.array([slots.get(f"R{p:02d}", np.nan) for p in prn], dtype=float)
            if np.isnan(k).any() and tab is not None and tab.system == "R":
                kk = {int(p): f for p, f in zip(tab.prn, tab["freq"])}
                k = np.where(np.isnan(k), [kk.get(int(p), np.nan) for p in prn], k)
            known = np.isfinite(k)
            if not known.all():
                # no frequency channel from the header or a GLONASS navigation record: these
                # satellites cannot be used (counted with the missing navigation)
                missing[s] = missing.get(s, 0) + int(np.sum(~known))
                ep, prn, P, D, S, k = ep[known], prn[known], P[known], D[known], S[known], k[known]
                rs, dts, vs, ddts = rs[known], dts[known], vs[known], ddts[known]
            freq = carrier_frequency("R", k)
        else:
            freq = np.full(P.shape, carrier_frequency(s) if f_band is None else f_band)
        parts.append(_Obs(ep, np.full(ep.shape, si), P, D, S, freq, rs, vs, dts, ddts,
                          np.full(ep.shape, cfg.system_factor.get(s, 1.0))))
    if not parts:
        raise DataError("no usable pseudoranges for the requested systems")
    cat = {f: np.concatenate([getattr(p, f) for p in parts]) for f in _Obs.__dataclass_fields__}
    order = np.argsort(cat["ep"], kind="stable")
    return _Obs(**{k: v[order] for k, v in cat.items()}), clocks, missing


def _normal(ep, E, H, w, r):
    """Per-epoch normal equations N = sum w h h^T, b = sum w h r, via bincount (vectorised)."""
    k = H.shape[1]
    N = np.empty((E, k, k))
    b = np.empty((E, k))
    for i in range(k):
        wh = w * H[:, i]
        b[:, i] = np.bincount(ep, weights=wh * r, minlength=E)
        for j in range(i, k):
            N[:, i, j] = N[:, j, i] = np.bincount(ep, weights=wh * H[:, j], minlength=E)
    return N, b


def solve_spp(obs: ObsData, nav: NavData, config: SppConfig | None = None, precise=None) -> SppResult:
    """SPP for every epoch of ``obs``; unsolved epochs are kept with a reason. ``precise``
    (`gnss.sp3.PreciseOrbits`) replaces the broadcast orbits and clocks of the systems it
    covers, and adds systems the navigation files lack; the broadcast file still gives the
    ionosphere coefficients and group delays."""
    cfg = config or SppConfig()
    cfg.validate()
    if cfg.carrier_smoothing:
        from givnav.gnss.carrier_smoothing import hatch_smooth

        obs, _ = hatch_smooth(obs)
    o, systems, missing = _gather(obs, nav, cfg, precise)
    E = obs.n_epochs
    ns = len(systems)
    k = 3 + ns
    M = o.ep.size
    x = np.zeros((E, k))
    if obs.approx_ecef is not None:
        x[:, :3] = obs.approx_ecef
    onehot = np.zeros((M, ns))
    onehot[np.arange(M), o.sysi] = 1.0
    active = np.ones(M, bool)
    mask_el = np.radians(cfg.elevation_mask_deg)
    iono_coef = nav.iono_gps

    def model(x):
        rr = x[o.ep, :3]
        d = o.rs - rr
        geo = np.linalg.norm(d, axis=1)
        los = d / geo[:, None]
        rho = geo + OMEGA_E_GPS * (o.rs[:, 0] * rr[:, 1] - o.rs[:, 1] * rr[:, 0]) / C_LIGHT
        plausible = np.linalg.norm(rr, axis=1) > 6.0e6
        llh = geodesy.ecef_to_llh(np.where(plausible[:, None], rr, [6378137.0, 0, 0]))
        az, el = corrections.az_el(llh, los)
        el = np.where(plausible, el, np.pi / 2)
        corr = np.zeros(M)
        if cfg.ionosphere:
            corr += np.where(plausible, corrections.klobuchar(obs.t[o.ep], llh, az, el, iono_coef) * corrections.iono_scale(o.freq), 0.0)
        if cfg.troposphere:
            corr += np.where(plausible, corrections.saastamoinen(llh, el), 0.0)
        clk = np.sum(x[o.ep, 3:] * onehot, axis=1)
        res = o.P - (rho + clk - C_LIGHT * o.dts + corr)
        s_el = np.maximum(np.sin(el), 0.05)
        if cfg.weighting == "cn0":
            cn0 = np.where(np.isfinite(o.cn0), o.cn0, 30.0)
            var = cfg.code_sigma_a_m**2 + cfg.cn0_sigma_m**2 * 10.0 ** (-cn0 / 10.0) / s_el**2
        else:
            var = cfg.code_sigma_a_m**2 + cfg.code_sigma_b_m**2 / s_el**2
        var = var * o.sys_factor**2
        use = active & (el >= mask_el)
        H = np.column_stack([-los, onehot])
        return res, var, use, H, el

    def robust_factor(res, var):
        u = np.abs(res) / np.sqrt(var)
        if cfg.robust == "huber":
            return np.where(u <= 1.5, 1.0, 1.5 / np.maximum(u, 1e-12))
        k0, k1 = 1.5, 3.0  # IGG-III
        mid = (k0 / np.maximum(u, 1e-12)) * ((k1 - u) / (k1 - k0)) ** 2
        return np.where(u <= k0, 1.0, np.where(u <= k1, mid, 0.0))

    def iterate(x, n_iter, robust=False):
        conv = np.zeros(E, bool)
        for _ in range(n_iter):
            res, var, use, H, el = model(x)
            w = np.where(use, 1.0 / var, 0.0)
            if robust:
                w = w * robust_factor(res, var)
            N, b = _normal(o.ep, E, H, w, res)
            nuse = np.bincount(o.ep, weights=use.astype(float), minlength=E)
            present = np.diagonal(N, axis1=1, axis2=2)[:, 3:] > 0
            kk = 3 + present.sum(axis=1)
            solvable = nuse >= kk
            idx = np.arange(ns)
            N[:, 3 + idx, 3 + idx] += np.where(present, 0.0, 1.0)
            N[~solvable] = np.eye(k)
            b[~solvable] = 0.0
            try:
                dx = np.linalg.solve(N, b[..., None])[..., 0]
            except np.linalg.LinAlgError:
                dx = np.zeros_like(b)
                for e in range(E):
                    try:
                        dx[e] = np.linalg.solve(N[e], b[e])
                    except np.linalg.LinAlgError:
                        solvable[e] = False
            x = x + dx
            conv = np.linalg.norm(dx[:, :3], axis=1) < 1e-3
            if conv[solvable].all():
                break
        return x, conv, solvable

    x, conv, solvable = iterate(x, cfg.max_iterations)
    n_excl = np.zeros(E, int)
    chi_fail = np.zeros(E, bool)
    if cfg.raim:
        for _round in range(cfg.max_exclusions + 1):
            res, var, use, H, el = model(x)
            z2 = np.where(use, res * res / var, 0.0)
            chi2 = np.bincount(o.ep, weights=z2, minlength=E)
            nuse = np.bincount(o.ep, weights=use.astype(float), minlength=E)
            nsys = np.zeros(E)
            for si in range(ns):
                nsys += np.bincount(o.ep, weights=(use & (o.sysi == si)).astype(float), minlength=E) > 0
            dof = nuse - 3 - nsys
            chi_fail = solvable & (dof > 0) & (chi2 > _chi2_quantile(dof, cfg.chi2_alpha))
            can = chi_fail & (dof >= 2)
            if _round == cfg.max_exclusions or not can.any():
                break
            # exclude, per failing epoch, the observation with the largest normalised residual
            score = np.where(use & can[o.ep], z2, -1.0)
            best = np.full(E, -1.0)
            np.maximum.at(best, o.ep, score)
            worst = (score == best[o.ep]) & (score > 0)
            first = np.zeros(M, bool)
            wi = np.flatnonzero(worst)
            _, uniq = np.unique(o.ep[wi], return_index=True)
            first[wi[uniq]] = True
            active &= ~first
            n_excl += np.bincount(o.ep[first], minlength=E)
            x, conv2, solvable = iterate(x, 4)
            conv = conv | conv2
    if cfg.robust != "none":
        x, conv3, solvable = iterate(x, cfg.max_iterations, robust=True)
        conv = conv | conv3
    # final statistics, covariance and DOP
    res, var, use, H, el = model(x)
    w = np.where(use, 1.0 / var, 0.0)
    if cfg.robust != "none":
        w = w * robust_factor(res, var)
    N, _ = _normal(o.ep, E, H, w, res)
    G, _ = _normal(o.ep, E, H, use.astype(float), res)
    nuse = np.bincount(o.ep, weights=use.astype(float), minlength=E).astype(int)
    present = np.diagonal(N, axis1=1, axis2=2)[:, 3:] > 0
    idx = np.arange(ns)
    N[:, 3 + idx, 3 + idx] += np.where(present, 0.0, 1.0)
    G[:, 3 + idx, 3 + idx] += np.where(present, 0.0, 1.0)
    kk = 3 + present.sum(axis=1)
    solvable &= nuse >= kk
    N[~solvable] = np.eye(k)
    G[~solvable] = np.eye(k)
    Q = np.linalg.inv(N)
    Qg = np.linalg.inv(G)
    llh = geodesy.ecef_to_llh(np.where(solvable[:, None], x[:, :3], [6378137.0, 0, 0]))
    R = geodesy.enu_rotation(llh)
    Qenu = np.einsum("nij,njk,nlk->nil", R, Qg[:, :3, :3], R)
    gdop = np.sqrt(np.trace(Qg, axis1=1, axis2=2) - np.where(present, 0.0, 1.0).sum(axis=1))
    pdop = np.sqrt(np.trace(Qenu, axis1=1, axis2=2))
    hdop = np.sqrt(Qenu[:, 0, 0] + Qenu[:, 1, 1])
    vdop = np.sqrt(Qenu[:, 2, 2])
    z2 = np.where(use, res * res / var, 0.0)
    dof = nuse - kk
    s0 = np.bincount(o.ep, weights=z2, minlength=E) / np.maximum(dof, 1)
    scale = np.where(dof >= 3, np.maximum(s0, 1.0), 1.0)
    cov = Q[:, :3, :3] * scale[:, None, None]

    status = np.full(E, STATUS_OK)
    reason = np.zeros(E, int)
    reason[chi_fail] = 4
    status[chi_fail] = STATUS_CHI2_FAILED if cfg.keep_chi2_failures else STATUS_UNSOLVED
    bad_conv = solvable & ~conv
    reason[bad_conv] = 3
    reason[solvable & (gdop > cfg.max_gdop)] = 2
    reason[~solvable] = 1
    status[np.isin(reason, (1, 2, 3))] = STATUS_UNSOLVED
    ok = status > 0
    ecef = np.where(ok[:, None], x[:, :3], np.nan)

    vel, vcov, factor = _doppler_velocity(o, E, x, use, ok, cfg)
    return SppResult(obs.t.copy(), ecef, cov, np.where(ok[:, None], x[:, 3:], np.nan), "".join(dict.fromkeys(c[0] for c in systems)),
                     nuse, gdop, pdop, hdop, vdop, status, reason, vel, vcov, n_excl, missing,
                     velocity_std_stated=cfg.doppler_sigma_from_data,
                     doppler_sigma_estimated_mps=cfg.doppler_sigma_mps * np.sqrt(factor))


#: epochs of Doppler residuals below which the log's own Doppler noise is not estimated
MIN_DOPPLER_EPOCHS = 30


def doppler_variance_factor(chi2: np.ndarray, dof: np.ndarray) -> float:
    """The log's a-posteriori variance factor of the Doppler range rates against the configured
    `doppler_sigma_mps` (sum chi^2 / sum dof over the epochs whose velocity is reported), or NaN
    on fewer than MIN_DOPPLER_EPOCHS epochs (too few to estimate it: the configured sigma stands). A phone's Doppler noise
    differs between chips and scenes by a factor of several; a fixed sigma states every
    velocity that much too loose or too tight, and the GNSS/IMU filter weighs it so."""
    if chi2.size < MIN_DOPPLER_EPOCHS or dof.sum() <= 0:
        return float("nan")
    return float(np.sum(chi2) / np.sum(dof))


def _doppler_velocity(o: _Obs, E: int, x: np.ndarray, use: np.ndarray, ok: np.ndarray, cfg: SppConfig):
    """Receiver velocity [m/s], its covariance from Doppler (one common clock drift) and the
    variance factor estimated from the log that scales it (NaN: the configured sigma kept)."""
    vel = np.full((E, 3), np.nan)
    vcov = np.full((E, 3, 3), np.nan)
    dm = use & np.isfinite(o.D) & ok[o.ep]
    if not dm.any():
        return vel, vcov, float("nan")
    rr = x[o.ep, :3]
    d = o.rs - rr
    los = d / np.linalg.norm(d, axis=1)[:, None]
    rate = -o.D * C_LIGHT / o.freq
    v = np.zeros((E, 4))
    active = dm.copy()
    for rnd in range(4):
        pred = np.sum(los * (o.vs - v[o.ep, :3]), axis=1) + v[o.ep, 3] - C_LIGHT * o.ddts
        res = rate - pred
        H = np.column_stack([-los, np.ones(o.ep.size)])
        w = np.where(active, 1.0 / cfg.doppler_sigma_mps**2, 0.0)
        N, b = _normal(o.ep, E, H, w, res)
        n = np.bincount(o.ep, weights=active.astype(float), minlength=E)
        good = n >= 5
        N[~good] = np.eye(4)
        b[~good] = 0
        v = v + np.linalg.solve(N, b[..., None])[..., 0]
        pred = np.sum(los * (o.vs - v[o.ep, :3]), axis=1) + v[o.ep, 3] - C_LIGHT * o.ddts
        res = rate - pred
        z2 = np.where(active, (res / cfg.doppler_sigma_mps) ** 2, 0.0)
        chi2 = np.bincount(o.ep, weights=z2, minlength=E)
        fail = good & (chi2 > _chi2_quantile(n - 4, cfg.chi2_alpha)) & (n >= 6)
        if not fail.any() or rnd == 3:
            break
        score = np.where(active & fail[o.ep], z2, -1.0)
        best = np.full(E, -1.0)
        np.maximum.at(best, o.ep, score)
        worst = np.flatnonzero((score == best[o.ep]) & (score > 0))
        _, uniq = np.unique(o.ep[worst], return_index=True)
        active[worst[uniq]] = False
    n = np.bincount(o.ep, weights=active.astype(float), minlength=E)
    dof = np.maximum(n - 4, 1)
    chi2 = np.bincount(o.ep, weights=np.where(active, (res / cfg.doppler_sigma_mps) ** 2, 0.0), minlength=E)
    s0 = chi2 / dof
    # a velocity whose residuals still fail the test is not reported: better none than wrong
    good = (n >= 6) & (chi2 <= _chi2_quantile(n - 4, cfg.chi2_alpha))
    estimate = doppler_variance_factor(chi2[good], dof[good]) if cfg.doppler_sigma_from_data else float("nan")
    factor = estimate if np.isfinite(estimate) else 1.0
    Q = np.linalg.inv(N)[:, :3, :3] * (cfg.doppler_sigma_mps**2) * np.maximum(s0, factor)[:, None, None] / cfg.doppler_sigma_mps**2
    vel[good] = v[good, :3]
    vcov[good] = Q[good]
    return vel, vcov, estimate
