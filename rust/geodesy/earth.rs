//! WGS84 constants, normal gravity and radii of curvature (all SI, angles in radians).

use nalgebra::Vector3;

/// WGS84 semi-major axis [m].
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// First eccentricity squared.
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);
/// Earth rotation rate [rad/s] (WGS84 / IS-GPS-200).
pub const OMEGA_E: f64 = 7.292_115_146_7e-5;
/// Earth gravitational constant GM [m^3/s^2].
pub const GM: f64 = 3.986_004_418e14;

/// The Earth quantities of one place, from one sine/cosine and one square root: radii of
/// curvature, normal gravity, Earth rate; transport rate for any velocity near it.
#[derive(Clone, Copy, Debug)]
pub struct LocalEarth {
    pub sin_lat: f64,
    pub cos_lat: f64,
    /// meridian and prime-vertical radii [m]
    pub rm: f64,
    pub rn: f64,
    /// ellipsoidal height [m] and normal gravity there [m/s^2]
    pub h: f64,
    pub g: f64,
}

impl LocalEarth {
    #[inline]
    pub fn new(lat: f64, h: f64) -> Self {
        let (s, c) = lat.sin_cos();
        let s2 = s * s;
        let w = 1.0 - WGS84_E2 * s2;
        let sw = w.sqrt();
        let rn = WGS84_A / sw;
        let rm = WGS84_A * (1.0 - WGS84_E2) / (w * sw);
        let g0 = 9.780_325_335_9 * (1.0 + 0.001_931_852_652_41 * s2) / sw;
        let g = g0 + (-3.087_691_089e-6 + 4.397_731e-9 * s2) * h + 0.721e-12 * h * h;
        LocalEarth { sin_lat: s, cos_lat: c, rm, rn, h, g }
    }

    /// Earth rotation in NED [rad/s].
    #[inline]
    pub fn earth_rate(&self) -> Vector3<f64> {
        Vector3::new(OMEGA_E * self.cos_lat, 0.0, -OMEGA_E * self.sin_lat)
    }

    /// Transport rate of NED [rad/s] for velocity `v` at height `h` (radii of this place).
    #[inline]
    pub fn transport_rate(&self, h: f64, v: &Vector3<f64>) -> Vector3<f64> {
        let rn_h = self.rn + h;
        Vector3::new(v.y / rn_h, -v.x / (self.rm + h), -v.y * self.sin_lat / (self.cos_lat * rn_h))
    }
}

/// Meridian (north-south) radius of curvature M [m] at geodetic latitude `lat` [rad].
#[inline]
pub fn meridian_radius(lat: f64) -> f64 {
    let s = lat.sin();
    let w = 1.0 - WGS84_E2 * s * s;
    WGS84_A * (1.0 - WGS84_E2) / (w * w.sqrt())
}

/// Prime-vertical (east-west) radius of curvature N [m] at geodetic latitude `lat` [rad].
#[inline]
pub fn prime_vertical_radius(lat: f64) -> f64 {
    let s = lat.sin();
    WGS84_A / (1.0 - WGS84_E2 * s * s).sqrt()
}

/// Normal gravity magnitude [m/s^2] at latitude `lat` [rad] and ellipsoidal height `h` [m]:
/// Somigliana's closed form on WGS84 with the free-air height terms KF-GINS uses.
#[inline]
pub fn normal_gravity(lat: f64, h: f64) -> f64 {
    let s2 = lat.sin().powi(2);
    let g0 = 9.780_325_335_9 * (1.0 + 0.001_931_852_652_41 * s2) / (1.0 - WGS84_E2 * s2).sqrt();
    g0 + (-3.087_691_089e-6 + 4.397_731e-9 * s2) * h + 0.721e-12 * h * h
}

/// Earth rotation expressed in the local NED frame at latitude `lat` [rad/s].
#[inline]
pub fn earth_rate_ned(lat: f64) -> Vector3<f64> {
    Vector3::new(OMEGA_E * lat.cos(), 0.0, -OMEGA_E * lat.sin())
}

/// Transport rate of the NED frame for velocity `v_ned` [m/s] at `lat` [rad], `h` [m].
#[inline]
pub fn transport_rate_ned(lat: f64, h: f64, v_ned: &Vector3<f64>) -> Vector3<f64> {
    let rm = meridian_radius(lat);
    let rn = prime_vertical_radius(lat);
    Vector3::new(
        v_ned.y / (rn + h),
        -v_ned.x / (rm + h),
        -v_ned.y * lat.tan() / (rn + h),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gravity_at_equator_and_pole() {
        assert!((normal_gravity(0.0, 0.0) - 9.7803253359).abs() < 1e-9);
        let gp = normal_gravity(std::f64::consts::FRAC_PI_2, 0.0);
        assert!((gp - 9.8321849378).abs() < 1e-4, "{gp}");
    }

    #[test]
    fn radii_at_equator() {
        assert!((prime_vertical_radius(0.0) - WGS84_A).abs() < 1e-6);
        assert!((meridian_radius(0.0) - WGS84_A * (1.0 - WGS84_E2)).abs() < 1e-6);
    }
}
