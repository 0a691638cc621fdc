//! Strapdown inertial navigation: the navigation state, IMU increments and their compensation,
//! and the mechanization step. The navigation frame is NED internally (as KF-GINS); the Python
//! layer converts to the ENU users see.
pub mod imu;
pub mod mechanization;
pub mod state;
pub mod synthesis;
