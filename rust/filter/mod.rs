//! Kalman filters: the 21-state loosely coupled GNSS/INS error-state filter (paper eq. 7-11)
//! with its vehicle constraints, time sequencing and RTS smoother, the adaptive measurement
//! noise estimator (eq. 10-11) shared with the visual fusion filter (eq. 12-13).
pub mod adaptive;
pub mod config;
pub mod constraints;
pub mod detector;
pub mod gins;
pub mod gins_batch;
pub mod heading_check;
pub mod sequencer;
pub mod smoother;
pub mod transition;
pub mod visual;
