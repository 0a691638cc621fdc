//! Visual odometry numerics: SE(3) helpers and Gauss-Newton PnP refinement (paper eq. 1-6).
pub mod pnp;
pub mod se3;
