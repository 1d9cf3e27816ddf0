//! How the emulated arm departs from a rigid, cold, unloaded one, and what its controller
//! reports of that: joints that yield under the gravity torque they carry (each by torque
//! over its stiffness), links that grow as the arm warms (one scale on every a and d, along a
//! first-order temperature rise), a payload that changes at the program's move boundaries
//! (a pick-and-place), and the joint torques, joint temperatures and payload a UR controller
//! reports, with noise. Quasi-static: the moves' inertial torques are left out.
//!
//! Everything is drawn from the emulation's seed on a stream of its own, so a rigid arm
//! draws exactly what it always drew. The detector is never told any of these constants: a
//! cell's commissioning has to identify them.

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use jointwatch_feed::ControllerSignals;
use jointwatch_kin::gravity::gravity_torques;
use jointwatch_kin::{Joints, LinkMasses, Payload, RobotModel};

/// The thermal growth of aluminium, per K.
pub const ALUMINIUM_GROWTH_PER_K: f64 = 23e-6;

/// The arm's warm-up: its links' temperature rises by `rise_k` along
/// `1 - exp(-t / time_constant_s)` from a cold start at `ambient_c`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Warmup {
    /// The links' rise once warm, K (0: the arm stays cold).
    pub rise_k: f64,
    /// Time constant of the rise, s (20 min: 95% of it within the first hour).
    pub time_constant_s: f64,
    /// Growth of every link length per K.
    pub growth_per_k: f64,
    /// The cell's (and the cold arm's) temperature, deg C.
    pub ambient_c: f64,
}

impl Default for Warmup {
    fn default() -> Self {
        Warmup {
            rise_k: 0.0,
            time_constant_s: 1200.0,
            growth_per_k: ALUMINIUM_GROWTH_PER_K,
            ambient_c: 25.0,
        }
    }
}

impl Warmup {
    /// The links' rise above ambient at `t_s`, K.
    pub fn rise_at(&self, t_s: f64) -> f64 {
        if self.rise_k == 0.0 {
            return 0.0;
        }
        self.rise_k * (1.0 - (-t_s.max(0.0) / self.time_constant_s).exp())
    }
}

/// The arm's mechanics and what its controller reports. The default is the rigid, cold,
/// unloaded arm whose controller the emulation does not model (no signals).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MechanicsSpec {
    /// Each joint's stiffness, Nm/rad; 0 is rigid.
    pub stiffness_nm_per_rad: [f64; 6],
    /// The links' masses and centres of mass.
    pub links: LinkMasses,
    /// Payloads the program carries in turn, one per move (empty: none).
    pub payload_cycle: Vec<Payload>,
    /// The warm-up.
    pub warmup: Warmup,
    /// Report torques, temperatures and payload as a UR controller does (implied by any of
    /// the other settings).
    pub report_signals: bool,
    /// Noise of the reported torques (1 sigma), Nm.
    pub torque_noise_nm: f64,
    /// Coulomb friction of each drive, Nm: in the reported torque while the joint moves, but
    /// not in what bends the joint.
    pub friction_nm: [f64; 6],
    /// Noise of the reported temperatures (1 sigma), deg C.
    pub temperature_noise_c: f64,
}

impl Default for MechanicsSpec {
    fn default() -> Self {
        MechanicsSpec {
            stiffness_nm_per_rad: [0.0; 6],
            links: LinkMasses::ur10(),
            payload_cycle: Vec::new(),
            warmup: Warmup::default(),
            report_signals: false,
            torque_noise_nm: 0.5,
            friction_nm: [4.0, 4.0, 3.0, 1.5, 1.5, 1.5],
            temperature_noise_c: 0.1,
        }
    }
}

/// The joint temperatures follow the links' rise by a factor each, drawn in this range: the
/// detector does not know it.
pub(crate) const TEMPERATURE_FACTOR: (f64, f64) = (0.6, 1.6);
/// Joint speed (deg/s) over which a drive's friction reaches its full value.
const FRICTION_SPEED_DEG_S: f64 = 1.0;

impl MechanicsSpec {
    /// Whether the arm is rigid, cold, unloaded and its controller unmodelled: the emulator of
    /// before.
    pub(crate) fn is_rigid(&self) -> bool {
        !self.reports_signals()
    }

    /// Whether the controller reports its signals.
    pub fn reports_signals(&self) -> bool {
        self.report_signals
            || self.stiffness_nm_per_rad.iter().any(|&k| k > 0.0)
            || !self.payload_cycle.is_empty()
            || self.warmup.rise_k != 0.0
    }

    /// Checks the ranges; the message names the setting.
    pub fn check(&self) -> Result<(), String> {
        use jointwatch_feed::signals::{MAX_COG_MM, MAX_PAYLOAD_KG};
        let within = |v: f64, lo: f64, hi: f64| v.is_finite() && (lo..=hi).contains(&v);
        for (i, &k) in self.stiffness_nm_per_rad.iter().enumerate() {
            if !(k == 0.0 || within(k, 1e3, 1e9)) {
                return Err(format!(
                    "joint {} stiffness {k} Nm/rad must be 0 (rigid) or within 1e3..1e9",
                    i + 1
                ));
            }
        }
        let l = &self.links;
        let masses_ok = l.mass_kg.iter().all(|&m| within(m, 0.0, 500.0));
        let centres_ok = l
            .com_mm
            .iter()
            .flatten()
            .all(|&c| within(c, -5000.0, 5000.0));
        if !(masses_ok && centres_ok) {
            return Err("link masses must be 0..500 kg with centres within 5 m".into());
        }
        for p in &self.payload_cycle {
            let cog_ok = p.cog_mm.iter().all(|&c| within(c, -MAX_COG_MM, MAX_COG_MM));
            if !(within(p.mass_kg, 0.0, MAX_PAYLOAD_KG) && cog_ok) {
                return Err(format!(
                    "payload {} kg at {:?} mm: the mass must be 0..{MAX_PAYLOAD_KG} kg, the centre of gravity within {MAX_COG_MM} mm",
                    p.mass_kg, p.cog_mm
                ));
            }
        }
        let w = &self.warmup;
        let warmup_ok = within(w.rise_k, 0.0, 60.0)
            && within(w.time_constant_s, 1e-3, 1e9)
            && within(w.growth_per_k, 0.0, 1e-3)
            && within(w.ambient_c, -20.0, 60.0);
        if !warmup_ok {
            return Err(format!(
                "warm-up: rise {} K must be 0..60, its time constant > 0 s, growth 0..1e-3 per K, ambient -20..60 deg C",
                w.rise_k
            ));
        }
        let noise = [self.torque_noise_nm, self.temperature_noise_c];
        if !noise
            .iter()
            .chain(&self.friction_nm)
            .all(|&v| within(v, 0.0, 100.0))
        {
            return Err("torque and temperature noise and friction must be 0..100".into());
        }
        Ok(())
    }

    /// One line for feed comments and reports.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if self.stiffness_nm_per_rad.iter().any(|&k| k > 0.0) {
            let k: Vec<String> = self
                .stiffness_nm_per_rad
                .iter()
                .map(|k| {
                    if *k == 0.0 {
                        "rigid".into()
                    } else {
                        format!("{k:e}")
                    }
                })
                .collect();
            parts.push(format!("joint stiffness {} Nm/rad", k.join("/")));
        }
        if !self.payload_cycle.is_empty() {
            let p: Vec<String> = self
                .payload_cycle
                .iter()
                .map(|p| {
                    if p.mass_kg == 0.0 {
                        "0 kg".into()
                    } else {
                        let [x, y, z] = p.cog_mm;
                        format!("{} kg at ({x}, {y}, {z}) mm", p.mass_kg)
                    }
                })
                .collect();
            parts.push(format!("payload per move {}", p.join(", ")));
        }
        if self.warmup.rise_k != 0.0 {
            parts.push(format!(
                "warm-up {} K (time constant {} s, growth {:e}/K)",
                self.warmup.rise_k, self.warmup.time_constant_s, self.warmup.growth_per_k
            ));
        }
        if parts.is_empty() && self.report_signals {
            parts.push("controller signals".into());
        }
        parts.join(", ")
    }
}

/// The mechanics of one run: the arm as it is now (grown), and the controller's report.
#[derive(Debug)]
pub struct Mechanics {
    spec: MechanicsSpec,
    cold: RobotModel,
    warm: RobotModel,
    rise_k: f64,
    temperature_factor: [f64; 6],
    rng: ChaCha8Rng,
    noise_seed: u64,
}

impl Mechanics {
    /// The mechanics of `true_arm` under `spec`, drawn from `seed` (a stream of its own).
    pub fn new(spec: MechanicsSpec, true_arm: &RobotModel, seed: u64) -> Self {
        let noise_seed = seed ^ 0x3ec4_a41c_0000_0000;
        let mut rng = ChaCha8Rng::seed_from_u64(noise_seed);
        let (lo, hi) = TEMPERATURE_FACTOR;
        let temperature_factor = std::array::from_fn(|_| rng.random_range(lo..hi));
        Mechanics {
            spec,
            cold: true_arm.clone(),
            warm: true_arm.clone(),
            rise_k: 0.0,
            temperature_factor,
            rng,
            noise_seed,
        }
    }

    /// Makes the next report's noise a function of `key` alone (an instant's bits): what a
    /// controller serving several clients sends each the same values.
    pub(crate) fn reseed_noise(&mut self, key: u64) {
        self.rng =
            ChaCha8Rng::seed_from_u64(self.noise_seed ^ key.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    }

    /// The settings.
    pub fn spec(&self) -> &MechanicsSpec {
        &self.spec
    }

    /// Sets the time: the links grow by the warm-up's rise at `t_s`.
    pub(crate) fn set_time(&mut self, t_s: f64) {
        let rise = self.spec.warmup.rise_at(t_s);
        if rise == self.rise_k {
            return;
        }
        self.rise_k = rise;
        let scale = 1.0 + self.spec.warmup.growth_per_k * rise;
        for (w, c) in self.warm.joints.iter_mut().zip(&self.cold.joints) {
            w.a_mm = c.a_mm * scale;
            w.d_mm = c.d_mm * scale;
        }
    }

    /// The true arm, cold.
    pub(crate) fn cold_arm(&self) -> &RobotModel {
        &self.cold
    }

    /// The arm as it is at the time set: the true arm, its links grown.
    pub fn arm(&self) -> &RobotModel {
        &self.warm
    }

    /// The links' rise above ambient at the time set, K.
    pub fn rise_k(&self) -> f64 {
        self.rise_k
    }

    /// The payload during move `moves_done` of the program.
    pub fn payload(&self, moves_done: u64) -> Payload {
        let c = &self.spec.payload_cycle;
        if c.is_empty() {
            return Payload::NONE;
        }
        c[(moves_done % c.len() as u64) as usize]
    }

    /// Gravity's torque about each joint (Nm) of the arm as it is, at `q`, carrying `payload`.
    pub fn gravity(&self, q: &Joints, payload: &Payload) -> [f64; 6] {
        gravity_torques(&self.warm.frames(q), &self.spec.links, payload)
    }

    /// Where joints commanded (and offset) to `q` really are: each yields by gravity's torque
    /// over its stiffness (one fixed-point step: a deflection of a milliradian changes the
    /// torques by a part in a thousand).
    pub fn deflected(&self, q: &Joints, payload: &Payload) -> Joints {
        let k = &self.spec.stiffness_nm_per_rad;
        if k.iter().all(|&k| k == 0.0) {
            return *q;
        }
        let tau = self.gravity(q, payload);
        std::array::from_fn(|i| {
            if k[i] == 0.0 {
                q[i]
            } else {
                q[i] + (tau[i] / k[i]).to_degrees()
            }
        })
    }

    /// What the controller reports with joints at `q` moving at `qd_deg_s`, carrying
    /// `payload`: the drives' torques (holding against gravity, plus friction while moving,
    /// plus noise), the joints' temperatures (following the links' rise, each by its own
    /// factor, plus noise) and the payload it is set to. Nothing when it reports nothing.
    pub fn report(
        &mut self,
        q: &Joints,
        qd_deg_s: &Joints,
        payload: &Payload,
    ) -> ControllerSignals {
        if !self.spec.reports_signals() {
            return ControllerSignals::NONE;
        }
        let tau_g = self.gravity(q, payload);
        let mut noise = |sigma: f64| -> f64 {
            if sigma == 0.0 {
                return 0.0;
            }
            sigma * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, &mut self.rng)
        };
        let s = &self.spec;
        let torques: [f64; 6] = std::array::from_fn(|i| {
            let friction = s.friction_nm[i] * (qd_deg_s[i] / FRICTION_SPEED_DEG_S).tanh();
            -tau_g[i] + friction + noise(s.torque_noise_nm)
        });
        let (ambient, rise, factor) = (s.warmup.ambient_c, self.rise_k, self.temperature_factor);
        let temperatures: [f64; 6] =
            std::array::from_fn(|i| ambient + factor[i] * rise + noise(s.temperature_noise_c));
        ControllerSignals {
            torques_nm: Some(torques),
            temperatures_c: Some(temperatures),
            payload: Some(*payload),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn soft() -> MechanicsSpec {
        MechanicsSpec {
            stiffness_nm_per_rad: [0.0, 2.5e5, 2.5e5, 5e4, 5e4, 5e4],
            payload_cycle: vec![
                Payload::NONE,
                Payload {
                    mass_kg: 5.0,
                    cog_mm: [0.0, 0.0, 60.0],
                },
            ],
            warmup: Warmup {
                rise_k: 12.0,
                ..Warmup::default()
            },
            ..MechanicsSpec::default()
        }
    }

    #[test]
    fn the_default_arm_is_rigid_and_reports_nothing() {
        let m = RobotModel::ur10();
        let mut mech = Mechanics::new(MechanicsSpec::default(), &m, 1);
        mech.set_time(3600.0);
        assert_eq!(mech.arm(), &m);
        let q = [10.0, -80.0, 70.0, -90.0, 90.0, 0.0];
        assert_eq!(mech.deflected(&q, &Payload::NONE), q);
        assert_eq!(
            mech.report(&q, &[0.0; 6], &Payload::NONE),
            ControllerSignals::NONE
        );
        assert!(MechanicsSpec::default().is_rigid() && soft().check().is_ok());
    }

    #[test]
    fn a_soft_loaded_warm_arm_yields_grows_and_reports_it() {
        let m = RobotModel::ur10();
        let mut mech = Mechanics::new(soft(), &m, 3);
        let q = [0.0, -30.0, 40.0, -90.0, 90.0, 0.0];
        let load = mech.payload(1);
        assert_eq!(
            (
                mech.payload(0).mass_kg,
                load.mass_kg,
                mech.payload(2).mass_kg
            ),
            (0.0, 5.0, 0.0)
        );
        // The deflection is gravity's torque over the stiffness, and the drives report the
        // opposite torque.
        let tau = mech.gravity(&q, &load);
        let bent = mech.deflected(&q, &load);
        assert!((bent[1] - q[1] - (tau[1] / 2.5e5).to_degrees()).abs() < 1e-12);
        assert_eq!(bent[0], q[0]);
        let shown = mech.report(&q, &[0.0; 6], &load);
        let t = shown.torques_nm.unwrap();
        assert!((t[1] + tau[1]).abs() < 3.0, "{} vs {}", t[1], -tau[1]);
        assert_eq!(shown.payload, Some(load));
        // At the tool: a few tenths of a millimetre.
        let d = (m.fk(&bent).translation.vector - m.fk(&q).translation.vector).norm();
        assert!(d > 0.1 && d < 2.0, "{d} mm");
        // Warm after an hour: 95% of 12 K, every a and d longer by 23e-6 per K.
        mech.set_time(3600.0);
        assert!((mech.rise_k() - 12.0 * (1.0 - (-3.0f64).exp())).abs() < 1e-12);
        let grown = mech.arm().joints[1].a_mm / m.joints[1].a_mm - 1.0;
        assert!((grown - 23e-6 * mech.rise_k()).abs() < 1e-15);
        let temps = mech.report(&q, &[0.0; 6], &load).temperatures_c.unwrap();
        for t in temps {
            let rise = t - 25.0;
            assert!(rise > 0.5 * 11.4 && rise < 1.7 * 11.4, "{t}");
        }
        let d = (mech.arm().fk(&q).translation.vector - m.fk(&q).translation.vector).norm();
        assert!(d > 0.2 && d < 0.6, "{d} mm of growth");
    }

    #[test]
    fn settings_out_of_range_are_refused_by_name() {
        let mut s = soft();
        s.stiffness_nm_per_rad[2] = 10.0;
        assert!(s.check().unwrap_err().contains("joint 3 stiffness"));
        let mut s = soft();
        s.payload_cycle[1].mass_kg = -1.0;
        assert!(s.check().unwrap_err().contains("payload"));
        let mut s = soft();
        s.warmup.rise_k = f64::NAN;
        assert!(s.check().unwrap_err().contains("warm-up"));
    }
}
