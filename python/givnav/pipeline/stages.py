"""The stages of a run, each from its typed section to its result, with the key its cache
entry goes under: SPP, the IMU log, the GNSS/IMU filter, VO, and the visual fusion."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from givnav.errors import ConfigError, DataError
from givnav.pipeline.cache import file_digest, stage_key
from givnav.trajectory import Frame, Trajectory


def gnss_key(g) -> str:
    files = [g.obs, *g.nav, g.sp3, g.solution, g.segment]
    return stage_key("spp", files=[file_digest(p) for p in files if p is not None], format=g.format, phone=g.phone,
                     spp=g.spp)


def run_gnss(g, notes: list) -> Trajectory:
    """The GNSS positions: SPP of RINEX (or a GnssLogger log), or a given solution."""
    from givnav.io import load

    if g.solution is not None:
        tr = load(g.solution)
        tr.name = "spp"
        return tr
    if g.format == "comma2k19":
        from givnav.io import comma2k19

        tr = comma2k19.read_ublox(g.segment)
        tr.name = "spp"
        return tr
    from givnav.gnss import read_nav, solve_spp
    from givnav.gnss.observations import read_observations

    o = read_observations(g.obs)
    n = read_nav(*g.nav)
    precise = None
    if g.sp3 is not None:
        from givnav.gnss.sp3 import read_sp3

        precise = read_sp3(g.sp3)
    sol = solve_spp(o, n, g.spp, precise=precise)
    notes.append(f"SPP [{sol.systems}]: {sol.summary()}")
    tr = sol.to_trajectory()
    tr.name = "spp"
    return tr


def imu_key(m) -> str:
    return stage_key("imu", file=file_digest(m.file if m.file is not None else m.segment), format=m.format, delay=m.delay_s, repair=m.repair)


def run_imu(m, notes: list):
    from givnav.imulog import ImuLog

    if m.format == "comma2k19":
        from givnav.io import comma2k19

        t, g, a = comma2k19.read_imu(m.segment)
        return ImuLog.from_rates(t, g, a, name="comma2k19")
    from givnav.io.imu import read_imu

    return read_imu(m.file, fmt=None if m.format == "auto" else m.format, delay_s=m.delay_s, notes=notes, repair=m.repair)


def gins_key(spp_key: str, imu_key_: str, cfg, default_std) -> str:
    return stage_key("gins", spp=spp_key, imu=imu_key_, gins=cfg, default_std=default_std)


def run_gins(imu, spp: Trajectory, cfg, default_std, notes: list, smoothed: bool = False):
    """The GNSS/IMU trajectory at the GNSS epochs; ``smoothed``: its RTS-smoothed twin (a run
    of its own, so that the causal solution is the same with or without it)."""
    from givnav import gins
    from givnav.fixes import GnssFixes
    from givnav.fusion import check_overlap

    check_overlap(Trajectory(imu.t, np.zeros((len(imu.t), 3)), spp.frame, name="imu"), spp, "IMU log and GNSS fixes")
    fixes = GnssFixes.from_trajectory(spp, default_std_m=tuple(default_std))
    if smoothed:
        res = gins.run(imu, fixes, cfg.with_(smooth=True))
        notes.append(f"GNSS/IMU, RTS-smoothed for the smoothed fusion: {res.summary()}")
        tr = res.trajectory(at=spp.t, smoothed=True)
        tr.name = "gnss_imu_smoothed"
        return tr
    res = gins.run(imu, fixes, cfg)
    notes.append(f"GNSS/IMU: {res.summary()}")
    notes.extend(f"GNSS/IMU: {n}" for n in res.notes)
    tr = res.trajectory(at=spp.t)
    tr.name = "gnss_imu"
    return tr


def input_missing(section, name: str) -> str | None:
    """The first input path of a section that does not exist, as a note ("[imu] file X does
    not exist"), or None."""
    from dataclasses import fields as dc_fields

    for f in dc_fields(section):
        v = getattr(section, f.name)
        for p in (v if isinstance(v, list) else [v]):
            if isinstance(p, Path) and not p.exists():
                return f"[{name}] {f.name} {p} does not exist"
    return None


def vo_input_missing(v, sources: dict) -> str | None:
    """Why the VO stage has nothing to run on (its inputs are absent), or None. A missing
    input skips the stage with this note, as a missing section does."""
    if sources.get("vo.sequence") is not None or v.simulate is not None:
        return None
    if v.file is not None:
        return None if v.file.exists() else f"[vo] file {v.file} does not exist"
    if v.sequence is None:
        return None
    if not v.sequence.exists():
        return f"[vo] sequence {v.sequence} does not exist"
    root = v.sequence / "frames" if (v.sequence / "frames").is_dir() else v.sequence
    if not (root / "rgb.txt").exists() and not any(root.glob("frame-*.color.*")):
        return (f"[vo] sequence {v.sequence} holds no RGB-D frames (a data set written without its frames, e.g. "
                "`givnav simulate --no-frames` or a demo run folder)")
    return None


def vo_key(v, sources: dict) -> str | None:
    seq = sources.get("vo.sequence")
    if seq is not None:
        ident = getattr(seq, "cache_key", None)
        if ident is None:
            return None
        src = {"in_memory": ident}
    elif v.file is not None:
        src = {"file": file_digest(v.file)}
    elif v.sequence is not None:
        if not v.sequence.exists():
            raise ConfigError(f"[vo] sequence: {v.sequence} does not exist")
        src = {"sequence": file_digest(v.sequence)}
    else:
        src = {"simulate": v.simulate, "seed": v.seed}
    intr = file_digest(v.intrinsics) if v.intrinsics is not None and v.intrinsics.exists() else None
    return stage_key("vo", **src, intrinsics=intr, fps=v.fps, tracker=v.tracker)


def run_vo(v, truth, sources: dict, notes: list, progress):
    """VO in its own frame (with the per-frame covariance where givnav's VO made it)."""
    if v.file is not None:
        from givnav.io import load

        tr = load(v.file)
        tr.frame = Frame.local("camera")
        return tr
    if v.simulate is not None:
        if truth is None:
            raise DataError("[vo] simulate needs a [truth] trajectory to follow")
        from givnav.sim.vo import VoErrorModel, simulate_vo

        model = {"open": VoErrorModel.xtion_open, "dim": VoErrorModel.xtion_dim}.get(v.simulate)
        if model is None:
            raise ConfigError(f"[vo] simulate: {v.simulate!r} is not 'open' or 'dim'")
        ref = tuple(truth.to_llh().pos[0])
        notes.append("VO simulated from the truth trajectory (VO-level model: keyframes, scale, heading drift)")
        return simulate_vo(truth.to_enu(ref), model(), seed=v.seed)
    from givnav.vo import load_camera, open_sequence
    from givnav.vo import run_vo as track

    seq = sources.get("vo.sequence")
    if seq is None:
        if not v.sequence.exists():
            raise ConfigError(f"[vo] sequence: {v.sequence} does not exist")
        seq = open_sequence(v.sequence, fps=v.fps)
    if v.intrinsics is not None:
        if not v.intrinsics.exists():
            raise ConfigError(f"[vo] intrinsics: {v.intrinsics} does not exist")
        cam = load_camera(v.intrinsics)
    elif getattr(seq, "camera", None) is not None:
        cam = seq.camera
    else:
        from givnav.vo.camera import default_camera

        cam = default_camera(v.sequence, seq)
    vres = track(seq, cam, v.tracker, progress=progress)
    notes.append(f"VO: {vres.summary()}")
    return vres.trajectory()


def align_vo(f, nav: Trajectory, spp: Trajectory | None, vo: Trajectory, notes: list):
    """The VO in ENU, corrected with the satellite positioning as the paper does (its first
    segment's translation fitted to the SPP fixes, or to the integrated navigation on request,
    its rotation to the integrated navigation unless `f.align_rotation` says "reference";
    segments after a tracking loss to `f.realign_reference`). Returns (VO in ENU, first segment's
    alignment or None); raises DataError when no segment can be aligned."""
    from givnav.fusion import align_segments
    from givnav.fusion.align import align_sliding, skipped_summary

    pick = lambda which: spp if (which == "spp" and spp is not None) else nav
    name = lambda tr: "SPP fixes" if tr is spp else "integrated navigation"
    ref_src = pick(f.align_reference)
    if f.align_reference == "spp" and spp is None:
        notes.append("VO alignment: no SPP fixes; aligned to the integrated navigation")
    ref = tuple(nav.to_llh().pos[0])
    if f.align_window_s:
        vo_enu = align_sliding(vo, ref_src, f.align_window_s, mode=f.align, ref_llh=ref, weighted=f.align_weighted,
                               level=f.align_level)
        notes.append(f"VO alignment: {f.align} in sliding windows of {f.align_window_s:g} s to the {name(ref_src)}")
        return vo_enu, None
    re_src = pick(f.realign_reference)
    rot_src = nav if (f.align_rotation == "integrated" and ref_src is not nav) else None
    vo_enu, fits, skipped = align_segments(vo, ref_src, mode=f.align, ref_llh=ref, weighted=f.align_weighted,
                                           realign_ref=re_src, rotation_from=rot_src, level=f.align_level)
    if skipped:
        notes.append(f"{len(skipped)} VO segment(s) of {len(skipped) + len(fits)} not aligned: {skipped_summary(skipped)}")
    for s, al in fits.items():
        if al.rotation_from:
            al.rotation_from = "integrated navigation"
        notes.append(f"VO alignment (segment {s}, to the {name(ref_src if al.reference == 'first' else re_src)}): "
                     f"{al.summary()}")
    return vo_enu, (next(iter(fits.values())) if fits else None)


def run_fusion(f, nav: Trajectory, spp: Trajectory | None, vo: Trajectory, notes: list, results: dict,
               nav_smoothed: Trajectory | None = None):
    """The VO aligned to ENU (`align_vo`), then the visual AKF (eq. 12-13) against the
    integrated navigation; the smoothed twin on request, against ``nav_smoothed`` (the
    RTS-smoothed integrated navigation; None: ``nav``). Returns the alignment of the first
    segment (for the Figure 2 plot)."""
    from givnav.fusion import fuse, fuse_smoothed

    ref = tuple(nav.to_llh().pos[0])
    try:
        vo_enu, first = align_vo(f, nav, spp, vo, notes)
    except DataError as e:
        # no VO piece long enough to correct: the fused solution is the navigation itself
        # (what the visual filter gives at epochs without VO), never a failed run
        notes.append(f"WARNING: VO not used, the fused solution is the integrated navigation: {e}")
        fused = nav.to_enu(ref)
        fused.name = "fused"
        results["fused"] = fused
        if f.smoothed:
            src = (nav_smoothed if nav_smoothed is not None else nav).to_enu(ref)
            results["fused_smoothed"] = Trajectory(src.t, src.pos.copy(), src.frame, cov=src.cov, name="fused_smoothed")
        return None
    results["vo"] = vo_enu
    fr = fuse(nav, vo_enu, f.filter, ref_llh=ref)
    notes.append(f"visual AKF: {fr.summary()}")
    results["fused"] = fr.fused
    if f.smoothed and not f.filter.smooth:
        # the batch answer from batch inputs: the smoothed navigation, whose error no longer
        # lags its fixes, with the navigation model the causal run fitted. Smoothed fused mean
        # against the causal navigation -> this: demo walks (seeds 1-18) 3.02 -> 2.91 m, the
        # accuracy matrix's fusion rows 3.66 -> 3.22 (seeds 1-12) and 3.45 -> 2.99 m (13-24);
        # it follows the smoothed navigation's level, which on a short walk can be the worse
        # (demo --quick: 3.35 -> 3.62 and 3.30 -> 4.31 m)
        fs = fuse_smoothed(nav_smoothed if nav_smoothed is not None else nav, vo_enu, f.filter, fr, ref_llh=ref)
        fs.fused.name = "fused_smoothed"
        results["fused_smoothed"] = fs.fused
    return first


def run_vo_velocity(f, gins_cfg, default_std_m, imu, spp: Trajectory, nav: Trajectory, vo: Trajectory, notes: list,
                    results: dict):
    """The second fusion mode: the aligned VO's displacements between keyframes as velocity
    updates of the 21-state GNSS/IMU filter (their own R, apart from the GNSS adaptive R)."""
    from givnav import gins
    from givnav.fixes import GnssFixes
    from givnav.fusion import vo_velocity_updates

    vo_enu = results.get("vo")
    if vo_enu is None:
        try:
            vo_enu, _ = align_vo(f, nav, spp, vo, [])
        except DataError as e:
            notes.append(f"GNSS/IMU + VO velocity: no VO aligned ({str(e)[:120]}...); the solution is the GNSS/IMU one")
            results["fused_vo_velocity"] = Trajectory(nav.t, nav.pos.copy(), nav.frame, cov=nav.cov, name="fused_vo_velocity")
            return
    extra = vo_velocity_updates(vo_enu)
    vres = gins.run(imu, GnssFixes.from_trajectory(spp, default_std_m=tuple(default_std_m)), gins_cfg, velocity_updates=extra)
    tr = vres.trajectory(at=spp.t)
    tr.name = "fused_vo_velocity"
    results["fused_vo_velocity"] = tr
    notes.append(f"GNSS/IMU + VO velocity ({len(extra)} updates): {vres.summary()}")
