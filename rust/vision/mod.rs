//! Visual odometry numerics: SE(3) helpers, guided descriptor matching, Gauss-Newton PnP
//! refinement (paper eq. 1-6), a frame's rolling-shutter rotation beside its pose, and windowed
//! bundle adjustment.
pub mod matching;
pub mod pnp;
pub mod rolling_shutter;
pub mod ba;
pub mod se3;
