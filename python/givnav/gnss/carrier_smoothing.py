"""Carrier-smoothed pseudoranges (Hatch filter) for phone logs.

Per satellite and signal, with N the number of epochs since the last reset (capped at the
window, `window_s` / interval; 100 s as RTCA DO-229's smoothing):

    P_s(k) = P(k) / N + (N - 1) / N * (P_s(k-1) + lambda * (L(k) - L(k-1)))

The filter restarts a signal when its phase is missing, when epochs were skipped, on a
Doppler-phase disagreement (the phase change against the Doppler's over the interval, a
cycle slip or an ADR reset of the phone), or when the smoothed range runs away from the raw
code (code-minus-carrier jump). Phase and Doppler are in RINEX units (cycles, Hz); the sign
convention between them is taken from the data (the majority of consecutive epochs)."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from givnav.gnss.constants import C_LIGHT, DFREQ_G1, FREQ_B1I, FREQ_G1, FREQ_L1

_BAND_HZ = {"1": FREQ_L1, "5": 1176.45e6, "7": 1207.14e6, "2": 1227.60e6, "6": 1278.75e6, "8": 1191.795e6}


def _frequency(system: str, code: str, prn: np.ndarray, glonass_slots: dict) -> np.ndarray | None:
    band = code[1]
    if system == "R":
        k = np.array([glonass_slots.get(f"R{int(p):02d}", np.nan) for p in prn], dtype=float)
        if band == "1":
            return FREQ_G1 + DFREQ_G1 * k
        if band == "2":
            return 1246.0e6 + 0.4375e6 * k
        return None
    if system == "C" and band == "2":
        return np.full(len(prn), FREQ_B1I)
    f = _BAND_HZ.get(band)
    return None if f is None else np.full(len(prn), f)


@dataclass
class HatchStats:
    signals: int = 0
    smoothed: int = 0
    resets_slip: int = 0
    resets_gap: int = 0
    resets_divergence: int = 0

    def summary(self) -> str:
        return (f"carrier smoothing: {self.smoothed} of the code observations smoothed on {self.signals} signal type(s); "
                f"restarts: {self.resets_gap} gaps/missing phase, {self.resets_slip} Doppler-phase slips, "
                f"{self.resets_divergence} code-carrier jumps")


def hatch_smooth(obs, window_s: float = 100.0, slip_cycles: float = 10.0, divergence_m: float = 30.0):
    """A copy of `obs` whose code columns (those with a phase column of the same signal) are
    carrier-smoothed, and the `HatchStats`."""
    stats = HatchStats()
    t = obs.t
    dt_nominal = float(obs.interval or (np.median(np.diff(t)) if t.size > 1 else 1.0))
    n_max = max(1, int(round(window_s / dt_nominal)))
    blocks = {}
    for s, b in obs.blocks.items():
        values = b.values.copy()
        for code in b.types:
            if code[0] != "C" or ("L" + code[1:]) not in b.types:
                continue
            freq = _frequency(s, code, b.prn, obs.glonass_slots)
            if freq is None:
                continue
            ci, li = b.types.index(code), b.types.index("L" + code[1:])
            di = b.types.index("D" + code[1:]) if ("D" + code[1:]) in b.types else None
            stats.signals += 1
            lam = C_LIGHT / freq
            P, L = b.values[:, ci], b.values[:, li]
            D = b.values[:, di] if di is not None else np.full(len(P), np.nan)
            # rows of one satellite in time order
            order = np.lexsort((b.epoch, b.prn))
            prn_o, ep_o = b.prn[order], b.epoch[order]
            same = np.concatenate([[False], prn_o[1:] == prn_o[:-1]])
            dtk = np.where(same, np.diff(t[ep_o], prepend=np.nan), np.nan)
            dL = np.where(same, np.diff(L[order], prepend=np.nan), np.nan)
            Do = D[order]
            Dm = 0.5 * (Do + np.concatenate([[np.nan], Do[:-1]]))
            with np.errstate(invalid="ignore"):
                plus = np.abs(dL - Dm * dtk)
                minus = np.abs(dL + Dm * dtk)
            sign = 1.0 if np.nanmedian(plus) <= np.nanmedian(minus) else -1.0
            slip_res = np.abs(dL - sign * Dm * dtk)
            Po, Lo, lamo = P[order], L[order], lam[order]
            out = Po.copy()
            ps_prev = np.nan
            n = 0
            for j in range(len(order)):
                p, l_ok = Po[j], np.isfinite(Lo[j])
                if not np.isfinite(p):
                    n, ps_prev = 0, np.nan
                    continue
                restart = False
                if n == 0 or not same[j] or not l_ok or not np.isfinite(dL[j]) or dtk[j] > 1.5 * dt_nominal:
                    restart = True
                    stats.resets_gap += n > 0
                elif np.isfinite(slip_res[j]) and slip_res[j] > slip_cycles * max(dtk[j], 1.0):
                    restart = True
                    stats.resets_slip += 1
                if not restart:
                    n = min(n + 1, n_max)
                    ps = p / n + (n - 1) / n * (ps_prev + lamo[j] * dL[j])
                    if abs(ps - p) > divergence_m:
                        restart = True
                        stats.resets_divergence += 1
                if restart:
                    n, ps = (1, p) if l_ok else (0, np.nan)
                    out[j] = p
                else:
                    out[j] = ps
                    stats.smoothed += 1
                ps_prev = ps
            values[order, ci] = out
        blocks[s] = replace(b, values=values)
    return replace(obs, blocks=blocks), stats
