//! LLH <-> ECEF and the rotation between ECEF and local ENU / NED frames.

use super::earth::{prime_vertical_radius, WGS84_A, WGS84_E2};
use nalgebra::{Matrix3, Vector3};

/// Geodetic (lat [rad], lon [rad], h [m]) to ECEF [m].
pub fn llh_to_ecef(llh: &Vector3<f64>) -> Vector3<f64> {
    let (lat, lon, h) = (llh.x, llh.y, llh.z);
    let n = prime_vertical_radius(lat);
    let (sl, cl) = lat.sin_cos();
    let (so, co) = lon.sin_cos();
    Vector3::new(
        (n + h) * cl * co,
        (n + h) * cl * so,
        (n * (1.0 - WGS84_E2) + h) * sl,
    )
}

/// ECEF [m] to geodetic (lat [rad], lon [rad], h [m]); Bowring's start then Newton steps,
/// good to well below a micrometre everywhere outside the Earth's core.
pub fn ecef_to_llh(ecef: &Vector3<f64>) -> Vector3<f64> {
    let (x, y, z) = (ecef.x, ecef.y, ecef.z);
    let p = (x * x + y * y).sqrt();
    let lon = y.atan2(x);
    if p < 1e-9 {
        let b = WGS84_A * (1.0 - WGS84_E2).sqrt();
        let lat = if z >= 0.0 { std::f64::consts::FRAC_PI_2 } else { -std::f64::consts::FRAC_PI_2 };
        return Vector3::new(lat, lon, z.abs() - b);
    }
    let mut lat = (z / (p * (1.0 - WGS84_E2))).atan();
    for _ in 0..8 {
        let n = prime_vertical_radius(lat);
        let h = p / lat.cos() - n;
        let new_lat = (z / (p * (1.0 - WGS84_E2 * n / (n + h)))).atan();
        if (new_lat - lat).abs() < 1e-15 {
            lat = new_lat;
            break;
        }
        lat = new_lat;
    }
    let n = prime_vertical_radius(lat);
    // Height from the better-conditioned component at high latitudes.
    let h = if lat.abs() > 1.0 {
        z / lat.sin() - n * (1.0 - WGS84_E2)
    } else {
        p / lat.cos() - n
    };
    Vector3::new(lat, lon, h)
}

/// Rotation R_en taking ECEF vectors into ENU at (lat, lon): v_enu = R * v_ecef.
pub fn rot_ecef_to_enu(lat: f64, lon: f64) -> Matrix3<f64> {
    let (sl, cl) = lat.sin_cos();
    let (so, co) = lon.sin_cos();
    Matrix3::new(-so, co, 0.0, -sl * co, -sl * so, cl, cl * co, cl * so, sl)
}

/// Rotation taking ECEF vectors into NED at (lat, lon).
pub fn rot_ecef_to_ned(lat: f64, lon: f64) -> Matrix3<f64> {
    let enu = rot_ecef_to_enu(lat, lon);
    Matrix3::from_rows(&[enu.row(1).into_owned(), enu.row(0).into_owned(), -enu.row(2)])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn llh_round_trip() {
        for &(lat, lon, h) in &[(0.3, 1.2, 100.0), (-1.5, -2.9, -50.0), (1.0, 0.1, 9000.0), (0.0, 0.0, 0.0)] {
            let llh = Vector3::new(lat, lon, h);
            let back = ecef_to_llh(&llh_to_ecef(&llh));
            assert!((back - llh).abs().max() < 1e-8, "{back:?} vs {llh:?}");
        }
    }

    #[test]
    fn enu_rotation_is_orthonormal() {
        let r = rot_ecef_to_enu(0.7, -1.1);
        assert!((r * r.transpose() - Matrix3::identity()).abs().max() < 1e-14);
        let n = rot_ecef_to_ned(0.7, -1.1);
        assert!((n.determinant() - 1.0).abs() < 1e-14);
    }
}
