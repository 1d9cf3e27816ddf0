//! The paper's joint fault database (Table III, eq. 9): the paper's trajectory sampled at f,
//! seven classes (healthy, a constant offset on joint 1..6), N = T * f samples each, with the
//! measurement errors of section 4.2.2 and Gaussian sensor noise as options.
//!
//! The classes are laid end to end in time (class c occupies [c*T, (c+1)*T)) so that the
//! database is a valid feed with strictly increasing `t_s`.

use nalgebra::{Rotation3, Vector3};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use jointwatch_feed::{FeedMeta, FeedRow};
use jointwatch_kin::rotation::wrap_deg;
use jointwatch_kin::traj::{Interp, JointMove, PAPER_DURATION_S};
use jointwatch_kin::{EulerPaper, RobotModel};

/// Errors on the measured pose, as the paper's section 4.2.2 and a real sensor make them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct MeasurementErrors {
    /// Zero-mean Gaussian noise on each position axis, mm (1 sigma).
    pub pos_noise_mm: f64,
    /// Zero-mean Gaussian noise on each orientation axis, deg (1 sigma), applied as a small
    /// rotation in the base frame.
    pub rot_noise_deg: f64,
    /// Constant error added to the third attitude angle (the paper's gamma, the `yaw_deg`
    /// column), deg (section 4.2.2, case a).
    pub gamma_error_deg: f64,
    /// Random error N(mean, sd) added to each of the six pose numbers, mm and deg
    /// (section 4.2.2, case b).
    pub random_error: Option<(f64, f64)>,
}

impl MeasurementErrors {
    /// True when nothing is added.
    pub fn is_none(&self) -> bool {
        *self == MeasurementErrors::default()
    }

    /// The pose as the sensor reports it: `[x, y, z, roll, pitch, yaw]` (mm, deg).
    pub fn measure(&self, truth: &jointwatch_kin::Pose, rng: &mut ChaCha8Rng) -> [f64; 6] {
        let mut p = truth.translation.vector;
        let mut r = truth.rotation;
        if self.pos_noise_mm > 0.0 {
            let n = Normal::new(0.0, self.pos_noise_mm).expect("finite sd");
            p += Vector3::new(n.sample(rng), n.sample(rng), n.sample(rng));
        }
        if self.rot_noise_deg > 0.0 {
            let n = Normal::new(0.0, self.rot_noise_deg.to_radians()).expect("finite sd");
            let w = Vector3::new(n.sample(rng), n.sample(rng), n.sample(rng));
            r = Rotation3::from_scaled_axis(w) * r;
        }
        let e = EulerPaper::from_rotation(&r);
        let mut out = [
            p.x,
            p.y,
            p.z,
            e.roll_deg,
            e.pitch_deg,
            e.yaw_deg + self.gamma_error_deg,
        ];
        if let Some((mean, sd)) = self.random_error {
            let n = Normal::new(mean, sd).expect("finite sd");
            for v in &mut out {
                *v += n.sample(rng);
            }
        }
        for v in &mut out[3..] {
            *v = wrap_deg(*v);
        }
        out
    }

    fn describe(&self, meta: &mut FeedMeta) {
        meta.push("pos_noise_mm", self.pos_noise_mm);
        meta.push("rot_noise_deg", self.rot_noise_deg);
        meta.push("gamma_error_deg", self.gamma_error_deg);
        match self.random_error {
            Some((m, s)) => meta.push("random_error", format!("N({m}, {s})")),
            None => meta.push("random_error", "none"),
        }
    }
}

/// Everything that determines a fault database; the same spec gives the same bytes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetSpec {
    /// Sampling frequency f in Hz.
    pub freq_hz: f64,
    /// Size of the injected offset in degrees (signed).
    pub fault_deg: f64,
    /// Motion time T in seconds.
    pub duration_s: f64,
    /// Time scaling of the move.
    pub interp: Interp,
    /// Kinematic model name (the joint convention of the `q` columns).
    pub model: String,
    /// Measurement errors and noise.
    pub errors: MeasurementErrors,
    /// Seed of the noise generator (ChaCha8).
    pub seed: u64,
}

/// Why a spec cannot be generated.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A parameter is out of range.
    #[error("dataset parameter {0}: {1}")]
    Invalid(&'static str, String),
    /// The kinematic model is unknown.
    #[error(transparent)]
    Model(#[from] jointwatch_kin::ModelError),
}

impl DatasetSpec {
    /// The paper's database at `freq_hz` with offsets of `fault_deg`, no noise.
    pub fn paper(freq_hz: f64, fault_deg: f64, seed: u64) -> Self {
        DatasetSpec {
            freq_hz,
            fault_deg,
            duration_s: PAPER_DURATION_S,
            interp: Interp::Quintic,
            model: "ur10-paper".into(),
            errors: MeasurementErrors::default(),
            seed,
        }
    }

    /// Samples per class, N = T * f.
    pub fn samples_per_class(&self) -> usize {
        (self.duration_s * self.freq_hz).round() as usize
    }

    fn validate(&self) -> Result<(), DatasetError> {
        let positive = |name, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(DatasetError::Invalid(
                    name,
                    format!("{v} must be a positive number"),
                ))
            }
        };
        positive("freq_hz", self.freq_hz)?;
        positive("duration_s", self.duration_s)?;
        if !self.fault_deg.is_finite() || self.fault_deg.abs() > 45.0 {
            return Err(DatasetError::Invalid(
                "fault_deg",
                format!("{} must be a finite offset within +-45 deg", self.fault_deg),
            ));
        }
        let e = &self.errors;
        for (name, v) in [
            ("pos_noise_mm", e.pos_noise_mm),
            ("rot_noise_deg", e.rot_noise_deg),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(DatasetError::Invalid(name, format!("{v} must be >= 0")));
            }
        }
        if !e.gamma_error_deg.is_finite() {
            return Err(DatasetError::Invalid(
                "gamma_error_deg",
                "must be finite".into(),
            ));
        }
        if let Some((m, s)) = e.random_error
            && (!m.is_finite() || !s.is_finite() || s < 0.0)
        {
            return Err(DatasetError::Invalid(
                "random_error",
                format!("N({m}, {s}) needs a finite mean and sd >= 0"),
            ));
        }
        if self.samples_per_class() < 2 {
            return Err(DatasetError::Invalid(
                "freq_hz",
                "T * f must give at least 2 samples per class".into(),
            ));
        }
        Ok(())
    }

    /// Generates the rows: class 0 (healthy) first, then a fault on joint 1..6.
    pub fn generate(&self) -> Result<Vec<FeedRow>, DatasetError> {
        self.validate()?;
        let model = RobotModel::resolve(&self.model)?;
        let mv = JointMove::paper(self.interp);
        let mv = JointMove {
            duration_s: self.duration_s,
            ..mv
        };
        let n = self.samples_per_class();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut rows = Vec::with_capacity(7 * n);
        for class in 0..=6u8 {
            for k in 0..n {
                let t = k as f64 / self.freq_hz;
                let q = mv.at(t);
                let mut q_true = q;
                if class > 0 {
                    q_true[class as usize - 1] += self.fault_deg;
                }
                let pose = self.errors.measure(&model.fk(&q_true), &mut rng);
                rows.push(FeedRow {
                    t_s: class as f64 * self.duration_s + t,
                    pose,
                    q: Some(q),
                    joints_t_s: None,
                    label: Some(class),
                    fault_deg: Some(if class > 0 { self.fault_deg } else { 0.0 }),
                    signals: jointwatch_feed::ControllerSignals::NONE,
                });
            }
        }
        Ok(rows)
    }

    /// The comment lines that record every parameter.
    pub fn meta(&self) -> FeedMeta {
        let mut m = FeedMeta::default();
        m.push("model", &self.model);
        m.push(
            "generator",
            concat!("jointwatch dataset ", env!("CARGO_PKG_VERSION")),
        );
        m.push("program", "paper (Table II start to end)");
        m.push("interp", self.interp.name());
        m.push("freq_hz", self.freq_hz);
        m.push("duration_s", self.duration_s);
        m.push("samples_per_class", self.samples_per_class());
        m.push("fault_deg", self.fault_deg);
        self.errors.describe(&mut m);
        m.push("seed", self.seed);
        m.push("rng", "ChaCha8");
        m.push(
            "layout",
            "7 classes end to end in time: class c at t in [c*T, (c+1)*T)",
        );
        m
    }

    /// The database as feed CSV bytes.
    pub fn to_feed_bytes(&self) -> Result<Vec<u8>, DatasetError> {
        let rows = self.generate()?;
        Ok(jointwatch_feed::feed_bytes(
            &self.meta(),
            jointwatch_feed::FeedColumns::LABELLED,
            &rows,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_follow_table_iii() {
        for (f, total) in [(50.0, 1400), (250.0, 7000), (1250.0, 35000)] {
            let s = DatasetSpec::paper(f, 0.5, 1);
            assert_eq!(7 * s.samples_per_class(), total);
        }
        let rows = DatasetSpec::paper(50.0, 0.5, 1).generate().unwrap();
        assert_eq!(rows.len(), 1400);
        assert!(rows.windows(2).all(|w| w[1].t_s > w[0].t_s));
        assert_eq!(rows[200].label, Some(1));
        // Healthy first sample is Table II's start pose.
        assert!((rows[0].pose[0] - 612.0).abs() < 1e-9 && (rows[0].pose[1] + 256.1).abs() < 1e-9);
    }

    #[test]
    fn a_fault_moves_the_pose_and_errors_are_applied() {
        let clean = DatasetSpec::paper(50.0, 1.0, 1).generate().unwrap();
        // Joint 1 faulty at the start: rotation about the base z moves y by about 612 * 1 deg.
        let d = clean[200].pose[1] - clean[0].pose[1];
        assert!((d - 612.0 * 1f64.to_radians()).abs() < 0.1, "{d}");
        let mut spec = DatasetSpec::paper(50.0, 1.0, 1);
        spec.errors.gamma_error_deg = 0.5;
        let biased = spec.generate().unwrap();
        assert!((wrap_deg(biased[5].pose[5] - clean[5].pose[5]) - 0.5).abs() < 1e-9);
    }

    #[test]
    fn same_seed_same_bytes_other_seed_other_bytes() {
        let mut spec = DatasetSpec::paper(50.0, 0.1, 42);
        spec.errors.pos_noise_mm = 0.2;
        spec.errors.rot_noise_deg = 0.05;
        let a = spec.to_feed_bytes().unwrap();
        assert_eq!(a, spec.to_feed_bytes().unwrap());
        spec.seed = 43;
        assert_ne!(a, spec.to_feed_bytes().unwrap());
    }

    #[test]
    fn bad_parameters_are_named() {
        let mut s = DatasetSpec::paper(0.0, 0.5, 1);
        assert!(s.generate().unwrap_err().to_string().contains("freq_hz"));
        s.freq_hz = 50.0;
        s.errors.random_error = Some((0.5, -1.0));
        assert!(
            s.generate()
                .unwrap_err()
                .to_string()
                .contains("random_error")
        );
    }
}
