//! The identification Jacobian: at one configuration, how the modelled tool pose moves per
//! unit of each calibration parameter, in the world frame (position mm, rotation deg, the same
//! units as the pose residual). Each column is the twist of one parameter's motion carried to
//! the tool point: a zero offset turns the tool about its joint's axis, a `d` slides it along
//! that axis, an `a` along the link's x axis, a twist turns it about x at the link's end, a
//! Hayati tilt about the y axis there; the base correction moves the whole arm in the world,
//! the tool correction moves the tool point in its own frame; the delay moves it along the
//! path the joints take. Checked against finite differences of forward kinematics in the tests.

use nalgebra::{Matrix3, Rotation3, Translation3, Vector3};

use super::params::Param;
use jointwatch_kin::{Joints, Pose, RobotModel};

const DEG: f64 = std::f64::consts::PI / 180.0;

/// The axes and points of one link that its parameters act on, world frame.
#[derive(Debug, Clone, Copy)]
struct LinkAxes {
    /// The joint's axis (z of the frame before the link) and a point on it.
    z_prev: Vector3<f64>,
    o_prev: Vector3<f64>,
    /// The link's x axis (after the joint's rotation) and its end point.
    x: Vector3<f64>,
    o: Vector3<f64>,
    /// The y axis after the twist (what a Hayati tilt turns about).
    y_twisted: Vector3<f64>,
}

fn rot(axis: &nalgebra::Unit<Vector3<f64>>, angle_rad: f64) -> Pose {
    Pose::from_parts(
        Translation3::identity(),
        Rotation3::from_axis_angle(axis, angle_rad),
    )
}

/// Forward kinematics with every link's axes, and the tool pose.
fn chain(model: &RobotModel, q: &Joints) -> ([LinkAxes; 6], Pose) {
    let mut f = model.base_frame();
    let mut links = [LinkAxes {
        z_prev: Vector3::zeros(),
        o_prev: Vector3::zeros(),
        x: Vector3::zeros(),
        o: Vector3::zeros(),
        y_twisted: Vector3::zeros(),
    }; 6];
    for (i, j) in model.joints.iter().enumerate() {
        let col = |p: &Pose, c: usize| -> Vector3<f64> { p.rotation.matrix().column(c).into() };
        let z_prev = col(&f, 2);
        let o_prev = f.translation.vector;
        let f1 = f * rot(&Vector3::z_axis(), (q[i] + j.offset_deg) * DEG);
        let f2 = f1 * Translation3::new(j.a_mm, 0.0, j.d_mm);
        let f3 = f2 * rot(&Vector3::x_axis(), j.alpha_deg * DEG);
        links[i] = LinkAxes {
            z_prev,
            o_prev,
            x: col(&f1, 0),
            o: f2.translation.vector,
            y_twisted: col(&f3, 1),
        };
        f = if j.beta_deg == 0.0 {
            f3
        } else {
            f3 * rot(&Vector3::y_axis(), j.beta_deg * DEG)
        };
    }
    (links, f * model.tool_frame())
}

/// The tool pose at `q` (the joints where they are: deflected by their load where the model
/// is compliant) and, in `out` (one column of six per parameter), its motion per unit of each
/// parameter. `qdot_deg_per_ms` is the joints' velocity at the pose's instant (for the delay
/// column: a pose that shows the arm `D` ms earlier shows the joints `-qdot D` back);
/// `load_nm` gravity's torque on each joint (for the compliance columns).
pub fn jacobian(
    model: &RobotModel,
    q: &Joints,
    qdot_deg_per_ms: &Joints,
    load_nm: &Joints,
    params: &[Param],
    out: &mut [[f64; 6]],
) -> Pose {
    let (links, tool) = chain(model, q);
    let p = tool.translation.vector;
    let r_tool: Matrix3<f64> = *tool.rotation.matrix();
    // A rotation of one radian about `axis` through `point`, per degree: linear mm/deg, angular
    // deg/deg.
    let turn = |axis: Vector3<f64>, point: Vector3<f64>| -> [f64; 6] {
        let v = axis.cross(&(p - point)) * DEG;
        [v.x, v.y, v.z, axis.x, axis.y, axis.z]
    };
    let slide = |dir: Vector3<f64>| -> [f64; 6] { [dir.x, dir.y, dir.z, 0.0, 0.0, 0.0] };
    for (col, param) in out.iter_mut().zip(params) {
        *col = match *param {
            Param::Theta(i) => turn(links[i].z_prev, links[i].o_prev),
            Param::D(i) => slide(links[i].z_prev),
            Param::A(i) => slide(links[i].x),
            Param::Alpha(i) => turn(links[i].x, links[i].o),
            Param::Beta(i) => turn(links[i].y_twisted, links[i].o),
            Param::BaseTranslation(k) => slide(Vector3::ith(k, 1.0)),
            Param::BaseRotation(k) => turn(Vector3::ith(k, 1.0), Vector3::zeros()),
            Param::ToolTranslation(k) => slide(r_tool.column(k).into()),
            Param::ToolRotation(k) => {
                let a = r_tool.column(k);
                [0.0, 0.0, 0.0, a.x, a.y, a.z]
            }
            Param::Delay => {
                let mut c = [0.0; 6];
                for (i, l) in links.iter().enumerate() {
                    let t = turn(l.z_prev, l.o_prev);
                    for r in 0..6 {
                        c[r] -= t[r] * qdot_deg_per_ms[i];
                    }
                }
                c
            }
            Param::Compliance(i) => {
                let t = turn(links[i].z_prev, links[i].o_prev);
                t.map(|v| v * load_nm[i] * 1e-3)
            }
        };
    }
    tool
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calib::params::{Scope, apply, parameters};
    use jointwatch_kin::rotation::rotation_log_deg;

    /// Every column against a central difference of forward kinematics under the same step
    /// the fit takes, on a model with no zero term (every link tilted and offset).
    #[test]
    fn columns_match_finite_differences_of_forward_kinematics() {
        let mut m = RobotModel::ur10();
        m.base = Some(jointwatch_kin::FrameSpec {
            xyz_mm: [3.0, -2.0, 1.0],
            rotvec_deg: [0.4, -0.3, 0.2],
        });
        m.tool = Some(jointwatch_kin::FrameSpec {
            xyz_mm: [1.0, 2.0, 60.0],
            rotvec_deg: [0.1, 0.2, -0.3],
        });
        for (i, j) in m.joints.iter_mut().enumerate() {
            j.a_mm += 0.5 - 0.1 * i as f64;
            j.d_mm += 0.3;
            j.alpha_deg += 0.05;
            j.offset_deg += 0.02 * i as f64;
        }
        m.joints[1].beta_deg = 0.03;
        m.compliance_deg_per_knm = Some([0.0, 0.2, 0.25, 0.9, 1.1, 0.0]);
        let mut params = parameters(&m, Scope::Full, true);
        params.extend((1..6).map(Param::Compliance));
        let load = [0.0, -90.0, -35.0, 4.0, -1.5, 0.2];
        assert_eq!(
            params
                .iter()
                .filter(|p| matches!(p, Param::Beta(_)))
                .count(),
            2
        );
        let q = [20.0, -100.0, 80.0, -70.0, 60.0, 30.0];
        let qdot = [0.03, -0.02, 0.05, 0.01, -0.04, 0.06];
        let mut cols = vec![[0.0; 6]; params.len()];
        let tool = jacobian(&m, &q, &qdot, &load, &params, &mut cols);
        assert!((tool.translation.vector - m.fk(&q).translation.vector).norm() < 1e-9);
        let h = 1e-5;
        for (k, p) in params.iter().enumerate() {
            let pose_at = |step: f64| {
                let mut mm = m.clone();
                let mut delay = 0.0;
                let mut d = vec![0.0; params.len()];
                d[k] = step;
                apply(&mut mm, &mut delay, &params, &d);
                // The delay shows the joints `delay` ms earlier; a compliance change bends them
                // by the load (the columns are taken at the deflected joints).
                let qq: Joints = std::array::from_fn(|i| q[i] - qdot[i] * delay);
                let dc = |m: &RobotModel| m.compliance_deg_per_knm.unwrap_or_default();
                let (c1, c0) = (dc(&mm), dc(&m));
                let change: [f64; 6] = std::array::from_fn(|i| c1[i] - c0[i]);
                mm.fk(&jointwatch_kin::gravity::deflected(&qq, &change, &load))
            };
            let (a, b) = (pose_at(h), pose_at(-h));
            let dp = (a.translation.vector - b.translation.vector) / (2.0 * h);
            let dr = rotation_log_deg(&a.rotation, &b.rotation) / (2.0 * h);
            let want = [dp.x, dp.y, dp.z, dr.x, dr.y, dr.z];
            for r in 0..6 {
                assert!(
                    (cols[k][r] - want[r]).abs() < 1e-5 * (1.0 + want[r].abs()),
                    "{}: row {r}: {} vs {}",
                    p.name(),
                    cols[k][r],
                    want[r]
                );
            }
        }
    }
}
