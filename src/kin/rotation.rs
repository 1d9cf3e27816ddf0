//! Rotation conventions: the paper's Euler angles, UR's rotation vector, quaternions, the
//! rotation log map, and angle wrapping.
//!
//! The paper's Table II orientation is `R = Rx(yaw) * Ry(pitch) * Rz(roll)`: the column called
//! roll is the rotation about z, applied first. Euler angles wrap at +-180 deg, so arithmetic on
//! orientations goes through [`rotation_log_deg`], never through Euler differences.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Wraps an angle in degrees into (-180, 180].
pub fn wrap_deg(a: f64) -> f64 {
    let mut w = a % 360.0;
    if w <= -180.0 {
        w += 360.0;
    } else if w > 180.0 {
        w -= 360.0;
    }
    w
}

/// Paper Euler angles in degrees, in the order the paper prints them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EulerPaper {
    /// Rotation about z, applied first (the paper's "Roll" column).
    pub roll_deg: f64,
    /// Rotation about y.
    pub pitch_deg: f64,
    /// Rotation about x, applied last (the paper's "Yaw" column).
    pub yaw_deg: f64,
}

impl EulerPaper {
    /// The three angles as `[roll, pitch, yaw]` in degrees.
    pub fn as_array(&self) -> [f64; 3] {
        [self.roll_deg, self.pitch_deg, self.yaw_deg]
    }

    /// Builds the rotation `Rx(yaw) * Ry(pitch) * Rz(roll)`.
    pub fn to_rotation(&self) -> Rotation3<f64> {
        let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), self.yaw_deg.to_radians());
        let ry = Rotation3::from_axis_angle(&Vector3::y_axis(), self.pitch_deg.to_radians());
        let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), self.roll_deg.to_radians());
        rx * ry * rz
    }

    /// Extracts the paper's angles from a rotation. Pitch is in [-90, 90]; roll and yaw in
    /// (-180, 180]. At pitch = +-90 (gimbal lock) roll is set to 0.
    pub fn from_rotation(r: &Rotation3<f64>) -> Self {
        let m = r.matrix();
        // R = Rx(c) Ry(b) Rz(a): R02 = sin b, R00 = cos b cos a, R01 = -cos b sin a,
        // R12 = -sin c cos b, R22 = cos c cos b.
        let sb = m[(0, 2)].clamp(-1.0, 1.0);
        let pitch = sb.asin();
        let cb = (m[(0, 0)].powi(2) + m[(0, 1)].powi(2)).sqrt();
        let (roll, yaw) = if cb > 1e-12 {
            ((-m[(0, 1)]).atan2(m[(0, 0)]), (-m[(1, 2)]).atan2(m[(2, 2)]))
        } else {
            // Gimbal lock: only roll +- yaw is defined; put it all in yaw.
            (0.0, m[(2, 1)].atan2(m[(1, 1)]))
        };
        EulerPaper {
            roll_deg: wrap_deg(clean_zero(roll.to_degrees())),
            pitch_deg: clean_zero(pitch.to_degrees()),
            yaw_deg: wrap_deg(clean_zero(yaw.to_degrees())),
        }
    }
}

/// Turns -0.0 into 0.0 so that printed tables do not show "-0".
fn clean_zero(v: f64) -> f64 {
    if v == 0.0 { 0.0 } else { v }
}

/// Unit quaternion of a rotation, `[w, x, y, z]`, with w >= 0.
pub fn quaternion_wxyz(r: &Rotation3<f64>) -> [f64; 4] {
    let q = UnitQuaternion::from_rotation_matrix(r);
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    [s * q.w, s * q.i, s * q.j, s * q.k]
}

/// The rotation taking `model` to `measured`, as a rotation vector in degrees expressed in the
/// base frame: `log(R_measured * R_model^T)`. This is the angular part of a pose residual.
pub fn rotation_log_deg(measured: &Rotation3<f64>, model: &Rotation3<f64>) -> Vector3<f64> {
    rotation_log(&(measured * model.inverse())) * (180.0 / std::f64::consts::PI)
}

/// The rotation vector (radians) of `r`, accurate for small angles: the axis comes from the
/// skew-symmetric part and the angle from `atan2(sin, cos)`, not from `acos` of the trace,
/// which loses half the digits near the identity.
pub fn rotation_log(r: &Rotation3<f64>) -> Vector3<f64> {
    let m = r.matrix();
    let v = Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    ) * 0.5;
    let s2 = v.norm_squared();
    let c = (m.trace() - 1.0) * 0.5;
    if c > 0.0 && s2 < 1e-4 {
        // Under 0.57 deg (pose residuals): angle / sin(angle) = asin(s) / s by its series in
        // s^2 (no square root), the first omitted term (35/1152 s^8) below 1e-17.
        v * (1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * (5.0 / 112.0))))
    } else if c > -0.99 {
        let s = s2.sqrt();
        let angle = s.atan2(c);
        // angle / sin(angle) -> 1 as angle -> 0.
        let k = if s > 1e-300 { angle / s } else { 1.0 };
        v * k
    } else {
        // Near 180 deg the skew part vanishes; nalgebra's eigen-based path is exact there.
        r.scaled_axis()
    }
}

/// Projects a nearly orthonormal 3x3 matrix onto the nearest rotation. Returns `None` when the
/// matrix is further than `tol` (Frobenius norm of `M^T M - I`) from orthonormal or is a
/// reflection.
pub fn orthonormalize(m: &Matrix3<f64>, tol: f64) -> Option<Rotation3<f64>> {
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    let err = (m.transpose() * m - Matrix3::identity()).norm();
    if err > tol || m.determinant() <= 0.0 {
        return None;
    }
    Some(Rotation3::from_matrix_eps(
        m,
        1e-15,
        100,
        Rotation3::identity(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_covers_the_edges() {
        assert_eq!(wrap_deg(180.0), 180.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(540.0), 180.0);
        assert!((wrap_deg(-190.0) - 170.0).abs() < 1e-12);
        assert!((wrap_deg(359.0) + 1.0).abs() < 1e-12);
    }

    #[test]
    fn euler_round_trip() {
        for &(r, p, y) in &[
            (10.0, 20.0, 30.0),
            (-170.0, -80.0, 179.0),
            (165.557, 64.975, 121.313),
        ] {
            let e = EulerPaper {
                roll_deg: r,
                pitch_deg: p,
                yaw_deg: y,
            };
            let back = EulerPaper::from_rotation(&e.to_rotation());
            assert!((back.roll_deg - r).abs() < 1e-9, "{back:?}");
            assert!((back.pitch_deg - p).abs() < 1e-9, "{back:?}");
            assert!((back.yaw_deg - y).abs() < 1e-9, "{back:?}");
        }
    }

    #[test]
    fn log_of_a_small_rotation_is_its_angle() {
        let a = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.3);
        let b = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.1);
        let l = rotation_log_deg(&a, &b);
        assert!((l.z - 0.2f64.to_degrees()).abs() < 1e-9);
        assert!(l.x.abs() < 1e-12 && l.y.abs() < 1e-12);
    }

    #[test]
    fn log_is_accurate_near_identity_and_near_half_turn() {
        for angle in [1e-9, 1e-6, 1e-3, 1.0, 3.0, std::f64::consts::PI - 1e-6] {
            let axis = nalgebra::Unit::new_normalize(Vector3::new(0.3, -0.5, 0.8));
            let r = Rotation3::from_axis_angle(&axis, angle);
            let l = rotation_log(&r);
            let rel = (l - axis.into_inner() * angle).norm() / angle;
            assert!(rel < 1e-9, "angle {angle}: relative error {rel}");
        }
        // Either side of the switch from the series to atan2.
        for angle in [2e-3, 5e-3, 9.9e-3, 1.01e-2, 2e-2] {
            let axis = nalgebra::Unit::new_normalize(Vector3::new(-0.7, 0.2, 0.4));
            let l = rotation_log(&Rotation3::from_axis_angle(&axis, angle));
            let rel = (l - axis.into_inner() * angle).norm() / angle;
            assert!(rel < 1e-12, "angle {angle}: relative error {rel}");
        }
    }

    #[test]
    fn orthonormalize_rejects_junk() {
        assert!(orthonormalize(&Matrix3::identity(), 1e-3).is_some());
        assert!(orthonormalize(&(Matrix3::identity() * 2.0), 1e-3).is_none());
        assert!(orthonormalize(&(-Matrix3::identity()), 1e-3).is_none());
    }
}
