"""Damaged-input campaign for every reader: real files (../shared/data) and files givnav's own
writers make are mutated -- truncated, bytes flipped, lines deleted, duplicated or swapped,
numbers turned into NaN/Inf/huge, CRLF, a BOM, tabs, garbage lines, emptied -- and each reader
must either return finite data or raise a `GivnavError`, within a time bound. Any other
exception, a hang or a NaN in the output is a finding.

Used by `tests/test_reliability.py` (a few cases per reader, through hypothesis) and run as
``python -m givnav.bench.fuzz [CASES] [--seed N] [--data DIR]`` (also `benches/fuzz.py`): the
long campaign whose counts the README's "Reliability" section gives."""
from __future__ import annotations

import random
import re
import signal
import tempfile
import time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

NUMBER = re.compile(rb"-?\d+\.\d+(?:[eEdD][-+]?\d+)?")
MUTATIONS = ("truncate", "flip", "delete_line", "duplicate_line", "swap_lines", "nan", "inf", "huge", "crlf", "bom",
             "tabs", "garbage_line", "empty")


def mutate(data: bytes, rng: random.Random, kinds: tuple = MUTATIONS, n: int | None = None) -> tuple:
    """(mutated bytes, names of the mutations applied): 1-3 random damages of `kinds`."""
    names = []
    for _ in range(n or rng.randint(1, 3)):
        k = rng.choice(kinds)
        names.append(k)
        lines = data.split(b"\n")
        if k == "truncate" and data:
            data = data[: rng.randrange(len(data))]
        elif k == "flip" and data:
            b = bytearray(data)
            for _ in range(rng.randint(1, 8)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            data = bytes(b)
        elif k == "delete_line" and len(lines) > 1:
            del lines[rng.randrange(len(lines))]
            data = b"\n".join(lines)
        elif k == "duplicate_line" and lines:
            i = rng.randrange(len(lines))
            lines.insert(i, lines[i])
            data = b"\n".join(lines)
        elif k == "swap_lines" and len(lines) > 2:
            i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
            lines[i], lines[j] = lines[j], lines[i]
            data = b"\n".join(lines)
        elif k in ("nan", "inf", "huge"):
            hits = list(NUMBER.finditer(data))
            if hits:
                m = hits[rng.randrange(len(hits))]
                rep = {"nan": b"NaN", "inf": rng.choice([b"inf", b"-inf"]), "huge": rng.choice([b"1e308", b"-9e307", b"1e999"])}[k]
                data = data[: m.start()] + rep.rjust(len(m.group())) + data[m.end():]
        elif k == "crlf":
            data = data.replace(b"\r\n", b"\n").replace(b"\n", b"\r\n")
        elif k == "bom":
            data = b"\xef\xbb\xbf" + data
        elif k == "tabs" and lines:
            i = rng.randrange(len(lines))
            lines[i] = lines[i].replace(b" ", b"\t")
            data = b"\n".join(lines)
        elif k == "garbage_line":
            i = rng.randrange(len(lines) + 1)
            lines.insert(i, bytes(rng.randrange(32, 127) for _ in range(rng.randint(1, 90))))
            data = b"\n".join(lines)
        elif k == "empty":
            data = b""
    return data, names


class Hang(Exception):
    pass


@contextmanager
def time_limit(seconds: float):
    """Raises `Hang` when the block runs longer than `seconds` (Unix main thread; elsewhere a
    no-op)."""
    try:
        old = signal.signal(signal.SIGALRM, lambda *_: (_ for _ in ()).throw(Hang(f"over {seconds} s")))
    except (ValueError, AttributeError):
        yield
        return
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def finite_output(value) -> str | None:
    """Why a reader's output is not usable (NaN/Inf where data must be finite), or None."""
    from givnav.trajectory import Trajectory

    if value is None:
        return None
    if isinstance(value, Trajectory):
        if not (np.isfinite(value.t).all() and np.isfinite(value.pos).all()):
            return "non-finite time or position in a trajectory"
        if value.t.size > 1 and not np.all(np.diff(value.t) > 0):
            return "trajectory times do not increase"
        return None
    if hasattr(value, "dtheta") and hasattr(value, "dvel"):  # ImuLog
        if not (np.isfinite(value.t).all() and np.isfinite(value.dtheta).all() and np.isfinite(value.dvel).all()):
            return "non-finite IMU sample"
        if value.t.size > 1 and not np.all(np.diff(value.t) > 0):
            return "IMU times do not increase"
        return None
    if hasattr(value, "blocks") and hasattr(value, "t"):  # ObsData
        if not np.isfinite(value.t).all():
            return "non-finite epoch time"
        for b in value.blocks.values():
            if b.epoch.size and (b.epoch.min() < 0 or b.epoch.max() >= value.t.size):
                return "observation record points to no epoch"
        return None
    if hasattr(value, "tables"):  # NavData
        for t in value.tables.values():
            if not np.isfinite(t.toc).all():
                return "non-finite ephemeris time"
        return None
    if isinstance(value, tuple):
        for v in value:
            why = finite_output(v)
            if why:
                return why
    return None


@dataclass
class Reader:
    """One reader under test: the file it reads (made in `workdir`), how to read it, and the
    file suffix the mutated copy keeps."""

    name: str
    make: Callable  # (workdir: Path) -> Path of an intact sample
    read: Callable  # (path) -> value
    suffix: str = ""


@dataclass
class Tally:
    cases: int = 0
    ok: int = 0
    givnav_errors: int = 0
    findings: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"cases": self.cases, "read": self.ok, "givnav_error": self.givnav_errors, "findings": len(self.findings)}


def check_case(reader: Reader, data: bytes, workdir: Path, limit_s: float = 20.0) -> tuple:
    """Reads `data` as `reader`'s file: ("ok" | "givnav_error" | "finding", detail)."""
    from givnav.errors import GivnavError

    p = workdir / f"case{reader.suffix}"
    p.write_bytes(data)
    try:
        with warnings.catch_warnings(), time_limit(limit_s):
            warnings.simplefilter("ignore")
            value = reader.read(p)
    except GivnavError as e:
        return "givnav_error", str(e)[:200]
    except Hang as e:
        return "finding", f"hang: {e}"
    except Exception as e:  # anything else is what the campaign looks for
        return "finding", f"{type(e).__name__}: {e}"[:300]
    why = finite_output(value)
    return ("finding", why) if why else ("ok", "")


def campaign(readers: list, cases_per_reader: int, seed: int = 0, progress=None) -> dict:
    """Runs `cases_per_reader` mutated copies of every reader's sample; {name: Tally}."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for r in readers:
            rdir = work / r.name.replace(" ", "_")
            rdir.mkdir()
            sample = r.make(rdir)
            data = Path(sample).read_bytes()
            tally = Tally()
            rng = random.Random(f"{seed}:{r.name}")
            t0 = time.perf_counter()
            for _ in range(cases_per_reader):
                bad, names = mutate(data, rng)
                status, detail = check_case(r, bad, rdir)
                tally.cases += 1
                if status == "ok":
                    tally.ok += 1
                elif status == "givnav_error":
                    tally.givnav_errors += 1
                else:
                    tally.findings.append((names, detail))
            out[r.name] = tally
            if progress:
                progress(r.name, tally, time.perf_counter() - t0)
    return out


def _head(src: Path, dst: Path, n_lines: int | None = None, record_start=None) -> Path:
    """The first `n_lines` of `src` (cut before the last line where `record_start(line)` holds,
    so that no record is cut) in `dst`."""
    raw = src.read_bytes()
    if n_lines is not None:
        lines = raw.split(b"\n")[:n_lines + 1]
        if record_start is not None:
            end = next(i for i in range(len(lines) - 1, 0, -1) if record_start(lines[i]) and b"END OF HEADER" not in lines[i - 1][60:])
            lines = lines[:end]
        else:
            lines = lines[:n_lines]
        raw = b"\n".join(lines) + b"\n"
    dst.write_bytes(raw)
    return dst


_V2_EPOCH = re.compile(rb"^ [ \d]\d [ \d]\d [ \d]\d [ \d]\d [ \d]\d [ \d]\d\.\d{7}  [0-6][ \d]{2}\d")
RINEX2_OBS = lambda l: bool(_V2_EPOCH.match(l))
RINEX3_OBS = lambda l: l.startswith(b">")
RINEX2_NAV = lambda l: bool(l[:2].strip())
RINEX3_NAV = lambda l: bool(l[:1].strip())
SP3_EPOCH = lambda l: l.startswith(b"*")


def readers(data_root: Path | None) -> list:
    """Every reader with a sample: from `data_root` (../shared/data) where it has one, else
    written by givnav's own writers."""
    from givnav.gnss.gnsslogger import read_gnsslogger
    from givnav.gnss.rinex_nav import read_nav
    from givnav.gnss.rinex_obs import read_obs
    from givnav.gnss.sp3 import read_sp3
    from givnav.io import kfgins, read_tum
    from givnav.io.rtklib import read_pos
    from givnav.io.rtklib_imu import read_imu as read_rtklib_imu

    out = []
    root = Path(data_root) if data_root is not None else None
    have = lambda *p: root is not None and root.joinpath(*p).exists()

    if have("gnss", "geonet_0759_2005092"):
        g = root / "gnss" / "geonet_0759_2005092"
        out.append(Reader("RINEX 2 obs", lambda d: _head(g / "07590920.05o", d / "s.05o", 400, RINEX2_OBS), read_obs, ".05o"))
        out.append(Reader("RINEX 2 nav", lambda d: _head(g / "07590920.05n", d / "s.05n", 300, RINEX2_NAV), read_nav, ".05n"))
    if have("gnss", "esbc00dnk_2020177"):
        e = root / "gnss" / "esbc00dnk_2020177"
        out.append(Reader("RINEX 3 obs", lambda d: _head(e / "DERIVED_ESBC00DNK_20201770200-0400_30S_MO.rnx", d / "s.rnx", 600, RINEX3_OBS),
                          read_obs, ".rnx"))
        out.append(Reader("RINEX 3 obs Hatanaka gz", lambda d: _crx_head(e / "ESBC00DNK_R_20201770000_01D_30S_MO.crx.gz", d),
                          read_obs, ".crx.gz"))
        out.append(Reader("RINEX 3 nav gz", lambda d: _gz_head(e / "ESBC00DNK_R_20201770000_01D_MN.rnx.gz", d, 600), read_nav, ".rnx.gz"))
        out.append(Reader("RINEX 3 nav", lambda d: _plain_head(e / "ESBC00DNK_R_20201770000_01D_MN.rnx.gz", d, 600), read_nav, ".rnx"))
        out.append(Reader("RINEX 4 nav", lambda d: write_rinex4_nav(e / "ESBC00DNK_R_20201770000_01D_MN.rnx.gz", d / "s4.rnx", 600),
                          read_nav, ".rnx"))
    if have("gnss", "gmt_demo_2016_static"):
        m = root / "gnss" / "gmt_demo_2016_static"
        out.append(Reader("GnssLogger v1.4", lambda d: _head(m / "pseudoranges_log_2016_06_30_21_26_07.txt", d / "s.txt", 400),
                          read_gnsslogger, ".txt"))
    if have("gnss", "glp_android_fixtures", "gsdc2023_pixel7pro", "gnss_log.txt"):
        p7 = root / "gnss" / "glp_android_fixtures" / "gsdc2023_pixel7pro" / "gnss_log.txt"
        out.append(Reader("GnssLogger v3", lambda d: _head(p7, d / "s.txt", 400), read_gnsslogger, ".txt"))
    if have("gnss", "gsdc2021_mtv1_pixel5"):
        sp3 = root / "gnss" / "gsdc2021_mtv1_pixel5" / "COD0MGXFIN_20211180000_01D_05M_ORB.SP3"
        out.append(Reader("SP3", lambda d: _head(sp3, d / "s.sp3", 1500, SP3_EPOCH), read_sp3, ".sp3"))
    if have("gins", "rtkx_drive0708"):
        rx = root / "gins" / "rtkx_drive0708"
        out.append(Reader("RTKLIB .pos", lambda d: _head(rx / "gnss_1934_sf.pos", d / "s.pos", 400), read_pos, ".pos"))

        def rtk_imu(d):
            (d / "imu.tag").write_bytes((rx / "imu_1934.csv.tag").read_bytes())
            return _head(rx / "imu_1934.csv", d / "s.csv", 3000)

        out.append(Reader("RTKLIB IMU log", rtk_imu, lambda p: read_rtklib_imu(p, tag_path=p.parent / "imu.tag"), ".csv"))
    if have("gins", "kfgins_matlab_ds2"):
        kd = root / "gins" / "kfgins_matlab_ds2"
        out.append(Reader("KF-GINS .nav", lambda d: _head(kd / "truth.nav", d / "s.nav", 400), kfgins.read_nav, ".nav"))
        out.append(Reader("KF-GINS GNSS", lambda d: _head(kd / "GNSS-POSVEL.txt", d / "s.txt", 400), kfgins.read_gnss, ".txt"))
    if have("vo", "tum_fr1_xyz_textonly"):
        tv = root / "vo" / "tum_fr1_xyz_textonly"
        out.append(Reader("TUM trajectory", lambda d: _head(tv / "groundtruth.txt", d / "s.txt", 400), read_tum, ".txt"))
    out += _own_writers()
    return out


def _own_writers() -> list:
    """Readers whose samples givnav's own writers make (formats without a file in the data)."""
    from givnav.io import kfgins, read_csv, save
    from givnav.io.imu import read_imu_csv, write_imu_csv
    from givnav.imulog import ImuLog
    from givnav.trajectory import Frame, Trajectory
    from givnav.vo.camera import read_orbslam_yaml

    def traj():
        t = 1.3e9 + np.arange(200) * 0.1
        return Trajectory(t, np.column_stack([np.sin(t / 10) * 5, np.cos(t / 10) * 5, 0.01 * np.arange(200)]),
                          Frame.enu((0.6, 1.9, 20.0)), name="x")

    def csv(d):
        p = d / "s.csv"
        save(traj(), p)
        return p

    def imu_csv(d):
        t = 1e5 + np.arange(300) * 0.01
        rng = np.random.default_rng(0)
        p = d / "imu.csv"
        write_imu_csv(p, ImuLog.from_rates(t, rng.normal(0, 0.01, (300, 3)), rng.normal(0, 0.1, (300, 3)) + [0, 0, -9.8]))
        return p

    def kf_imu(d):
        t = 1e5 + np.arange(300) * 0.005
        rows = np.column_stack([t, np.full((300, 3), 1e-5), np.tile([0.0, 0.0, -0.049], (300, 1))])
        p = d / "imu.txt"
        p.write_bytes(kfgins._core.format_table(np.ascontiguousarray(rows), [6] + [12] * 6))
        return p

    def cam_yaml(d):
        p = d / "camera.yaml"
        p.write_text("%YAML:1.0\nCamera.fx: 285.17\nCamera.fy: 285.17\nCamera.cx: 159.5\nCamera.cy: 119.5\n"
                     "Camera.width: 320\nCamera.height: 240\nDepthMapFactor: 1000.0\n")
        return p

    def toml(d):
        for f in ("obs.rnx", "nav.rnx"):
            (d / f).write_text("")
        p = d / "run.toml"
        p.write_text('[run]\nname = "x"\n[gnss]\nobs = "obs.rnx"\nnav = "nav.rnx"\n[fusion]\nmode = "both"\n')
        return p

    def read_toml(p):
        from givnav.pipeline.config import load_config, parse

        table, base = load_config(p)
        return parse(table, base, p) and None

    def tum_list(d):
        p = d / "rgb.txt"
        p.write_text("# color images\n# timestamp filename\n" +
                     "".join(f"{1305031102.175304 + 0.033 * k:.6f} rgb/{1305031102.175304 + 0.033 * k:.6f}.png\n" for k in range(200)))
        return p

    from givnav.vo.sequence import _read_list

    return [Reader("TUM RGB-D list", tum_list, _read_list, ".txt"), Reader("givnav CSV", csv, read_csv, ".csv"),
            Reader("IMU CSV", imu_csv, read_imu_csv, ".csv"),
            Reader("KF-GINS IMU", kf_imu, kfgins.read_imu, ".txt"), Reader("ORB-SLAM2 YAML", cam_yaml, read_orbslam_yaml, ".yaml"),
            Reader("run TOML", toml, read_toml, ".toml")]


def _record_lines(text: bytes, n_lines: int, record_start) -> list:
    lines = text.split(b"\n")[:n_lines + 1]
    end = next(i for i in range(len(lines) - 1, 0, -1) if record_start(lines[i]) and b"END OF HEADER" not in lines[i - 1][60:])
    return lines[:end]


def _gz_head(src: Path, d: Path, n_lines: int) -> Path:
    import gzip

    lines = _record_lines(gzip.decompress(src.read_bytes()), n_lines, RINEX3_NAV)
    p = d / "s.rnx.gz"
    p.write_bytes(gzip.compress(b"\n".join(lines) + b"\n"))
    return p


def _plain_head(src: Path, d: Path, n_lines: int) -> Path:
    import gzip

    lines = _record_lines(gzip.decompress(src.read_bytes()), n_lines, RINEX3_NAV)
    p = d / "s.rnx"
    p.write_bytes(b"\n".join(lines) + b"\n")
    return p


def _crx_head(src: Path, d: Path) -> Path:
    """The first ~4 kB of a gzipped Hatanaka file, cut at a line end and re-gzipped."""
    import gzip

    text = gzip.decompress(src.read_bytes())
    cut = text.index(b"\n", 20000) + 1
    p = d / "s.crx.gz"
    p.write_bytes(gzip.compress(text[:cut]))
    return p


def write_rinex4_nav(src_v3: Path, dst: Path, n_lines: int | None = None) -> Path:
    """A RINEX 4.00 navigation file with the records of a RINEX 3 one behind `> EPH` lines (the
    layout RINEX 4 keeps for LNAV/INAV/D1/FDMA), plus an ION record and a CNAV and STO record
    givnav does not use."""
    import gzip

    raw = src_v3.read_bytes()
    raw = gzip.decompress(raw) if raw[:2] == b"\x1f\x8b" else raw
    lines = raw.splitlines()
    h = next(i for i, l in enumerate(lines) if l[60:73] == b"END OF HEADER")
    body = lines[h + 1:]
    if n_lines is not None:
        body = body[:n_lines + 1]
        body = body[: next(i for i in range(len(body) - 1, 0, -1) if RINEX3_NAV(body[i]))]
    out = [b"     4.00" + lines[0][9:]] + [l for l in lines[1: h + 1] if b"IONOSPHERIC CORR" not in l]
    out += [b"> ION G01 LNAV",
            b"    2020 06 25 00 00 00 1.024454832077E-08 1.490116119385E-08-5.960464477539E-08",
            b"    -1.192092895508E-07 8.806400000000E+04 3.276800000000E+04-1.966080000000E+05",
            b"    -1.966080000000E+05 0.000000000000E+00"]
    msg = {"G": "LNAV", "E": "INAV", "C": "D1", "R": "FDMA", "J": "LNAV", "I": "LNAV"}
    i = 0
    while i < len(body):
        j = i + 1
        while j < len(body) and body[j][:1] == b" ":
            j += 1
        sy = body[i][:1].decode(errors="replace")
        if sy in msg:
            out.append(f"> EPH {body[i][:3].decode(errors='replace')} {msg[sy]}".encode())
            out += body[i:j]
        i = j
    out += [b"> EPH G05 CNAV", b"G05 2020 06 25 00 00 00 1.0E-04 0.0E+00 0.0E+00"] + [b"     0.0E+00 0.0E+00 0.0E+00 0.0E+00"] * 8
    out += [b"> STO G01 LNAV", b"    2020 06 25 00 00 00 GPUT        UTC(USNO)", b"     1.0E+05 1.0E-09 0.0E+00 0.0E+00"]
    dst.write_bytes(b"\n".join(out) + b"\n")
    return dst


def main(argv=None) -> int:
    """The campaign from the command line: a progress line per reader, a table and a summary;
    exit status 1 on a finding."""
    import argparse
    import sys

    from givnav.bench.harness import resolve_data_root

    ap = argparse.ArgumentParser(prog="python -m givnav.bench.fuzz",
                                 description="Damaged-input campaign: every reader is fed mutated copies of a real file "
                                             "(shared/data) or of one givnav's writers make -- truncated, bytes flipped, lines "
                                             "deleted/duplicated/swapped, NaN/Inf/huge numbers, CRLF, BOM, tabs, garbage, "
                                             "emptied -- and must return finite data or raise a GivnavError within 20 s.")
    ap.add_argument("cases", nargs="?", type=int, default=300, help="cases per reader (default 300)")
    ap.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    ap.add_argument("--data", help="shared/ or shared/data folder (default ../shared beside the current directory, then $GIVNAV_SHARED)")
    a = ap.parse_args(argv)
    if a.cases < 1:
        ap.error("cases must be at least 1")
    data = resolve_data_root(a.data)
    if a.data and data is None:
        ap.error(f"--data {a.data}: no gnss/, gins/ or vo/ folder there")
    rs = readers(data)
    print(f"{len(rs)} readers, {a.cases} cases each, seed {a.seed}, data {data or 'not found (own writers only)'}", file=sys.stderr)
    k = [0]

    def progress(name, t, secs):
        k[0] += 1
        d = t.as_dict()
        print(f"  [{k[0]}/{len(rs)}] {name}: {d['read']} read, {d['givnav_error']} GivnavError, {d['findings']} findings "
              f"({secs:.1f} s)", file=sys.stderr, flush=True)

    res = campaign(rs, a.cases, a.seed, progress=progress)
    print("| reader | cases | read | GivnavError | findings |\n|---|---|---|---|---|")
    for name, t in res.items():
        d = t.as_dict()
        print(f"| {name} | {d['cases']} | {d['read']} | {d['givnav_error']} | {d['findings']} |")
    total = sum(t.cases for t in res.values())
    bad = [(name, f) for name, t in res.items() for f in t.findings]
    print(f"\n{len(rs)} readers x {a.cases} cases = {total} cases: {len(bad)} findings (crashes, hangs or non-finite output)")
    for name, (muts, detail) in bad:
        print(f"- {name} [{', '.join(muts)}]: {detail}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
