"""Type stubs of givnav's Rust core (`rust/bindings/`). Everything is SI: metres, seconds,
radians; arrays are float64 (N, k) with the column layouts named by the *_COLUMNS tuples.
Checked against the built module by mypy's stubtest in CI."""

from os import PathLike
from typing import Any, Optional, final

import numpy as np
from numpy.typing import NDArray

_F64 = NDArray[np.float64]

__all__ = [
    'GivnavError',
    'FormatError',
    'ConfigError',
    'DataError',
    'NumericalError',
    'llh_to_ecef',
    'ecef_to_llh',
    'so3_exp',
    'so3_log',
    'euler_to_dcm',
    'dcm_to_euler',
    'normal_gravity',
    'radii',
    'OMEGA_E',
    'WGS84_A',
    'WGS84_F',
    'GinsCoreConfig',
    'GinsOutput',
    'GinsStream',
    'gins_run',
    'gins_run_many',
    'NAV_COLUMNS',
    'STD_COLUMNS',
    'SENSOR_COLUMNS',
    'UPDATE_COLUMNS',
    'UPDATE_KINDS',
    'UPDATE_STATUS',
    'ADAPTIVE_MODES',
    'format_table',
    'imu_from_truth',
    'PnpOutput',
    'PnpBatchOutput',
    'BaOutput',
    'bundle_adjust',
    'match_projected',
    'pnp_information',
    'pnp_refine',
    'pnp_refine_batch',
    'rs_frame_rotation',
    'PNP_STATUS',
    'VisualCoreConfig',
    'VisualOutput',
    'visual_run',
    'visual_fit',
    'VISUAL_IN_COLS',
    'VISUAL_FLAGS',
    'VISUAL_STATE',
    '__version__',
]

__version__: str

# --- the exception family (raised by the core and by the Python readers alike)
class GivnavError(Exception): ...
class FormatError(GivnavError): ...
class ConfigError(GivnavError): ...
class DataError(GivnavError): ...
class NumericalError(GivnavError): ...

# --- constants and layouts exported from Rust (never copied by hand)
WGS84_A: float
WGS84_F: float
OMEGA_E: float
ADAPTIVE_MODES: tuple[str, ...]
NAV_COLUMNS: tuple[str, ...]
STD_COLUMNS: tuple[str, ...]
SENSOR_COLUMNS: tuple[str, ...]
UPDATE_COLUMNS: tuple[str, ...]
UPDATE_KINDS: tuple[str, ...]
UPDATE_STATUS: tuple[str, ...]
PNP_STATUS: tuple[str, ...]
VISUAL_FLAGS: tuple[str, ...]
VISUAL_STATE: tuple[str, ...]
VISUAL_IN_COLS: int

# --- geodesy and rotations
def llh_to_ecef(llh: _F64) -> _F64: ...
def ecef_to_llh(ecef: _F64) -> _F64: ...
def so3_exp(phi: _F64) -> _F64: ...
def so3_log(r: _F64) -> _F64: ...
def euler_to_dcm(rpy: _F64) -> _F64: ...
def dcm_to_euler(c: _F64) -> _F64: ...
def normal_gravity(lat_rad: float, h_m: float) -> float: ...
def radii(lat_rad: float) -> tuple[float, float]: ...

# --- tools
def format_table(rows: _F64, decimals: list[int]) -> bytes: ...
def imu_from_truth(truth: _F64) -> _F64: ...

# --- the 21-state GNSS/INS filter
@final
class GinsCoreConfig:
    def __new__(
        cls,
        *,
        arw_rad_per_sqrt_s: float,
        vrw_mps_per_sqrt_s: float,
        gyro_bias_std_rad_s: float,
        accel_bias_std_mps2: float,
        gyro_scale_std: float,
        accel_scale_std: float,
        corr_time_s: float = 3600.0,
        init_pos_std_m: tuple[float, float, float] = ...,
        init_vel_std_mps: tuple[float, float, float] = ...,
        init_att_std_rad: tuple[float, float, float] = ...,
        init_gyro_bias_rad_s: tuple[float, float, float] = ...,
        init_accel_bias_mps2: tuple[float, float, float] = ...,
        init_gyro_bias_std_rad_s: float = 0.0,
        init_accel_bias_std_mps2: float = 0.0,
        lever_arm_m: tuple[float, float, float] = ...,
        adaptive: str = "residual",
        fading_b: float = 0.97,
        r_floor_pos_m2: float = 1e-4,
        r_floor_vel_m2s2: float = 1e-4,
        r_floor_rel: float = 0.1,
        r_floor_rel_vel: float = 0.1,
        r_floor_innov_vel: float = 0.0,
        r_cap_rel: float = 25.0,
        adaptive_warmup: int = 30,
        gate_chi2: float = 16.27,
        gate_reject_chi2: float = 162.7,
        gate_recover_after: int = 5,
        nis_reset: float = 0.0,
        nis_window: int = 20,
        use_velocity: bool = True,
        heading_check: bool = True,
        heading_check_min_rad: float = ...,  # pi / 4 (45 deg)
        vel_std_assumed: bool = False,
        zupt: bool = False,
        zupt_window_s: float = 0.5,
        zupt_accel_std_mps2: float = 0.3,
        zupt_gyro_rate_rad_s: float = 0.02,
        zupt_accel_horizontal_mps2: float = 0.2,
        zupt_speed_max_mps: float = 0.3,
        zupt_min_duration_s: float = 1.0,
        zupt_vel_std_mps: float = 0.02,
        zaru_rate_std_rad_s: float = 0.002,
        zupt_interval_s: float = 0.1,
        zaru: bool = True,
        nhc: bool = False,
        nhc_mounting_rpy_rad: tuple[float, float, float] = ...,
        nhc_std_mps: float = 0.1,
        nhc_min_speed_mps: float = 2.0,
        nhc_max_yaw_rate_rad_s: float = 0.5,
        nhc_interval_s: float = 0.1,
        cov_interval_s: float = 0.0,
    ) -> GinsCoreConfig: ...
    @property
    def adaptive(self) -> str: ...
    @property
    def gate_chi2(self) -> float: ...
    @property
    def nhc(self) -> bool: ...
    @property
    def zupt(self) -> bool: ...
    def as_dict(self) -> dict[str, Any]: ...

@final
class GinsOutput:
    """nav (N, len(NAV_COLUMNS)), std (N, 21), sensors (N, 12), updates (K, len(UPDATE_COLUMNS));
    the smoothed twins and the smoother's nodes when smoothing ran."""

    @property
    def nav(self) -> _F64: ...
    @property
    def std(self) -> _F64: ...
    @property
    def sensors(self) -> _F64: ...
    @property
    def updates(self) -> _F64: ...
    @property
    def smoothed_nav(self) -> Optional[_F64]: ...
    @property
    def smoothed_std(self) -> Optional[_F64]: ...
    @property
    def smoothed_sensors(self) -> Optional[_F64]: ...
    @property
    def node_nav(self) -> Optional[_F64]: ...
    @property
    def node_std(self) -> Optional[_F64]: ...
    @property
    def counters(self) -> dict[str, int]: ...

def gins_run(
    imu: _F64,
    gnss: _F64,
    gnss_vel: _F64,
    t0: float,
    init: list[float],
    config: GinsCoreConfig,
    output_stride: int = 1,
    heading_reset: Optional[tuple[float, float, float]] = None,
    smooth: bool = False,
    spill_dir: Optional[str | PathLike[str]] = None,
    max_nodes_in_memory: int = 4096,
    aided_vel: Optional[_F64] = None,
) -> GinsOutput: ...
def gins_run_many(
    imus: list[_F64],
    gnss: list[_F64],
    gnss_vel: list[_F64],
    t0s: list[float],
    inits: list[list[float]],
    configs: list[GinsCoreConfig],
    output_stride: int = 1,
    threads: Optional[int] = None,
    heading_resets: Optional[list[Optional[tuple[float, float, float]]]] = None,
) -> list[GinsOutput]: ...

@final
class GinsStream:
    def __new__(
        cls,
        t0: float,
        init: list[float],
        config: GinsCoreConfig,
        nominal_dt: Optional[float] = None,
        heading_reset: Optional[tuple[float, float, float]] = None,
    ) -> GinsStream: ...
    def push_imu(self, rows: _F64) -> _F64: ...
    def push_gnss(self, rows: _F64) -> None: ...
    def push_gnss_vel(self, rows: _F64) -> None: ...
    def push_aided_vel(self, rows: _F64) -> None: ...
    def state(self) -> dict[str, Any]: ...
    def take_updates(self) -> _F64: ...
    def counters(self) -> dict[str, int]: ...
    def record_for_smoothing(self, spill_dir: Optional[str | PathLike[str]] = None, max_nodes_in_memory: int = 4096) -> None: ...
    def smoothed_updates(self) -> tuple[_F64, _F64, _F64]: ...

# --- the visual AKF (eq. 12-13)
@final
class VisualCoreConfig:
    def __new__(
        cls,
        *,
        q_vel_psd_m2_s3: float = 0.0,
        init_vel_std_mps: float = 1e-3,
        nav_sigma_h_m: float = 3.0,
        nav_sigma_v_m: float = 9.0,
        nav_tau_s: float = 30.0,
        white_std_m: float = 0.3,
        adaptive: bool = True,
        fading_b: float = 0.97,
        r_floor_m2: float = 1e-4,
        gate_chi2: float = 0.0,
        smooth: bool = False,
        vo_var_scale: float = 1.0,
        yaw_walk_rad_per_sqrt_m: float = 0.0,
        scale_std: float = 0.0,
        heading_rate_std_rad_s: float = 0.0,
        heading_rate_rw_rad_s_sqrt_s: float = 0.0,
        heading_white_rad: float = 0.0,
        heading_offset_std_rad: float = 0.0,
    ) -> VisualCoreConfig: ...

@final
class VisualOutput:
    @property
    def fused(self) -> _F64: ...
    @property
    def state(self) -> _F64: ...
    @property
    def std(self) -> _F64: ...
    @property
    def flag(self) -> NDArray[np.uint8]: ...
    @property
    def nis(self) -> _F64: ...
    @property
    def r_diag(self) -> _F64: ...
    @property
    def fallbacks(self) -> int: ...
    @property
    def adapted(self) -> int: ...
    @property
    def not_identifiable(self) -> int: ...
    @property
    def resets(self) -> int: ...
    @property
    def neg2_log_likelihood(self) -> float: ...

def visual_run(rows: _F64, config: VisualCoreConfig) -> VisualOutput: ...
def visual_fit(
    rows: _F64,
    config: VisualCoreConfig,
    sigmas_m: list[float],
    taus_s: list[float],
    whites_m: list[float],
    vo_var_scales: list[float] = ...,
    yaw_walks_rad_per_sqrt_m: list[float] = ...,
) -> tuple[float, float, float, float, float, float, _F64]: ...

# --- Gauss-Newton PnP (eq. 1-6)
@final
class PnpOutput:
    @property
    def pose(self) -> _F64: ...
    @property
    def inliers(self) -> NDArray[np.bool_]: ...
    @property
    def n_inliers(self) -> int: ...
    @property
    def iterations(self) -> int: ...
    @property
    def rms_px(self) -> float: ...
    @property
    def status(self) -> int: ...
    @property
    def information(self) -> _F64: ...

@final
class PnpBatchOutput:
    @property
    def poses(self) -> _F64: ...
    @property
    def inliers(self) -> NDArray[np.bool_]: ...
    @property
    def n_inliers(self) -> NDArray[np.int64]: ...
    @property
    def status(self) -> NDArray[np.uint8]: ...
    @property
    def rms_px(self) -> _F64: ...
    @property
    def iterations(self) -> NDArray[np.int64]: ...

@final
class BaOutput:
    """A bundle-adjustment window's solution."""

    @property
    def poses(self) -> _F64: ...
    @property
    def points(self) -> _F64: ...
    @property
    def inliers(self) -> NDArray[np.bool_]: ...
    @property
    def initial_cost(self) -> float: ...
    @property
    def robust_cost(self) -> float: ...
    @property
    def final_chi2(self) -> float: ...
    @property
    def dof(self) -> int: ...
    @property
    def iterations(self) -> int: ...
    @property
    def covariance(self) -> Optional[_F64]: ...

def bundle_adjust(
    poses: _F64,
    fixed: NDArray[np.bool_],
    points: _F64,
    obs_index: NDArray[np.int64],
    obs: _F64,
    inv_sigma2: _F64,
    k: list[float],
    bf: float = 40.0,
    iterations: int = 5,
    rounds: int = 2,
    chi2_mono: float = 5.991,
    chi2_stereo: float = 7.815,
    dense: bool = False,
    inv_sigma2_d: Optional[_F64] = None,
) -> BaOutput:
    """Windowed bundle adjustment: poses (K,4,4) T_cw, fixed (K,), points (P,3) [m],
    obs_index (M,2) [keyframe, point], obs (M,3) [u, v, u_r] px (u_r NaN = monocular),
    inv_sigma2 (M,) of the pixel, inv_sigma2_d (M,) of the disparity row (NaN or None: the
    pixel's). LM with the points eliminated by the Schur complement (faer Cholesky)."""
    ...

def match_projected(
    proj_uv: _F64,
    map_desc: NDArray[np.uint8],
    feat_uv: _F64,
    feat_desc: NDArray[np.uint8],
    radius_px: float,
    max_hamming: int = 50,
    ratio: float = 0.9,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int32]]:
    """Guided ORB matching: each projected map point (N, 2) px against the features within
    radius_px; Hamming distance on 32-byte descriptors with the ratio test, one-to-one.
    Returns (map index, feature index, distance)."""
    ...
def pnp_information(points: _F64, k: list[float], pose: _F64, weights: Optional[_F64] = None) -> _F64:
    """The 6x6 information J^T W J (rotation last) of pose (4,4) T_cw from world points (N,3)
    [m] with weights (N,) 1/sigma^2 [px^-2] (None: all 1); DataError on bad input."""
    ...
def pnp_refine(
    points: _F64,
    pixels: _F64,
    k: list[float],
    pose: _F64,
    weights: Optional[_F64] = None,
    max_iterations: int = 10,
    rounds: int = 3,
    chi2_outlier: float = 9.21,
    huber_delta: Optional[float] = None,
    min_inliers: int = 6,
    step_tolerance: float = 1e-5,
) -> PnpOutput: ...
def rs_frame_rotation(
    points: _F64,
    pixels: _F64,
    frac: _F64,
    weights: _F64,
    k: list[float],
    pose: _F64,
    prior: tuple[float, float, float] | list[float],
    prior_sigma: float,
    iterations: int = 3,
    chi2_huber: float = 5.991,
) -> Optional[tuple[_F64, _F64, Optional[_F64]]]:
    """A frame's rolling-shutter rotation theta [rad] and T_cw refined beside it (nine-parameter
    Gauss-Newton PnP under the prior N(prior, prior_sigma^2)), and what the frame alone says of
    theta (or None); None when not determined."""
    ...
def pnp_refine_batch(
    points: _F64,
    pixels: _F64,
    offsets: list[int],
    k: list[float],
    poses: _F64,
    weights: Optional[_F64] = None,
    max_iterations: int = 10,
    rounds: int = 3,
    chi2_outlier: float = 9.21,
    huber_delta: Optional[float] = None,
    min_inliers: int = 6,
    step_tolerance: float = 1e-5,
    threads: Optional[int] = None,
) -> PnpBatchOutput: ...
