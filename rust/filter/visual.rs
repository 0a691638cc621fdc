//! The second adaptive filter (paper eq. 12-13): fuses integrated-navigation positions with
//! visual-odometry positions already aligned to ENU.
//!
//! State (eq. 12): the VO position error dr_vis and its rate dv_vis, augmented with the
//! navigation's own slowly varying error dr_nav and its constant error b_nav over the VO
//! segment, the VO's heading and scale errors and its error dr_pin where the alignment pins it.
//! Observation (eq. 13):
//! z = r_vis - r_nav = dr_vis - dr_nav - b_nav + v, v white with R (adapted as in eq. 10-11).
//!
//! * dr_vis starts at the alignment's uncertainty and walks with the VO's own covariance: the
//!   increments of its chained Gauss-Newton covariance between epochs are the process noise,
//!   so the fused result leans on VO exactly as far as VO says it can be trusted.
//! * dr_nav is first-order Gauss-Markov (std sigma_h / sigma_v, correlation time tau): GNSS
//!   errors (multipath, NLOS) and a GNSS/IMU filter's memory last tens of seconds, and a filter
//!   that took them for white noise would average them away far too confidently.
//! * dpsi_vis and ds_vis are the aligned VO's heading and scale errors: each VO step Δr adds
//!   dpsi_vis × Δr + ds_vis Δr to dr_vis (drift per distance and per angle, which a random walk
//!   in position cannot follow: a heading error makes the error grow in proportion to the
//!   distance walked). Both start at the alignment's uncertainty -- its yaw std, and the scale
//!   std given -- correlated with dr_vis through the segment start's offset from the point the
//!   alignment pins (its centroid); dpsi_vis walks per metre travelled (the VO's heading drift).
//! * dr_pin is the aligned VO's error where its alignment pins it. The alignment fits the whole
//!   segment, so it knows the VO's error about the segment's mean, not at its start: given the
//!   VO walk's variance still to come before the epoch where it is half done (an input column,
//!   0 where the caller pins the start), dr_vis - dr_pin runs as a Brownian bridge towards 0
//!   up to that epoch, shrinking by the ratio of what remains, and walks on after it.
//! * dw_vis and c_head (issue #26 item 2, opt-in): the VO's heading drifts at a rate dw_vis
//!   (a random constant with a random walk) and is measured against the navigation's heading:
//!   z = dpsi_vis + c_head - dpsi_nav, the camera's attitude against the body's, relative to
//!   the segment's first epoch (c_head the offset that leaves: the camera's mounting need not be
//!   known). dpsi_nav, the navigation's heading error, is a state: first-order Gauss-Markov with
//!   the navigation's own heading std and the correlation time of its position error (taken as
//!   white, a smooth heading error would read as VO drift). The alignment pins the heading where its
//!   fit does (an input: the start's heading and position per unit rate), so a drifting VO was
//!   off at its start by the rate times that time. The steps are turned by the estimated
//!   heading exactly (an extended filter), not by its small-angle form.
//! * b_nav is a random constant per VO segment. Over a segment the offset between the aligned
//!   VO and the navigation is either the alignment's error or a bias of the navigation, and no
//!   innovation can tell which; a filter without b_nav gives all of it to the VO (a
//!   Gauss-Markov error averages out over many correlation times), i.e. keeps the
//!   navigation's bias. Its prior variance is an input: the caller's estimate.
//!
//! `fit` chooses sigma, tau and the white R by maximum likelihood over a grid, from the data
//! alone. The fused position is r_vis - dr_vis; an RTS pass smooths for batch reprocessing.

use super::adaptive::AdaptiveR;
use super::config::AdaptiveMode;
use crate::error::{config_err, data_err, ensure_finite, ensure_increasing, CoreError, CoreResult};
use nalgebra::{DMatrix, Matrix3, SMatrix, SVector, Vector3};

/// state size: dr_vis, dv_vis, dr_nav, b_nav (3 each), dpsi_vis, ds_vis, dr_pin (3),
/// dw_vis, c_head, dr_head (3), dpsi_nav
pub const NX: usize = 23;
/// index of the VO's heading error dpsi_vis [rad] and scale error ds_vis in the state
pub const YAW: usize = 12;
pub const SCALE: usize = 13;
/// first index of dr_pin: the aligned VO's error at the point of the segment its alignment
/// pins (where the VO walk's remaining variance to the pin reaches zero)
pub const PIN: usize = 14;
/// the VO's heading-rate error dw_vis [rad/s] (dpsi_vis grows by it) and the constant offset
/// c_head [rad] between the VO camera's heading and the navigation body's over a segment (the
/// camera's mounting, as the segment's first heading measurement left it unknown)
pub const RATE: usize = 17;
pub const HOFF: usize = 18;
/// first index of dr_head: the part of dr_vis the VO's heading and scale errors have turned
/// and stretched into it (the rest is the VO's walk, which its alignment pins)
pub const HEAD: usize = 19;
/// the navigation's heading error dpsi_nav [rad]: first-order Gauss-Markov, its std the
/// navigation's own heading std, its correlation time the navigation error's (nav_tau)
pub const NAVH: usize = 22;
/// the state without the heading states (dpsi_vis and ds_vis stay, held at zero): a run
/// without them is done in this smaller state, at (17/23)^3 of the arithmetic
const NX_PLAIN: usize = 17;
type M<const N: usize> = SMatrix<f64, N, N>;
type V<const N: usize> = SVector<f64, N>;

#[derive(Clone, Debug)]
pub struct VisualConfig {
    /// PSD of the white acceleration driving the VO velocity error dv_vis [m^2/s^3]
    pub q_vel_psd: f64,
    /// std of the initial VO velocity error [m/s]
    pub init_vel_std: f64,
    /// std of the navigation's correlated error, horizontal and vertical [m]
    pub nav_sigma_h: f64,
    pub nav_sigma_v: f64,
    /// its correlation time [s]
    pub nav_tau: f64,
    /// nominal white observation noise [m] (the R of eq. 13)
    pub white_std: f64,
    pub adaptive: bool,
    pub fading_b: f64,
    /// smallest adaptive variance [m^2]
    pub r_floor: f64,
    /// chi-square gate on the NIS (3 dof); 0 disables
    pub gate_chi2: f64,
    /// follow the forward filter by a Rauch-Tung-Striebel backward pass
    pub smooth: bool,
    /// the VO's variance increments are multiplied by this (1: as the VO reports them)
    pub vo_var_scale: f64,
    /// random walk of the VO's heading error per sqrt(metre) travelled [rad/sqrt(m)]
    pub yaw_walk: f64,
    /// std of the aligned VO's scale error at a segment start (0: no scale error)
    pub scale_std: f64,
    /// prior std of the VO's heading-rate error dw_vis at a segment start [rad/s] (0: no rate state)
    pub heading_rate_std: f64,
    /// its random walk [rad/s/sqrt(s)]
    pub heading_rate_rw: f64,
    /// white noise of a heading measurement beyond the navigation's heading variance [rad]
    pub heading_white: f64,
    /// std of c_head where the camera's mounting is known (the heading measurement then taken
    /// against it, not against the segment's first difference) [rad]; 0: unknown mounting
    pub heading_offset_std: f64,
}

impl VisualConfig {
    pub fn validate(&self) -> CoreResult<()> {
        for (name, v) in [("q_vel_psd", self.q_vel_psd), ("init_vel_std", self.init_vel_std), ("nav_sigma_h", self.nav_sigma_h),
                          ("nav_sigma_v", self.nav_sigma_v), ("white_std", self.white_std), ("r_floor", self.r_floor),
                          ("vo_var_scale", self.vo_var_scale),
                          ("yaw_walk", self.yaw_walk), ("scale_std", self.scale_std),
                          ("heading_rate_std", self.heading_rate_std), ("heading_rate_rw", self.heading_rate_rw),
                          ("heading_white", self.heading_white), ("heading_offset_std", self.heading_offset_std)] {
            if !(v.is_finite() && v >= 0.0) {
                return config_err(format!("visual filter: {name} must be finite and >= 0, got {v}"));
            }
        }
        if !(self.nav_tau.is_finite() && self.nav_tau > 0.0) {
            return config_err(format!("visual filter: nav_tau must be > 0 s, got {}", self.nav_tau));
        }
        if self.adaptive && !(self.fading_b > 0.0 && self.fading_b < 1.0) {
            return config_err(format!("visual filter: fading_b must be in (0, 1), got {}", self.fading_b));
        }
        if !(self.gate_chi2 >= 0.0) {
            return config_err("visual filter: gate_chi2 >= 0 expected");
        }
        Ok(())
    }
}

/// Input columns: t, segment id, has_vis (0/1), r_vis ENU (3), r_nav ENU (3), nav std ENU (3),
/// VO variance increment since the previous row ENU (3) [m^2], initial VO error variance at a
/// segment start ENU (3) [m^2], prior variance of the navigation's constant error over the
/// segment ENU (3) [m^2], variance of the VO's heading error at a segment start [rad^2], the
/// segment start's offset from the point its alignment pins (E, N) [m], the VO walk's variance
/// still to accumulate before the epoch its alignment pins ENU (3) [m^2; 0 from that epoch on,
/// and everywhere when the alignment is taken to pin the segment start], the heading measurement
/// [rad]: the aligned VO camera's heading minus the navigation body's, less the segment's first
/// such difference (z = dpsi_vis + c_head - dpsi_nav), and its variance [rad^2]: the
/// navigation's heading variance (0: no heading measurement on the row), and, per segment, the
/// time from its start to the epoch its alignment pins [s] and the VO position error a unit
/// heading-rate error leaves at the start relative to that epoch (E, N) [m per rad/s]: the
/// alignment pins the VO's heading there, so a drifting heading was off at the start by the
/// rate times that time, and the start's position by the turned steps in between.
pub const IN_COLS: usize = 32;

pub const NO_VIS: u8 = 0;
pub const ACCEPTED: u8 = 1;
pub const REJECTED: u8 = 2;

#[derive(Default, Debug, Clone)]
pub struct VisualOutput {
    /// fused ENU position per row (the navigation position where there is no VO)
    pub fused: Vec<f64>,
    /// posterior state per row (NX entries: dr_vis, dv_vis, dr_nav, b_nav, dpsi_vis, ds_vis, dr_pin, dw_vis, c_head, dr_head, dpsi_nav)
    pub state: Vec<f64>,
    /// posterior std of the state per row
    pub std: Vec<f64>,
    /// per row: NO_VIS / ACCEPTED / REJECTED
    pub flag: Vec<u8>,
    pub nis: Vec<f64>,
    /// diagonal of the R used per row [m^2]
    pub r_diag: Vec<f64>,
    pub fallbacks: usize,
    /// updates whose R was adapted (eq. 10-11), and updates where the prediction's variance
    /// H P H^T exceeded the nominal R, so that the innovations could not measure R and the
    /// nominal one was kept
    pub adapted: usize,
    pub not_identifiable: usize,
    pub resets: usize,
    /// -2 log-likelihood of the innovations (horizontal), for `fit`
    pub neg2_log_likelihood: f64,
}

fn check(rows: &[f64]) -> CoreResult<()> {
    if rows.len() % IN_COLS != 0 {
        return data_err(format!("visual fusion input: expected {IN_COLS} columns"));
    }
    ensure_finite("visual fusion input", rows, IN_COLS)?;
    let t: Vec<f64> = rows.chunks_exact(IN_COLS).map(|r| r[0]).collect();
    ensure_increasing("visual fusion input", &t)?;
    for (i, r) in rows.chunks_exact(IN_COLS).enumerate() {
        if r[12..22].iter().chain(&r[24..27]).chain(&r[28..29]).any(|v| *v < 0.0) {
            return data_err(format!("visual fusion input: negative variance in row {i}"));
        }
    }
    Ok(())
}

/// `step`: the VO's own ENU displacement since the row before [m]; `heading`: dpsi_vis and
/// ds_vis are modelled (otherwise they stay zero and apart, and the filter is the 12-state one).
///
/// Returns (F, Q, u): the state moves as x' = F x + u. A heading error turns each VO step and a
/// scale error stretches it: the true step is R(-dpsi) v / (1 + ds) for the VO's step v, so the
/// VO's error grows by v - R(-dpsi) v / (1 + ds). That is exact in the estimate `x` (u carries
/// what F's linearisation about it leaves out): the aligned VO's heading error reaches tens of
/// degrees on a long walk, where the small-angle increment dpsi z x v is off by 1 - cos(dpsi)
/// of every step (17 % at 35 deg).
#[allow(clippy::too_many_arguments)]
fn transition<const N: usize>(dt: f64, cfg: &VisualConfig, vo_inc: &Vector3<f64>, step: &Vector3<f64>, heading: bool,
                              to_pin: (&Vector3<f64>, &Vector3<f64>), x: &V<N>, head_var: f64) -> (M<N>, M<N>, Vector3<f64>) {
    // the heading states exist (N == NX) exactly where `heading` is set
    let heading = heading && N == NX;
    let mut f = M::<N>::identity();
    let mut q = M::<N>::zeros();
    let mut u = Vector3::zeros();
    if heading {
        let (psi, ds) = (x[YAW], x[SCALE]);
        let k = 1.0 / (1.0 + ds).max(0.1);
        let (c, sn) = (psi.cos(), psi.sin());
        // R(-psi) v and its derivative in psi
        let back = Vector3::new(c * step.x + sn * step.y, -sn * step.x + c * step.y, step.z);
        let d_psi = Vector3::new(sn * step.x - c * step.y, c * step.x + sn * step.y, 0.0) * k;
        let d_ds = back * (k * k);
        let inc = step - back * k;
        for i in 0..3 {
            for row in [i, HEAD + i] {
                f[(row, YAW)] = d_psi[i];
                f[(row, SCALE)] = d_ds[i];
            }
        }
        u = inc - d_psi * psi - d_ds * ds;
        q[(YAW, YAW)] = cfg.yaw_walk * cfg.yaw_walk * step.xy().norm();
        // a heading-rate error turns the VO by dw dt; its random walk integrates into the heading
        f[(YAW, RATE)] = dt;
        let qw = cfg.heading_rate_rw * cfg.heading_rate_rw;
        q[(RATE, RATE)] = qw * dt;
        q[(YAW, RATE)] = qw * dt * dt / 2.0;
        q[(RATE, YAW)] = qw * dt * dt / 2.0;
        q[(YAW, YAW)] += qw * dt.powi(3) / 3.0;
    }
    let a = (-dt / cfg.nav_tau).exp();
    if heading && head_var > 0.0 {
        // the navigation's heading error lasts as long as its position error does
        f[(NAVH, NAVH)] = a;
        q[(NAVH, NAVH)] = head_var * (1.0 - a * a);
    }
    let qv = cfg.q_vel_psd;
    let sig = [cfg.nav_sigma_h, cfg.nav_sigma_h, cfg.nav_sigma_v];
    for i in 0..3 {
        f[(i, i + 3)] = dt;
        f[(i + 6, i + 6)] = a;
        // constant-velocity error driven by white acceleration, plus the VO's own random walk
        let (before, now) = (to_pin.0[i], to_pin.1[i]);
        let walk = if before > 0.0 {
            // before the pinned epoch the walk runs backwards from the pin: the walk's part of
            // dr_vis (dr_vis - dr_head) less dr_pin is a Brownian bridge in the walk's variance,
            // shrinking by now/before towards the pin; the heading's part is not the walk's
            let rho = (now / before).clamp(0.0, 1.0);
            f[(i, i)] = rho;
            f[(i, PIN + i)] = 1.0 - rho;
            if heading {
                f[(i, HEAD + i)] = 1.0 - rho;
            }
            cfg.vo_var_scale * now * (before - now).max(0.0) / before
        } else {
            cfg.vo_var_scale * vo_inc[i]
        };
        q[(i, i)] = qv * dt.powi(3) / 3.0 + walk;
        q[(i, i + 3)] = qv * dt * dt / 2.0;
        q[(i + 3, i)] = qv * dt * dt / 2.0;
        q[(i + 3, i + 3)] = qv * dt;
        q[(i + 6, i + 6)] = sig[i] * sig[i] * (1.0 - a * a);
    }
    (f, q, u)
}

/// The state's covariance at a segment start: the alignment pins the VO at `offset` (E, N)
/// from the start, so a heading or scale error of the alignment is an error of the start too
/// (dr_vis = dt + J [dpsi, ds], J = [-off_n, off_e; off_e, off_n] with off = start - pin).
/// `head_var`: the first heading measurement's variance, the offset c_head's prior (the
/// measurement is taken relative to it, so c_head is minus the heading errors there).
/// `rate_pin` (T [s], g (E, N) [m s/rad]): with a heading-rate error w the alignment's heading
/// error a holds at the pinned epoch, T after the start, so the start's is a - w T and its
/// position error carries w g on top of a's (dr_vis = ... + J [a, ds] + g w).
#[allow(clippy::too_many_arguments)]
fn start_cov<const N: usize>(cfg: &VisualConfig, init_var: &Vector3<f64>, bias_var: &Vector3<f64>, yaw_var: f64,
                             offset: (f64, f64), to_pin: &Vector3<f64>, head_var: f64, rate_pin: (f64, f64, f64)) -> M<N> {
    // the state as a linear map of independent sources (P = L D L^T): the alignment's error e
    // at the pinned epoch, the VO walk back from it to the start, the navigation's errors, the
    // alignment's heading a and scale s about its pin, the VO's heading rate w, the mounting's
    // calibration error and the navigation's heading error at the first heading measurement
    const NS: usize = 23;
    let mut l = SMatrix::<f64, N, NS>::zeros();
    let mut d = SVector::<f64, NS>::zeros();
    let sig = [cfg.nav_sigma_h, cfg.nav_sigma_h, cfg.nav_sigma_v];
    for i in 0..3 {
        d[i] = init_var[i].max(1e-8);
        l[(i, i)] = 1.0;
        if to_pin[i] > 0.0 {
            // the alignment's variance is the pinned epoch's; the start is the walk back from it
            l[(PIN + i, i)] = 1.0;
            d[3 + i] = cfg.vo_var_scale * to_pin[i];
            l[(i, 3 + i)] = 1.0;
        } else {
            d[6 + i] = 1e-8;
            l[(PIN + i, 6 + i)] = 1.0;
        }
        d[9 + i] = cfg.init_vel_std.powi(2).max(1e-12);
        l[(3 + i, 9 + i)] = 1.0;
        d[12 + i] = (sig[i] * sig[i]).max(1e-8);
        l[(6 + i, 12 + i)] = 1.0;
        d[15 + i] = bias_var[i].max(1e-8);
        l[(9 + i, 15 + i)] = 1.0;
    }
    let (sa, ss, sw, sn) = (18, 19, 20, 21);
    d[sa] = yaw_var.max(1e-12);
    d[ss] = (cfg.scale_std * cfg.scale_std).max(1e-12);
    d[sw] = (cfg.heading_rate_std * cfg.heading_rate_std).max(1e-16);
    l[(YAW, sa)] = 1.0;
    l[(SCALE, ss)] = 1.0;
    let full = N == NX; // the heading states dw_vis, c_head, dr_head, dpsi_nav exist
    if full {
        l[(RATE, sw)] = 1.0;
    }
    // the alignment pins the VO at `offset` (E, N) from the start, so its heading or scale
    // error is an error of the start too (J = [-off_n, off_e; off_e, off_n], off = start - pin);
    // with a rate w the heading held at the pinned epoch, T after the start: a - w T there, and
    // the turned steps in between leave w g. Both are the heading's part dr_head of dr_vis
    let (oe, on) = offset;
    let j = [[-on, oe], [oe, on]];
    let (tp, g) = (rate_pin.0, [rate_pin.1, rate_pin.2]);
    l[(YAW, sw)] = -tp;
    for a in 0..2 {
        let rows: &[usize] = if full { &[a, HEAD + a] } else { &[a] };
        for &row in rows {
            l[(row, sa)] = j[a][0];
            l[(row, ss)] = j[a][1];
            l[(row, sw)] = g[a];
        }
    }
    // the navigation's heading error at the first measurement (source sh), and c_head: with
    // the measurement relative to that epoch, c_head = -(dpsi_vis - dpsi_nav) there; with a
    // known mounting, its calibration error alone (source sn)
    let sh = 22;
    if !full {
        // no heading states: nothing more to place
    } else if head_var <= 0.0 {
        d[sn] = 1e-12; // no heading measurement: c_head is never observed and stays apart
        l[(HOFF, sn)] = 1.0;
    } else {
        d[sh] = head_var;
        l[(NAVH, sh)] = 1.0;
        if cfg.heading_offset_std > 0.0 {
            d[sn] = cfg.heading_offset_std * cfg.heading_offset_std;
            l[(HOFF, sn)] = 1.0;
        } else {
            l[(HOFF, sh)] = 1.0;
            l[(HOFF, sa)] = -1.0;
            l[(HOFF, sw)] = tp;
        }
    }
    let ld = l * SMatrix::<f64, NS, NS>::from_diagonal(&d);
    let p = ld * l.transpose();
    0.5 * (p + p.transpose())
}

pub fn run(cfg: &VisualConfig, rows: &[f64]) -> CoreResult<VisualOutput> {
    cfg.validate()?;
    check(rows)?;
    Ok(run_dispatched(cfg, rows, heading_states(cfg, rows)))
}

/// The VO's heading and scale errors are modelled (a heading walk, a scale prior, the
/// alignment's yaw std or a heading measurement on some row): the run needs the heading states.
fn heading_states(cfg: &VisualConfig, rows: &[f64]) -> bool {
    cfg.yaw_walk > 0.0 || cfg.scale_std > 0.0 || rows.chunks_exact(IN_COLS).any(|r| r[21] > 0.0 || r[28] > 0.0)
}

fn run_dispatched(cfg: &VisualConfig, rows: &[f64], heading: bool) -> VisualOutput {
    if heading {
        run_checked::<NX>(cfg, rows, true)
    } else {
        run_checked::<NX_PLAIN>(cfg, rows, false)
    }
}

struct Hist<const N: usize> {
    x_pred: V<N>,
    p_pred: M<N>,
    x: V<N>,
    p: M<N>,
    f: M<N>,
    /// the row starts a segment (no transition from the row before)
    start: bool,
}

fn run_checked<const N: usize>(cfg: &VisualConfig, rows: &[f64], heading: bool) -> VisualOutput {
    let n = rows.len() / IN_COLS;
    let mut out = VisualOutput {
        fused: Vec::with_capacity(3 * n),
        state: Vec::with_capacity(NX * n),
        std: Vec::with_capacity(NX * n),
        flag: Vec::with_capacity(n),
        nis: Vec::with_capacity(n),
        r_diag: Vec::with_capacity(3 * n),
        ..Default::default()
    };
    let mut x = V::<N>::zeros();
    let mut p = M::<N>::zeros();
    let mode = if cfg.adaptive { AdaptiveMode::Innovation } else { AdaptiveMode::Off };
    let mut ar = AdaptiveR::<3>::new(mode, cfg.fading_b, cfg.r_floor).with_relative_floor(0.1);
    let mut last_t = f64::NAN;
    let mut last_vis = Vector3::zeros();
    let mut last_pin = Vector3::zeros();
    let mut h_head = SMatrix::<f64, 1, N>::zeros();
    if heading {
        h_head[YAW] = 1.0;
        h_head[HOFF] = 1.0;
        h_head[NAVH] = -1.0;
    }
    let mut segment = f64::NAN;
    let mut started = false;
    let mut hist: Vec<Hist<N>> = if cfg.smooth { Vec::with_capacity(n) } else { Vec::new() };
    let mut h = SMatrix::<f64, 3, N>::zeros();
    for i in 0..3 {
        h[(i, i)] = 1.0;
        h[(i, i + 6)] = -1.0;
        h[(i, i + 9)] = -1.0;
    }
    let r_nom = Matrix3::identity() * (cfg.white_std * cfg.white_std).max(cfg.r_floor);
    for r in rows.chunks_exact(IN_COLS) {
        let (ti, seg, has_vis) = (r[0], r[1], r[2] != 0.0);
        let vis = Vector3::new(r[3], r[4], r[5]);
        let nav = Vector3::new(r[6], r[7], r[8]);
        let vo_inc = Vector3::new(r[12], r[13], r[14]);
        let init_var = Vector3::new(r[15], r[16], r[17]);
        let bias_var = Vector3::new(r[18], r[19], r[20]);
        let (yaw_var, offset) = (r[21], (r[22], r[23]));
        let to_pin = Vector3::new(r[24], r[25], r[26]);
        let (z_head, head_var, rate_pin) = (r[27], r[28], (r[29], r[30], r[31]));
        let mut start = false;
        if has_vis && (!started || seg != segment) {
            // a new VO segment (first, or re-aligned after loss): its error starts afresh at the
            // alignment's uncertainty, and the navigation's constant error relative to it at
            // its prior; the navigation's correlated error keeps its state
            if started {
                out.resets += 1;
            }
            let nav_err = x.fixed_rows::<3>(6).into_owned();
            let p_nav = p.fixed_view::<3, 3>(6, 6).into_owned();
            x = V::<N>::zeros();
            p = start_cov(cfg, &init_var, &bias_var, yaw_var, offset, &to_pin, head_var, rate_pin);
            if started {
                x.fixed_rows_mut::<3>(6).copy_from(&nav_err);
                p.fixed_view_mut::<3, 3>(6, 6).copy_from(&p_nav);
            }
            segment = seg;
            started = true;
            last_t = ti;
            last_vis = vis;
            last_pin = to_pin;
            start = true;
        } else if started {
            let dt = ti - last_t;
            // the VO's own step since its last row (none across rows without VO)
            let step = if has_vis { vis - last_vis } else { Vector3::zeros() };
            if has_vis {
                last_vis = vis;
            }
            // rows without VO do not move along the walk towards the pin
            let pin_now = if has_vis { to_pin } else { last_pin };
            let (f, q, u) = transition(dt, cfg, &vo_inc, &step, heading, (&last_pin, &pin_now), &x, head_var);
            last_pin = pin_now;
            x = f * x;
            for i in 0..3 {
                x[i] += u[i];
                if heading {
                    x[HEAD + i] += u[i];
                }
            }
            p = f * p * f.transpose() + q;
            last_t = ti;
            if cfg.smooth {
                hist.push(Hist { x_pred: x, p_pred: p, x, p, f, start: false });
            }
        }
        if start && cfg.smooth {
            hist.push(Hist { x_pred: x, p_pred: p, x, p, f: M::<N>::identity(), start: true });
        }
        if !has_vis || !started {
            if cfg.smooth && !started {
                hist.push(Hist { x_pred: x, p_pred: p, x, p, f: M::<N>::identity(), start: true });
            }
            push(&mut out, &x, &p, vis, nav, false, NO_VIS, f64::NAN, &Vector3::from_element(f64::NAN));
            continue;
        }
        let z = (vis - nav) - h * x; // innovation of eq. (13)
        let hph = h * p * h.transpose();
        let s_nom = hph + r_nom;
        let nis = s_nom.cholesky().map(|c| z.dot(&c.solve(&z))).unwrap_or(f64::INFINITY);
        if cfg.gate_chi2 > 0.0 && nis > cfg.gate_chi2 {
            push(&mut out, &x, &p, vis, nav, true, REJECTED, nis, &r_nom.diagonal());
            continue;
        }
        let before = ar.fallbacks;
        let r_use = ar.before_update(&z, &hph, &r_nom); // eq. (10)-(11)
        out.fallbacks += ar.fallbacks - before;
        let s = hph + r_use;
        let Some(sc) = s.cholesky() else {
            push(&mut out, &x, &p, vis, nav, true, REJECTED, nis, &r_use.diagonal());
            continue;
        };
        // -2 log L of the horizontal innovation (the vertical one is poorly modelled by VO)
        let s2 = s.fixed_view::<2, 2>(0, 0).into_owned();
        if let Some(c2) = s2.cholesky() {
            let z2 = z.fixed_rows::<2>(0).into_owned();
            out.neg2_log_likelihood += z2.dot(&c2.solve(&z2)) + s2.determinant().ln();
        }
        let pht = p * h.transpose();
        let k = (sc.solve(&pht.transpose())).transpose();
        x += k * z;
        let ikh = M::<N>::identity() - k * h;
        p = ikh * p * ikh.transpose() + k * r_use * k.transpose();
        p = 0.5 * (p + p.transpose());
        if heading && head_var > 0.0 && (!start || cfg.heading_offset_std > 0.0) {
            // the VO's heading against the navigation's: z = dpsi_vis + c_head - dpsi_nav, the
            // navigation's heading error white with its own variance
            let r_h = cfg.heading_white * cfg.heading_white;
            let nu = z_head - (x[YAW] + x[HOFF] - x[NAVH]);
            let pht = p * h_head.transpose();
            let s_h = (h_head * pht)[0] + r_h;
            if s_h > 0.0 {
                // the heading innovations score the model too: a navigation model that bends
                // the VO's heading away from the measured one is less likely
                out.neg2_log_likelihood += nu * nu / s_h + s_h.ln();
                let k = pht / s_h;
                x += k * nu;
                let ikh = M::<N>::identity() - k * h_head;
                p = ikh * p * ikh.transpose() + k * k.transpose() * r_h;
                p = 0.5 * (p + p.transpose());
            }
        }
        if cfg.smooth {
            if let Some(last) = hist.last_mut() {
                last.x = x;
                last.p = p;
            }
        }
        push(&mut out, &x, &p, vis, nav, true, ACCEPTED, nis, &r_use.diagonal());
    }
    out.adapted = ar.adapted;
    out.not_identifiable = ar.not_identifiable;
    if cfg.smooth {
        smooth_backward(&hist, rows, &mut out);
    }
    out
}

/// Rauch-Tung-Striebel: x_s(k) = x_f(k) + C (x_s(k+1) - x_p(k+1)), C = P_f(k) F^T P_p(k+1)^-1,
/// within each VO segment (a segment start has no transition from the row before).
fn smooth_backward<const N: usize>(hist: &[Hist<N>], rows: &[f64], out: &mut VisualOutput) {
    let n = hist.len();
    if n == 0 {
        return;
    }
    let mut xs = hist[n - 1].x;
    let mut ps = hist[n - 1].p;
    write_row(out, rows, n - 1, &xs, &ps);
    for k in (0..n - 1).rev() {
        let cur = &hist[k];
        let next = &hist[k + 1];
        if next.start {
            xs = cur.x;
            ps = cur.p;
        } else {
            let c = cur.p * next.f.transpose() * pseudo_inverse(&next.p_pred);
            xs = cur.x + c * (xs - next.x_pred);
            ps = cur.p + c * (ps - next.p_pred) * c.transpose();
            ps = 0.5 * (ps + ps.transpose());
        }
        write_row(out, rows, k, &xs, &ps);
    }
}

/// The pseudo-inverse of a covariance, on its correlations (diagonal scaling first) with
/// eigenvalues below PINV_REL_TOL of the largest taken as zero. The predicted covariance the
/// smoother inverts is singular by construction where the VO's error meets the point its
/// alignment pins (dr_vis - dr_pin has no variance left there) and near-singular wherever a
/// state is held (scale under an SE(3) alignment); whether a Cholesky solve got through there
/// turned on rounding: a 6e-8 m change of the navigation flipped a simulated walk's smoothed
/// result between 1.48 and 1.51 m, and its figures differed between machines. In the singular
/// directions the state is determined by the forward pass, and the pseudo-inverse gives the
/// RTS gain's limit there.
fn pseudo_inverse<const N: usize>(p: &M<N>) -> M<N> {
    let d = p.diagonal().map(|v| if v > 0.0 { 1.0 / v.sqrt() } else { 0.0 });
    let scale = d * d.transpose();
    let m = p.component_mul(&scale);
    // a dynamic matrix for the eigen-decomposition: nalgebra's is not generic over a const size
    let eig = DMatrix::from_column_slice(N, N, (0.5 * (m + m.transpose())).as_slice()).symmetric_eigen();
    let tol = eig.eigenvalues.max() * PINV_REL_TOL;
    let inv = eig.eigenvalues.map(|l| if l > tol { 1.0 / l } else { 0.0 });
    let v = &eig.eigenvectors;
    let pinv = v * DMatrix::from_diagonal(&inv) * v.transpose();
    M::<N>::from_column_slice(pinv.as_slice()).component_mul(&scale)
}

/// eigenvalues of the smoother's scaled predicted covariance below this fraction of the
/// largest are rounding, not information (double precision carries ~16 digits; the covariance
/// is the product of several hundred updates)
const PINV_REL_TOL: f64 = 1e-10;

/// The output keeps NX columns per row whatever the run's state size (zeros beyond it).
fn write_row<const N: usize>(out: &mut VisualOutput, rows: &[f64], k: usize, x: &V<N>, p: &M<N>) {
    let r = &rows[k * IN_COLS..(k + 1) * IN_COLS];
    if r[2] != 0.0 {
        for i in 0..3 {
            out.fused[3 * k + i] = r[3 + i] - x[i];
        }
    }
    out.state[NX * k..NX * k + N].copy_from_slice(x.as_slice());
    for i in 0..N {
        out.std[NX * k + i] = p[(i, i)].max(0.0).sqrt();
    }
}

#[allow(clippy::too_many_arguments)]
fn push<const N: usize>(out: &mut VisualOutput, x: &V<N>, p: &M<N>, vis: Vector3<f64>, nav: Vector3<f64>, has_vis: bool, flag: u8, nis: f64, r: &Vector3<f64>) {
    // a row without VO keeps the navigation position; elsewhere VO corrected by its error
    let fused = if has_vis { vis - x.fixed_rows::<3>(0) } else { nav };
    out.fused.extend_from_slice(fused.as_slice());
    out.state.extend_from_slice(x.as_slice());
    out.state.resize(out.state.len() + NX - N, 0.0);
    out.std.extend((0..N).map(|i| p[(i, i)].max(0.0).sqrt()));
    out.std.resize(out.std.len() + NX - N, 0.0);
    out.flag.push(flag);
    out.nis.push(nis);
    out.r_diag.extend_from_slice(r.as_slice());
}

/// The result of a likelihood fit of the navigation-error model, the VO's variance scale and
/// its heading walk.
#[derive(Clone, Debug)]
pub struct FitResult {
    pub nav_sigma_h: f64,
    pub nav_tau: f64,
    pub white_std: f64,
    pub vo_var_scale: f64,
    pub yaw_walk: f64,
    pub neg2_log_likelihood: f64,
    /// every candidate tried: (sigma_h, tau, white, VO variance scale, heading walk, -2 log L)
    pub table: Vec<[f64; 6]>,
}

/// The grids `fit` searches; each needs at least one value.
pub struct FitGrid<'a> {
    pub sigmas: &'a [f64],
    pub taus: &'a [f64],
    pub whites: &'a [f64],
    pub vo_scales: &'a [f64],
    /// candidate heading walks [rad/sqrt(m)]; 0 is allowed (no heading drift)
    pub yaw_walks: &'a [f64],
}

/// Maximum-likelihood choice of the navigation's correlated error (sigma_h, tau; the vertical
/// sigma keeps its ratio to the horizontal), the white noise, the scale of the VO's own
/// variance (a VO whose covariance is too optimistic -- unmodelled scale or heading drift --
/// is caught here rather than trusted) and the VO's heading walk, over the given grids: the
/// filter is run for every candidate (across cores) and the innovations scored.
pub fn fit(cfg: &VisualConfig, rows: &[f64], grid: &FitGrid) -> CoreResult<FitResult> {
    cfg.validate()?;
    check(rows)?;
    let g = [grid.sigmas, grid.taus, grid.whites, grid.vo_scales];
    if g.iter().chain([&grid.yaw_walks]).any(|v| v.is_empty()) {
        return config_err("visual fit: every grid needs at least one value");
    }
    if g.iter().flat_map(|v| v.iter()).any(|v| !(v.is_finite() && *v > 0.0)) {
        return config_err("visual fit: grid values must be finite and > 0");
    }
    if grid.yaw_walks.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
        return config_err("visual fit: heading walks must be finite and >= 0");
    }
    let ratio = if cfg.nav_sigma_h > 0.0 { cfg.nav_sigma_v / cfg.nav_sigma_h } else { 3.0 };
    let mut cands = Vec::new();
    for &s in grid.sigmas {
        for &t in grid.taus {
            for &w in grid.whites {
                for &k in grid.vo_scales {
                    for &y in grid.yaw_walks {
                        cands.push((s, t, w, k, y));
                    }
                }
            }
        }
    }
    use rayon::prelude::*;
    let table: Vec<[f64; 6]> = crate::parallel::on_local_pool(None, || {
        cands
            .par_iter()
            .map(|&(s, t, w, k, y)| {
                let mut c = cfg.clone();
                c.nav_sigma_h = s;
                c.nav_sigma_v = s * ratio;
                c.nav_tau = t;
                c.white_std = w;
                c.vo_var_scale = k;
                c.yaw_walk = y;
                c.smooth = false;
                c.adaptive = false; // the likelihood of the model itself, not of its adapted R
                [s, t, w, k, y, run_dispatched(&c, rows, heading_states(&c, rows)).neg2_log_likelihood]
            })
            .collect()
    })?;
    let best = table
        .iter()
        .filter(|r| r[5].is_finite())
        .min_by(|a, b| a[5].total_cmp(&b[5]))
        .ok_or_else(|| CoreError::Numerical("visual fit: no candidate had a finite likelihood".into()))?;
    Ok(FitResult {
        nav_sigma_h: best[0],
        nav_tau: best[1],
        white_std: best[2],
        vo_var_scale: best[3],
        yaw_walk: best[4],
        neg2_log_likelihood: best[5],
        table: table.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> VisualConfig {
        VisualConfig {
            q_vel_psd: 0.0,
            init_vel_std: 1e-4,
            nav_sigma_h: 3.0,
            nav_sigma_v: 6.0,
            nav_tau: 30.0,
            white_std: 0.3,
            adaptive: true,
            fading_b: 0.97,
            r_floor: 1e-4,
            gate_chi2: 0.0,
            smooth: false,
            vo_var_scale: 1.0,
            yaw_walk: 0.0,
            scale_std: 0.0,
            heading_rate_std: 0.0,
            heading_rate_rw: 0.0,
            heading_white: 0.0,
            heading_offset_std: 0.0,
        }
    }

    fn gauss(seed: &mut u64) -> f64 {
        let mut u = || {
            *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((*seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
    }

    /// truth: a line at 1 m/s; nav = truth + a 30 s Gauss-Markov error of 3 m + white 0.3 m;
    /// VO = truth + an offset of 1 m + a random walk of 1 cm/sqrt(s) (what its covariance says)
    fn scene(n: usize, seed: u64) -> (Vec<f64>, Vec<Vector3<f64>>) {
        let mut s = seed;
        let mut rows = Vec::new();
        let mut truth = Vec::new();
        let a = (-1.0f64 / 30.0).exp();
        let mut gm = Vector3::zeros();
        let mut rw = Vector3::new(1.0, -0.5, 0.2);
        for i in 0..n {
            let t = i as f64;
            let tr = Vector3::new(t, 0.5 * t, 0.0);
            gm = gm * a + Vector3::new(gauss(&mut s), gauss(&mut s), 2.0 * gauss(&mut s)) * 3.0 * (1.0 - a * a).sqrt();
            rw += Vector3::new(gauss(&mut s), gauss(&mut s), gauss(&mut s)) * 0.01;
            let vis = tr + rw;
            let nav = tr + gm + Vector3::new(gauss(&mut s), gauss(&mut s), gauss(&mut s)) * 0.3;
            let inc = if i == 0 { 0.0 } else { 1e-4 };
            rows.extend_from_slice(&[t, 0.0, 1.0, vis.x, vis.y, vis.z, nav.x, nav.y, nav.z, 3.0, 3.0, 3.0, inc, inc, inc, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
            truth.push(tr);
        }
        (rows, truth)
    }

    /// The VO of `rows` replaced by truth + `err`, walking 5 cm/sqrt(s) (its variance
    /// increments), its alignment's std 0.3 m, pinned at row `pin` (the walk's variance still
    /// to come before it).
    fn walking_vo_pinned_at(rows: &mut [f64], truth: &[Vector3<f64>], err: &[Vector3<f64>], pin: f64) {
        for (i, r) in rows.chunks_exact_mut(IN_COLS).enumerate() {
            for k in 0..3 {
                r[3 + k] = truth[i][k] + err[i][k];
                r[12 + k] = if i == 0 { 0.0 } else { 0.0025 };
                r[15 + k] = 0.09;
                r[24 + k] = (0.0025 * (pin - i as f64)).max(0.0);
            }
        }
    }

    fn rms(out: &VisualOutput, rows: &[f64], truth: &[Vector3<f64>], nav: bool) -> f64 {
        let mut se = 0.0;
        for (i, tr) in truth.iter().enumerate() {
            let p = if nav {
                Vector3::new(rows[IN_COLS * i + 6], rows[IN_COLS * i + 7], rows[IN_COLS * i + 8])
            } else {
                Vector3::new(out.fused[3 * i], out.fused[3 * i + 1], out.fused[3 * i + 2])
            };
            se += (p - tr).xy().norm_squared();
        }
        (se / truth.len() as f64).sqrt()
    }

    #[test]
    fn fused_beats_correlated_navigation_when_vo_drifts_slowly() {
        // over several realisations: the causal filter well ahead of the navigation, the
        // smoother ahead of the causal filter on average (not in every single realisation)
        let (mut f_sum, mut s_sum, mut n_sum) = (0.0, 0.0, 0.0);
        for seed in 1..=8 {
            let (rows, truth) = scene(600, seed);
            let out = run(&cfg(), &rows).unwrap();
            let mut c = cfg();
            c.smooth = true;
            let sm = run(&c, &rows).unwrap();
            f_sum += rms(&out, &rows, &truth, false);
            s_sum += rms(&sm, &rows, &truth, false);
            n_sum += rms(&out, &rows, &truth, true);
        }
        assert!(f_sum < 0.5 * n_sum, "fused {f_sum} nav {n_sum}");
        assert!(s_sum < f_sum, "smoothed {s_sum} causal {f_sum}");
    }

    #[test]
    fn the_likelihood_finds_the_correlation_of_the_navigation_error() {
        let (rows, _) = scene(1500, 11);
        let grid = FitGrid { sigmas: &[0.5, 1.0, 2.0, 3.0, 5.0, 8.0], taus: &[3.0, 10.0, 30.0, 100.0, 300.0], whites: &[0.1, 0.3, 1.0],
                             vo_scales: &[1.0], yaw_walks: &[0.0] };
        let r = fit(&cfg(), &rows, &grid).unwrap();
        assert!((2.0..=5.0).contains(&r.nav_sigma_h), "{r:?}");
        assert!((10.0..=100.0).contains(&r.nav_tau), "{r:?}");
        assert_eq!(r.table.len(), 6 * 5 * 3);
    }

    #[test]
    fn a_vo_aligned_on_its_mean_is_pinned_in_mid_segment_not_at_its_start() {
        // the VO walks 5 cm/sqrt(s) and is aligned as `fusion::align` does it: its mean over the
        // segment is right within the alignment's 0.3 m, so at the start it is off by the walk's
        // distance from that mean. Pinned at the start, the filter reads that offset as the
        // navigation's error; pinned where the walk is half done, the start is the walk back
        let (mut bridge, mut start) = ((0.0, 0.0), (0.0, 0.0));
        for seed in 1..=6 {
            let (mut rows, truth) = scene(600, seed);
            let mut s = seed + 100;
            let mut w = Vector3::zeros();
            let mut walk = Vec::new();
            for _ in 0..600 {
                w += Vector3::new(gauss(&mut s), gauss(&mut s), gauss(&mut s)) * 0.05;
                walk.push(w);
            }
            let mean = walk.iter().sum::<Vector3<f64>>() / 600.0;
            let err: Vec<Vector3<f64>> = walk.iter().map(|w| w - mean + Vector3::new(0.3, -0.2, 0.1)).collect();
            walking_vo_pinned_at(&mut rows, &truth, &err, 300.0);
            let mut c = cfg();
            for (acc, smooth) in [(&mut bridge.0, false), (&mut bridge.1, true)] {
                c.smooth = smooth;
                *acc += rms(&run(&c, &rows).unwrap(), &rows, &truth, false);
            }
            for r in rows.chunks_exact_mut(IN_COLS) {
                r[24..27].fill(0.0);
            }
            for (acc, smooth) in [(&mut start.0, false), (&mut start.1, true)] {
                c.smooth = smooth;
                *acc += rms(&run(&c, &rows).unwrap(), &rows, &truth, false);
            }
        }
        // measured, summed over the six seeds: causal 4.57 against 5.90 m, smoothed 4.44 against 5.87 m
        assert!(bridge.0 < 0.8 * start.0, "causal: pinned mid-segment {}, at the start {}", bridge.0, start.0);
        assert!(bridge.1 < 0.8 * start.1, "smoothed: pinned mid-segment {}, at the start {}", bridge.1, start.1);
    }

    #[test]
    fn the_smoother_is_continuous_in_its_inputs_where_its_covariance_is_singular() {
        // pinned in mid-segment, dr_vis - dr_pin has no variance left at the pin and the held
        // states (scale under SE(3), dr_pin where unpinned) next to none: the predicted
        // covariance the RTS pass inverts is singular. A Cholesky solve there flipped a
        // simulated walk's smoothed result between 1.48 and 1.51 m on a 6e-8 m change of its
        // navigation (and between machines); the smoothed output must move with its inputs
        let (mut rows, truth) = scene(400, 3);
        let mut s = 103;
        let mut w = Vector3::zeros();
        let err: Vec<Vector3<f64>> = (0..400)
            .map(|_| {
                w += Vector3::new(gauss(&mut s), gauss(&mut s), gauss(&mut s)) * 0.05;
                w
            })
            .collect();
        walking_vo_pinned_at(&mut rows, &truth, &err, 200.0);
        let mut c = cfg();
        c.smooth = true;
        let base = run(&c, &rows).unwrap();
        let mut worst: f64 = 0.0;
        for trial in 0..40u64 {
            // rounding-level changes of every input (as another machine's arithmetic gives
            // them), and 1e-9 m of the navigation
            let mut seed = 7 + trial;
            let mut moved = rows.clone();
            for r in moved.chunks_exact_mut(IN_COLS) {
                for v in r[3..].iter_mut() {
                    *v *= 1.0 + 1e-15 * gauss(&mut seed);
                }
                for v in r[6..9].iter_mut() {
                    *v += 1e-9 * gauss(&mut seed);
                }
            }
            let out = run(&c, &moved).unwrap();
            for (a, b) in base.fused.iter().zip(&out.fused) {
                worst = worst.max((a - b).abs());
            }
        }
        assert!(worst < 1e-6, "a rounding-level change of the inputs moved the smoothed output {worst} m");
        assert!(rms(&base, &rows, &truth, false) < rms(&base, &rows, &truth, true));
    }

    #[test]
    fn a_bias_of_the_navigation_is_not_kept_when_its_prior_allows_it() {
        // the navigation carries a 4 m constant error north on top of its correlated error; the
        // aligned VO's offset is 1 m (its alignment's std). Without b_nav the filter hands the
        // whole 3 m offset between them to the VO and keeps the navigation's bias; with b_nav's
        // prior at the squared mean offset (what `fusion_rows` gives) it splits it
        let (mut with_b, mut without_b) = (0.0, 0.0);
        for seed in 1..=6 {
            let (mut rows, truth) = scene(600, seed);
            let mut mean_n = 0.0;
            for r in rows.chunks_exact_mut(IN_COLS) {
                r[7] += 4.0;
                mean_n += (r[4] - r[7]) / 600.0;
            }
            without_b += rms(&run(&cfg(), &rows).unwrap(), &rows, &truth, false);
            for r in rows.chunks_exact_mut(IN_COLS) {
                r[19] = mean_n * mean_n;
            }
            with_b += rms(&run(&cfg(), &rows).unwrap(), &rows, &truth, false);
        }
        // measured: 4.40 m against 8.94 m summed over the six seeds
        assert!(with_b < 0.6 * without_b, "with b_nav {with_b}, without {without_b}");
    }

    /// Row `i` of a walk round a 40 m square centred on the origin at 1 m per row.
    fn square_walk(i: usize) -> Vector3<f64> {
        let d = i as f64 % 160.0;
        let (e, n) = match (d / 40.0) as i32 {
            0 => (d, 0.0),
            1 => (40.0, d - 40.0),
            2 => (120.0 - d, 40.0),
            _ => (0.0, 160.0 - d),
        };
        Vector3::new(e - 20.0, n - 20.0, 0.0)
    }

    #[test]
    fn heading_states_follow_a_vo_whose_heading_drifts() {
        // a walk round a 40 m square; the VO's heading error walks (3 mrad/sqrt(m)) on top of a
        // 2 deg alignment error, its position covariance saying nothing of it; the navigation
        // has a 1.5 m, 60 s correlated error. With the heading states (the true walk rate and
        // the alignment's yaw std as prior) the fused result is well ahead of the filter
        // without them, summed over the seeds
        let (mut with_h, mut without_h) = (0.0, 0.0);
        for seed in 1..=6u64 {
            let mut s = seed;
            let a = (-1.0f64 / 60.0).exp();
            let mut gm = Vector3::zeros();
            let (mut psi, mut err) = (0.035, Vector3::zeros());
            let mut prev = Vector3::zeros();
            let mut rows = Vec::new();
            let mut truth = Vec::new();
            for i in 0..320 {
                let tr = square_walk(i);
                let step = if i == 0 { Vector3::zeros() } else { tr - prev };
                prev = tr;
                psi += 0.003 * step.xy().norm().sqrt() * gauss(&mut s);
                err += Vector3::new(-psi * step.y, psi * step.x, 0.0);
                gm = gm * a + Vector3::new(gauss(&mut s), gauss(&mut s), gauss(&mut s)) * 1.5 * (1.0 - a * a).sqrt();
                let vis = tr + err;
                let nav = tr + gm;
                let inc = if i == 0 { 0.0 } else { 1e-4 };
                rows.extend_from_slice(&[i as f64, 0.0, 1.0, vis.x, vis.y, vis.z, nav.x, nav.y, nav.z, 1.5, 1.5, 1.5, inc, inc, inc,
                                         1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.035f64.powi(2), -20.0, -20.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
                truth.push(tr);
            }
            let mut c = cfg();
            c.nav_sigma_h = 1.5;
            c.nav_tau = 60.0;
            c.smooth = true;
            let mut off = rows.clone();
            for r in off.chunks_exact_mut(IN_COLS) {
                r[21] = 0.0;
            }
            without_h += rms(&run(&c, &off).unwrap(), &off, &truth, false);
            c.yaw_walk = 0.003;
            with_h += rms(&run(&c, &rows).unwrap(), &rows, &truth, false);
        }
        // measured: 5.52 m against 8.10 m summed over the six seeds
        assert!(with_h < 0.75 * without_h, "with heading states {with_h}, without {without_h}");
    }

    #[test]
    fn a_heading_measurement_finds_the_rate_of_a_vos_heading_drift() {
        // the square walk again; the VO's heading drifts at a constant rate (2 mrad/s, ~7 deg/min)
        // from a 2 deg alignment error to 35-39 deg after 320 s, its covariance saying nothing of
        // it; the navigation has a 1.5 m, 60 s correlated position error and a 2 deg heading
        // error correlated as long (the filter's dpsi_nav). The heading measurement (camera
        // against body, relative to the first epoch: the camera's mounting unknown) narrows the
        // rate and the heading down. Measured, worst of the six seeds: rate within 7.4 %
        // (without the measurement 11.3 %), end heading within 0.032 rad (without 0.055). With
        // the navigation's heading error taken as white instead, the measurement makes it worse
        // than none (15.2 %, 0.055 rad; fused 5.79 m summed)
        let (mut rate_err, mut psi_err) = ([0.0f64; 2], [0.0f64; 2]);
        let (mut fused_sum, mut nav_sum) = ([0.0f64; 2], 0.0);
        for seed in 1..=6u64 {
            let mut s = seed + 40;
            let a = (-1.0f64 / 60.0).exp();
            let mut gm = Vector3::zeros();
            let (psi0, rate) = (0.035, 0.002 * if seed % 2 == 0 { 1.0 } else { -1.0 });
            let mut err = Vector3::zeros();
            let mut nav_head = 0.035 * gauss(&mut s);
            let mut prev = Vector3::zeros();
            let (mut rows, mut truth) = (Vec::new(), Vec::new());
            let mut z0 = 0.0;
            for i in 0..320 {
                let tr = square_walk(i);
                let step = if i == 0 { Vector3::zeros() } else { tr - prev };
                prev = tr;
                let psi = psi0 + rate * i as f64;
                // the VO's step is the true one turned by its heading error
                err += Vector3::new(psi.cos() * step.x - psi.sin() * step.y - step.x,
                                    psi.sin() * step.x + psi.cos() * step.y - step.y, 0.0);
                gm = gm * a + Vector3::new(gauss(&mut s), gauss(&mut s), gauss(&mut s)) * 1.5 * (1.0 - a * a).sqrt();
                let (vis, nav) = (tr + err, tr + gm);
                // the navigation's heading error: 2 deg, correlated over 60 s as its position's
                nav_head = nav_head * a + 0.035 * (1.0 - a * a).sqrt() * gauss(&mut s);
                let meas = psi - nav_head;
                if i == 0 {
                    z0 = meas;
                }
                let inc = if i == 0 { 0.0 } else { 1e-4 };
                rows.extend_from_slice(&[i as f64, 0.0, 1.0, vis.x, vis.y, vis.z, nav.x, nav.y, nav.z, 1.5, 1.5, 1.5, inc, inc, inc,
                                         1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.035f64.powi(2), 0.0, 0.0, 0.0, 0.0, 0.0,
                                         meas - z0, 0.035f64.powi(2), 0.0, 0.0, 0.0]);
                truth.push(tr);
            }
            let mut c = cfg();
            c.nav_sigma_h = 1.5;
            c.nav_tau = 60.0;
            c.heading_rate_std = 0.01;
            let mut off = rows.clone();
            for r in off.chunks_exact_mut(IN_COLS) {
                r[27] = 0.0;
                r[28] = 0.0;
            }
            for (k, r) in [&rows, &off].into_iter().enumerate() {
                let o = run(&c, r).unwrap();
                rate_err[k] = rate_err[k].max((o.state[NX * 319 + RATE] / rate - 1.0).abs());
                psi_err[k] = psi_err[k].max((o.state[NX * 319 + YAW] - (psi0 + rate * 319.0)).abs());
                fused_sum[k] += rms(&o, r, &truth, false);
                if k == 0 {
                    nav_sum += rms(&o, r, &truth, true);
                }
            }
        }
        assert!(rate_err[0] < 0.085 && psi_err[0] < 0.037, "with the heading measurement: rate off by {:.3}, heading by {:.4} rad",
                rate_err[0], psi_err[0]);
        assert!(rate_err[1] > 0.1 && psi_err[1] > 0.045, "without: rate off by {:.3}, heading by {:.4} rad", rate_err[1], psi_err[1]);
        // summed over the seeds: fused 4.69 m with the measurement, 5.42 m without, the
        // navigation 9.66 m. The steps turned by the small-angle form instead (dpsi z x v) give
        // 12.42 and 12.64 m: the VO's heading error reaches 35-39 deg here
        assert!(fused_sum[0] < 0.92 * fused_sum[1] && fused_sum[1] < 0.65 * nav_sum, "fused {fused_sum:?}, navigation {nav_sum}");
    }

    #[test]
    fn rows_without_vo_keep_navigation_and_segments_reset() {
        let mut rows = Vec::new();
        for i in 0..20 {
            let has = if (8..12).contains(&i) { 0.0 } else { 1.0 };
            let seg = if i < 12 { 0.0 } else { 1.0 };
            rows.extend_from_slice(&[i as f64, seg, has, 5.0, 5.0, 0.0, 1.0, 1.0, 0.0, 2.0, 2.0, 2.0, 1e-4, 1e-4, 1e-4, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        }
        let out = run(&cfg(), &rows).unwrap();
        assert_eq!(out.flag[9], NO_VIS);
        assert_eq!(&out.fused[27..30], &[1.0, 1.0, 0.0]);
        assert_eq!(out.resets, 1);
        let mut bad = rows[..IN_COLS].to_vec();
        bad[3] = f64::NAN;
        assert!(run(&cfg(), &bad).is_err());
        let mut c = cfg();
        c.fading_b = 1.5;
        assert!(run(&c, &rows).is_err());
    }
}
