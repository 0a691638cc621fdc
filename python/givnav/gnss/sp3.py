"""SP3-c/d precise orbits and clocks (IGS/MGEX products): satellite positions by Lagrange
interpolation (degree 10 over the 5- or 15-minute epochs), clocks linearly between epochs,
with the periodic relativistic correction applied as for broadcast clocks. They let SPP use
constellations whose broadcast navigation is missing (the Pixel 5 log has GPS navigation
only) and remove the broadcast orbit/clock errors.

The SP3 clock refers to the ionosphere-free code combination, like the broadcast one; the
single-frequency group delay (GPS TGD) is applied where a broadcast record gives it."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from givnav.errors import format_error
from givnav.gnss.constants import C_LIGHT
from givnav.timeutil import gps_from_calendar

ORDER = 11  # interpolation points (degree 10)
BAD_CLOCK = 999999.0  # microseconds: 999999.999999 marks a missing clock


@dataclass
class PreciseOrbits:
    """t (E,) GPS s of the epochs; sats ["G01", ...]; pos (E,S,3) ECEF m (NaN where missing);
    clk (E,S) s (NaN where missing)."""

    path: Path
    t: np.ndarray
    sats: list
    pos: np.ndarray
    clk: np.ndarray

    @property
    def systems(self) -> str:
        return "".join(sorted({s[0] for s in self.sats}))

    def covers(self, system: str) -> bool:
        return any(s[0] == system for s in self.sats)

    def _columns(self, system: str, prn: np.ndarray) -> np.ndarray:
        lut = {int(s[1:]): j for j, s in enumerate(self.sats) if s[0] == system}
        return np.array([lut.get(int(p), -1) for p in prn], dtype=int)

    def state(self, system: str, prn, t):
        """(pos (M,3) m, clock (M,) s, vel (M,3) m/s, drift (M,) s/s, ok (M,)) at GPS times t
        for satellites ``prn`` of ``system``. ``ok`` is False outside the product's span, for
        satellites it lacks, and where an interpolation window holds a missing value."""
        prn = np.asarray(prn)
        t = np.asarray(t, dtype=float)
        col = self._columns(system, prn)
        E = self.t.size
        k = np.searchsorted(self.t, t) - ORDER // 2
        i0 = np.clip(k, 0, max(E - ORDER, 0))
        inside = (t >= self.t[0]) & (t <= self.t[-1]) & (col >= 0) & (E >= ORDER)
        c = np.where(col >= 0, col, 0)
        win = i0[:, None] + np.arange(ORDER)[None, :]  # (M, ORDER)
        win = np.minimum(win, E - 1)
        pts = self.pos[win, c[:, None]]  # (M, ORDER, 3)
        tw = self.t[win]

        def lagrange(tq):
            # basis l_j(tq) = prod_{m != j} (tq - t_m) / (t_j - t_m), in hours for conditioning
            # differences first, then scaling: GPS seconds are ~1e9, their hours would lose
            # the 1e-9 relative precision a 25,000 km orbit needs
            x = (tq[:, None] - tw) / 3600.0
            num = np.ones_like(x)
            den = np.ones_like(x)
            for m in range(ORDER):
                dm = (tw - tw[:, m : m + 1]) / 3600.0
                fac = np.where(np.arange(ORDER)[None, :] == m, 1.0, x[:, m : m + 1])
                num *= fac
                den *= np.where(np.arange(ORDER)[None, :] == m, 1.0, dm)
            return np.einsum("mj,mjk->mk", num / den, pts)

        pos = lagrange(t)
        h = 0.05
        vel = (lagrange(t + h) - lagrange(t - h)) / (2 * h)
        # clock: linear between the bracketing epochs
        j = np.clip(np.searchsorted(self.t, t) - 1, 0, E - 2)
        c0, c1 = self.clk[j, c], self.clk[j + 1, c]
        a = (t - self.t[j]) / (self.t[j + 1] - self.t[j])
        drift = (c1 - c0) / (self.t[j + 1] - self.t[j])
        clk = c0 + a * (c1 - c0)
        ok = inside & np.isfinite(pos).all(axis=1) & np.isfinite(clk)
        # relativistic clock correction, as applied to broadcast clocks: -2 r.v / c^2
        clk = clk - 2.0 * np.einsum("mk,mk->m", pos, vel) / C_LIGHT**2
        return pos, clk, vel, drift, ok


def read_sp3(path) -> PreciseOrbits:
    """Reads an SP3-c or SP3-d file (plain or .gz): position records (P) and their clocks;
    velocity records (V) and correlation records are skipped."""
    import gzip

    from givnav.errors import Damaged, read_bytes

    path = Path(path)
    raw = read_bytes(path)
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError, ValueError) as e:
            raise format_error(path, None, f"cannot decompress: {e}") from None
    lines = raw.decode(errors="replace").splitlines()
    if not lines or not lines[0].startswith("#") or lines[0][1:2] not in "cdCD":
        raise format_error(path, 1, f"not an SP3-c/d file (first line {lines[0][:20] if lines else ''!r})")
    time_sys = "GPS"
    for ln in lines[:40]:
        if ln.startswith("%c") and len(ln) > 12 and ln[9:12].strip():
            time_sys = ln[9:12].strip()
            break
    if time_sys not in ("GPS", "ccc"):
        raise format_error(path, None, f"time system {time_sys!r}: only GPS time SP3 files are supported")
    dmg = Damaged(path)
    epochs, recs = [], []
    in_bad_epoch = False
    for i, ln in enumerate(lines, 1):
        if ln.startswith("*"):
            try:
                y, mo, d, hh, mm = (int(v) for v in ln[1:].split()[:5])
                ss = float(ln[1:].split()[5])
                t = gps_from_calendar(y, mo, d, hh, mm, ss)
                if epochs and not t > epochs[-1]:
                    raise ValueError(f"epoch {ln[1:].strip()!r} does not increase")
            except (ValueError, IndexError, OverflowError) as e:
                why = str(e) if "increase" in str(e) else f"cannot read the epoch line {ln[:40]!r}"
                dmg.skip(i, f"{why}; its records are skipped")
                in_bad_epoch = True
                continue
            in_bad_epoch = False
            epochs.append(t)
        elif ln.startswith("P") and epochs and not in_bad_epoch:
            try:
                sat = ln[1:4].replace(" ", "0")
                x, yv, z = float(ln[4:18]), float(ln[18:32]), float(ln[32:46])
                c = float(ln[46:60]) if len(ln) >= 60 and ln[46:60].strip() else BAD_CLOCK
                if not (np.isfinite([x, yv, z, c]).all() and max(abs(x), abs(yv), abs(z)) < 1e6):
                    raise ValueError
            except ValueError:
                dmg.skip(i, f"cannot read the position record {ln[:60]!r}")
                continue
            recs.append((len(epochs) - 1, sat, x, yv, z, c))
        elif ln.startswith("EOF"):
            break
    dmg.report()
    if not epochs or not recs:
        raise format_error(path, None, "no epochs with position records")
    sats = sorted({r[1] for r in recs})
    col = {s: j for j, s in enumerate(sats)}
    E, S = len(epochs), len(sats)
    pos = np.full((E, S, 3), np.nan)
    clk = np.full((E, S), np.nan)
    for e, s, x, yv, z, c in recs:
        if x == 0.0 and yv == 0.0 and z == 0.0:
            continue  # no orbit for this satellite at this epoch
        pos[e, col[s]] = (x * 1e3, yv * 1e3, z * 1e3)
        if c < BAD_CLOCK - 1:
            clk[e, col[s]] = c * 1e-6
    t = np.array(epochs, dtype=float)
    return PreciseOrbits(path, t, sats, pos, clk)
