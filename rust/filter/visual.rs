//! The second adaptive filter (paper eq. 12-13): fuses integrated-navigation positions with
//! visual-odometry positions already aligned to ENU.
//!
//! State (eq. 12): x = [dr_vis, dv_vis], the VO position error and its rate, with constant-
//! velocity dynamics driven by white acceleration noise of PSD q. Observation (eq. 13):
//! z = r_vis - r_nav = H x + v, H = [I 0], v ~ R, R the integrated-navigation noise,
//! estimated online by the same Sage-Husa recursion as the GNSS/IMU filter (eq. 10-11).
//! The fused position is r_vis - dr_vis: VO's short-term shape, navigation's long-term anchor.

use super::adaptive::AdaptiveR;
use super::config::AdaptiveMode;
use crate::error::{config_err, data_err, ensure_finite, ensure_increasing, CoreResult};
use nalgebra::{Matrix3, SMatrix, Vector3};

type M6 = SMatrix<f64, 6, 6>;
type V6 = SMatrix<f64, 6, 1>;

#[derive(Clone, Debug)]
pub struct VisualConfig {
    /// PSD of the white acceleration driving the VO error [m^2/s^3]
    pub q_vel_psd: f64,
    pub init_pos_std: f64,
    pub init_vel_std: f64,
    /// VO position noise added to the nominal R [m]
    pub vis_std: f64,
    pub adaptive: bool,
    pub fading_b: f64,
    /// smallest adaptive variance [m^2]
    pub r_floor: f64,
    /// chi-square gate on the NIS (3 dof); 0 disables
    pub gate_chi2: f64,
    /// follow the forward filter by a Rauch-Tung-Striebel backward pass (batch reprocessing:
    /// each epoch then uses the whole log, as the global VO alignment does)
    pub smooth: bool,
}

impl VisualConfig {
    pub fn validate(&self) -> CoreResult<()> {
        if !(self.q_vel_psd >= 0.0 && self.init_pos_std > 0.0 && self.init_vel_std > 0.0 && self.vis_std >= 0.0) {
            return config_err("visual filter: q_vel_psd >= 0, init_pos_std > 0, init_vel_std > 0 and vis_std >= 0 expected");
        }
        if self.adaptive && !(self.fading_b > 0.0 && self.fading_b < 1.0) {
            return config_err(format!("visual filter: fading_b must be in (0, 1), got {}", self.fading_b));
        }
        if !(self.r_floor > 0.0) || self.gate_chi2 < 0.0 {
            return config_err("visual filter: r_floor > 0 and gate_chi2 >= 0 expected");
        }
        Ok(())
    }
}

/// Input columns: t, segment id, has_vis (0/1), r_vis ENU (3), r_nav ENU (3), nav std ENU (3).
pub const IN_COLS: usize = 12;

pub const NO_VIS: u8 = 0;
pub const ACCEPTED: u8 = 1;
pub const REJECTED: u8 = 2;

#[derive(Default, Debug, Clone)]
pub struct VisualOutput {
    /// fused ENU position per row (the navigation position where there is no VO)
    pub fused: Vec<f64>,
    /// posterior state [dr, dv] per row
    pub state: Vec<f64>,
    /// posterior std of the state per row
    pub std: Vec<f64>,
    /// per row: NO_VIS / ACCEPTED / REJECTED
    pub flag: Vec<u8>,
    pub nis: Vec<f64>,
    /// diagonal of the R used per row [m^2]
    pub r_diag: Vec<f64>,
    pub fallbacks: usize,
    pub resets: usize,
}

pub fn run(cfg: &VisualConfig, rows: &[f64]) -> CoreResult<VisualOutput> {
    cfg.validate()?;
    if rows.len() % IN_COLS != 0 {
        return data_err(format!("visual fusion input: expected {IN_COLS} columns"));
    }
    ensure_finite("visual fusion input", rows, IN_COLS)?;
    let t: Vec<f64> = rows.chunks_exact(IN_COLS).map(|r| r[0]).collect();
    ensure_increasing("visual fusion input", &t)?;
    let n = t.len();
    let mut out = VisualOutput {
        fused: Vec::with_capacity(3 * n),
        state: Vec::with_capacity(6 * n),
        std: Vec::with_capacity(6 * n),
        flag: Vec::with_capacity(n),
        nis: Vec::with_capacity(n),
        r_diag: Vec::with_capacity(3 * n),
        ..Default::default()
    };
    let p0 = {
        let mut p = M6::zeros();
        for i in 0..3 {
            p[(i, i)] = cfg.init_pos_std.powi(2);
            p[(i + 3, i + 3)] = cfg.init_vel_std.powi(2);
        }
        p
    };
    let mut x = V6::zeros();
    let mut p = p0;
    let mut ar = AdaptiveR::<3>::new(AdaptiveMode::Innovation, cfg.fading_b, cfg.r_floor);
    let mut last_t = f64::NAN;
    let mut segment = f64::NAN;
    let mut started = false;
    // for the backward pass: per row the predicted (x, P), the filtered (x, P), the transition
    // dt from the previous row (NaN at a segment start) and the VO/nav positions
    let mut hist: Vec<(V6, M6, V6, M6, f64)> = if cfg.smooth { Vec::with_capacity(n) } else { Vec::new() };
    for r in rows.chunks_exact(IN_COLS) {
        let (ti, seg, has_vis) = (r[0], r[1], r[2] != 0.0);
        let vis = Vector3::new(r[3], r[4], r[5]);
        let nav = Vector3::new(r[6], r[7], r[8]);
        let nav_std = Vector3::new(r[9], r[10], r[11]);
        if has_vis && (!started || seg != segment) {
            // a new VO segment (first, or re-aligned after loss): its error starts afresh. VO
            // arrives aligned to ENU (the paper corrects it with satellite positioning first), so
            // its error starts at zero with the alignment's uncertainty (init_pos_std), rather
            // than at this one epoch's navigation error.
            if started {
                out.resets += 1;
            }
            x = V6::zeros();
            p = p0;
            segment = seg;
            started = true;
            last_t = ti;
            if cfg.smooth {
                hist.push((x, p, x, p, f64::NAN));
            }
            push(&mut out, &x, &p, vis, nav, true, NO_VIS, f64::NAN, &Vector3::from_element(f64::NAN));
            continue;
        }
        let mut dt_row = f64::NAN;
        if started {
            let dt = ti - last_t;
            predict(&mut x, &mut p, dt, cfg.q_vel_psd);
            last_t = ti;
            dt_row = dt;
        }
        let (x_pred, p_pred) = (x, p);
        if !has_vis || !started {
            if cfg.smooth {
                hist.push((x_pred, p_pred, x, p, if started { dt_row } else { f64::NAN }));
            }
            push(&mut out, &x, &p, vis, nav, false, NO_VIS, f64::NAN, &Vector3::from_element(f64::NAN));
            continue;
        }
        let z = (vis - nav) - x.fixed_view::<3, 1>(0, 0); // innovation of eq. (13)
        let hph: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into_owned();
        let r_nom = Matrix3::from_diagonal(&nav_std.map(|s| s * s + cfg.vis_std * cfg.vis_std));
        let s_nom = hph + r_nom;
        let nis = s_nom.cholesky().map(|c| z.dot(&c.solve(&z))).unwrap_or(f64::INFINITY);
        if cfg.gate_chi2 > 0.0 && nis > cfg.gate_chi2 {
            if cfg.smooth {
                hist.push((x_pred, p_pred, x, p, dt_row));
            }
            push(&mut out, &x, &p, vis, nav, true, REJECTED, nis, &r_nom.diagonal());
            continue;
        }
        let r_use = if cfg.adaptive {
            let before = ar.fallbacks;
            let rr = ar.before_update(&z, &hph, &r_nom); // eq. (10)-(11)
            out.fallbacks += ar.fallbacks - before;
            rr
        } else {
            r_nom
        };
        let s = hph + r_use;
        let Some(sc) = s.cholesky() else {
            if cfg.smooth {
                hist.push((x_pred, p_pred, x, p, dt_row));
            }
            push(&mut out, &x, &p, vis, nav, true, REJECTED, nis, &r_use.diagonal());
            continue;
        };
        // K = P H^T S^-1 with H = [I 0]
        let pht: SMatrix<f64, 6, 3> = p.fixed_view::<6, 3>(0, 0).into_owned();
        let k = (sc.solve(&pht.transpose())).transpose();
        x += k * z;
        // Joseph form keeps P symmetric positive definite
        let mut ikh = M6::identity();
        {
            let mut block = ikh.fixed_view_mut::<6, 3>(0, 0);
            block -= &k;
        }
        p = ikh * p * ikh.transpose() + k * r_use * k.transpose();
        p = 0.5 * (p + p.transpose());
        if cfg.smooth {
            hist.push((x_pred, p_pred, x, p, dt_row));
        }
        push(&mut out, &x, &p, vis, nav, true, ACCEPTED, nis, &r_use.diagonal());
    }
    if cfg.smooth {
        smooth_backward(&hist, rows, &mut out);
    }
    Ok(out)
}

/// Rauch-Tung-Striebel: x_s(k) = x_f(k) + C (x_s(k+1) - x_p(k+1)), C = P_f(k) Phi^T P_p(k+1)^-1,
/// within each VO segment (a segment start has no transition from the row before).
fn smooth_backward(hist: &[(V6, M6, V6, M6, f64)], rows: &[f64], out: &mut VisualOutput) {
    let n = hist.len();
    if n == 0 {
        return;
    }
    let mut xs = hist[n - 1].2;
    let mut ps = hist[n - 1].3;
    write_row(out, rows, n - 1, &xs, &ps);
    for k in (0..n - 1).rev() {
        let (_, _, xf, pf, _) = &hist[k];
        let (xp1, pp1, _, _, dt1) = &hist[k + 1];
        if dt1.is_nan() {
            xs = *xf; // row k+1 starts a segment: row k is the end of the previous one
            ps = *pf;
        } else {
            let mut phi = M6::identity();
            for i in 0..3 {
                phi[(i, i + 3)] = *dt1;
            }
            match pp1.cholesky() {
                Some(ch) => {
                    let c = (ch.solve(&(phi * pf))).transpose(); // P_f Phi^T P_p^-1 (P_p symmetric)
                    xs = xf + c * (xs - xp1);
                    ps = pf + c * (ps - pp1) * c.transpose();
                    ps = 0.5 * (ps + ps.transpose());
                }
                None => {
                    xs = *xf;
                    ps = *pf;
                }
            }
        }
        write_row(out, rows, k, &xs, &ps);
    }
}

fn write_row(out: &mut VisualOutput, rows: &[f64], k: usize, x: &V6, p: &M6) {
    let r = &rows[k * IN_COLS..(k + 1) * IN_COLS];
    if r[2] != 0.0 {
        for i in 0..3 {
            out.fused[3 * k + i] = r[3 + i] - x[i];
        }
    }
    out.state[6 * k..6 * k + 6].copy_from_slice(x.as_slice());
    for i in 0..6 {
        out.std[6 * k + i] = p[(i, i)].max(0.0).sqrt();
    }
}

fn predict(x: &mut V6, p: &mut M6, dt: f64, q: f64) {
    let mut phi = M6::identity();
    for i in 0..3 {
        phi[(i, i + 3)] = dt;
    }
    *x = phi * *x;
    let mut qd = M6::zeros();
    for i in 0..3 {
        qd[(i, i)] = q * dt.powi(3) / 3.0;
        qd[(i, i + 3)] = q * dt * dt / 2.0;
        qd[(i + 3, i)] = q * dt * dt / 2.0;
        qd[(i + 3, i + 3)] = q * dt;
    }
    *p = phi * *p * phi.transpose() + qd;
}

#[allow(clippy::too_many_arguments)]
fn push(out: &mut VisualOutput, x: &V6, p: &M6, vis: Vector3<f64>, nav: Vector3<f64>, has_vis: bool, flag: u8, nis: f64, r: &Vector3<f64>) {
    // a row without VO keeps the navigation position; elsewhere VO corrected by its error
    let fused = if has_vis { vis - x.fixed_view::<3, 1>(0, 0) } else { nav };
    out.fused.extend_from_slice(fused.as_slice());
    out.state.extend_from_slice(x.as_slice());
    out.std.extend((0..6).map(|i| p[(i, i)].max(0.0).sqrt()));
    out.flag.push(flag);
    out.nis.push(nis);
    out.r_diag.extend_from_slice(r.as_slice());
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> VisualConfig {
        VisualConfig { q_vel_psd: 1e-4, init_pos_std: 5.0, init_vel_std: 0.1, vis_std: 0.05, adaptive: true, fading_b: 0.97, r_floor: 0.01, gate_chi2: 0.0, smooth: false }
    }

    #[test]
    fn fused_beats_noisy_navigation_when_vo_drifts_slowly() {
        // truth: a line at 1 m/s; nav = truth + white 3 m noise; VO = truth + offset + slow drift
        let mut seed = 3u64;
        let mut g = || {
            let mut u = || {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
        };
        let n = 600;
        let mut rows = Vec::new();
        let mut truth = Vec::new();
        for i in 0..n {
            let t = i as f64;
            let tr = Vector3::new(t, 0.5 * t, 0.0);
            let vis = tr + Vector3::new(10.0 + 0.002 * t, -4.0 - 0.001 * t, 1.0);
            let nav = tr + Vector3::new(3.0 * g(), 3.0 * g(), 3.0 * g());
            rows.extend_from_slice(&[t, 0.0, 1.0, vis.x, vis.y, vis.z, nav.x, nav.y, nav.z, 3.0, 3.0, 3.0]);
            truth.push(tr);
        }
        let out = run(&cfg(), &rows).unwrap();
        let mut se_f = 0.0;
        let mut se_n = 0.0;
        for i in 100..n {
            let f = Vector3::new(out.fused[3 * i], out.fused[3 * i + 1], out.fused[3 * i + 2]);
            let nav = Vector3::new(rows[12 * i + 6], rows[12 * i + 7], rows[12 * i + 8]);
            se_f += (f - truth[i]).xy().norm_squared();
            se_n += (nav - truth[i]).xy().norm_squared();
        }
        assert!(se_f < 0.1 * se_n, "fused {se_f} nav {se_n}");
    }

    #[test]
    fn rows_without_vo_keep_navigation_and_segments_reset() {
        let mut rows = Vec::new();
        for i in 0..20 {
            let has = if (8..12).contains(&i) { 0.0 } else { 1.0 };
            let seg = if i < 12 { 0.0 } else { 1.0 };
            rows.extend_from_slice(&[i as f64, seg, has, 5.0, 5.0, 0.0, 1.0, 1.0, 0.0, 2.0, 2.0, 2.0]);
        }
        let out = run(&cfg(), &rows).unwrap();
        assert_eq!(out.flag[9], NO_VIS);
        assert_eq!(&out.fused[27..30], &[1.0, 1.0, 0.0]);
        assert_eq!(out.resets, 1);
        let bad = [0.0, 0.0, 1.0, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0];
        assert!(run(&cfg(), &bad).is_err());
        let mut c = cfg();
        c.fading_b = 1.5;
        assert!(run(&c, &rows).is_err());
    }
}
