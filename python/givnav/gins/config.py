"""GNSS/IMU filter configuration. Fields carry their datasheet unit in the name and are
converted to SI once, in `to_core()`."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np

from givnav.errors import ConfigError

G0 = 9.80665
DEG = np.pi / 180.0


@dataclass(frozen=True)
class ImuSpec:
    """IMU error figures as datasheets give them."""

    name: str
    gyro_arw_deg_per_sqrt_h: float
    accel_vrw_m_s_per_sqrt_h: float
    gyro_bias_deg_per_h: float
    accel_bias_mg: float
    gyro_scale_ppm: float
    accel_scale_ppm: float
    corr_time_h: float = 1.0

    @staticmethod
    def from_densities(name, gyro_dps_per_sqrt_hz, accel_ug_per_sqrt_hz, gyro_bias_dps, accel_bias_mg,
                       gyro_scale_pct, accel_scale_pct, corr_time_h=1.0) -> "ImuSpec":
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
        )


#: Bosch BMI260 (paper Table 1): 0.008 dps/sqrt(Hz), 160 ug/sqrt(Hz), zero bias 0.5 dps / 20 mg,
#: sensitivity error 0.4 %.
BMI260 = ImuSpec.from_densities("BMI260", 0.008, 160.0, 0.5, 20.0, 0.4, 0.4)
#: Analog Devices ADIS16465 as KF-GINS dataset 2 configures it (industrial MEMS).
ADIS16465 = ImuSpec("ADIS16465", 0.1, 0.1, 50.0, 50.0 * 1e-5 / G0 * 1e3, 1000.0, 1000.0, 1.0)
#: a tactical-grade IMU (1 deg/h class)
TACTICAL = ImuSpec("tactical", 0.05, 0.03, 1.0, 0.1, 100.0, 100.0, 1.0)
PRESETS = {s.name.lower(): s for s in (BMI260, ADIS16465, TACTICAL)}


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
    fading_b: float = 0.97  # eq. (11), paper range 0.9-0.999
    r_floor_pos_m2: float = 0.01
    r_floor_vel_m2s2: float = 1e-4
    #: the adaptive position variance never drops below this fraction of the fix's stated
    #: variance (a fix is not trusted beyond ~3x its stated accuracy)
    r_floor_rel: float = 0.1
    #: updates with the nominal R before the adaptive estimate starts (the first innovations
    #: reflect the initial state error, not the measurement noise)
    adaptive_warmup: int = 30
    gate_chi2: float = 16.27  # 3 dof, p = 0.999; 0 disables
    use_velocity: bool = True
    #: rotation of the sensor axes into the body FRD frame as roll, pitch, yaw [deg]
    mounting_rpy_deg: tuple = (0.0, 0.0, 0.0)

    def with_(self, **kw) -> "GinsConfig":
        return replace(self, **kw)

    def validate(self):
        if self.adaptive and not 0.0 < self.fading_b < 1.0:
            raise ConfigError(f"fading_b: expected a value in (0, 1) (paper: 0.9-0.999), got {self.fading_b}")
        for name in ("init_pos_std_m", "init_vel_std_mps", "init_att_std_deg", "lever_arm_m", "mounting_rpy_deg"):
            v = getattr(self, name)
            if len(v) != 3:
                raise ConfigError(f"{name}: expected 3 numbers, got {v!r}")

    def to_core(self) -> dict:
        """The SI dictionary the Rust filter reads (its keys name their units)."""
        self.validate()
        s = self.imu
        return {
            "arw_rad_per_sqrt_s": s.gyro_arw_deg_per_sqrt_h * DEG / 60.0,
            "vrw_mps_per_sqrt_s": s.accel_vrw_m_s_per_sqrt_h / 60.0,
            "gyro_bias_std_rad_s": s.gyro_bias_deg_per_h * DEG / 3600.0,
            "accel_bias_std_mps2": s.accel_bias_mg * 1e-3 * G0,
            "gyro_scale_std": s.gyro_scale_ppm * 1e-6,
            "accel_scale_std": s.accel_scale_ppm * 1e-6,
            "corr_time_s": s.corr_time_h * 3600.0,
            "init_pos_std_m": list(map(float, self.init_pos_std_m)),
            "init_vel_std_mps": list(map(float, self.init_vel_std_mps)),
            "init_att_std_rad": [float(v) * DEG for v in self.init_att_std_deg],
            "init_gyro_bias_rad_s": [float(v) * DEG / 3600.0 for v in self.init_gyro_bias_deg_per_h],
            "init_accel_bias_mps2": [float(v) * 1e-3 * G0 for v in self.init_accel_bias_mg],
            "lever_arm_m": list(map(float, self.lever_arm_m)),
            "adaptive": float(self.adaptive),
            "fading_b": float(self.fading_b),
            "r_floor_pos_m2": float(self.r_floor_pos_m2),
            "r_floor_vel_m2s2": float(self.r_floor_vel_m2s2),
            "r_floor_rel": float(self.r_floor_rel),
            "adaptive_warmup": float(self.adaptive_warmup),
            "gate_chi2": float(self.gate_chi2),
            "use_velocity": float(self.use_velocity),
        }

    @staticmethod
    def from_dict(d: dict) -> "GinsConfig":
        """From a TOML/YAML table; an unknown key is an error naming it."""
        d = dict(d)
        imu = d.pop("imu", "bmi260")
        known = set(GinsConfig.__dataclass_fields__)
        bad = set(d) - known
        if bad:
            raise ConfigError(f"unknown GNSS/IMU config key(s) {sorted(bad)}; known: {sorted(known)}")
        if isinstance(imu, str):
            if imu.lower() not in PRESETS:
                raise ConfigError(f"imu: unknown preset {imu!r}; choose from {sorted(PRESETS)} or give a table")
            imu = PRESETS[imu.lower()]
        elif isinstance(imu, dict):
            imu = ImuSpec(**{"name": "custom", **imu})
        return GinsConfig(imu=imu, **{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})

    def as_dict(self) -> dict:
        return asdict(self)
