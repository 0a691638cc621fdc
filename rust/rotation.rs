//! SO(3) helpers: skew, exp/log, DCM <-> quaternion <-> Euler (ZYX: yaw, pitch, roll).
//!
//! Quaternions are Hamilton, scalar first [w, x, y, z]; a DCM `c_nb` maps body vectors into the
//! navigation frame (v_n = C_nb v_b). Euler angles are [roll, pitch, yaw] in radians.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

#[inline]
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Rodrigues: exp of the rotation vector `phi` [rad] as a DCM.
pub fn so3_exp(phi: &Vector3<f64>) -> Matrix3<f64> {
    let th = phi.norm();
    let k = skew(phi);
    if th < 1e-8 {
        return Matrix3::identity() + k + 0.5 * k * k;
    }
    let a = th.sin() / th;
    let b = (1.0 - th.cos()) / (th * th);
    Matrix3::identity() + a * k + b * k * k
}

/// Log of a DCM as a rotation vector [rad]; exact near 0 and near pi.
pub fn so3_log(r: &Matrix3<f64>) -> Vector3<f64> {
    UnitQuaternion::from_matrix_eps(r, 1e-12, 100, UnitQuaternion::identity()).scaled_axis()
}

/// Quaternion of the rotation vector `phi` [rad], exact for any angle.
pub fn quat_from_rotvec(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*phi)
}

/// DCM C_nb from [roll, pitch, yaw] (ZYX sequence).
pub fn euler_to_dcm(rpy: &Vector3<f64>) -> Matrix3<f64> {
    let (sr, cr) = rpy.x.sin_cos();
    let (sp, cp) = rpy.y.sin_cos();
    let (sy, cy) = rpy.z.sin_cos();
    Matrix3::new(
        cp * cy,
        -cr * sy + sr * sp * cy,
        sr * sy + cr * sp * cy,
        cp * sy,
        cr * cy + sr * sp * sy,
        -sr * cy + cr * sp * sy,
        -sp,
        sr * cp,
        cr * cp,
    )
}

/// [roll, pitch, yaw] from C_nb; pitch is clamped at +-90 deg where the sequence is singular.
pub fn dcm_to_euler(c: &Matrix3<f64>) -> Vector3<f64> {
    let pitch = (-c[(2, 0)]).clamp(-1.0, 1.0).asin();
    let roll = c[(2, 1)].atan2(c[(2, 2)]);
    let yaw = c[(1, 0)].atan2(c[(0, 0)]);
    Vector3::new(roll, pitch, yaw)
}

pub fn dcm_to_quat(c: &Matrix3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_matrix_eps(c, 1e-12, 100, UnitQuaternion::identity())
}

pub fn quat_to_dcm(q: &UnitQuaternion<f64>) -> Matrix3<f64> {
    q.to_rotation_matrix().into_inner()
}

/// Builds a unit quaternion from [w, x, y, z], normalising it.
pub fn quat_from_wxyz(w: f64, x: f64, y: f64, z: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_log_round_trip() {
        for v in [Vector3::new(0.1, -0.2, 0.3), Vector3::new(1e-10, 0.0, 0.0), Vector3::new(3.0, 0.5, -0.2)] {
            let back = so3_log(&so3_exp(&v));
            assert!((back - v).norm() < 1e-9, "{back:?} vs {v:?}");
        }
    }

    #[test]
    fn euler_round_trip_and_quat() {
        let rpy = Vector3::new(0.1, -0.4, 2.5);
        let c = euler_to_dcm(&rpy);
        assert!((dcm_to_euler(&c) - rpy).norm() < 1e-12);
        let q = dcm_to_quat(&c);
        assert!((quat_to_dcm(&q) - c).abs().max() < 1e-12);
        // nalgebra's own Euler convention agrees with ZYX.
        let r = nalgebra::Rotation3::from_euler_angles(rpy.x, rpy.y, rpy.z);
        assert!((r.matrix() - c).abs().max() < 1e-12);
    }
}
