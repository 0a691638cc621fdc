//! Sage-Husa style recursive estimate of the measurement noise R with fading factor b
//! (paper eq. 10-11):
//!   R_k = (1 - beta_k) R_{k-1} + beta_k (z z^T - H P^- H^T),   beta_k = beta_{k-1} / (beta_{k-1} + b),
//! with z the innovation. Smaller b adapts faster (beta_k tends to 1 - b). The estimate is
//! guarded: where it is not symmetric positive definite above a floor, the nominal R is used
//! for that update and the estimate keeps its previous value.

use nalgebra::SMatrix;

#[derive(Clone, Debug)]
pub struct AdaptiveR<const M: usize> {
    pub b: f64,
    pub beta: f64,
    pub r_hat: SMatrix<f64, M, M>,
    pub initialized: bool,
    /// updates where the estimate was not SPD and the nominal R was used instead
    pub fallbacks: usize,
    /// smallest variance the estimate may hold [unit^2]
    pub floor: f64,
    /// smallest variance as a fraction of the nominal one (a fix is never trusted more than
    /// 1/sqrt(floor_rel) times its stated accuracy)
    pub floor_rel: f64,
    /// updates at the start that use the nominal R and do not feed the estimate: the first
    /// innovations measure the initial state error, not the measurement noise
    pub warmup: usize,
    seen: usize,
}

impl<const M: usize> AdaptiveR<M> {
    pub fn new(b: f64, floor: f64) -> Self {
        AdaptiveR { b, beta: 1.0, r_hat: SMatrix::zeros(), initialized: false, fallbacks: 0, floor, floor_rel: 0.0, warmup: 0, seen: 0 }
    }

    pub fn with_warmup(mut self, warmup: usize) -> Self {
        self.warmup = warmup;
        self
    }

    pub fn with_relative_floor(mut self, floor_rel: f64) -> Self {
        self.floor_rel = floor_rel;
        self
    }

    /// The R to use for this update, given the innovation `z`, H P^- H^T and the nominal R.
    pub fn estimate(&mut self, z: &SMatrix<f64, M, 1>, hph: &SMatrix<f64, M, M>, r_nominal: &SMatrix<f64, M, M>) -> SMatrix<f64, M, M> {
        if self.seen < self.warmup {
            self.seen += 1;
            return *r_nominal;
        }
        if !self.initialized {
            self.r_hat = *r_nominal;
            self.initialized = true;
            self.beta = 1.0;
        }
        let beta = self.beta / (self.beta + self.b); // eq. (11)
        let mut cand = (1.0 - beta) * self.r_hat + beta * (z * z.transpose() - hph); // eq. (10)
        cand = 0.5 * (cand + cand.transpose());
        let diag_ok = (0..M).all(|i| cand[(i, i)] >= self.floor.max(self.floor_rel * r_nominal[(i, i)]));
        self.beta = beta;
        if diag_ok && cand.cholesky().is_some() {
            self.r_hat = cand;
            cand
        } else {
            self.fallbacks += 1;
            *r_nominal
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    #[test]
    fn converges_to_true_noise_and_beta_to_one_minus_b() {
        // innovations with variance 4 on both axes, HPH^T = 0.5: R -> 3.5
        let mut a = AdaptiveR::<2>::new(0.99, 1e-6);
        let mut seed: u64 = 7;
        let mut gauss = || {
            // Box-Muller from a tiny LCG, deterministic
            let mut u = || {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (u1, u2) = (u(), u());
            (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
        };
        let hph = Matrix2::identity() * 0.5;
        let r0 = Matrix2::identity() * 1.0;
        let mut r = r0;
        for _ in 0..20000 {
            let z = Vector2::new(2.0 * gauss(), 2.0 * gauss());
            r = a.estimate(&z, &hph, &r0);
        }
        assert!((a.beta - 0.01).abs() < 1e-3, "{}", a.beta);
        assert!((r[(0, 0)] - 3.5).abs() < 0.8 && (r[(1, 1)] - 3.5).abs() < 0.8, "{r}");
    }

    #[test]
    fn non_spd_estimate_falls_back_to_nominal() {
        let mut a = AdaptiveR::<2>::new(0.5, 1e-3);
        let r0 = Matrix2::identity();
        let hph = Matrix2::identity() * 100.0; // z z^T - HPH^T strongly negative
        let _ = a.estimate(&Vector2::zeros(), &hph, &r0);
        let r = a.estimate(&Vector2::zeros(), &hph, &r0);
        assert_eq!(r, r0);
        assert!(a.fallbacks >= 1);
    }
}
