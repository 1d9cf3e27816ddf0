//! Forward kinematics of a DH chain: the frame of every joint and the tool pose.

use nalgebra::{Matrix3, Point3, Rotation3, Translation3, Vector3};

use super::Joints;
use super::Pose;
use super::model::{DhJoint, RobotModel};

/// The link transform `Rz(theta) Tz(d) Tx(a) Rx(alpha)` (eq. 1 of the paper), in mm, built
/// directly as the matrix of eq. 1, then `Ry(beta)` when the row has a Hayati tilt.
pub(crate) fn dh_transform(j: &DhJoint, theta_rad: f64) -> Pose {
    let (st, ct) = theta_rad.sin_cos();
    let (sa, ca) = j.alpha_deg.to_radians().sin_cos();
    let a = dh_matrix(st, ct, sa, ca, j.a_mm, j.d_mm);
    if j.beta_deg == 0.0 {
        return a;
    }
    a * Pose::from_parts(
        Translation3::identity(),
        Rotation3::from_axis_angle(&Vector3::y_axis(), j.beta_deg.to_radians()),
    )
}

#[inline]
fn dh_matrix(st: f64, ct: f64, sa: f64, ca: f64, a: f64, d: f64) -> Pose {
    #[rustfmt::skip]
    let r = Matrix3::new(
        ct, -st * ca, st * sa,
        st, ct * ca, -ct * sa,
        0.0, sa, ca,
    );
    Pose::from_parts(
        Translation3::new(a * ct, a * st, d),
        Rotation3::from_matrix_unchecked(r),
    )
}

/// Every frame of the chain for one configuration, in the world frame (base frame applied).
#[derive(Debug, Clone, Copy)]
pub struct ChainFrames {
    /// `joint[0]` is the DH base frame, `joint[i]` the frame after joint i (`joint[6]` = flange).
    pub joint: [Pose; 7],
    /// The tool point: flange times the model's tool frame.
    pub tool: Pose,
}

impl ChainFrames {
    /// Axis of joint `i` (0-based) in the world frame: z of the frame before it.
    pub fn axis(&self, i: usize) -> Vector3<f64> {
        self.joint[i].rotation * Vector3::z()
    }

    /// A point on the axis of joint `i` (0-based): origin of the frame before it.
    pub(crate) fn axis_origin(&self, i: usize) -> Point3<f64> {
        Point3::from(self.joint[i].translation.vector)
    }
}

/// A model's chain with everything that does not depend on the joints worked out once: base
/// and tool frames, and each link's `sin`/`cos` of alpha. The daemon's hot path uses it: it
/// takes `sin`/`cos` in degrees inline ([`super::trig`]) and applies each link's rotations to
/// the frame's columns directly (at most 48 flops a link instead of a general 63-flop product,
/// fewer where a link's a, d or twist make terms zero), so its frames agree with
/// [`RobotModel::frames`] to rounding (about 1e-13 mm), not bit for bit.
#[derive(Debug, Clone)]
pub struct Chain {
    base: Pose,
    /// The tool frame; `None` when the model has none (the flange is the tool point).
    tool: Option<Pose>,
    /// Per link: sin alpha, cos alpha, a, d, zero offset (deg).
    links: [[f64; 5]; 6],
    /// Per link: sin and cos of the Hayati tilt beta.
    tilts: [[f64; 2]; 6],
    /// Whether any link is tilted (a calibrated table); nominal tables take the plain path.
    tilted: bool,
    /// Per link: a and d as the model has them, before [`Self::set_length_scale`].
    lengths: [[f64; 2]; 6],
}

impl Chain {
    /// The chain of `m`.
    pub fn new(m: &RobotModel) -> Self {
        Chain {
            base: m.base_frame(),
            tool: m.tool.map(|_| m.tool_frame()),
            links: std::array::from_fn(|i| {
                let j = &m.joints[i];
                // In degrees, so that a twist of a whole number of quarter turns (every UR
                // link's) has its sine and cosine exactly 0 and +-1.
                let (sa, ca) = super::trig::sin_cos_deg(j.alpha_deg);
                [sa, ca, j.a_mm, j.d_mm, j.offset_deg]
            }),
            tilts: std::array::from_fn(|i| {
                let (sb, cb) = super::trig::sin_cos_deg(m.joints[i].beta_deg);
                [sb, cb]
            }),
            tilted: m.joints.iter().any(|j| j.beta_deg != 0.0),
            lengths: std::array::from_fn(|i| [m.joints[i].a_mm, m.joints[i].d_mm]),
        }
    }

    /// Scales every link's a and d by `k` against the model's (a uniform growth of the links,
    /// as warming does); 1 is the model itself.
    pub fn set_length_scale(&mut self, k: f64) {
        for (link, [a, d]) in self.links.iter_mut().zip(self.lengths) {
            link[2] = a * k;
            link[3] = d * k;
        }
    }

    /// Puts the base frame and the tool frame (on the flange) where they are now (a
    /// registration's creep tracked online); the links stay.
    pub fn set_frames(&mut self, base: Pose, tool: Pose) {
        self.base = base;
        self.tool = Some(tool);
    }

    /// All frames at `q`. A table with Hayati tilts takes its own copy of the chain, out of
    /// line, in which every link applies its tilt (an untilted link's is exactly the identity);
    /// a nominal one never meets the tilt at all.
    #[inline]
    pub fn frames(&self, q: &Joints) -> ChainFrames {
        if self.tilted {
            return self.frames_tilted(q);
        }
        let theta: [f64; 6] = std::array::from_fn(|i| q[i] + self.links[i][4]);
        let (sin, cos) = super::trig::sin_cos_deg_n(&theta);
        // Unrolled, each frame from the previous one's value (not reloaded from the array).
        let link = |i: usize, f: &Pose| {
            let [sa, ca, a, d, _] = self.links[i];
            apply_link(f, sin[i], cos[i], sa, ca, a, d)
        };
        let f1 = link(0, &self.base);
        let f2 = link(1, &f1);
        let f3 = link(2, &f2);
        let f4 = link(3, &f3);
        let f5 = link(4, &f4);
        let f6 = link(5, &f5);
        ChainFrames {
            joint: [self.base, f1, f2, f3, f4, f5, f6],
            tool: self.tool.map_or(f6, |t| f6 * t),
        }
    }

    /// [`Self::frames`] with each link's tilt applied. A copy, not one generic function for
    /// both: the shared form made the plain chain 53 -> 91 ns (benches/CHANGELOG.md, 2026-12-15).
    #[inline(never)]
    fn frames_tilted(&self, q: &Joints) -> ChainFrames {
        let theta: [f64; 6] = std::array::from_fn(|i| q[i] + self.links[i][4]);
        let (sin, cos) = super::trig::sin_cos_deg_n(&theta);
        let link = |i: usize, f: &Pose| {
            let [sa, ca, a, d, _] = self.links[i];
            let [sb, cb] = self.tilts[i];
            apply_tilt(&apply_link(f, sin[i], cos[i], sa, ca, a, d), sb, cb)
        };
        let f1 = link(0, &self.base);
        let f2 = link(1, &f1);
        let f3 = link(2, &f2);
        let f4 = link(3, &f3);
        let f5 = link(4, &f4);
        let f6 = link(5, &f5);
        ChainFrames {
            joint: [self.base, f1, f2, f3, f4, f5, f6],
            tool: self.tool.map_or(f6, |t| f6 * t),
        }
    }
}

/// `frame * Rz(theta) Tz(d) Tx(a) Rx(alpha)` on the frame's columns x, y, z and origin p:
/// `x' = c x + s y`, `y' = c y - s x`, `p' = p + d z + a x'`, then `y'' = ca y' + sa z`,
/// `z' = ca z - sa y'`. The terms a link's constants make exactly zero (a or d of 0, a twist of
/// 0 or +-90 deg) are left out: the same numbers as with them, fewer operations. Which terms a
/// link has never changes, so the branches are always predicted.
#[inline(always)]
fn apply_link(frame: &Pose, st: f64, ct: f64, sa: f64, ca: f64, a: f64, d: f64) -> Pose {
    let r = frame.rotation.matrix();
    let (x, y, z) = (r.column(0), r.column(1), r.column(2));
    let x1 = x * ct + y * st;
    let y1 = y * ct - x * st;
    let o = frame.translation.vector;
    let p = if a == 0.0 {
        o + z * d
    } else if d == 0.0 {
        o + x1 * a
    } else {
        o + z * d + x1 * a
    };
    let (y2, z2) = if ca == 0.0 {
        (z * sa, -(y1 * sa))
    } else if sa == 0.0 {
        (y1 * ca, z * ca)
    } else {
        (y1 * ca + z * sa, z * ca - y1 * sa)
    };
    Pose::from_parts(
        Translation3::from(p),
        Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x1, y2, z2])),
    )
}

/// `frame * Ry(beta)`: `x' = cb x - sb z`, `z' = sb x + cb z` (a calibrated link's Hayati
/// tilt; with beta = 0 exactly the frame itself).
#[inline(always)]
fn apply_tilt(frame: &Pose, sb: f64, cb: f64) -> Pose {
    let r = frame.rotation.matrix();
    let (x, y, z) = (r.column(0), r.column(1), r.column(2));
    Pose::from_parts(
        frame.translation,
        Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
            x * cb - z * sb,
            y.into_owned(),
            x * sb + z * cb,
        ])),
    )
}

impl RobotModel {
    /// DH thetas in radians for joint angles `q` (degrees, model convention).
    pub(crate) fn theta_rad(&self, q: &Joints) -> [f64; 6] {
        std::array::from_fn(|i| (q[i] + self.joints[i].offset_deg).to_radians())
    }

    /// All frames of the chain at `q`.
    pub fn frames(&self, q: &Joints) -> ChainFrames {
        let theta = self.theta_rad(q);
        let mut joint = [self.base_frame(); 7];
        for i in 0..6 {
            joint[i + 1] = joint[i] * dh_transform(&self.joints[i], theta[i]);
        }
        ChainFrames {
            joint,
            tool: joint[6] * self.tool_frame(),
        }
    }

    /// Pose of the tool point in the world frame at `q` (mm).
    pub fn fk(&self, q: &Joints) -> Pose {
        self.frames(q).tool
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::EulerPaper;

    #[test]
    fn the_precomputed_chain_gives_the_same_frames_to_rounding() {
        let mut with_frames = RobotModel::ur10();
        with_frames.base = Some(crate::FrameSpec {
            xyz_mm: [1.5, -2.0, 3.0],
            rotvec_deg: [0.2, -0.1, 0.3],
        });
        with_frames.tool = with_frames.base;
        // A commissioned model: every link with a, d and a twist off the quarter turns, so
        // that no term of a link is zero.
        let mut corrected = with_frames.clone();
        for (i, j) in corrected.joints.iter_mut().enumerate() {
            j.a_mm += 0.3 + i as f64 * 0.1;
            j.d_mm -= 0.2 + i as f64 * 0.05;
            j.alpha_deg += 0.01 * (i as f64 - 2.5);
        }
        // Hayati tilts on the links between parallel axes.
        corrected.joints[1].beta_deg = 0.02;
        corrected.joints[2].beta_deg = -0.015;
        for m in [
            RobotModel::ur10(),
            RobotModel::ur10_paper(),
            with_frames,
            corrected,
        ] {
            let chain = Chain::new(&m);
            for k in 0..200 {
                let q: Joints = std::array::from_fn(|i| {
                    ((k * 37 + i * 101) % 360) as f64 - 180.0 + 0.123 * k as f64
                });
                let (a, b) = (m.frames(&q), chain.frames(&q));
                let close = |x: &Pose, y: &Pose| {
                    let d = x.to_homogeneous() - y.to_homogeneous();
                    // Rotation entries to 1e-14, positions (up to ~2 m) to 1e-11 mm.
                    d.fixed_view::<3, 3>(0, 0).amax() < 1e-14
                        && d.fixed_view::<3, 1>(0, 3).amax() < 1e-11
                };
                assert!(close(&a.tool, &b.tool), "{q:?}");
                for i in 0..7 {
                    assert!(close(&a.joint[i], &b.joint[i]), "{q:?} frame {i}");
                }
            }
        }
    }

    #[test]
    fn ur10_zero_pose_is_the_stretched_arm() {
        // All thetas zero: the arm lies along -x; y = -(d4 + d6), z = d1 - d5.
        let p = RobotModel::ur10().fk(&[0.0; 6]);
        let t = p.translation.vector;
        assert!((t.x - (-612.0 - 572.3)).abs() < 1e-9);
        assert!((t.y - -(163.941 + 92.2)).abs() < 1e-9);
        assert!((t.z - (127.3 - 115.7)).abs() < 1e-9);
    }

    #[test]
    fn paper_start_point_matches_table_ii() {
        let p = RobotModel::ur10_paper().fk(&[0.0, -90.0, 90.0, 0.0, 0.0, 0.0]);
        let t = p.translation.vector;
        assert!(
            (t - Vector3::new(612.0, -256.1, 815.3)).norm() < 1e-9,
            "{t}"
        );
        let e = EulerPaper::from_rotation(&p.rotation);
        assert!((e.roll_deg.abs() - 180.0).abs() < 1e-9 && e.pitch_deg.abs() < 1e-9);
        assert!((e.yaw_deg - 90.0).abs() < 1e-9, "{e:?}");
    }
}
