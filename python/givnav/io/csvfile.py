"""givnav CSV: one header row of named columns, one row per epoch, a `# frame:` comment first.

Primary columns (read back exactly, float64 printed with 17 significant digits):
  t_gps; positions ecef_x,ecef_y,ecef_z [m] | lat_deg,lon_deg,h_m | e_m,n_m,u_m [m] | x_m,y_m,z_m;
  velocity vel_x.. (ECEF) or vel_e,vel_n,vel_u [m/s]; quaternion qw,qx,qy,qz;
  covariance cov_11,cov_22,cov_33,cov_12,cov_13,cov_23 [m^2] in the frame's axes (ENU for LLH).
Convenience columns for global frames (ignored on reading when primary ones exist):
  lat_deg,lon_deg,h_m; std_e,std_n,std_u [m]; vel_e,vel_n,vel_u [m/s].
Any other column is a per-epoch extra (n_sat, pdop, ...).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav.errors import Damaged, GivnavError, format_error, read_lines
from givnav.io.textrows import increasing
from givnav.trajectory import Frame, Trajectory

_POS = {"ecef": ["ecef_x", "ecef_y", "ecef_z"], "llh": ["lat_deg", "lon_deg", "h_m"],
        "enu": ["e_m", "n_m", "u_m"], "local": ["x_m", "y_m", "z_m"]}
_VEL = {"ecef": ["vel_x", "vel_y", "vel_z"], "llh": ["vel_e", "vel_n", "vel_u"],
        "enu": ["vel_e", "vel_n", "vel_u"], "local": ["vel_x", "vel_y", "vel_z"]}
_COV = ["cov_11", "cov_22", "cov_33", "cov_12", "cov_13", "cov_23"]
_COV_IDX = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]


def write_csv(traj: Trajectory, path) -> Path:
    path = Path(path)
    kind = traj.frame.kind
    cols, names = [traj.t], ["t_gps"]
    pos = traj.pos.copy()
    if kind == "llh":
        pos[:, :2] = np.degrees(pos[:, :2])
    cols += list(pos.T)
    names += _POS[kind]
    if traj.vel is not None:
        cols += list(traj.vel.T)
        names += _VEL[kind]
    if traj.quat is not None:
        cols += list(traj.quat.T)
        names += ["qw", "qx", "qy", "qz"]
    if traj.cov is not None:
        cols += [traj.cov[:, i, j] for i, j in _COV_IDX]
        names += _COV
    if kind == "ecef":
        enu = traj.to_llh()
        cols += [np.degrees(enu.pos[:, 0]), np.degrees(enu.pos[:, 1]), enu.pos[:, 2]]
        names += ["lat_deg", "lon_deg", "h_m"]
        if enu.vel is not None:
            cols += list(enu.vel.T)
            names += ["vel_e", "vel_n", "vel_u"]
        if enu.cov is not None:
            cols += [np.sqrt(enu.cov[:, i, i]) for i in range(3)]
            names += ["std_e", "std_n", "std_u"]
    elif kind in ("enu", "llh") and traj.cov is not None:
        cols += [np.sqrt(traj.cov[:, i, i]) for i in range(3)]
        names += ["std_e", "std_n", "std_u"]
    for k, v in traj.extra.items():
        if k in names:
            continue
        cols.append(np.asarray(v, dtype=float))
        names.append(k)
    a = np.column_stack(cols) if cols else np.empty((0, 0))
    with open(path, "w") as f:
        f.write(f"# frame: {traj.frame.describe()}\n")
        if traj.epochs_given is not None:
            f.write(f"# epochs_given: {int(traj.epochs_given)}\n")
        f.write(",".join(names) + "\n")
        np.savetxt(f, a, fmt="%.17g", delimiter=",")
    return path


def read_csv(path, name: str | None = None) -> Trajectory:
    path = Path(path)
    frame = None
    epochs_given = None
    header = None
    data_start = 0
    lines = read_lines(path)
    for i, line in enumerate(lines):
        s = line.strip().lstrip("\ufeff")
        if s.startswith("#"):
            if s[1:].strip().startswith("frame:"):
                try:
                    frame = Frame.parse(s[1:].strip()[6:])
                except GivnavError:
                    raise
                except Exception as e:
                    raise format_error(path, i + 1, f"unreadable frame line: {e}") from None
            elif s[1:].strip().startswith("epochs_given:"):
                try:
                    epochs_given = int(s[1:].strip()[13:])
                except ValueError:
                    raise format_error(path, i + 1, f"epochs_given: expected a whole number, got {s!r}") from None
            continue
        if s:
            header = [c.strip() for c in s.split(",")]
            data_start = i + 1
            break
    if header is None:
        raise format_error(path, None, "no header row")
    if "t_gps" not in header:
        raise format_error(path, data_start, f"header has no 't_gps' column: {header}")
    rows, line_of = [], []
    dmg = Damaged(path)
    for j, line in enumerate(lines[data_start:], data_start + 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = line.split(",")
        if len(parts) != len(header):
            dmg.skip(j, f"expected {len(header)} columns, got {len(parts)}")
            continue
        try:
            rows.append([float(v) if v.strip() else np.nan for v in parts])
            line_of.append(j)
        except ValueError:
            dmg.skip(j, f"non-numeric value in {line[:60]!r}")
    a = np.array(rows, dtype=float).reshape(-1, len(header))
    line_of = np.array(line_of, dtype=int)
    col = {c: a[:, k] for k, c in enumerate(header)}
    if frame is None:
        frame = Frame.ecef() if "ecef_x" in col else Frame.llh() if "lat_deg" in col else None
        if frame is None:
            raise format_error(path, data_start, "no '# frame:' line and no ecef_x or lat_deg columns")
    kind = frame.kind
    missing = [c for c in _POS[kind] if c not in col]
    if missing:
        raise format_error(path, data_start, f"frame {kind} needs columns {missing}")
    # time and position must be numbers; other columns may be blank (NaN: not given)
    need = np.column_stack([col["t_gps"]] + [col[c] for c in _POS[kind]])
    bad = ~np.isfinite(need).all(axis=1)
    # `givnav spp --all-epochs` rows: an epoch given to the solver but not solved (status 0,
    # no position) is not damage; it counts towards the epochs given
    unsolved = bad & (col["status"] == 0) & np.isfinite(col["t_gps"]) if "status" in col else np.zeros_like(bad)
    if unsolved.any() and epochs_given is None:
        epochs_given = int(np.isfinite(col["t_gps"]).sum())
    for k in np.flatnonzero(bad & ~unsolved):
        dmg.skip(int(line_of[k]), "time or position is not a finite number")
    dmg.report()
    keep = ~bad
    if keep.any():
        _, kept = increasing(path, need[keep], line_of[keep])
        keep &= np.isin(line_of, kept)
    if not keep.any():
        raise format_error(path, None, "no usable data row")
    a = a[keep]
    col = {c: a[:, k] for k, c in enumerate(header)}
    pos = np.column_stack([col[c] for c in _POS[kind]])
    if kind == "llh":
        pos[:, :2] = np.radians(pos[:, :2])
    used = {"t_gps", *_POS[kind]}
    vel = None
    if all(c in col for c in _VEL[kind]):
        vel = np.column_stack([col[c] for c in _VEL[kind]])
        used |= set(_VEL[kind])
    quat = None
    if all(c in col for c in ("qw", "qx", "qy", "qz")):
        quat = np.column_stack([col[c] for c in ("qw", "qx", "qy", "qz")])
        used |= {"qw", "qx", "qy", "qz"}
    cov = None
    if all(c in col for c in _COV):
        cov = np.empty((a.shape[0], 3, 3))
        for c, (i, j) in zip(_COV, _COV_IDX):
            cov[:, i, j] = cov[:, j, i] = col[c]
        used |= set(_COV)
    elif kind != "ecef" and all(c in col for c in ("std_e", "std_n", "std_u")):
        cov = np.zeros((a.shape[0], 3, 3))
        for i, c in enumerate(("std_e", "std_n", "std_u")):
            cov[:, i, i] = col[c] ** 2
    if kind == "ecef":
        used |= {"lat_deg", "lon_deg", "h_m", "std_e", "std_n", "std_u", "vel_e", "vel_n", "vel_u"}
    elif cov is not None:
        used |= {"std_e", "std_n", "std_u"}
    extra = {c: col[c] for c in header if c not in used}
    return Trajectory(col["t_gps"], pos, frame, vel=vel, quat=quat, cov=cov, extra=extra, name=name or path.stem,
                      epochs_given=epochs_given)
