"""GNSS/IMU filter configuration. Fields carry their datasheet unit in the name and are
converted to SI once, in `to_core()`, into the Rust core's typed `GinsCoreConfig`."""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from givnav import _core
from givnav.errors import ConfigError
from givnav.units import DEG, G0, nearest_key


@dataclass(frozen=True)
class ImuSpec:
    """IMU error figures as datasheets give them, and the standstill detector's thresholds
    for this class of sensor (overridable in `GinsConfig`)."""

    name: str
    gyro_arw_deg_per_sqrt_h: float
    accel_vrw_m_s_per_sqrt_h: float
    gyro_bias_deg_per_h: float
    accel_bias_mg: float
    gyro_scale_ppm: float
    accel_scale_ppm: float
    corr_time_h: float = 1.0
    #: at rest: spread of the specific force over the detector window below this [m/s^2]
    #: (an idling car or a hand-held phone stays below, driving or walking does not) ...
    zupt_accel_std_mps2: float = 0.3
    #: ... and mean angular rate after the bias below this [deg/s]
    zupt_gyro_rate_dps: float = 1.0
    #: where this spec comes from
    source: str = ""

    @staticmethod
    def from_densities(name, gyro_dps_per_sqrt_hz, accel_ug_per_sqrt_hz, gyro_bias_dps, accel_bias_mg,
                       gyro_scale_pct, accel_scale_pct, corr_time_h=1.0, source: str = "") -> "ImuSpec":
        """From noise densities (deg/s/sqrt(Hz), ug/sqrt(Hz)) as consumer datasheets state them."""
        return ImuSpec(
            name,
            gyro_arw_deg_per_sqrt_h=gyro_dps_per_sqrt_hz * 60.0,
            accel_vrw_m_s_per_sqrt_h=accel_ug_per_sqrt_hz * 1e-6 * G0 * 60.0,
            gyro_bias_deg_per_h=gyro_bias_dps * 3600.0,
            accel_bias_mg=accel_bias_mg,
            gyro_scale_ppm=gyro_scale_pct * 1e4,
            accel_scale_ppm=accel_scale_pct * 1e4,
            corr_time_h=corr_time_h,
            source=source,
        )

    @property
    def gyro_dps_per_sqrt_hz(self) -> float:
        return self.gyro_arw_deg_per_sqrt_h / 60.0

    @property
    def accel_ug_per_sqrt_hz(self) -> float:
        return self.accel_vrw_m_s_per_sqrt_h / 60.0 / G0 * 1e6

    def with_noise(self, gyro_dps_per_sqrt_hz: float, accel_ug_per_sqrt_hz: float, why: str) -> "ImuSpec":
        """The same spec with other white-noise densities (e.g. measured at rest)."""
        return replace(self, gyro_arw_deg_per_sqrt_h=gyro_dps_per_sqrt_hz * 60.0,
                       accel_vrw_m_s_per_sqrt_h=accel_ug_per_sqrt_hz * 1e-6 * G0 * 60.0,
                       source=f"{self.source}; {why}" if self.source else why)


#: Bosch BMI260 (paper Table 1): 0.008 dps/sqrt(Hz), 160 ug/sqrt(Hz), zero bias 0.5 dps / 20 mg,
#: sensitivity error 0.4 %.
BMI260 = ImuSpec.from_densities("BMI260", 0.008, 160.0, 0.5, 20.0, 0.4, 0.4,
                                source="paper Table 1 (Bosch BMI260 datasheet)")
#: TDK ICM-45686 as rtklibexplorer's GNSS_IMU configures it for its drive and walk logs
#: (drive_config.py: gyro noise 0.0038 dps/sqrt(Hz), accel noise 70 ug/sqrt(Hz), initial
#: bias uncertainties 0.1 dps and 0.1 m/s^2 ~ 10 mg, scale 0.1 %).
ICM45686 = ImuSpec.from_densities("ICM45686", 0.0038, 70.0, 0.1, 10.0, 0.1, 0.1,
                                  source="rtklibexplorer GNSS_IMU drive_config.py (ICM-45686 spec values)")
#: Analog Devices ADIS16465 as KF-GINS dataset 2 configures it (industrial MEMS).
ADIS16465 = ImuSpec("ADIS16465", 0.1, 0.1, 50.0, 50.0 * 1e-5 / G0 * 1e3, 1000.0, 1000.0, 1.0,
                    zupt_accel_std_mps2=0.1, zupt_gyro_rate_dps=0.2, source="KF-GINS dataset 2 configuration")
#: a tactical-grade IMU (1 deg/h class)
TACTICAL = ImuSpec("tactical", 0.05, 0.03, 1.0, 0.1, 100.0, 100.0, 1.0,
                   zupt_accel_std_mps2=0.05, zupt_gyro_rate_dps=0.05, source="tactical-grade class figures")
PRESETS = {s.name.lower(): s for s in (BMI260, ICM45686, ADIS16465, TACTICAL)}

ADAPTIVE_FORMS = ("residual", "innovation")

#: the covariance propagation interval of a causal run [s] (`GinsConfig.cov_interval_s`)
DEFAULT_COV_INTERVAL_S = 0.02
#: the velocity R's floor as a fraction of a stated velocity variance (`r_floor_rel_vel`): a
#: velocity is not trusted beyond ~3x the accuracy its source states
VELOCITY_FLOOR_REL = 0.1
#: the velocity R's floor as a fraction of the innovations' own variance where the std is only
#: assumed (`r_floor_rel_vel` = "auto"): an innovation is a fix's error plus the prediction's
#: from the last update, so the fix's variance is at least about half of it where the filter's
#: velocity is as good as a fix, and the floor stays below the noise wherever the filter's
#: velocity is better than that. It bounds what the printed eq. (10) subtracts as H P- H^T
VELOCITY_FLOOR_INNOVATION = 0.5


def imu_spec(imu) -> ImuSpec:
    """An ImuSpec from a preset name (any case), a table of ImuSpec keys, or an ImuSpec."""
    if isinstance(imu, ImuSpec):
        return imu
    if isinstance(imu, str):
        if imu.lower() not in PRESETS:
            raise ConfigError(f"imu: unknown preset {imu!r}; choose from {sorted(PRESETS)} or give a table")
        return PRESETS[imu.lower()]
    if isinstance(imu, dict):
        spec_keys = {f.name for f in fields(ImuSpec)}
        for k in imu:
            if k not in spec_keys:
                raise ConfigError(f"imu: unknown key {k!r}{nearest_key(k, spec_keys)}")
        try:
            return ImuSpec(**{"name": "custom", "source": "configuration", **imu})
        except TypeError as e:
            raise ConfigError(f"imu: {e}") from None
    raise ConfigError(f"imu: expected a preset name or a table, got {imu!r}")


@dataclass
class GinsConfig:
    imu: ImuSpec = BMI260
    init_pos_std_m: tuple = (5.0, 5.0, 10.0)
    init_vel_std_mps: tuple = (0.5, 0.5, 0.5)
    init_att_std_deg: tuple = (2.0, 2.0, 10.0)
    init_gyro_bias_deg_per_h: tuple = (0.0, 0.0, 0.0)
    init_accel_bias_mg: tuple = (0.0, 0.0, 0.0)
    lever_arm_m: tuple = (0.0, 0.0, 0.0)  # GNSS antenna in the body frame (FRD)
    adaptive: bool = True  # paper eq. (10)-(11); False: plain EKF
    #: "innovation": eq. (10) exactly as printed (the nominal R where it is indefinite);
    #: "residual": eq. (10) on the post-fit residuals, positive definite by construction.
    #: Either adapts only where the measurement dominates the innovation (see `_core` docs)
    adaptive_form: str = "innovation"
    fading_b: float = 0.97  # eq. (11), paper range 0.9-0.999
    #: the adaptive variances never drop below these: loosely coupled model error (lever arm,
    #: time tags, antenna phase centre) that no fix's own sigma contains -- 3 cm, 1 cm/s
    r_floor_pos_m2: float = 9e-4
    r_floor_vel_m2s2: float = 1e-4
    #: the adaptive position variance never drops below this fraction of the fix's stated
    #: variance (a fix is not trusted beyond ~3x its stated accuracy)
    r_floor_rel: float = 0.1
    #: ... and the velocity variance below this fraction of the stated one. "auto" (opt-in):
    #: VELOCITY_FLOOR_REL where the source stated its velocity std; where the std is the
    #: assumed `GnssFixes` default, a floor from the data instead (r_floor_innov_vel, default
    #: VELOCITY_FLOOR_INNOVATION): a floor relative to an assumption binds at the assumption,
    #: not at the data (0.1 x (0.3 m/s)^2 is a 0.095 m/s floor above the ~0.05 m/s a phone's
    #: Doppler velocity has on the simulated walks). Not the default: it moves the visual
    #: fusion's model fit (README, "GNSS/IMU without a camera")
    r_floor_rel_vel: float | str = VELOCITY_FLOOR_REL
    #: the velocity variance never below this fraction of the innovations' variance, faded as
    #: eq. (10) is (0..1; None: VELOCITY_FLOOR_INNOVATION where "auto" applies it, else none)
    r_floor_innov_vel: float | None = None
    #: ... nor above this multiple of it: a fix is never distrusted beyond 5x its stated
    #: accuracy, so model error the filter fails to predict cannot pass for measurement noise
    r_cap_rel: float = 25.0
    #: updates with the nominal R before the adaptive estimate starts (the first innovations
    #: reflect the initial state error, not the measurement noise)
    adaptive_warmup: int = 30
    gate_chi2: float = 16.27  # 3 dof, p = 0.999; 0 disables
    #: fixes beyond the gate up to this NIS are down-weighted (R scaled by NIS / gate_chi2,
    #: IGG-III style) rather than rejected; beyond it rejected. <= gate_chi2: reject at the gate
    gate_reject_chi2: float = 162.7
    #: consecutive rejected fixes that agree with each other after which the filter widens
    #: its covariance and takes them (it had drifted off them); 0: never
    gate_recover_after: int = 5
    #: mean NIS per dof over `nis_window` position fixes above which the navigation covariance
    #: is inflated (the filter is inconsistent; catches divergence with the gate off); 0: never
    nis_reset: float = 10.0
    nis_window: int = 20
    use_velocity: bool = True
    #: check the heading against the GNSS velocity increments (the angle from the
    #: mechanization's to the fixes' over the last 5 s, `rust/filter/heading_check.rs`) and
    #: re-align it, with the vertical gyro bias back at its prior, where it is off by more than
    #: `heading_check_min_deg` and by more than 3 sigma of the check and of the filter's own
    #: heading uncertainty: an error-state filter cannot bring back a heading that drifted past
    #: ~90 deg while it was not observable. 45 deg: where its small-angle model (sin x ~ x) is
    #: 10 % off; below it the filter's own update is left to work
    heading_check: bool = True
    heading_check_min_deg: float = 45.0
    #: raise the GNSS velocities' std to their disagreement with the differenced positions
    velocity_consistency: bool = True
    #: rotation of the sensor axes into the body FRD frame as roll, pitch, yaw [deg]
    #: (C_bs = R(roll, pitch, yaw), x_body = C_bs x_sensor)
    mounting_rpy_deg: tuple = (0.0, 0.0, 0.0)
    #: zero-velocity / zero-angular-rate updates at standstill detected from the IMU
    zupt: bool = True
    zupt_window_s: float = 0.5
    #: detector thresholds; None: the IMU preset's (and, with a static start, 2.5x the
    #: specific-force spread measured there)
    zupt_accel_std_mps2: float | None = None
    zupt_gyro_rate_dps: float | None = None
    #: ... and no acceleration in the navigation frame [m/s^2], and the filter's speed below
    #: this (or below 3 sigma of its own velocity uncertainty) [m/s]
    zupt_accel_horizontal_mps2: float = 0.2
    zupt_speed_max_mps: float = 0.3
    #: ... all of them for this long before the first zero update (the end of a smooth stop
    #: looks static to a short window while still creeping) [s]
    zupt_min_duration_s: float = 1.0
    zupt_vel_std_mps: float = 0.02
    zaru_rate_std_dps: float = 0.05
    zupt_interval_s: float = 0.1
    zaru: bool = True
    #: non-holonomic constraint for land vehicles (no lateral or vertical velocity in the
    #: vehicle frame); the vehicle frame is the body frame turned by `vehicle_rpy_deg`
    nhc: bool = False
    vehicle_rpy_deg: tuple = (0.0, 0.0, 0.0)
    nhc_std_mps: float = 0.1
    nhc_min_speed_mps: float = 2.0
    nhc_max_yaw_rate_dps: float = 30.0
    nhc_interval_s: float = 0.1
    #: propagate the covariance once per this interval with the summed increments (0: every
    #: IMU sample); the mechanization always runs at every sample. None (default):
    #: DEFAULT_COV_INTERVAL_S for a causal run, every sample for a smoothed one. On the
    #: accuracy matrix (`givnav bench --accuracy --gins cov_interval_s=0.02`) 20 ms moves the
    #: causal rows by +1.9 % / -3.2 % at most (walks 0.4 %), as much as 10 ms and 20 ms blocks
    #: differ from each other, bar one outage maximum (24 % better), at 2.4x the throughput;
    #: it moves the smoother's outage bridging by up to 4x, which needs every sample's
    #: transition
    cov_interval_s: float | None = None
    #: the initial heading [deg] for a log whose GNSS never moves fast enough to give one (a
    #: static log); None: from the GNSS course once moving
    yaw_deg: float | None = None
    #: std of the initial gyro-bias error [deg/h]; None: the preset's bias figure
    init_gyro_bias_std_deg_per_h: float | None = None
    #: start at the initial standstill (levelling, gyro bias, ZUPT/ZARU there) rather than at
    #: the first motion; the heading is set from the GNSS course once moving
    static_start: bool = True
    #: white-noise densities no lower than those measured at the static start (vibration of
    #: an idling engine, a hand): the datasheet's are for a sensor on a bench
    noise_from_static: bool = True
    #: the gyro-bias wander measured between the log's standstills (`givnav.gins.noise`)
    #: replaces the preset's Gauss-Markov sigma where it is smaller (the datasheet's zero-rate
    #: offset is a turn-on spread, not an in-run wander)
    bias_from_standstills: bool = True
    #: seconds added to the IMU time tags (at the log's first IMU sample); with
    #: `estimate_time_offset` the search starts here
    imu_time_offset_s: float = 0.0
    #: rate error of the IMU clock against GNSS time [ppm]: a sample at IMU time t is taken
    #: at t + offset + rate (t - first IMU time) (a logger whose clock drifts)
    imu_clock_rate_ppm: float = 0.0
    #: the IMU clock against GNSS time (offset and rate) from the position innovations it
    #: minimises (`engine.estimate_time_offset`): True estimates and applies the offset (and
    #: the rate where significant); "auto" (default) applies each only where the log
    #: determines it (a likelihood-ratio test at 3 sigma that counts the fixes' correlation in
    #: time) and only on logs up to AUTO_CLOCK_MAX_SPAN_S (the search runs the filter ~20
    #: times); False takes the time tags as given. On the rtkx drive it finds +17.7 ms and
    #: -332 ppm; on the simulated walks, whose IMU clock is exact, it applies nothing
    estimate_time_offset: bool | str = "auto"
    time_offset_search_s: float = 0.3
    #: the sensor-error priors refined by the log itself (`engine.estimate_sensor_priors`): one
    #: EM step on the RTS-smoothed initial state -- the initial bias sigmas become
    #: sqrt(smoothed correction^2 + smoothed variance), and a scale factor the log does not
    #: determine (its smoothed sigma at the start within 10 % of the prior) is held at nominal
    #: instead of estimated. "auto" (default): on logs up to AUTO_CLOCK_MAX_SPAN_S; True,
    #: False (the preset's priors as they are). With the clock estimate it brings the default
    #: BMI260 preset within 4 % of the chip's on the rtkx drive (21 % with the preset's priors)
    sensor_priors_from_data: bool | str = "auto"
    #: RTS smoothing (batch post-processing) in addition to the causal filter
    smooth: bool = False

    def with_(self, **kw) -> "GinsConfig":
        return replace(self, **kw)

    def for_velocity_fixes(self, fixes) -> tuple["GinsConfig", bool]:
        """(this config with `r_floor_rel_vel` resolved for these `GnssFixes`, whether the run
        takes velocities whose std is only assumed (`GnssFixes.vel_std_assumed`))."""
        assumed = bool(self.use_velocity and fixes.vel_ned is not None and fixes.vel_std_assumed)
        floor, innov = self.r_floor_rel_vel, self.r_floor_innov_vel
        if floor == "auto":
            floor = 0.0 if assumed else VELOCITY_FLOOR_REL
            if innov is None and assumed:
                innov = VELOCITY_FLOOR_INNOVATION
        return self.with_(r_floor_rel_vel=float(floor), r_floor_innov_vel=float(innov or 0.0)), assumed

    def validate(self):
        if self.adaptive and not 0.0 < self.fading_b < 1.0:
            raise ConfigError(f"fading_b: expected a value in (0, 1) (paper: 0.9-0.999), got {self.fading_b}")
        if self.adaptive_form not in ADAPTIVE_FORMS:
            raise ConfigError(f"adaptive_form: expected one of {ADAPTIVE_FORMS}, got {self.adaptive_form!r}")
        for name in ("init_pos_std_m", "init_vel_std_mps", "init_att_std_deg", "lever_arm_m", "mounting_rpy_deg",
                     "vehicle_rpy_deg", "init_gyro_bias_deg_per_h", "init_accel_bias_mg"):
            v = getattr(self, name)
            if len(v) != 3:
                raise ConfigError(f"{name}: expected 3 numbers, got {v!r}")
        if not (isinstance(self.heading_check, bool) and 0.0 <= float(self.heading_check_min_deg) <= 180.0):
            raise ConfigError(f"heading_check / heading_check_min_deg: expected true or false and 0..180 deg, got "
                              f"{self.heading_check!r}, {self.heading_check_min_deg!r}")
        if self.cov_interval_s is not None and not 0.0 <= self.cov_interval_s <= 1.0:
            raise ConfigError(f"cov_interval_s: expected 0..1 s, got {self.cov_interval_s}")
        if not (np.isfinite(self.imu_clock_rate_ppm) and abs(self.imu_clock_rate_ppm) <= 1e4):
            raise ConfigError(f"imu_clock_rate_ppm: expected a clock rate error within +-10000 ppm, got {self.imu_clock_rate_ppm}")

    @property
    def c_body_sensor(self) -> np.ndarray:
        """C_bs of the mounting (x_body = C_bs x_sensor)."""
        from givnav.rotations import euler_to_dcm

        return euler_to_dcm(np.radians(np.asarray(self.mounting_rpy_deg, float)))

    def covariance_interval_s(self, smooth: bool | None = None) -> float:
        """The covariance propagation interval a run uses [s] (`cov_interval_s`; ``smooth``:
        whether the run smooths, default the config's)."""
        if self.cov_interval_s is not None:
            return float(self.cov_interval_s)
        return 0.0 if (self.smooth if smooth is None else smooth) else DEFAULT_COV_INTERVAL_S

    def to_core(self, smooth: bool | None = None, vel_std_assumed: bool = False) -> "_core.GinsCoreConfig":
        """The typed SI configuration the Rust filter runs with; ``vel_std_assumed``: the
        velocity fixes' std is an assumed default (`GnssFixes.vel_std_assumed`), which the
        heading check then replaces by the adaptive R."""
        self.validate()
        s = self.imu
        return _core.GinsCoreConfig(
            arw_rad_per_sqrt_s=s.gyro_arw_deg_per_sqrt_h * DEG / 60.0,
            vrw_mps_per_sqrt_s=s.accel_vrw_m_s_per_sqrt_h / 60.0,
            gyro_bias_std_rad_s=s.gyro_bias_deg_per_h * DEG / 3600.0,
            accel_bias_std_mps2=s.accel_bias_mg * 1e-3 * G0,
            gyro_scale_std=s.gyro_scale_ppm * 1e-6,
            accel_scale_std=s.accel_scale_ppm * 1e-6,
            corr_time_s=s.corr_time_h * 3600.0,
            init_pos_std_m=_f3(self.init_pos_std_m),
            init_vel_std_mps=_f3(self.init_vel_std_mps),
            init_att_std_rad=_f3(np.radians(self.init_att_std_deg)),
            init_gyro_bias_rad_s=_f3(np.radians(self.init_gyro_bias_deg_per_h) / 3600.0),
            init_accel_bias_mps2=_f3(np.asarray(self.init_accel_bias_mg, float) * 1e-3 * G0),
            init_gyro_bias_std_rad_s=float(self.init_gyro_bias_std_deg_per_h or 0.0) * DEG / 3600.0,
            lever_arm_m=_f3(self.lever_arm_m),
            adaptive=self.adaptive_form if self.adaptive else "off",
            fading_b=float(self.fading_b),
            r_floor_pos_m2=float(self.r_floor_pos_m2),
            r_floor_vel_m2s2=float(self.r_floor_vel_m2s2),
            r_floor_rel=float(self.r_floor_rel),
            # "auto" is resolved per fixes (`for_velocity_fixes`); without them, as for a stated std
            r_floor_rel_vel=VELOCITY_FLOOR_REL if self.r_floor_rel_vel == "auto" else float(self.r_floor_rel_vel),
            r_floor_innov_vel=float(self.r_floor_innov_vel or 0.0),
            r_cap_rel=float(self.r_cap_rel),
            adaptive_warmup=int(self.adaptive_warmup),
            gate_chi2=float(self.gate_chi2),
            gate_reject_chi2=float(self.gate_reject_chi2),
            gate_recover_after=int(self.gate_recover_after),
            nis_reset=float(self.nis_reset),
            nis_window=int(self.nis_window),
            use_velocity=bool(self.use_velocity),
            heading_check=bool(self.heading_check),
            heading_check_min_rad=float(np.radians(self.heading_check_min_deg)),
            vel_std_assumed=bool(vel_std_assumed),
            zupt=bool(self.zupt),
            zupt_window_s=float(self.zupt_window_s),
            zupt_accel_std_mps2=float(self.zupt_accel_std_mps2 if self.zupt_accel_std_mps2 is not None else s.zupt_accel_std_mps2),
            zupt_gyro_rate_rad_s=float(self.zupt_gyro_rate_dps if self.zupt_gyro_rate_dps is not None else s.zupt_gyro_rate_dps) * DEG,
            zupt_accel_horizontal_mps2=float(self.zupt_accel_horizontal_mps2),
            zupt_speed_max_mps=float(self.zupt_speed_max_mps),
            zupt_min_duration_s=float(self.zupt_min_duration_s),
            zupt_vel_std_mps=float(self.zupt_vel_std_mps),
            zaru_rate_std_rad_s=float(self.zaru_rate_std_dps) * DEG,
            zupt_interval_s=float(self.zupt_interval_s),
            zaru=bool(self.zaru),
            nhc=bool(self.nhc),
            nhc_mounting_rpy_rad=_f3(np.radians(self.vehicle_rpy_deg)),
            nhc_std_mps=float(self.nhc_std_mps),
            nhc_min_speed_mps=float(self.nhc_min_speed_mps),
            nhc_max_yaw_rate_rad_s=float(self.nhc_max_yaw_rate_dps) * DEG,
            nhc_interval_s=float(self.nhc_interval_s),
            cov_interval_s=self.covariance_interval_s(smooth),
        )

    @staticmethod
    def from_dict(d: dict) -> "GinsConfig":
        """From a TOML/YAML table; an unknown key is an error naming it and the nearest key."""
        d = dict(d)
        known = {f.name for f in fields(GinsConfig)}
        for k in d:
            if k not in known:
                raise ConfigError(f"unknown GNSS/IMU config key {k!r}{nearest_key(k, known)}")
        return GinsConfig(**d)

    def __post_init__(self):
        # the Python API takes the TOML's spellings (imu = "bmi260" or a table, lists for
        # triples) and refuses a wrong type with a ConfigError naming the key
        self.imu = imu_spec(self.imu)
        for f in fields(self):
            if f.name == "imu":
                continue
            v, default = getattr(self, f.name), f.default
            if isinstance(default, tuple):
                try:
                    v = tuple(float(x) for x in v)
                except (TypeError, ValueError):
                    raise ConfigError(f"{f.name}: expected {len(default)} numbers, got {v!r}") from None
                if len(v) != len(default):
                    raise ConfigError(f"{f.name}: expected {len(default)} numbers, got {v!r}")
            elif f.name == "r_floor_innov_vel":
                number = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))
                if v is not None and not (number and 0.0 <= v < 1.0):
                    raise ConfigError(f"{f.name}: expected a fraction 0..1 of the innovation variance, got {v!r}")
                v = None if v is None else float(v)
            elif f.name == "r_floor_rel_vel":
                if isinstance(v, (bool, np.bool_)) or not (v == "auto" or (isinstance(v, (int, float, np.integer, np.floating)) and 0.0 <= v <= 1.0)):
                    raise ConfigError(f"{f.name}: expected a fraction 0..1 or \"auto\", got {v!r}")
                v = v if isinstance(v, str) else float(v)
            elif f.name in ("estimate_time_offset", "sensor_priors_from_data"):
                if v not in (True, False, "auto") or not isinstance(v, (bool, np.bool_, str)):
                    raise ConfigError(f"{f.name}: expected true, false or \"auto\", got {v!r}")
                v = v if isinstance(v, str) else bool(v)
            elif isinstance(default, bool):
                if not isinstance(v, (bool, np.bool_)):
                    raise ConfigError(f"{f.name}: expected true or false, got {v!r}")
                v = bool(v)
            elif isinstance(default, (int, float)) or (default is None and f.type in ("float | None", "Optional[float]")):
                if v is None and default is None:
                    pass
                elif isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
                    raise ConfigError(f"{f.name}: expected a number, got {v!r}")
                else:
                    v = type(default)(v) if default is not None else float(v)
                    if not np.isfinite(v):
                        raise ConfigError(f"{f.name}: expected a finite number, got {v!r}")
            elif isinstance(default, str) and not isinstance(v, str):
                raise ConfigError(f"{f.name}: expected a string, got {v!r}")
            object.__setattr__(self, f.name, v)

    def as_dict(self) -> dict:
        return asdict(self)


def _f3(v) -> list:
    return [float(x) for x in np.asarray(v, float).reshape(3)]
