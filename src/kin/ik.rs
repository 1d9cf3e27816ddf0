//! Analytic inverse kinematics of UR-type arms: all solutions of a tool pose (8 for an ideal
//! table), and the branch nearest a given configuration.
//!
//! The closed form is the usual one for arms whose joints 2-4 are parallel (shoulder, elbow,
//! wrist 1) with a spherical-offset wrist: theta1 from the wrist centre, theta5 from the height
//! of the flange along z1, theta6 from the rotation, then a planar 2R problem for theta2/theta3
//! and theta4 from the remaining rotation. A calibrated model whose DH table departs slightly
//! from the ideal UR structure is solved analytically on its ideal twin and then refined on the
//! real model, by Newton steps from the twin's solution and by following that solution while the
//! table moves from the twin to the real one (near a singularity either alone can miss a branch).

use nalgebra::Vector6;

use super::Pose;

use super::Joints;
use super::fk::dh_transform;
use super::model::RobotModel;
use super::rotation::{rotation_log_deg, wrap_deg};

/// Most solutions kept: an ideal UR table has at most 8; a calibrated one near a singularity
/// can have a few more (a general 6R arm up to 16).
pub(crate) const MAX_SOLUTIONS: usize = 16;

/// The solutions of an IK problem (at most `MAX_SOLUTIONS`), each within the model's joint
/// limits, angles in (-180, 180].
#[derive(Debug, Clone, Copy, Default)]
pub struct IkSolutions {
    sols: [Joints; MAX_SOLUTIONS],
    len: usize,
}

impl IkSolutions {
    /// The solutions found.
    pub fn as_slice(&self) -> &[Joints] {
        &self.sols[..self.len]
    }

    /// How many solutions there are.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when the pose is unreachable (or every solution lies outside the limits).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn push_unique(&mut self, q: Joints) {
        let dup = self
            .as_slice()
            .iter()
            .any(|s| s.iter().zip(&q).all(|(a, b)| wrap_deg(a - b).abs() < 1e-7));
        if !dup && self.len < MAX_SOLUTIONS {
            self.sols[self.len] = q;
            self.len += 1;
        }
    }
}

/// Why the analytic solver cannot handle a model.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum IkError {
    /// The DH table is too far from a UR-type arm for the closed form (and its refinement).
    #[error(
        "model '{model}' is not a UR-type arm ({field} = {value}, expected about {expected}); analytic IK needs a1=a4=a5=a6=0, d2=d3=0, alpha=(90,0,0,90,-90,0)"
    )]
    NotUrStructure {
        /// Model name.
        model: String,
        /// The offending field.
        field: &'static str,
        value: f64,
        /// What a UR arm has there.
        expected: f64,
    },
}

/// For a non-ideal table (`slack` > 0) an angle `acos(c)` at least half a degree away from 0
/// and 180 deg: there the twin's two branches `+-angle` coincide, while the table's own two
/// solutions lie on either side; seeds half a degree apart reach both.
fn away_from_fold(angle: f64, slack: f64) -> f64 {
    if slack < 1e-6 {
        return angle;
    }
    let d = 0.5f64.to_radians();
    angle.clamp(d, std::f64::consts::PI - d)
}

/// How far a calibrated table may depart from the ideal structure and still be refined.
const STRUCTURE_TOLERANCE: [f64; 2] = [5.0, 2.0]; // mm, deg
const EXACT: f64 = 1e-12;

impl RobotModel {
    /// Checks the UR structure; returns whether the table is exactly ideal (no refinement).
    fn ur_structure(&self) -> Result<bool, IkError> {
        let j = &self.joints;
        // (field, value, ideal value, tolerance index: 0 = length, 1 = angle)
        let checks: [(&'static str, f64, f64, usize); 12] = [
            ("joints[0].a_mm", j[0].a_mm, 0.0, 0),
            ("joints[3].a_mm", j[3].a_mm, 0.0, 0),
            ("joints[4].a_mm", j[4].a_mm, 0.0, 0),
            ("joints[5].a_mm", j[5].a_mm, 0.0, 0),
            ("joints[1].d_mm", j[1].d_mm, 0.0, 0),
            ("joints[2].d_mm", j[2].d_mm, 0.0, 0),
            ("joints[0].alpha_deg", j[0].alpha_deg, 90.0, 1),
            ("joints[1].alpha_deg", j[1].alpha_deg, 0.0, 1),
            ("joints[2].alpha_deg", j[2].alpha_deg, 0.0, 1),
            ("joints[3].alpha_deg", j[3].alpha_deg, 90.0, 1),
            ("joints[4].alpha_deg", j[4].alpha_deg, -90.0, 1),
            ("joints[5].alpha_deg", j[5].alpha_deg, 0.0, 1),
        ];
        let mut exact = true;
        for (field, value, expected, kind) in checks {
            let dev = (value - expected).abs();
            if dev > STRUCTURE_TOLERANCE[kind] {
                return Err(IkError::NotUrStructure {
                    model: self.name.clone(),
                    field,
                    value,
                    expected,
                });
            }
            exact &= dev < EXACT;
        }
        Ok(exact)
    }

    /// The ideal UR-type twin of a slightly non-ideal table.
    fn ideal_twin(&self) -> RobotModel {
        let mut m = self.clone();
        for (i, alpha) in [90.0, 0.0, 0.0, 90.0, -90.0, 0.0].into_iter().enumerate() {
            m.joints[i].alpha_deg = alpha;
        }
        for i in [0, 3, 4, 5] {
            m.joints[i].a_mm = 0.0;
        }
        // Joints 2-4 turn about parallel axes: their d's add up to one lateral offset.
        m.joints[3].d_mm += m.joints[1].d_mm + m.joints[2].d_mm;
        m.joints[1].d_mm = 0.0;
        m.joints[2].d_mm = 0.0;
        for j in &mut m.joints {
            j.beta_deg = 0.0;
        }
        m
    }

    /// Every IK solution of a tool pose (world frame, mm). Wrist-singular poses (theta5 = 0 or
    /// 180 deg) have a free theta6; it is set to `q6_hint` deg (0 when `None`).
    pub fn ik(&self, pose: &Pose) -> Result<IkSolutions, IkError> {
        self.ik_with_hint(pose, None)
    }

    fn ik_with_hint(&self, pose: &Pose, q6_hint: Option<f64>) -> Result<IkSolutions, IkError> {
        let exact = self.ur_structure()?;
        let solver = if exact {
            self.clone()
        } else {
            self.ideal_twin()
        };
        // A slightly non-ideal table can reach a pose near the elbow or wrist singularity that
        // its ideal twin just misses: seed the refinement from the twin's nearest branch.
        let slack = if exact { 1e-9 } else { 0.02 };
        let raw = solver.ik_closed_form(pose, q6_hint.unwrap_or(0.0), slack);
        let mut out = IkSolutions::default();
        for q in raw.as_slice() {
            // Newton straight from the twin's solution, and the same solution followed while
            // the table moves from the twin to this one: near a singularity (two elbow
            // solutions a few degrees apart) either alone can land on the neighbouring branch
            // or fail, together they find both.
            let found = if exact {
                [Some(*q), None]
            } else {
                [self.newton(pose, q), self.refine(pose, q)]
            };
            for q in found.into_iter().flatten() {
                let q = q.map(wrap_deg);
                if self.within_limits(&q) {
                    out.push_unique(q);
                }
            }
        }
        Ok(out)
    }

    /// The solution nearest `q_ref` (sum of squared wrapped joint differences), expressed as
    /// the angles closest to `q_ref` that lie within the joint limits. `None` when unreachable.
    pub fn ik_nearest(&self, pose: &Pose, q_ref: &Joints) -> Result<Option<Joints>, IkError> {
        let sols = self.ik_with_hint(pose, Some(q_ref[5]))?;
        let dist = |s: &Joints| {
            s.iter()
                .zip(q_ref)
                .map(|(a, b)| wrap_deg(a - b).powi(2))
                .sum::<f64>()
        };
        let best = sols
            .as_slice()
            .iter()
            .min_by(|a, b| dist(a).total_cmp(&dist(b)));
        Ok(best.map(|s| {
            std::array::from_fn(|i| {
                let near = q_ref[i] + wrap_deg(s[i] - q_ref[i]);
                let j = &self.joints[i];
                if near < j.min_deg || near > j.max_deg {
                    s[i]
                } else {
                    near
                }
            })
        }))
    }

    /// The closed form on an exactly UR-structured table; angles in the model convention, not
    /// yet wrapped or limit-checked.
    fn ik_closed_form(&self, pose: &Pose, q6_free: f64, slack: f64) -> IkSolutions {
        let j = &self.joints;
        let (a2, a3, d4, d6) = (j[1].a_mm, j[2].a_mm, j[3].d_mm, j[5].d_mm);
        let t06 = self.base_frame().inverse() * pose * self.tool_frame().inverse();
        let p = t06.translation.vector;
        let z6 = t06.rotation * nalgebra::Vector3::z();
        let p05 = p - z6 * d6;
        let mut out = IkSolutions::default();
        let rxy = p05.x.hypot(p05.y);
        if rxy < d4.abs() * (1.0 - slack) - 1e-9 || rxy < 1e-12 {
            return out;
        }
        let psi = p05.y.atan2(p05.x);
        let phi = (d4 / rxy).clamp(-1.0, 1.0).asin();
        let theta6_free = (q6_free + j[5].offset_deg).to_radians();
        for t1 in [psi + phi, psi + std::f64::consts::PI - phi] {
            let (s1, c1) = t1.sin_cos();
            let c5 = (p.x * s1 - p.y * c1 - d4) / d6;
            if c5.abs() > 1.0 + slack {
                continue;
            }
            let t16 = dh_transform(&j[0], t1).inverse() * t06;
            let r16 = t16.rotation.matrix();
            let base5 = away_from_fold(c5.clamp(-1.0, 1.0).acos(), slack);
            for t5 in [base5, -base5] {
                let s5 = t5.sin();
                let t6 = if s5.abs() > 1e-10 {
                    (-r16[(2, 1)] / s5).atan2(r16[(2, 0)] / s5)
                } else {
                    theta6_free
                };
                let t14 = t16 * (dh_transform(&j[4], t5) * dh_transform(&j[5], t6)).inverse();
                let p14 = t14.translation.vector;
                let r14 = t14.rotation.matrix();
                let t234 = r14[(1, 0)].atan2(r14[(0, 0)]);
                let c3 = (p14.x * p14.x + p14.y * p14.y - a2 * a2 - a3 * a3) / (2.0 * a2 * a3);
                if c3.abs() > 1.0 + slack {
                    continue;
                }
                let base3 = away_from_fold(c3.clamp(-1.0, 1.0).acos(), slack);
                for t3 in [base3, -base3] {
                    let t2 = p14.y.atan2(p14.x) - (a3 * t3.sin()).atan2(a2 + a3 * t3.cos());
                    let t4 = t234 - t2 - t3;
                    let theta = [t1, t2, t3, t4, t5, t6];
                    out.push_unique(std::array::from_fn(|i| {
                        theta[i].to_degrees() - j[i].offset_deg
                    }));
                }
            }
        }
        out
    }

    /// Newton (Gauss-Newton with the geometric Jacobian) refinement of a seed on this model.
    /// The twin's solution `seed` followed while the table moves from the twin to this one in
    /// small steps.
    fn refine(&self, pose: &Pose, seed: &Joints) -> Option<Joints> {
        let twin = self.ideal_twin();
        let mut q = *seed;
        const STAGES: usize = 16;
        for k in 1..=STAGES {
            let w = k as f64 / STAGES as f64;
            let mut m = self.clone();
            for (mj, (a, b)) in m
                .joints
                .iter_mut()
                .zip(twin.joints.iter().zip(&self.joints))
            {
                mj.a_mm = a.a_mm + w * (b.a_mm - a.a_mm);
                mj.d_mm = a.d_mm + w * (b.d_mm - a.d_mm);
                mj.alpha_deg = a.alpha_deg + w * (b.alpha_deg - a.alpha_deg);
                mj.beta_deg = a.beta_deg + w * (b.beta_deg - a.beta_deg);
            }
            q = m.newton(pose, &q)?;
        }
        Some(q)
    }

    /// Damped Newton steps (at most 10 deg on any joint per step) from `seed` to a solution of
    /// this table.
    fn newton(&self, pose: &Pose, seed: &Joints) -> Option<Joints> {
        let target_r = pose.rotation;
        let mut q = *seed;
        for _ in 0..60 {
            let f = self.frames(&q);
            let dp = pose.translation.vector - f.tool.translation.vector;
            let dr = rotation_log_deg(&target_r, &f.tool.rotation).map(f64::to_radians);
            let err = Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z);
            if dp.norm() < 1e-9 && dr.norm() < 1e-12 {
                return Some(q);
            }
            let jac = super::jacobian::jacobian_from_frames(&f);
            let step = jac.lu().solve(&err)?;
            let largest = step.amax().to_degrees();
            let scale = if largest > 10.0 { 10.0 / largest } else { 1.0 };
            for i in 0..6 {
                q[i] += scale * step[i].to_degrees();
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_generating_configuration_among_eight() {
        let m = RobotModel::ur10();
        let q = [20.0, -70.0, 80.0, -30.0, 50.0, 60.0];
        let sols = m.ik(&m.fk(&q)).unwrap();
        assert_eq!(sols.len(), 8);
        assert!(
            sols.as_slice()
                .iter()
                .any(|s| s.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-7))
        );
        let near = m.ik_nearest(&m.fk(&q), &q).unwrap().unwrap();
        assert!(
            near.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-7),
            "{near:?}"
        );
    }

    #[test]
    fn unreachable_pose_has_no_solution() {
        let m = RobotModel::ur10();
        let far = Pose::translation(5000.0, 0.0, 0.0);
        assert!(m.ik(&far).unwrap().is_empty());
    }

    #[test]
    fn non_ur_model_is_refused_by_name() {
        let mut m = RobotModel::ur10();
        m.joints[1].alpha_deg = 45.0;
        let e = m.ik(&Pose::identity()).unwrap_err().to_string();
        assert!(e.contains("joints[1].alpha_deg"), "{e}");
    }

    #[test]
    fn slightly_calibrated_model_is_refined_to_exact() {
        let mut m = RobotModel::ur10();
        m.joints[1].alpha_deg = 0.05;
        m.joints[3].a_mm = 0.3;
        let q = [10.0, -60.0, 70.0, -40.0, 30.0, 20.0];
        let sols = m.ik(&m.fk(&q)).unwrap();
        assert!(
            sols.as_slice()
                .iter()
                .any(|s| s.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-6))
        );
        for s in sols.as_slice() {
            let d = (m.fk(s).translation.vector - m.fk(&q).translation.vector).norm();
            assert!(d < 1e-6, "{d}");
        }
    }
}
