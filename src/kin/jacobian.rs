//! The geometric Jacobian: how the tool pose moves per joint, in the world frame.
//!
//! Column j is `[z_{j-1} x (p_tool - p_{j-1}); z_{j-1}]`: the first-order pose change of a
//! unit offset on joint j, which is what a constant joint fault looks like at the tool.

use nalgebra::{Matrix6, Vector6};

use super::Joints;
use super::fk::ChainFrames;
use super::model::RobotModel;

/// Geometric Jacobian columns from precomputed frames: rows (vx, vy, vz) in mm/rad and
/// (wx, wy, wz) in rad/rad.
pub fn jacobian_from_frames(f: &ChainFrames) -> Matrix6<f64> {
    let p_end = f.tool.translation.vector;
    let mut j = Matrix6::zeros();
    for i in 0..6 {
        let z = f.axis(i);
        let lin = z.cross(&(p_end - f.axis_origin(i).coords));
        j.set_column(i, &Vector6::new(lin.x, lin.y, lin.z, z.x, z.y, z.z));
    }
    j
}

impl RobotModel {
    /// Geometric Jacobian at `q` (mm/rad for the linear rows, rad/rad for the angular rows).
    pub fn jacobian(&self, q: &Joints) -> Matrix6<f64> {
        jacobian_from_frames(&self.frames(q))
    }

    /// Geometric Jacobian per degree of joint motion: linear rows in mm/deg, angular rows in
    /// deg/deg. A fault of delta deg on joint j moves the pose by column j times delta.
    pub fn jacobian_per_deg(&self, q: &Joints) -> Matrix6<f64> {
        let mut j = self.jacobian(q);
        let k = std::f64::consts::PI / 180.0;
        for c in 0..6 {
            for r in 0..3 {
                j[(r, c)] *= k;
            }
        }
        j
    }
}
