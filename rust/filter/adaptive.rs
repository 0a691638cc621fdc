//! Recursive estimate of the measurement noise R with fading factor b (paper eq. 10-11), in
//! two forms:
//!
//! * `Innovation` -- eq. (10) as printed, from the innovation z of each update:
//!   R_k = (1 - beta_k) R_{k-1} + beta_k (z z^T - H P- H^T),  beta_k = beta_{k-1} / (beta_{k-1} + b)  (eq. 11).
//!   The difference can be indefinite; where the estimate is not positive definite the nominal R
//!   is used for that update and the estimate keeps its value (a *fallback*, counted).
//! * `Residual` -- the same recursion on the post-fit residual e = z - H dx, whose covariance
//!   is R - H P+ H^T, so R = E[e e^T] + H P+ H^T: positive definite by construction. The
//!   estimate made after update k is the R of update k+1.
//!
//! R is only re-estimated from updates whose innovation variance the measurement dominates
//! (tr R_nominal >= tr H P- H^T). Where the prediction dominates -- high-rate centimetre
//! fixes after a short coast -- the innovations say almost nothing about R: the residual
//! recursion then has every R as a fixed point and drifts, and the printed form subtracts
//! two nearly equal terms. There the nominal R stands (counted as not identifiable).
//!
//! Both keep every variance above an absolute floor (model error the fixes' own sigma does
//! not contain) and a fraction of the nominal variance (a fix is never trusted beyond
//! 1/sqrt(floor_rel) times its stated accuracy); raising a variance to its floor is counted.
//! Where the nominal variance is only an assumed default, a fraction of it says nothing; the
//! floor can then come from the data instead: a fraction of the innovations' own variance,
//! faded as eq. (10) fades (`with_innovation_floor`). In the printed form that bounds what is
//! subtracted as H P- H^T -- the filter's model, not the data -- to the rest of the innovation
//! variance: an overstated P cannot drive R below what the fixes show.

use super::config::AdaptiveMode;
use nalgebra::SMatrix;

/// The next weight of eq. (11), beta_k = beta_{k-1} / (beta_{k-1} + b): below 1 from the first
/// step on for any fading factor b in (0, 1).
fn faded_weight(beta_prev: f64, b: f64) -> f64 {
    beta_prev / (beta_prev + b)
}

/// What an adaptive-R estimator did over a run.
#[derive(Clone, Copy, Debug, Default)]
pub struct AdaptiveCounts {
    /// updates that used the adapted R
    pub adapted: usize,
    /// eq. (10) not positive definite: the nominal R was used
    pub fallbacks: usize,
    /// a variance raised to its floor / lowered to its cap
    pub floored: usize,
    pub capped: usize,
    /// the prediction dominated the innovation: the nominal R was used
    pub not_identifiable: usize,
}

#[derive(Clone, Debug)]
pub struct AdaptiveR<const M: usize> {
    pub mode: AdaptiveMode,
    pub b: f64,
    pub beta: f64,
    pub r_hat: SMatrix<f64, M, M>,
    pub initialized: bool,
    /// updates where the eq. (10) estimate was not positive definite and the nominal R was used
    pub fallbacks: usize,
    /// updates where a variance was raised to its floor
    pub floored: usize,
    /// updates that used the adapted R
    pub adapted: usize,
    /// smallest variance the estimate may hold [unit^2]
    pub floor: f64,
    pub floor_rel: f64,
    /// largest variance as a multiple of the nominal one (a fix is never distrusted beyond
    /// sqrt(cap_rel) times its stated accuracy: model error the filter fails to predict must
    /// not pass for measurement noise); 0: no cap
    pub cap_rel: f64,
    /// updates where a variance was capped
    pub capped: usize,
    /// updates where the prediction dominated the innovation and the nominal R was used
    pub not_identifiable: usize,
    /// updates at the start that use the nominal R and do not feed the estimate: the first
    /// innovations measure the initial state error, not the measurement noise
    pub warmup: usize,
    /// smallest variance as a fraction of the faded innovation variance (0: none)
    pub floor_innov: f64,
    /// the faded innovation second moment, z z^T with eq. (11)'s weights [unit^2]
    zz_hat: SMatrix<f64, M, M>,
    /// eq. (11)'s weight of the moment's last term; 1 until the first innovation is taken
    zz_beta: f64,
    seen: usize,
    last_identifiable: bool,
}

impl<const M: usize> AdaptiveR<M> {
    pub fn new(mode: AdaptiveMode, b: f64, floor: f64) -> Self {
        AdaptiveR {
            mode,
            b,
            beta: 1.0,
            r_hat: SMatrix::zeros(),
            initialized: false,
            fallbacks: 0,
            floored: 0,
            adapted: 0,
            floor,
            floor_rel: 0.0,
            cap_rel: 0.0,
            capped: 0,
            not_identifiable: 0,
            warmup: 0,
            floor_innov: 0.0,
            zz_hat: SMatrix::zeros(),
            zz_beta: 1.0,
            seen: 0,
            last_identifiable: true,
        }
    }

    pub fn with_warmup(mut self, warmup: usize) -> Self {
        self.warmup = warmup;
        self
    }

    pub fn with_relative_floor(mut self, floor_rel: f64) -> Self {
        self.floor_rel = floor_rel;
        self
    }

    pub fn with_innovation_floor(mut self, floor_innov: f64) -> Self {
        self.floor_innov = floor_innov;
        self
    }

    pub fn with_relative_cap(mut self, cap_rel: f64) -> Self {
        self.cap_rel = cap_rel;
        self
    }

    fn next_beta(&mut self) -> f64 {
        self.beta = faded_weight(self.beta, self.b);
        self.beta
    }

    /// `r` with its variances kept between the floors and the cap: a variance below its floor
    /// is raised on the diagonal (which keeps a positive definite matrix so), one above the
    /// cap is scaled down with its row and column (D R D, which does too).
    fn floored_copy(&mut self, r: &SMatrix<f64, M, M>, r_nominal: &SMatrix<f64, M, M>) -> SMatrix<f64, M, M> {
        let mut out = *r;
        if self.cap_rel > 0.0 {
            let mut d = [1.0f64; M];
            let mut any = false;
            for (i, di) in d.iter_mut().enumerate() {
                let cap = self.cap_rel * r_nominal[(i, i)];
                if cap > 0.0 && out[(i, i)] > cap {
                    *di = (cap / out[(i, i)]).sqrt();
                    any = true;
                }
            }
            if any {
                for i in 0..M {
                    for j in 0..M {
                        out[(i, j)] *= d[i] * d[j];
                    }
                }
                self.capped += 1;
            }
        }
        let mut raised = false;
        for i in 0..M {
            let f = self.floor.max(self.floor_rel * r_nominal[(i, i)]).max(self.floor_innov * self.zz_hat[(i, i)]);
            if out[(i, i)] < f {
                out[(i, i)] = f;
                raised = true;
            }
        }
        if raised {
            self.floored += 1;
        }
        out
    }

    fn in_warmup(&mut self) -> bool {
        if self.seen < self.warmup {
            self.seen += 1;
            return true;
        }
        false
    }

    /// Feeds the faded innovation moment of the data floor (the first one replaces the
    /// nominal variance it starts from, as eq. (11)'s first beta does).
    fn note_innovation(&mut self, z: &SMatrix<f64, M, 1>, r_nominal: &SMatrix<f64, M, M>) {
        let zz = z * z.transpose();
        if !zz.iter().all(|v| v.is_finite()) {
            return;
        }
        if self.zz_beta >= 1.0 {
            self.zz_hat = *r_nominal;
        }
        self.zz_beta = faded_weight(self.zz_beta, self.b);
        self.zz_hat = (1.0 - self.zz_beta) * self.zz_hat + self.zz_beta * zz;
    }

    pub fn counts(&self) -> AdaptiveCounts {
        AdaptiveCounts { adapted: self.adapted, fallbacks: self.fallbacks, floored: self.floored, capped: self.capped, not_identifiable: self.not_identifiable }
    }

    fn identifiable(&self, hph: &SMatrix<f64, M, M>, r_nominal: &SMatrix<f64, M, M>) -> bool {
        r_nominal.trace() >= hph.trace()
    }

    /// The R to use for this update, given the innovation `z`, H P- H^T and the nominal R.
    pub fn before_update(&mut self, z: &SMatrix<f64, M, 1>, hph: &SMatrix<f64, M, M>, r_nominal: &SMatrix<f64, M, M>) -> SMatrix<f64, M, M> {
        if self.mode == AdaptiveMode::Off {
            return *r_nominal;
        }
        self.last_identifiable = self.identifiable(hph, r_nominal);
        if !self.last_identifiable && self.seen >= self.warmup {
            self.not_identifiable += 1;
        }
        if self.floor_innov > 0.0 && self.last_identifiable && self.seen >= self.warmup {
            self.note_innovation(z, r_nominal);
        }
        match self.mode {
            AdaptiveMode::Off => *r_nominal,
            AdaptiveMode::Residual => {
                if !self.initialized || self.seen < self.warmup || !self.last_identifiable {
                    return *r_nominal;
                }
                self.adapted += 1;
                let r = self.r_hat;
                self.floored_copy(&r, r_nominal)
            }
            AdaptiveMode::Innovation => {
                if self.in_warmup() || !self.last_identifiable {
                    return *r_nominal;
                }
                if !self.initialized {
                    self.r_hat = *r_nominal;
                    self.initialized = true;
                    self.beta = 1.0;
                }
                let beta = self.next_beta();
                let mut cand = (1.0 - beta) * self.r_hat + beta * (z * z.transpose() - hph); // eq. (10)
                cand = 0.5 * (cand + cand.transpose());
                let cand = self.floored_copy(&cand, r_nominal);
                if cand.cholesky().is_some() {
                    self.r_hat = cand;
                    self.adapted += 1;
                    cand
                } else {
                    self.fallbacks += 1;
                    *r_nominal
                }
            }
        }
    }

    /// Feeds the residual form after an accepted update: `e` = z - H dx, `hph_post` = H P+ H^T.
    pub fn after_update(&mut self, e: &SMatrix<f64, M, 1>, hph_post: &SMatrix<f64, M, M>, r_nominal: &SMatrix<f64, M, M>) {
        if self.mode != AdaptiveMode::Residual || self.in_warmup() || !self.last_identifiable {
            return;
        }
        if !self.initialized {
            self.r_hat = *r_nominal;
            self.initialized = true;
            self.beta = 1.0;
        }
        let beta = self.next_beta();
        let mut r = (1.0 - beta) * self.r_hat + beta * (e * e.transpose() + hph_post);
        r = 0.5 * (r + r.transpose());
        if r.iter().all(|v| v.is_finite()) && r.cholesky().is_some() {
            self.r_hat = r;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    fn gauss_source(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            let mut u = || {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (u1, u2) = (u(), u());
            (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
        }
    }

    #[test]
    fn innovation_form_converges_to_true_noise_and_beta_to_one_minus_b() {
        // innovations with variance 4 on both axes, HPH^T = 0.5: R -> 3.5
        let mut a = AdaptiveR::<2>::new(AdaptiveMode::Innovation, 0.99, 1e-6);
        let mut gauss = gauss_source(7);
        let hph = Matrix2::identity() * 0.5;
        let r0 = Matrix2::identity() * 1.0;
        let mut r = r0;
        for _ in 0..20000 {
            let z = Vector2::new(2.0 * gauss(), 2.0 * gauss());
            r = a.before_update(&z, &hph, &r0);
        }
        assert!((a.beta - 0.01).abs() < 1e-3, "{}", a.beta);
        assert!((r[(0, 0)] - 3.5).abs() < 0.8 && (r[(1, 1)] - 3.5).abs() < 0.8, "{r}");
    }

    #[test]
    fn residual_form_recovers_the_noise_and_stays_positive_definite() {
        // a scalar-per-axis filter measuring a constant: post-fit residual e = z - H dx with
        // var R - HP+H^T; the estimate adds HP+H^T back and converges to the true R = 4
        let mut a = AdaptiveR::<2>::new(AdaptiveMode::Residual, 0.99, 1e-6);
        let mut gauss = gauss_source(11);
        let r0 = Matrix2::identity();
        let p_post = 0.2;
        for _ in 0..20000 {
            let r = a.before_update(&Vector2::zeros(), &Matrix2::zeros(), &r0);
            assert!(r.cholesky().is_some());
            // residual of a measurement with noise var 4 after a gain k = p/(p+r_true)
            let k = p_post / 4.0;
            let e = Vector2::new(2.0 * gauss(), 2.0 * gauss()) * (1.0 - k);
            a.after_update(&e, &(Matrix2::identity() * p_post), &r0);
        }
        let r = a.before_update(&Vector2::zeros(), &Matrix2::zeros(), &r0);
        assert!((r[(0, 0)] - 4.0).abs() < 0.9 && (r[(1, 1)] - 4.0).abs() < 0.9, "{r}");
        assert_eq!(a.fallbacks, 0);
    }

    #[test]
    fn the_innovation_floor_bounds_what_an_overstated_prediction_takes_from_r() {
        // innovations of variance 4 of which the filter claims 3.9 as its prediction's: the
        // printed form leaves R ~0.1; the data floor keeps half the innovation variance
        let run = |frac: f64| {
            let mut a = AdaptiveR::<2>::new(AdaptiveMode::Innovation, 0.99, 1e-6).with_innovation_floor(frac);
            let mut gauss = gauss_source(5);
            let (hph, r0) = (Matrix2::identity() * 3.9, Matrix2::identity() * 9.0);
            let mut r = r0;
            for _ in 0..20000 {
                r = a.before_update(&Vector2::new(2.0 * gauss(), 2.0 * gauss()), &hph, &r0);
            }
            (r, a.floored)
        };
        let (free, _) = run(0.0);
        assert!(free[(0, 0)] < 0.5 && free[(1, 1)] < 0.5, "{free}");
        let (held, floored) = run(0.5);
        assert!((held[(0, 0)] - 2.0).abs() < 0.5 && (held[(1, 1)] - 2.0).abs() < 0.5, "{held}");
        assert!(floored > 10000, "{floored}");
    }

    #[test]
    fn non_spd_estimate_falls_back_to_nominal() {
        let mut a = AdaptiveR::<2>::new(AdaptiveMode::Innovation, 0.5, 1e-3);
        let r0 = Matrix2::identity();
        // z z^T - HPH^T indefinite: a large cross term the floors on the diagonal cannot fix
        let hph = Matrix2::new(0.0, 50.0, 50.0, 0.0);
        let _ = a.before_update(&Vector2::zeros(), &hph, &r0);
        let r = a.before_update(&Vector2::zeros(), &hph, &r0);
        assert_eq!(r, r0);
        assert!(a.fallbacks >= 1);
    }

    #[test]
    fn floors_raise_small_variances_instead_of_rejecting_the_estimate() {
        let mut a = AdaptiveR::<2>::new(AdaptiveMode::Innovation, 0.5, 0.25);
        let r0 = Matrix2::identity() * 0.01;
        let r = a.before_update(&Vector2::new(0.01, 0.01), &Matrix2::zeros(), &r0);
        assert_eq!(a.fallbacks, 0);
        assert!((r[(0, 0)] - 0.25).abs() < 1e-12 && a.floored == 1);
    }
}
