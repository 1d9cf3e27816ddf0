//! The arm's masses and what gravity makes each joint carry: the links' masses and centres of
//! mass (the UR10's published figures by default), a payload on the flange, and the static
//! gravity torque about every joint axis at a configuration. Lengths in mm, masses in kg,
//! torques in Nm; the model's world frame is taken with z up (a floor-mounted arm).

use serde::{Deserialize, Serialize};

use super::{ChainFrames, Joints};

/// Standard gravity, m/s^2.
pub const G: f64 = 9.806_65;

/// A payload on the tool flange: its mass and centre of gravity in the flange frame (what a
/// UR controller's `set_payload` takes, here in mm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Payload {
    pub mass_kg: f64,
    /// Centre of gravity in the flange frame, mm.
    #[serde(default)]
    pub cog_mm: [f64; 3],
}

impl std::str::FromStr for Payload {
    type Err = String;

    /// `KG[@X,Y,Z]`: the mass, and the centre of gravity in the flange frame (mm; the
    /// flange's origin when not given).
    fn from_str(s: &str) -> Result<Self, String> {
        let (kg, cog) = match s.split_once('@') {
            Some((kg, cog)) => (kg, Some(cog)),
            None => (s, None),
        };
        let mass_kg = kg
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|m| m.is_finite())
            .ok_or_else(|| format!("'{kg}' is not a mass in kg (KG[@X,Y,Z])"))?;
        let cog_mm = match cog {
            Some(c) => {
                c.parse::<jointwatch_util::numbers::Numbers<3>>()
                    .map_err(|e| format!("the centre of gravity X,Y,Z (mm): {e}"))?
                    .0
            }
            None => [0.0; 3],
        };
        Ok(Payload { mass_kg, cog_mm })
    }
}

impl Payload {
    /// Nothing on the flange.
    pub const NONE: Payload = Payload {
        mass_kg: 0.0,
        cog_mm: [0.0; 3],
    };
}

/// Each link's mass and centre of mass, link `i` in the frame after joint `i` (the standard
/// DH link frame, as UR's table of dynamics parameters gives it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkMasses {
    /// Mass of links 1..6, kg.
    pub mass_kg: [f64; 6],
    /// Centre of mass of links 1..6 in their own frame, mm.
    pub com_mm: [[f64; 3]; 6],
}

impl LinkMasses {
    /// The UR10 (CB3) as Universal Robots publishes it ("DH parameters for calculations of
    /// kinematics and dynamics").
    pub fn ur10() -> Self {
        LinkMasses {
            mass_kg: [7.1, 12.7, 4.27, 2.0, 2.0, 0.365],
            com_mm: [
                [21.0, 0.0, 27.0],
                [380.0, 0.0, 158.0],
                [240.0, 0.0, 68.0],
                [0.0, 7.0, 18.0],
                [0.0, 7.0, 18.0],
                [0.0, 0.0, -26.0],
            ],
        }
    }
}

impl Default for LinkMasses {
    fn default() -> Self {
        Self::ur10()
    }
}

/// The torque gravity exerts about each joint's axis (Nm) at the configuration whose frames
/// are `frames`: the sum, over the links beyond the joint and the payload, of the moment of
/// their weight about the axis. A drive holding the arm still supplies the opposite torque.
pub fn gravity_torques(frames: &ChainFrames, links: &LinkMasses, payload: &Payload) -> [f64; 6] {
    let weight = |m: f64| nalgebra::Vector3::new(0.0, 0.0, -m * G);
    // Every body's centre and weight: link k in frame k (k = 1..6), the payload in the flange.
    let body = |k: usize| -> (nalgebra::Point3<f64>, nalgebra::Vector3<f64>) {
        if k < 6 {
            let c = nalgebra::Point3::from(links.com_mm[k]);
            (frames.joint[k + 1] * c, weight(links.mass_kg[k]))
        } else {
            let c = nalgebra::Point3::from(payload.cog_mm);
            (frames.joint[6] * c, weight(payload.mass_kg))
        }
    };
    let bodies: [(nalgebra::Point3<f64>, nalgebra::Vector3<f64>); 7] = std::array::from_fn(body);
    std::array::from_fn(|i| {
        let (axis, origin) = (frames.axis(i), frames.axis_origin(i));
        // Joint i (0-based) carries links i+1.. and the payload: bodies i..6.
        bodies[i..]
            .iter()
            .map(|(c, f)| axis.dot(&(c - origin).cross(f)))
            .sum::<f64>()
            * 1e-3
    })
}

/// Where joints reported at `q` (deg) are under `load_nm` (gravity's torque on each, Nm),
/// with compliances in deg per kNm.
pub fn deflected(q: &Joints, compliance_deg_per_knm: &[f64; 6], load_nm: &[f64; 6]) -> Joints {
    std::array::from_fn(|i| q[i] + compliance_deg_per_knm[i] * load_nm[i] * 1e-3)
}

/// Converts a stiffness (Nm/rad) to a compliance in deg per kNm (0 for a rigid joint).
pub fn compliance_deg_per_knm(stiffness_nm_per_rad: f64) -> f64 {
    if stiffness_nm_per_rad > 0.0 {
        1e3 / stiffness_nm_per_rad * 180.0 / std::f64::consts::PI
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Joints, RobotModel};

    /// The potential energy of the arm and payload, J: an independent route to the torques.
    fn potential(m: &RobotModel, q: &Joints, links: &LinkMasses, p: &Payload) -> f64 {
        let f = m.frames(q);
        let mut v = 0.0;
        for k in 0..6 {
            let c = f.joint[k + 1] * nalgebra::Point3::from(links.com_mm[k]);
            v += links.mass_kg[k] * G * c.z * 1e-3;
        }
        let c = f.joint[6] * nalgebra::Point3::from(p.cog_mm);
        v + p.mass_kg * G * c.z * 1e-3
    }

    #[test]
    fn gravity_torques_are_minus_the_gradient_of_the_potential_energy() {
        let m = RobotModel::ur10();
        let links = LinkMasses::ur10();
        let p = Payload {
            mass_kg: 5.0,
            cog_mm: [10.0, -20.0, 60.0],
        };
        for q in [
            [0.0, -90.0, 90.0, -90.0, 90.0, 0.0],
            [30.0, -40.0, 70.0, -120.0, 60.0, 45.0],
            [-60.0, -135.0, 120.0, -30.0, 150.0, -90.0],
        ] {
            let tau = gravity_torques(&m.frames(&q), &links, &p);
            for i in 0..6 {
                let h = 1e-4;
                let (mut a, mut b) = (q, q);
                a[i] += h;
                b[i] -= h;
                let dv = (potential(&m, &a, &links, &p) - potential(&m, &b, &links, &p))
                    / (2.0 * h.to_radians());
                assert!(
                    (tau[i] + dv).abs() < 1e-5,
                    "joint {} at {q:?}: {} vs {}",
                    i + 1,
                    tau[i],
                    -dv
                );
            }
            // The base turns about the vertical: gravity has no moment about it.
            assert!(tau[0].abs() < 1e-9);
        }
    }

    #[test]
    fn the_shoulder_of_an_outstretched_ur10_carries_its_published_masses() {
        // Upper arm and forearm horizontal (q2 = 0 in the UR convention), wrist folded up.
        let m = RobotModel::ur10();
        let q = [0.0, 0.0, 0.0, -90.0, 0.0, 0.0];
        let none = gravity_torques(&m.frames(&q), &LinkMasses::ur10(), &Payload::NONE);
        let loaded = gravity_torques(
            &m.frames(&q),
            &LinkMasses::ur10(),
            &Payload {
                mass_kg: 5.0,
                cog_mm: [0.0; 3],
            },
        );
        // 5 kg at the flange, about 1.2 m out from the shoulder's horizontal axis: its weight
        // times the lever arm across that axis.
        let f = m.frames(&q);
        let (axis, at) = (
            f.axis(1),
            f.joint[6].translation.vector - f.joint[1].translation.vector,
        );
        let lever = (at - axis * axis.dot(&at)).xy().norm() * 1e-3;
        assert!(lever > 1.1 && lever < 1.4, "{lever}");
        let extra = (loaded[1] - none[1]).abs();
        assert!((extra - 5.0 * G * lever).abs() < 1e-6, "{extra}");
        // The arm alone: of the order of a hundred newton-metres.
        assert!(none[1].abs() > 80.0 && none[1].abs() < 200.0, "{}", none[1]);
    }
}
