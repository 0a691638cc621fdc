"""The paper's experiment (§4) as a seeded simulation: a walk around a court or a field with a
phone (BMI260 IMU, GNSS chip logging raw measurements) and an Xtion RGB-D camera, in the open
or between buildings. `build` makes every sensor stream from one truth; `write` stores them
in the formats the real readers take (RINEX 3 obs/nav, givnav IMU CSV, TUM RGB-D folder,
truth CSV) with a `run.toml` for `givnav run`."""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from givnav import geodesy, rotations
from givnav.gins.config import BMI260, ImuSpec
from givnav.imulog import ImuLog
from givnav.sim.constellation import ephemerides, nominal_satellites
from givnav.sim.gnss_raw import IONO_GPS, GnssErrorModel, RawGnss, simulate_raw
from givnav.sim.imu_synth import kinematics, synthesize
from givnav.sim.pedestrian import WalkPath
from givnav.sim.render import XTION_QVGA, Lighting, RenderedSequence
from givnav.trajectory import Frame, Trajectory
from givnav.units import G0
from givnav.io.imu import write_imu_csv



@dataclass
class Scenario:
    name: str
    group: str  # "open" or "obstructed"
    path: WalkPath = field(default_factory=WalkPath)
    gnss: GnssErrorModel = field(default_factory=GnssErrorModel.open_sky)
    lighting: Lighting = field(default_factory=Lighting.daylight)
    imu: ImuSpec = BMI260
    imu_rate_hz: float = 100.0
    #: phone timestamp jitter [s] and the BMI260's ranges (+-2000 dps, +-16 g)
    imu_jitter_s: float = 1e-4
    gyro_range_dps: float = 2000.0
    accel_range_g: float = 16.0
    gnss_rate_hz: float = 1.0
    camera_rate_hz: float = 7.5
    camera_pitch_deg: float = 40.0
    ref_llh_deg: tuple = (34.75, 113.65, 110.0)
    #: GPS time of the start (a weekday morning in 2026)
    t0_gps: float = 2400 * 604800.0 + 2 * 86400.0 + 2 * 3600.0


def court(group: str = "open") -> Scenario:
    s = Scenario("court" if group == "open" else "court-obstructed", group, WalkPath(14.0, 7.5, laps=3.0))
    return _group(s, group)


def field_walk(group: str = "open") -> Scenario:
    s = Scenario("field" if group == "open" else "field-obstructed", group,
                 WalkPath(52.5, 34.0, laps=1.0, stops=((0.5, 4.0),)))
    return _group(s, group)


def _group(s: Scenario, group: str) -> Scenario:
    if group == "open":
        return s
    if group != "obstructed":
        from givnav.errors import ConfigError

        raise ConfigError(f"scenario group {group!r}: expected 'open' or 'obstructed'")
    return replace(s, gnss=GnssErrorModel.obstructed(), lighting=Lighting.dim())


def with_laps(s: Scenario, laps: float) -> Scenario:
    """The scenario walked `laps` times round (its stops kept; below one lap only the first)."""
    if not laps > 0:
        from givnav.errors import ConfigError

        raise ConfigError(f"laps must be > 0, got {laps}")
    return replace(s, path=replace(s.path, laps=float(laps), stops=s.path.stops if laps >= 1 else s.path.stops[:1]))


def poor_camera() -> Scenario:
    """The open court walked with a poor camera (`Lighting.poor_camera`): the VO is then worse
    than the GNSS/IMU solution, and the fusion must not follow it."""
    return replace(court("open"), name="court-poor-camera", lighting=Lighting.poor_camera())


SCENARIOS = {"open": lambda: court("open"), "obstructed": lambda: court("obstructed"),
             "field-open": lambda: field_walk("open"), "field-obstructed": lambda: field_walk("obstructed"),
             "poor-camera": poor_camera}


@dataclass
class SimData:
    scenario: Scenario
    seed: int
    truth: Trajectory  # LLH of the phone at the IMU rate, with attitude
    imu: ImuLog  # what the phone logs (errors, jittered times)
    raw: RawGnss
    camera: RenderedSequence
    ref_llh: np.ndarray  # rad, rad, m (ground level at the loop centre)


def _ref(s: Scenario):
    return np.array([np.radians(s.ref_llh_deg[0]), np.radians(s.ref_llh_deg[1]), float(s.ref_llh_deg[2])])


def _phone_imu(clean: ImuLog, s: Scenario, rng: np.random.Generator) -> ImuLog:
    """BMI260 errors of Table 1: turn-on bias (a draw within the datasheet figure), scale,
    white noise; the sensor's range limits; timestamps with jitter."""
    sp = s.imu
    dt = np.diff(clean.t, prepend=clean.t[0] - 1.0 / s.imu_rate_hz)[:, None]
    deg = np.pi / 180.0
    bg = rng.normal(0, 0.3, 3) * sp.gyro_bias_deg_per_h / 3600.0 * deg
    ba = rng.normal(0, 0.3, 3) * sp.accel_bias_mg * 1e-3 * G0
    sg = rng.normal(0, 1.0, 3) * sp.gyro_scale_ppm * 1e-6
    sa = rng.normal(0, 1.0, 3) * sp.accel_scale_ppm * 1e-6
    arw = sp.gyro_arw_deg_per_sqrt_h / 60.0 * deg
    vrw = sp.accel_vrw_m_s_per_sqrt_h / 60.0
    w = clean.dtheta / dt * (1 + sg) + bg + rng.normal(0, arw, clean.dtheta.shape) / np.sqrt(dt)
    f = clean.dvel / dt * (1 + sa) + ba + rng.normal(0, vrw, clean.dvel.shape) / np.sqrt(dt)
    w = np.clip(w, -s.gyro_range_dps * deg, s.gyro_range_dps * deg)
    f = np.clip(f, -s.accel_range_g * G0, s.accel_range_g * G0)
    t_log = clean.t + rng.normal(0, s.imu_jitter_s, clean.t.size)
    t_log = np.maximum.accumulate(t_log + 1e-9 * np.arange(t_log.size))
    # rates as the phone reports them; the filter integrates them over the logged intervals
    return ImuLog.from_rates(t_log, w, f, name=f"{sp.name}-{s.name}")


def build(s: Scenario, seed: int = 0) -> SimData:
    rng = np.random.default_rng(seed)
    ref = _ref(s)
    dur = s.path.duration_s
    tr = np.arange(int(dur * s.imu_rate_hz) + 1) / s.imu_rate_hz
    motion = s.path.motion
    clean = synthesize(motion, tr, ref)
    llh, v_ned, rpy, _, _ = kinematics(motion, tr, ref)
    t0 = s.t0_gps + seed * 600.0  # runs at different times see different skies
    clean.t = clean.t + t0
    imu = _phone_imu(clean, s, rng)
    # body-to-ENU, the convention of every trajectory in a global frame (the filter's output too)
    quat = rotations.quat_enu_from_ned_euler(rpy)
    vel_enu = rotations.ned_to_enu(v_ned)
    truth = Trajectory(t0 + tr, llh, Frame.llh(), vel=vel_enu, quat=quat, name="truth")
    # GNSS at 1 Hz on the receiver's own (unaligned) sampling phase
    tg = np.arange(1.0, dur - 0.5, 1.0 / s.gnss_rate_hz) + 0.4299
    llh_g, v_g = kinematics(motion, tg, ref)[:2]
    ecef = geodesy.llh_to_ecef(llh_g)
    rot = geodesy.enu_rotation(llh_g)  # v_enu = R v_ecef
    v_enu = rotations.ned_to_enu(v_g)
    v_ecef = np.einsum("nji,nj->ni", rot, v_enu)
    tables = ephemerides(nominal_satellites("GEC"), t0 + 0.5 * dur, rng)  # toe mid-run
    raw = simulate_raw(t0 + tg, ecef, v_ecef, tables, s.gnss, rng)
    # camera: rigidly on the phone, looking forward and pitched down
    tc = np.arange(0.5, dur - 0.5, 1.0 / s.camera_rate_hz)
    m = motion(tc)
    p = np.deg2rad(s.camera_pitch_deg)
    r_b_cam = np.column_stack([[0.0, 1.0, 0.0], [-np.sin(p), 0.0, np.cos(p)], [np.cos(p), 0.0, np.sin(p)]])
    r_enu_cam = rotations.R_ENU_NED @ rotations.euler_to_dcm(m.rpy) @ r_b_cam
    p_enu = np.column_stack([m.neu[:, 1], m.neu[:, 0], m.neu[:, 2]])
    import hashlib

    recipe = hashlib.sha256(f"{s!r} seed {seed}".encode()).hexdigest()[:24]
    cam = RenderedSequence(t0 + tc, r_enu_cam, p_enu, s.lighting, XTION_QVGA, seed=seed, texture_seed=seed % 3,
                           cache_key=f"rendered {recipe}")
    return SimData(s, seed, truth, imu, raw, cam, ref)


def write(d: SimData, out, frames: bool = True, progress=None, name: str | None = None, fading_b: float = 0.97,
          smoothed: bool = False, n_features: int = 500, phone_log: bool = False) -> Path:
    """Writes the data set (see module doc) and the run.toml that processes it (run `name`,
    the GNSS/IMU fading factor, VO features per frame, and whether the smoothed fusion is
    written too); returns the path of the run.toml. `phone_log`: the GNSS and IMU go into one
    Android GnssLogger log (phone.txt, with a phone's clocks) instead, and the run.toml reads
    it through [phone] log."""
    from givnav.gnss.rinex_write import write_nav3, write_obs3
    from givnav.io import save

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_nav3(out / "nav.rnx", d.raw.tables, IONO_GPS)
    approx = geodesy.llh_to_ecef(d.ref_llh[None])[0]
    write_obs3(out / "obs.rnx", d.raw.t_rx, d.raw.blocks, approx_ecef=approx, marker=f"GIVNAV {d.scenario.name.upper()}",
               interval=1.0 / d.scenario.gnss_rate_hz)
    write_imu_csv(out / "imu.csv", d.imu, "phone body axes, FRD")
    save(d.truth.select(slice(None, None, 10)), out / "truth.csv")
    if frames:
        d.camera.write_tum(out / "rgbd", progress=progress)
    else:
        d.camera.write_camera(out / "rgbd")  # the frames themselves can come from memory
    s = d.scenario
    if phone_log:
        from givnav.gnss.gnsslogger_write import write_gnsslogger

        write_gnsslogger(out / "phone.txt", d.raw.t_rx, d.raw.blocks, d.imu, seed=d.seed)
        inputs = """[phone]
log = "phone.txt"

[gnss]
nav = "nav.rnx"
systems = "GC"  # the noise model is calibrated on G+C; the files hold G+E+C
"""
    else:
        inputs = """[gnss]
obs = "obs.rnx"
nav = "nav.rnx"
phone = true
systems = "GC"  # the noise model is calibrated on G+C; the files hold G+E+C

[imu]
format = "csv"
file = "imu.csv"
"""
    vo_note = "" if frames else ("# the RGB-D frames were not written (only rgbd/camera.yaml): `givnav run` skips the VO and\n"
                                 "# fusion stages with a note; write the data set again without --no-frames to run them\n")
    (out / "run.toml").write_text(f"""# givnav run {out / 'run.toml'}  (written by givnav simulate)
[run]
name = "{name or f'{s.name} seed {d.seed}'}"
group = "{s.group}"

{inputs}
[gins]
imu = "bmi260"
fading_b = {fading_b!r}

[vo]
{vo_note}sequence = "rgbd"
intrinsics = "rgbd/camera.yaml"
n_features = {int(n_features)}

[fusion]
mode = "both"
smoothed = {"true" if smoothed else "false"}

[truth]
file = "truth.csv"
""")
    return out / "run.toml"
