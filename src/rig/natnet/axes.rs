//! Motive's frame against the cell's. Motive streams Y-up by default (its ground plane is
//! x-z) and in metres; the cell frame of eq. 14 (the optical tracker's, in which the robot
//! base is registered) is Z-up, in millimetres. Converting is a rotation of +90 deg about x,
//! `(x, y, z) -> (x, -z, y)`, and a scale; a Motive set to stream Z-up needs the scale only.
//! The rigid body's own axes are kept: only the world frame it is expressed in changes.

use glam::{DAffine3, DMat3, DQuat, DVec3};

/// Which axis Motive streams up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum UpAxis {
    /// Motive's default.
    #[default]
    Y,
    /// Motive's "Up Axis: Z" streaming setting.
    Z,
}

impl jointwatch_util::named::Named for UpAxis {
    const ALL: &'static [Self] = &[UpAxis::Y, UpAxis::Z];
    fn name(self) -> &'static str {
        match self {
            UpAxis::Y => "y",
            UpAxis::Z => "z",
        }
    }
}

/// How Motive's frame maps to the cell's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotiveAxes {
    /// Motive's up axis.
    pub up: UpAxis,
    /// Millimetres per Motive unit (1000 for metres, Motive's default).
    pub mm_per_unit: f64,
}

impl Default for MotiveAxes {
    fn default() -> Self {
        MotiveAxes {
            up: UpAxis::Y,
            mm_per_unit: 1000.0,
        }
    }
}

impl MotiveAxes {
    /// The rotation taking Motive's axes to the cell's.
    fn cell_from_motive(&self) -> DMat3 {
        match self.up {
            UpAxis::Y => DMat3::from_cols(DVec3::X, DVec3::Z, -DVec3::Y),
            UpAxis::Z => DMat3::IDENTITY,
        }
    }

    /// A rigid body's pose in Motive's frame (position, quaternion x y z w) in the cell frame
    /// (mm).
    pub(crate) fn to_cell(self, position: [f32; 3], xyzw: [f32; 4]) -> DAffine3 {
        let r = self.cell_from_motive();
        let p = DVec3::new(position[0] as f64, position[1] as f64, position[2] as f64);
        let q = DQuat::from_xyzw(
            xyzw[0] as f64,
            xyzw[1] as f64,
            xyzw[2] as f64,
            xyzw[3] as f64,
        )
        .normalize();
        DAffine3::from_mat3_translation(r * DMat3::from_quat(q), r * p * self.mm_per_unit)
    }

    /// A pose in the cell frame (mm) as Motive streams it: position and quaternion (x y z w).
    pub fn to_motive(&self, a: &DAffine3) -> ([f32; 3], [f32; 4]) {
        let rt = self.cell_from_motive().transpose();
        let p = rt * a.translation / self.mm_per_unit;
        let q = DQuat::from_mat3(&(rt * a.matrix3)).normalize();
        (
            [p.x as f32, p.y as f32, p.z as f32],
            [q.x as f32, q.y as f32, q.z as f32, q.w as f32],
        )
    }

    /// A point in the cell frame (mm) in Motive's.
    pub(crate) fn point_to_motive(&self, p: DVec3) -> [f32; 3] {
        let p = self.cell_from_motive().transpose() * p / self.mm_per_unit;
        [p.x as f32, p.y as f32, p.z as f32]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motive_up_is_the_cells_up_and_a_pose_round_trips_to_float_precision() {
        let a = MotiveAxes::default();
        // Motive's +y (up) is the cell's +z; Motive's +z is the cell's -y.
        let up = a.to_cell([0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]);
        assert!((up.translation - DVec3::new(0.0, 0.0, 1000.0)).length() < 1e-9);
        let fwd = a.to_cell([0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]);
        assert!((fwd.translation - DVec3::new(0.0, -1000.0, 0.0)).length() < 1e-9);
        let pose = DAffine3::from_mat3_translation(
            DMat3::from_quat(DQuat::from_euler(glam::EulerRot::ZYX, 0.3, -0.4, 1.1)),
            DVec3::new(412.5, -230.25, 1250.0),
        );
        for up in [UpAxis::Y, UpAxis::Z] {
            let a = MotiveAxes {
                up,
                mm_per_unit: 1000.0,
            };
            let (p, q) = a.to_motive(&pose);
            let back = a.to_cell(p, q);
            assert!(
                (back.translation - pose.translation).length() < 1e-3,
                "{up:?}"
            );
            let d = back.matrix3 * pose.matrix3.transpose();
            let angle = DQuat::from_mat3(&d).angle_between(DQuat::IDENTITY);
            assert!(angle < 1e-6, "{angle}");
        }
    }
}
