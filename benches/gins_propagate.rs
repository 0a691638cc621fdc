//! `cargo bench --bench gins_propagate`: the Rust-only cost of one mechanization step and of
//! one full propagation (mechanization + 21-state covariance), without Python or I/O.
use givnav_core::filter::config::{GinsConfig, ImuNoise};
use givnav_core::filter::gins::GinsFilter;
use givnav_core::ins::imu::ImuSample;
use givnav_core::ins::state::NavState;
use nalgebra::Vector3;
use std::time::Instant;
fn main() {
    mech_only();
    let noise = ImuNoise { arw: 1e-3, vrw: 1e-3, gyro_bias_std: 1e-5, accel_bias_std: 1e-3, gyro_scale_std: 1e-3, accel_scale_std: 1e-3, corr_time: 3600.0 };
    let mut cfg = GinsConfig::with_noise(noise);
    cfg.gate.chi2 = 0.0;
    let nav = NavState::new(Vector3::new(0.53, 1.99, 20.0), Vector3::new(10.0, 0.0, 0.0), Vector3::zeros());
    let best = best_propagate_s(&cfg, nav);
    println!("propagate {:.1} ns/epoch = {:.0} epochs/s", best * 1e9, 1.0 / best);
    // the covariance once per 20 ms with the summed increments (GinsConfig.cov_interval_s)
    cfg.cov_interval_s = 0.02;
    let best = best_propagate_s(&cfg, nav);
    println!("propagate, covariance every 20 ms {:.1} ns/epoch = {:.0} epochs/s", best * 1e9, 1.0 / best);
}
fn mech_only() {
    use givnav_core::ins::mechanization::step;
    let mut nav = NavState::new(Vector3::new(0.53, 1.99, 20.0), Vector3::new(10.0, 0.0, 0.0), Vector3::zeros());
    let s = ImuSample { t: 0.005, dt: 0.005, dtheta: Vector3::new(1e-6, 2e-6, 5e-5), dvel: Vector3::new(0.0, 0.01, -0.049) };
    let n = 1_000_000;
    let t0 = Instant::now();
    for _ in 0..n { nav = step(&nav, &s, std::hint::black_box(&s)); }
    println!("mech {:.1} ns", t0.elapsed().as_secs_f64() / n as f64 * 1e9);
    std::hint::black_box(nav);
}

/// Best of 7 runs of 200k filter propagations at 200 Hz: seconds per epoch.
fn best_propagate_s(cfg: &GinsConfig, nav: NavState) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..7 {
        let mut kf = GinsFilter::new(cfg.clone(), nav, 0.0).unwrap();
        let n = 200_000;
        let t0 = Instant::now();
        for k in 1..=n {
            let s = ImuSample { t: k as f64 * 0.005, dt: 0.005, dtheta: Vector3::new(1e-6, 2e-6, 5e-5), dvel: Vector3::new(0.0, 0.01, -0.049) };
            kf.propagate(&s);
        }
        best = best.min(t0.elapsed().as_secs_f64() / n as f64);
        std::hint::black_box(&kf.p);
    }
    best
}
