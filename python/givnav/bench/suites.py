"""Benchmark suites behind `givnav bench` and `benches/`. Each suite yields harness records."""
from __future__ import annotations

import numpy as np

from givnav.bench.harness import data_missing, data_path, measure, peer_missing


def geodesy_suite(quick: bool = False):
    """LLH -> ECEF over many points: Rust core vs pymap3d's vectorised numpy."""
    import pymap3d

    from givnav import geodesy

    n = 200_000 if quick else 2_000_000
    rng = np.random.default_rng(0)
    llh = np.column_stack([rng.uniform(-1.5, 1.5, n), rng.uniform(-3, 3, n), rng.uniform(-100, 9000, n)])
    yield measure(
        "geodesy.llh_to_ecef", n, lambda: geodesy.llh_to_ecef(llh),
        peer="pymap3d.geodetic2ecef", peer_fn=lambda: pymap3d.geodetic2ecef(llh[:, 0], llh[:, 1], llh[:, 2], deg=False),
    )


SUITES = {"geodesy": geodesy_suite}


def synthetic_drive(hours: float = 1.0, rate_hz: float = 200.0, seed: int = 0):
    """A level drive on a slow circle with 1 Hz fixes, for throughput runs: (imu (N,7), gnss
    (M,7), init). Its IMU is not exactly consistent with the motion; accuracy is not the point."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    n = int(hours * 3600 * rate_hz)
    t = 1.3e9 + np.arange(n) * dt
    lat, lon, h = np.radians(30.5), np.radians(114.3), 20.0
    yaw_rate = 2 * np.pi / 600.0
    imu = np.zeros((n, 7))
    imu[:, 0] = t
    imu[:, 3] = yaw_rate * dt + rng.normal(0, 1e-6, n)
    imu[:, 5] = 10.0 * yaw_rate * dt
    imu[:, 6] = -9.79 * dt + rng.normal(0, 1e-5, n)
    tg = t[::int(rate_hz)][1:]
    gnss = np.column_stack([tg, np.full(tg.size, lat), np.full(tg.size, lon), np.full(tg.size, h), np.full((tg.size, 3), 1.0)])
    init = [lat, lon, h, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    return imu, gnss, init


def gins_suite(quick: bool = False):
    """Full mechanization + 21-state covariance propagation at every IMU epoch + 1 Hz updates:
    Rust core vs the numpy reference of the same filter vs FilterPy's KalmanFilter
    predict/update; the streaming API against the batch call; a whole KF-GINS-format run
    (read text, filter, write .nav at every epoch) against numpy reading and writing the same
    files."""
    from givnav import _core
    from givnav.gins import GinsConfig
    from givnav.bench.reference_gins import run_reference

    hours = 0.1 if quick else 1.0
    imu, gnss, init = synthetic_drive(hours)
    # the filter the numpy reference implements: no gate, no standstill detection
    g = GinsConfig(gate_chi2=0.0, zupt=False, nis_reset=0.0)
    cfg = g.to_core()  # the default: the covariance once per 20 ms (DEFAULT_COV_INTERVAL_S)
    # as the numpy reference does it: the covariance at every epoch
    every = g.with_(cov_interval_s=0.0).to_core()
    n = imu.shape[0]
    empty = np.empty((0, 7))
    peer_n = 2000 if quick else 6000
    ref = lambda: run_reference(imu, gnss, init, g, peer_n)
    yield measure(
        "gins.imu_epochs (1 core, 1 Hz output, covariance every epoch)", n,
        lambda: _core.gins_run(imu, gnss, empty, float(imu[0, 0]), init, every, 200),
        peer="numpy reference", peer_fn=ref, repeat=3, peer_repeat=1, peer_n=peer_n,
    )
    yield measure(
        "gins.imu_epochs (1 core, 1 Hz output, covariance every 20 ms: the default)", n,
        lambda: _core.gins_run(imu, gnss, empty, float(imu[0, 0]), init, cfg, 200),
        peer="same, covariance every epoch", peer_fn=lambda: _core.gins_run(imu, gnss, empty, float(imu[0, 0]), init, every, 200),
        repeat=3, peer_repeat=3,
    )
    yield measure(
        "gins.imu_epochs (1 core, every epoch out, covariance every epoch)", n,
        lambda: _core.gins_run(imu, gnss, empty, float(imu[0, 0]), init, every, 1),
        peer="numpy reference", peer_fn=ref, repeat=3, peer_repeat=1, peer_n=peer_n,
    )

    def stream():
        s = _core.GinsStream(float(imu[0, 0]), init, cfg, 0.005)
        s.push_gnss(np.ascontiguousarray(gnss))
        for i in range(0, n, 200):
            s.push_imu(imu[i:i + 200])

    yield measure(
        "gins.stream (push 200 samples a call)", n, stream,
        peer="gins_run (batch, every epoch)", peer_fn=lambda: _core.gins_run(imu, gnss, empty, float(imu[0, 0]), init, cfg, 1),
        repeat=3,
    )
    try:
        from filterpy.kalman import KalmanFilter
    except ImportError:
        KalmanFilter = None
        yield peer_missing("gins.imu_epochs vs FilterPy (cov only)", "filterpy")
    if KalmanFilter is not None:
        def filterpy_run():
            kf = KalmanFilter(dim_x=21, dim_z=3)
            kf.F = np.eye(21) + np.eye(21, k=3) * 0.005
            kf.Q = np.eye(21) * 1e-8
            kf.H = np.eye(3, 21)
            kf.R = np.eye(3)
            z = np.zeros(3)
            for k in range(peer_n):
                kf.predict()
                if k % 200 == 0:
                    kf.update(z)

        yield measure(
            "gins.imu_epochs vs FilterPy (cov only)", n,
            lambda: _core.gins_run(imu, gnss, empty, float(imu[0, 0]), init, cfg, 200),
            peer="filterpy.KalmanFilter", peer_fn=filterpy_run, repeat=3, peer_repeat=1, peer_n=peer_n,
        )
    yield from kfgins_run_suite(quick)


def kfgins_run_suite(quick: bool = False):
    """`givnav gins --kfgins` on a simulated 56-minute tactical drive in KF-GINS files
    (672,000 IMU epochs): read text, filter, write the .nav at every epoch."""
    import tempfile

    from givnav.gins.kfgins_run import run_config, write_dataset
    from givnav.sim.drive import DriveScenario, simulate_drive

    seconds = 336.0 if quick else 3360.0
    with tempfile.TemporaryDirectory() as tmp:
        y = write_dataset(simulate_drive(DriveScenario(duration_s=seconds), seed=2), tmp)
        parts = {}

        def ours():
            rep = run_config(y)
            parts.update(rep.seconds)

        def numpy_io():
            a = np.loadtxt(f"{tmp}/drive_imu.txt")
            np.savetxt(f"{tmp}/numpy.nav", np.column_stack([a, a[:, :4]]), fmt="%.10f")

        n = int(seconds * 200)
        rec = measure("gins.kfgins_run (read+filter+write .nav)", n, ours, peer="numpy loadtxt+savetxt (I/O only)",
                      peer_fn=numpy_io, repeat=2)
        rec.update({f"{k}_s": round(v, 3) for k, v in parts.items()})
        yield rec


SUITES["gins"] = gins_suite


def spp_suite(quick: bool = False):
    """Parse + SPP of the ESBC 24 h multi-GNSS file (../shared/data), vs pyrtklib's pntpos
    when it is installed (same file, same run)."""
    from pathlib import Path

    from givnav.gnss import SppConfig, read_nav, read_obs, solve_spp

    d = data_path("gnss", "esbc00dnk_2020177")
    if d is None or not d.exists():
        yield data_missing("spp.esbc parse+solve GEC vs pyrtklib", d)
        return
    obs_f = d / ("DERIVED_ESBC00DNK_20201770200-0400_30S_MO.rnx" if quick else "ESBC00DNK_R_20201770000_01D_30S_MO.crx.gz")
    nav_f = d / "ESBC00DNK_R_20201770000_01D_MN.rnx.gz"
    holder = {}

    def ours():
        obs = read_obs(obs_f)
        holder["n"] = obs.n_epochs
        solve_spp(obs, read_nav(nav_f), SppConfig(systems="GEC"))

    ours()
    peer_fn = None
    try:
        import tempfile

        import pyrtklib as rtk

        from givnav.gnss.rinex_text import read_rinex_bytes

        tmp = Path(tempfile.mkdtemp(prefix="givnav-bench-"))
        plain_obs, plain_nav = tmp / "obs.rnx", tmp / "nav.rnx"
        plain_obs.write_bytes(read_rinex_bytes(obs_f))  # RTKLIB gets plain files, untimed
        plain_nav.write_bytes(read_rinex_bytes(nav_f))

        def peer_fn():
            popt, sopt, fopt = rtk.prcopt_default, rtk.solopt_default, rtk.filopt_t()
            popt.mode = 0
            popt.navsys = rtk.SYS_GPS | rtk.SYS_GAL | rtk.SYS_CMP
            popt.elmin = np.radians(10.0)
            popt.ionoopt, popt.tropopt = 1, 1
            rtk.postpos(rtk.gtime_t(), rtk.gtime_t(), 0.0, 0.0, popt, sopt, fopt, [str(plain_obs), str(plain_nav)], 2,
                        rtk.Arr1Dchar(str(tmp / "out.pos")), "", "")
    except ImportError:
        yield peer_missing("spp.esbc parse+solve GEC vs pyrtklib", "pyrtklib")
    yield measure("spp.esbc parse+solve GEC (epochs)", holder["n"], ours, repeat=1,
                  peer="pyrtklib postpos (plain files)" if peer_fn else None, peer_fn=peer_fn)
    yield from rinex_parse_suite(quick)
    if not quick:
        yield from gnss_lib_py_suite()




def rinex_parse_suite(quick: bool = False):
    """RINEX observation parsing vs georinex.load (same files): the ESBC 2 h multi-GNSS file
    and the Pixel 5 phone log."""
    from givnav.gnss import read_obs

    try:
        import georinex
    except ImportError:
        yield peer_missing("rinex.parse vs georinex.load", "georinex")
        return
    g = data_path("gnss")
    if g is None:
        yield data_missing("rinex.parse vs georinex.load", g)
        return
    files = [g / "esbc00dnk_2020177" / "DERIVED_ESBC00DNK_20201770200-0400_30S_MO.rnx",
             g / "gsdc2021_mtv1_pixel5" / "Pixel5_GnssLog.21o"]
    for f in files[:1] if quick else files:
        if not f.exists():
            yield data_missing(f"rinex.parse {f.name[:24]} vs georinex.load", f)
            continue
        n = read_obs(f).n_epochs
        yield measure(f"rinex.parse {f.name[:24]} (epochs)", n, lambda f=f: read_obs(f), peer="georinex.load",
                      peer_fn=lambda f=f: georinex.load(f), repeat=1)


def gnss_lib_py_suite():
    """Parse + GPS SPP of the Pixel 5 log against gnss_lib_py's RINEX flow (RinexObs,
    add_sv_states_rinex, solve_wls) on the same files; its ephemeris folder is set up in a
    temporary directory with the names it looks for (no download)."""
    import tempfile
    from pathlib import Path

    from givnav.gnss import SppConfig, read_nav, read_obs, solve_spp

    try:
        import gnss_lib_py as glp
    except ImportError:
        yield peer_missing("spp.pixel5 parse+solve G vs gnss_lib_py", "gnss-lib-py")
        return
    d = data_path("gnss", "gsdc2021_mtv1_pixel5")
    if d is None or not d.exists():
        yield data_missing("spp.pixel5 parse+solve G vs gnss_lib_py", d)
        return
    obs_f, nav_f = d / "Pixel5_GnssLog.21o", d / "hour1180.21n"
    tmp = Path(tempfile.mkdtemp(prefix="givnav-glp-"))
    eph = tmp / "rinex" / "nav"
    eph.mkdir(parents=True)
    (eph / "brdc1180.21n").symlink_to(nav_f.resolve())
    (eph / "brdc1190.21n").symlink_to((d / "brdc1190.21n").resolve())

    def ours():
        solve_spp(read_obs(obs_f), read_nav(nav_f), SppConfig.smartphone(systems="G"))

    def peer():
        m = glp.RinexObs(str(obs_f)).where("gnss_id", "gps").where("signal_type", "l1")
        st = glp.add_sv_states_rinex(m, ephemeris_path=str(tmp), constellations=["gps"])
        st["corr_pr_m"] = st["raw_pr_m"] + st["b_sv_m"]
        glp.solve_wls(st)

    yield measure("spp.pixel5 parse+solve G (epochs)", read_obs(obs_f).n_epochs, ours, peer="gnss_lib_py 1.1 RINEX flow",
                  peer_fn=peer, repeat=1)


SUITES["spp"] = spp_suite


def pnp_problems(count: int, n_points: int = 200, noise_px: float = 1.0, outlier_frac: float = 0.0, seed: int = 0):
    """Synthetic PnP problems as issue #5 specifies them: 640x480, fx=525, points 1-4 m ahead,
    Gaussian pixel noise, a share of gross outliers (20-80 px), seeds off by ~1 deg / 3 cm."""
    import cv2

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        pc = np.column_stack([rng.uniform(-1.5, 1.5, n_points), rng.uniform(-1, 1, n_points), rng.uniform(1, 4, n_points)])
        r = cv2.Rodrigues(rng.normal(0, 0.2, 3))[0]
        t = rng.normal(0, 0.3, 3)
        pw = (pc - t) @ r
        uv = np.column_stack([525 * pc[:, 0] / pc[:, 2] + 320, 525 * pc[:, 1] / pc[:, 2] + 240]) + rng.normal(0, noise_px, (n_points, 2))
        k = int(outlier_frac * n_points)
        uv[:k] += rng.uniform(20, 80, (k, 2)) * rng.choice([-1, 1], (k, 2))
        truth = np.eye(4)
        truth[:3, :3], truth[:3, 3] = r, t
        seed_pose = truth.copy()
        seed_pose[:3, :3] = cv2.Rodrigues(rng.normal(0, 0.02, 3))[0] @ r
        seed_pose[:3, 3] += rng.normal(0, 0.03, 3)
        out.append((pw, uv, truth, seed_pose))
    return out


def _pose_errors(poses, problems):
    import cv2

    rot = [np.degrees(np.linalg.norm(cv2.Rodrigues(p[:3, :3] @ q[2][:3, :3].T)[0])) for p, q in zip(poses, problems)]
    tr = [np.linalg.norm(p[:3, 3] - q[2][:3, 3]) * 1e3 for p, q in zip(poses, problems)]
    return float(np.median(rot)), float(np.median(tr))


def pnp_suite(quick: bool = False):
    """Gauss-Newton PnP refinement per call (Rust, from Python) vs cv2.solvePnPRefineLM on the
    same problems, with and without 10% outliers, plus the batch rate across cores."""
    import cv2

    from givnav.vo import pnp

    k = [525.0, 525.0, 320.0, 240.0]
    kmat = np.array([[525.0, 0, 320.0], [0, 525.0, 240.0], [0, 0, 1.0]])
    count = 200 if quick else 2000
    for frac in (0.0, 0.1):
        probs = pnp_problems(count, outlier_frac=frac, seed=int(frac * 100))
        seeds = [(cv2.Rodrigues(p[3][:3, :3])[0], p[3][:3, 3].reshape(3, 1).copy()) for p in probs]
        res_ours, res_lm = [], []

        def ours(res_ours=res_ours, probs=probs):
            res_ours[:] = [pnp.refine(p[0], p[1], k, p[3]).pose_cw for p in probs]

        def lm(res_lm=res_lm, probs=probs, seeds=seeds):
            out = []
            for p, (rv, tv) in zip(probs, seeds):
                r, t = cv2.solvePnPRefineLM(p[0], p[1], kmat, None, rv.copy(), tv.copy())
                m = np.eye(4)
                m[:3, :3], m[:3, 3] = cv2.Rodrigues(r)[0], t.ravel()
                out.append(m)
            res_lm[:] = out

        # this VM's timings wander by 2x between runs: best of 7, alternating ours and the peer
        rec = measure(f"pnp.refine 200 pts, {int(frac * 100)}% outliers (calls)", count, ours,
                      peer="cv2.solvePnPRefineLM", peer_fn=lm, repeat=7)
        rec["us_per_call"] = rec["seconds"] / count * 1e6
        rec["peer_us_per_call"] = rec["peer_seconds"] / count * 1e6
        rec["median_rot_deg"], rec["median_trans_mm"] = _pose_errors(res_ours, probs)
        rec["peer_median_rot_deg"], rec["peer_median_trans_mm"] = _pose_errors(res_lm, probs)
        yield rec
    probs = pnp_problems(count, outlier_frac=0.1, seed=7)
    pts = np.vstack([p[0] for p in probs])
    uvs = np.vstack([p[1] for p in probs])
    off = np.concatenate([[0], np.cumsum([len(p[0]) for p in probs])])
    seeds = np.array([p[3] for p in probs])
    yield measure("pnp.refine_batch 200 pts, 10% outliers (frames)", count,
                  lambda: pnp.refine_batch(pts, uvs, off, k, seeds),
                  peer="pnp.refine one call per frame", peer_fn=lambda: [pnp.refine(p[0], p[1], k, p[3]) for p in probs])


SUITES["pnp"] = pnp_suite


def batch_suite(quick: bool = False):
    """Many independent GNSS/IMU filters in one Rust call (rayon, GIL released): all cores vs
    one thread on the same runs; the ratio over the core count is the scaling efficiency."""
    import os

    from givnav import _core
    from givnav.gins import GinsConfig

    runs = 4 if quick else 8
    hours = 0.05 if quick else 0.25
    cfg = GinsConfig(gate_chi2=0.0, zupt=False, nis_reset=0.0).to_core()
    drives = [synthetic_drive(hours, seed=s) for s in range(runs)]
    empty = np.empty((0, 7))
    args = ([d[0] for d in drives], [d[1] for d in drives], [empty] * runs, [float(d[0][0, 0]) for d in drives],
            [d[2] for d in drives], [cfg] * runs)
    cores = os.cpu_count() or 1
    n = sum(d[0].shape[0] for d in drives)
    rec = measure(f"gins_run_many {runs} runs (IMU epochs), {cores} threads", n,
                  lambda: _core.gins_run_many(*args, 10, cores),
                  peer="gins_run_many, 1 thread", peer_fn=lambda: _core.gins_run_many(*args, 10, 1))
    rec["scaling_efficiency"] = rec["ratio"] / cores if rec["ratio"] else None
    yield rec


SUITES["batch"] = batch_suite


def ba_window(frames: int = 120):
    """A real bundle-adjustment window as the tracker meets it: 7-Scenes redkitchen tracked with
    local BA for `frames` frames, then on to the next keyframe, whose window is returned before
    it is adjusted (../shared/data), with the bf of its RGB-D observations."""
    from givnav.vo import SEVEN_SCENES, open_sequence
    from givnav.vo.local_ba import build_window
    from givnav.vo.tracker import Tracker, VoConfig

    d = data_path("vo", "sevenscenes_redkitchen_300")
    if d is None or not d.exists():
        from givnav.errors import DataError

        raise DataError(f"data not found: {d or 'no shared/data folder'}; give --data DIR")
    seq = open_sequence(d)
    cfg = VoConfig(local_ba=True)
    tr = Tracker(SEVEN_SCENES, cfg)
    for i in range(frames):
        tr.track(seq.read(i))
    tr.cfg.local_ba = False
    i = frames
    while not tr.track(seq.read(i)).keyframe:
        i += 1
    return build_window(tr.keyframes, tr.map, cfg.ba_window, cfg.ba_max_fixed), SEVEN_SCENES.fx * cfg.ba_baseline_m


def cut_window(win, points: int):
    """The same window keeping `points` of its points (evenly spread) and their observations."""
    from dataclasses import replace

    if points >= len(win.point_ids):
        return win
    keep = np.zeros(len(win.point_ids), bool)
    keep[np.linspace(0, len(win.point_ids) - 1, points).astype(int)] = True
    remap = np.cumsum(keep) - 1
    m = keep[win.obs_index[:, 1]]
    idx = win.obs_index[m].copy()
    idx[:, 1] = remap[idx[:, 1]]
    return replace(win, point_ids=win.point_ids[keep], points_w=win.points_w[keep], obs_index=idx, obs=win.obs[m],
                   inv_sigma2=win.inv_sigma2[m], inv_sigma2_d=win.inv_sigma2_d[m], spans=[])


def _gtsam_graph(win, k, bf):
    import gtsam

    fx, fy, cx, cy = k
    mono_k = gtsam.Cal3_S2(fx, fy, 0.0, cx, cy)
    stereo_k = gtsam.Cal3_S2Stereo(fx, fy, 0.0, cx, cy, bf / fx)
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    X = lambda i: gtsam.symbol("x", i)  # noqa: E731
    L = lambda j: gtsam.symbol("l", j)  # noqa: E731
    for i, (t, fixed) in enumerate(zip(win.poses_cw, win.fixed)):
        pose = gtsam.Pose3(np.linalg.inv(t))
        values.insert(X(i), pose)
        if fixed:
            graph.add(gtsam.NonlinearEqualityPose3(X(i), pose))
    for j, p in enumerate(win.points_w):
        values.insert(L(j), gtsam.Point3(*p))
    for (i, j), (u, v, ur), w, wd in zip(win.obs_index, win.obs, win.inv_sigma2, win.inv_sigma2_d):
        sigma = 1.0 / np.sqrt(w)
        if np.isfinite(ur):
            # givnav's rows are (u, v, disparity u - u_r) at sigma, sigma, sigma_d: in GTSAM's
            # (u_L, u_R, v) that is u_R's error u's plus the disparity's (`rust/vision/ba.rs`)
            s2, sd2 = sigma**2, (1.0 / wd if np.isfinite(wd) else sigma**2)
            cov = np.array([[s2, s2, 0.0], [s2, s2 + sd2, 0.0], [0.0, 0.0, s2]])
            noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(np.sqrt(7.815)),
                                                   gtsam.noiseModel.Gaussian.Covariance(cov))
            graph.add(gtsam.GenericStereoFactor3D(gtsam.StereoPoint2(u, ur, v), noise, X(int(i)), L(int(j)), stereo_k))
        else:
            noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(np.sqrt(5.991)),
                                                   gtsam.noiseModel.Isotropic.Sigma(2, sigma))
            graph.add(gtsam.GenericProjectionFactorCal3_S2(gtsam.Point2(u, v), noise, X(int(i)), L(int(j)), mono_k))
    return graph, values, X, L


def _as_values(out, X, L):
    import gtsam

    v = gtsam.Values()
    for i, t in enumerate(out.poses):
        v.insert(X(i), gtsam.Pose3(np.linalg.inv(t)))
    for j, p in enumerate(out.points):
        v.insert(L(j), gtsam.Point3(*p))
    return v


def ba_suite(quick: bool = False):
    """One real local-BA window (7-Scenes, 10 free + fixed keyframes, robust, no outlier
    removal so both solve the same factors): the Rust LM with the Schur complement against
    GTSAM's LevenbergMarquardtOptimizer on the same factors and initial values (its
    optimize() only, graph building excluded), both scored by GTSAM's own objective; and
    against the dense solve of the full normal equations on a window cut to 300 points."""
    from givnav.vo import SEVEN_SCENES
    from givnav.vo.local_ba import solve

    from givnav.errors import GivnavError

    try:
        win, bf = ba_window(60 if quick else 120)
    except GivnavError as e:
        yield {"name": "ba.window", "n": 0, "seconds": None, "rate": None, "peer": f"skipped: {e}", "peer_seconds": None, "ratio": None}
        return
    k = SEVEN_SCENES.k
    iters = 20
    res = {}

    def ours():
        res["ours"] = solve(win, k, bf, iterations=iters, rounds=1)

    try:
        import gtsam
    except ImportError:
        yield peer_missing("ba.window (LM, Schur + faer Cholesky)", "gtsam")
        peer_fn = None
    else:
        graph, init, X, L = _gtsam_graph(win, k, bf)
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(iters)
        params.setRelativeErrorTol(1e-6)

        def peer_fn():
            res["gtsam"] = gtsam.LevenbergMarquardtOptimizer(graph, init, params).optimize()

    rec = measure(f"ba.window {int((~win.fixed).sum())}+{int(win.fixed.sum())} kf, {len(win.point_ids)} pts, {len(win.obs)} obs",
                  1, ours, peer="gtsam LevenbergMarquardtOptimizer" if peer_fn else None, peer_fn=peer_fn, repeat=3)
    out = res["ours"]
    rec["iterations"] = out.iterations
    if peer_fn is not None:
        rec["initial_cost_gtsam_objective"] = graph.error(init)
        rec["final_cost_gtsam_objective"] = graph.error(_as_values(out, X, L))
        rec["peer_final_cost_gtsam_objective"] = graph.error(res["gtsam"])
    yield rec
    small = cut_window(win, 300)
    yield measure(f"ba.window cut to {len(small.point_ids)} pts: Schur complement", 1,
                  lambda: solve(small, k, bf, iterations=iters, rounds=1),
                  peer="dense full normal equations (faer Cholesky)",
                  peer_fn=lambda: solve(small, k, bf, iterations=iters, rounds=1, dense=True), repeat=3)


SUITES["ba"] = ba_suite
