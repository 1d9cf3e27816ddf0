//! The optical tracker as the emulator models it: an OptiTrack V120:Trio tracking the tool's
//! marker rigid body, reporting its pose in the camera frame (eq. 15: `T_c = T * FK(q) *
//! T_tool`). Position noise is anisotropic, larger along the camera's line of sight (its z
//! axis) than across it; orientation noise is a small random rotation.
//!
//! The geometry is done with glam (f64): camera extrinsics, the rigid-body transform and the
//! noise live in the camera's own frame.

use glam::{DAffine3, DMat3, DQuat, DVec3};
use rand::rngs::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use jointwatch_kin::Pose;

/// Eq. 14 of the paper: the robot base frame in the camera frame (mm), as printed. Its rotation
/// block is orthonormal only to about 1e-3; [`camera_from_base`] re-orthonormalises it.
pub(crate) const PAPER_T: [[f64; 4]; 3] = [
    [-0.7548, -0.6395, -0.1459, 287.0956],
    [0.5397, -0.7319, 0.4160, -529.8563],
    [-0.3729, 0.23353, 0.8976, 257.4139],
];

/// Noise of the optical rigid body (1 sigma).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OpticalNoise {
    /// Along the line of sight, mm.
    pub along_mm: f64,
    /// Across the line of sight (each of two axes), mm.
    pub across_mm: f64,
    /// Orientation, per axis, deg.
    pub rot_deg: f64,
}

impl Default for OpticalNoise {
    /// About a V120:Trio at a 1-2 m working distance: 0.5 mm along, 0.12 mm across, 0.05 deg.
    fn default() -> Self {
        OpticalNoise {
            along_mm: 0.5,
            across_mm: 0.12,
            rot_deg: 0.05,
        }
    }
}

/// Converts a pose to glam.
pub fn to_glam(p: &Pose) -> DAffine3 {
    let m = p.rotation.matrix();
    let cols = [
        DVec3::new(m[(0, 0)], m[(1, 0)], m[(2, 0)]),
        DVec3::new(m[(0, 1)], m[(1, 1)], m[(2, 1)]),
        DVec3::new(m[(0, 2)], m[(1, 2)], m[(2, 2)]),
    ];
    let t = p.translation.vector;
    DAffine3::from_mat3_translation(
        DMat3::from_cols(cols[0], cols[1], cols[2]),
        DVec3::new(t.x, t.y, t.z),
    )
}

/// Converts a glam transform (rotation part orthonormal) to a pose.
pub(crate) fn from_glam(a: &DAffine3) -> Pose {
    let m = a.matrix3;
    let r = nalgebra::Matrix3::new(
        m.x_axis.x, m.y_axis.x, m.z_axis.x, m.x_axis.y, m.y_axis.y, m.z_axis.y, m.x_axis.z,
        m.y_axis.z, m.z_axis.z,
    );
    let t = a.translation;
    Pose::from_parts(
        nalgebra::Translation3::new(t.x, t.y, t.z),
        nalgebra::Rotation3::from_matrix_unchecked(r),
    )
}

/// Eq. 14's transform with its rotation projected onto the nearest rotation (polar
/// decomposition), as a glam affine map from base to camera coordinates.
pub fn camera_from_base() -> DAffine3 {
    let m = nalgebra::Matrix3::from_fn(|r, c| PAPER_T[r][c]);
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u.expect("u requested"), svd.v_t.expect("v requested"));
    let r = u * vt;
    let pose = Pose::from_parts(
        nalgebra::Translation3::new(PAPER_T[0][3], PAPER_T[1][3], PAPER_T[2][3]),
        nalgebra::Rotation3::from_matrix_unchecked(r),
    );
    to_glam(&pose)
}

/// An emulated optical tracker.
#[derive(Debug, Clone)]
pub struct OpticalTracker {
    /// Base to camera, as the producer believes it (eq. 14).
    pub camera_from_base: DAffine3,
    /// Base to camera as it really is: the believed one after a misregistration (identity when
    /// the registration is exact).
    pub(crate) true_camera_from_base: DAffine3,
    /// Flange to marker rigid body, as the producer believes it.
    pub flange_to_body: DAffine3,
    /// Flange to marker rigid body as it really is.
    pub(crate) true_flange_to_body: DAffine3,
    /// Noise levels.
    pub noise: OpticalNoise,
}

impl OpticalTracker {
    /// The paper's rig: eq. 14 extrinsics, a marker body 60 mm out along the tool axis.
    pub fn paper_rig(noise: OpticalNoise) -> Self {
        let c = camera_from_base();
        OpticalTracker {
            camera_from_base: c,
            true_camera_from_base: c,
            flange_to_body: DAffine3::from_translation(DVec3::new(0.0, 0.0, 60.0)),
            true_flange_to_body: DAffine3::from_translation(DVec3::new(0.0, 0.0, 60.0)),
            noise,
        }
    }

    /// The same rig whose real camera-to-base registration is off by `error`, a transform in
    /// the base frame: every measured base-frame pose comes out as `error` times the true one.
    /// A pure yaw error looks exactly like a joint-1 offset until the cell is commissioned.
    pub(crate) fn with_misregistration(mut self, error: &jointwatch_kin::FrameSpec) -> Self {
        self.true_camera_from_base = self.camera_from_base * to_glam(&error.isometry());
        self
    }

    /// The same rig whose marker body really sits at `error` (in the body frame) from where the
    /// producer believes it.
    pub(crate) fn with_body_error(mut self, error: &jointwatch_kin::FrameSpec) -> Self {
        self.true_flange_to_body = self.flange_to_body * to_glam(&error.isometry());
        self
    }

    /// The rigid body's pose in the camera frame as the tracker reports it, for a true flange
    /// pose in the base frame.
    pub fn measure(&self, flange_in_base: &Pose, rng: &mut ChaCha8Rng) -> DAffine3 {
        let truth = self.true_camera_from_base * to_glam(flange_in_base) * self.true_flange_to_body;
        let n = |sd: f64, rng: &mut ChaCha8Rng| {
            if sd > 0.0 {
                Normal::new(0.0, sd).expect("finite sd").sample(rng)
            } else {
                0.0
            }
        };
        let dp = DVec3::new(
            n(self.noise.across_mm, rng),
            n(self.noise.across_mm, rng),
            n(self.noise.along_mm, rng),
        );
        let sd = self.noise.rot_deg.to_radians();
        let w = DVec3::new(n(sd, rng), n(sd, rng), n(sd, rng));
        let dq = if w.length() > 0.0 {
            DQuat::from_scaled_axis(w)
        } else {
            DQuat::IDENTITY
        };
        let rot = DMat3::from_quat(dq) * truth.matrix3;
        DAffine3::from_mat3_translation(rot, truth.translation + dp)
    }

    /// Back to the flange pose in the base frame: `T^-1 * T_c * T_tool^-1`.
    pub(crate) fn flange_in_base(&self, body_in_camera: &DAffine3) -> Pose {
        let a = self.camera_from_base.inverse() * *body_in_camera * self.flange_to_body.inverse();
        // Re-orthonormalise the (numerically) rotation part.
        let q = DQuat::from_mat3(&a.matrix3).normalize();
        from_glam(&DAffine3::from_mat3_translation(
            DMat3::from_quat(q),
            a.translation,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use jointwatch_kin::RobotModel;
    use rand::SeedableRng;

    #[test]
    fn noise_free_round_trip_and_anisotropy() {
        let c = camera_from_base();
        let r = c.matrix3;
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        assert!(
            (r * r.transpose() - DMat3::IDENTITY)
                .to_cols_array()
                .iter()
                .all(|v| v.abs() < 1e-12)
        );
        let pose = RobotModel::ur10().fk(&[10.0, -80.0, 70.0, -60.0, 80.0, 20.0]);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let clean = OpticalTracker::paper_rig(OpticalNoise {
            along_mm: 0.0,
            across_mm: 0.0,
            rot_deg: 0.0,
        });
        let back = clean.flange_in_base(&clean.measure(&pose, &mut rng));
        assert!((back.translation.vector - pose.translation.vector).norm() < 1e-9);
        // Errors in the base frame are largest along the camera's z axis seen from the base.
        let noisy = OpticalTracker::paper_rig(OpticalNoise::default());
        let los = c.matrix3.transpose() * DVec3::Z;
        let (mut along, mut across) = (0.0, 0.0);
        for _ in 0..4000 {
            let e = noisy
                .flange_in_base(&noisy.measure(&pose, &mut rng))
                .translation
                .vector
                - pose.translation.vector;
            let e = DVec3::new(e.x, e.y, e.z);
            along += e.dot(los).powi(2);
            across += (e - los * e.dot(los)).length_squared() / 2.0;
        }
        let (along, across) = ((along / 4000.0).sqrt(), (across / 4000.0).sqrt());
        assert!((along - 0.5).abs() < 0.1, "along {along}");
        assert!(across < 0.3 && across > 0.05, "across {across}");
    }
}
