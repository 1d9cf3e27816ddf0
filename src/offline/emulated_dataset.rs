//! Fault databases recorded from the emulated rig instead of the paper's noise-free simulation:
//! seven classes (healthy, a constant offset on joint 1..6), each a run of a motion program
//! seen through the emulated optical tracker and attitude sensor. Same seed, same bytes.

use serde::{Deserialize, Serialize};

use jointwatch_feed::{FeedColumns, FeedMeta, FeedRow};
use jointwatch_kin::{ModelError, RobotModel};
use jointwatch_rig::emulator::row_from_frame;
use jointwatch_rig::emulator::{
    CellError, CellSpec, Emulator, EmulatorConfig, FaultSpec, OrientationSource, Program,
    ProgramError,
};
use jointwatch_rig::sensors::imu::ImuNoise;
use jointwatch_rig::sensors::optitrack::OpticalNoise;

/// Which motion program each class runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ProgramSpec {
    /// The paper's trajectory, back and forth.
    Paper,
    /// Random point-to-point moves; each class (and each run) draws its own program from the seed.
    Random {
        /// Peak joint speed, deg/s.
        speed_deg_s: f64,
    },
    /// Waypoints from a CSV file.
    File(String),
}

impl ProgramSpec {
    /// Parses `paper`, `random` or a file path.
    pub fn parse(s: &str) -> Self {
        match s {
            "paper" => ProgramSpec::Paper,
            "random" => ProgramSpec::Random { speed_deg_s: 60.0 },
            path => ProgramSpec::File(path.into()),
        }
    }

    /// Builds the program for a run; `seed` distinguishes random programs.
    pub fn build(&self, model: &RobotModel, seed: u64) -> Result<Program, ProgramError> {
        Ok(match self {
            ProgramSpec::Paper => Program::paper(model),
            ProgramSpec::Random { speed_deg_s } => Program::random(model, seed, *speed_deg_s),
            ProgramSpec::File(p) => Program::from_file(std::path::Path::new(p))?,
        })
    }

    fn describe(&self) -> String {
        match self {
            ProgramSpec::Paper => "paper (Table II start to end and back)".into(),
            ProgramSpec::Random { speed_deg_s } => {
                format!("random point-to-point, {speed_deg_s} deg/s peak, own seed per class")
            }
            ProgramSpec::File(p) => format!("waypoints from {p}"),
        }
    }
}

/// Everything that determines an emulated database.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EmulatedDatasetSpec {
    /// Motion program.
    pub program: ProgramSpec,
    /// Kinematic model (joint convention).
    pub model: String,
    /// Camera frame rate, Hz.
    pub rate_hz: f64,
    /// Length of each class's run, s.
    pub duration_s: f64,
    /// Offset size, deg.
    /// Offset sizes, deg: each class gets one run per size, the sign alternating (+, -, +, ...).
    pub fault_deg: Vec<f64>,
    /// When set, each faulty run starts healthy and the offset appears at a time drawn
    /// uniformly from `[min, max]` s (labels follow); otherwise it is there from the start.
    pub onset_s: Option<(f64, f64)>,
    /// Optical noise.
    pub optical: OpticalNoise,
    /// IMU noise.
    pub imu: ImuNoise,
    /// Orientation source.
    pub orientation: OrientationSource,
    /// How the cell departs from the nominal one (the same arm and registration in every run).
    pub cell: CellSpec,
    pub seed: u64,
}

/// Why an emulated database cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum EmulatedDatasetError {
    /// Unknown kinematic model.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Bad program.
    #[error(transparent)]
    Program(#[from] ProgramError),
    /// Bad cell settings.
    #[error(transparent)]
    Cell(#[from] CellError),
    /// A parameter is out of range.
    #[error("{0}")]
    Invalid(String),
}

impl EmulatedDatasetSpec {
    fn check(&self) -> Result<(), EmulatedDatasetError> {
        let bad = |m: String| Err(EmulatedDatasetError::Invalid(m));
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 10_000.0) {
            return bad(format!("rate {} Hz must be in (0, 10000]", self.rate_hz));
        }
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return bad(format!("duration {} s must be positive", self.duration_s));
        }
        if self.fault_deg.is_empty() {
            return bad("at least one fault size is needed".into());
        }
        for &d in &self.fault_deg {
            if !d.is_finite() || d.abs() > 45.0 {
                return bad(format!("fault {d} deg must be within +-45"));
            }
        }
        if let Some((a, b)) = self.onset_s
            && !(a.is_finite() && b.is_finite() && 0.0 <= a && a <= b && b < self.duration_s)
        {
            return bad(format!(
                "onset range {a}..{b} s must lie within the run of {} s",
                self.duration_s
            ));
        }
        Ok(())
    }

    /// Generates the rows, class 0 first; class c's rows have `t_s` in `[c T, (c + 1) T)`.
    pub fn generate(&self) -> Result<Vec<FeedRow>, EmulatedDatasetError> {
        self.check()?;
        let model = RobotModel::resolve(&self.model)?;
        let mut rows = Vec::new();
        let sizes = self.fault_deg.len();
        for class in 0..=6u8 {
            for (r, &size) in self.fault_deg.iter().enumerate() {
                let run = usize::from(class) * sizes + r;
                let run_seed = self.seed.wrapping_mul(1000).wrapping_add(run as u64);
                let deg = if r % 2 == 1 { -size } else { size };
                let at_s = match self.onset_s {
                    Some((a, b)) => {
                        use rand::{RngExt, SeedableRng};
                        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(run_seed ^ 0x0a5e_7000);
                        if b > a { rng.random_range(a..b) } else { a }
                    }
                    None => 0.0,
                };
                let faults = if class > 0 {
                    vec![FaultSpec::step(class, deg, at_s)]
                } else {
                    Vec::new()
                };
                let cfg = EmulatorConfig {
                    model: model.clone(),
                    rate_hz: self.rate_hz,
                    optical: self.optical,
                    imu: self.imu,
                    orientation: self.orientation,
                    faults,
                    seed: run_seed,
                    cell: self.cell.clone(),
                };
                let mut e = Emulator::new(cfg, self.program.build(&model, run_seed)?)?;
                let shift = run as f64 * self.duration_s;
                loop {
                    let f = e.next_frame();
                    if f.t_s >= self.duration_s {
                        break;
                    }
                    let mut row = row_from_frame(&f);
                    row.t_s += shift;
                    row.joints_t_s = row.joints_t_s.map(|t| t + shift);
                    rows.push(row);
                }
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
            concat!(
                "jointwatch dataset (emulated rig) ",
                env!("CARGO_PKG_VERSION")
            ),
        );
        m.push("program", self.program.describe());
        m.push("rate_hz", self.rate_hz);
        m.push("duration_s_per_class", self.duration_s);
        m.push(
            "fault_deg",
            self.fault_deg
                .iter()
                .map(f64::to_string)
                .collect::<Vec<_>>()
                .join(","),
        );
        if let Some((a, b)) = self.onset_s {
            m.push("onset_s", format!("uniform in [{a}, {b}] per faulty run"));
            m.push("sign", "alternating +, - over the sizes of each class");
        }
        m.push(
            "optical_noise_mm_along_across",
            format!("{} {}", self.optical.along_mm, self.optical.across_mm),
        );
        m.push("optical_noise_rot_deg", self.optical.rot_deg);
        m.push(
            "imu_noise_deg_static_dynamic",
            format!("{} {}", self.imu.static_deg, self.imu.dynamic_deg),
        );
        m.push("imu_yaw_drift_deg_per_min", self.imu.yaw_drift_deg_per_min);
        m.push(
            "orientation",
            format!("{:?}", self.orientation).to_lowercase(),
        );
        if !self.cell.is_nominal() {
            m.push("cell", self.cell.describe());
        }
        m.push("seed", self.seed);
        m.push("rng", "ChaCha8");
        m.push(
            "layout",
            "7 classes end to end in time: class c at t in [c*T, (c+1)*T)",
        );
        m
    }

    /// The database as feed CSV bytes.
    pub fn to_feed_bytes(&self) -> Result<Vec<u8>, EmulatedDatasetError> {
        let rows = self.generate()?;
        let cols = FeedColumns {
            joint_times: self.cell.stamp_apart,
            signals: if self.cell.mechanics.reports_signals() {
                jointwatch_feed::SignalColumns::ALL
            } else {
                jointwatch_feed::SignalColumns::NONE
            },
            ..FeedColumns::LABELLED
        };
        Ok(jointwatch_feed::feed_bytes(&self.meta(), cols, &rows))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> EmulatedDatasetSpec {
        EmulatedDatasetSpec {
            program: ProgramSpec::Random { speed_deg_s: 60.0 },
            model: "ur10".into(),
            rate_hz: 120.0,
            duration_s: 2.0,
            fault_deg: vec![0.5],
            onset_s: None,
            optical: OpticalNoise::default(),
            imu: ImuNoise::default(),
            orientation: OrientationSource::Optical,
            cell: Default::default(),
            seed: 5,
        }
    }

    #[test]
    fn seven_labelled_classes_deterministic_bytes() {
        let s = spec();
        let rows = s.generate().unwrap();
        assert_eq!(rows.len(), 7 * 240);
        assert!(rows.windows(2).all(|w| w[1].t_s > w[0].t_s));
        assert_eq!(rows[240 * 3 + 10].label, Some(3));
        let a = s.to_feed_bytes().unwrap();
        assert!(a == s.to_feed_bytes().unwrap());
        let mut other = s.clone();
        other.seed = 6;
        assert!(a != other.to_feed_bytes().unwrap());
    }

    /// A cell whose camera lags, stamped apart and jittered, still gives a feed every reader
    /// takes: times increasing across the classes, the joints' own stamps in their column.
    #[test]
    fn a_lagging_jittered_cell_gives_a_clean_feed() {
        let mut s = spec();
        s.cell = CellSpec {
            stream_delay_ms: 5.0,
            stamp_apart: true,
            jitter_ms: 0.3,
            ..CellSpec::default()
        };
        let bytes = s.to_feed_bytes().unwrap();
        let feed = jointwatch_feed::Feed::from_reader(
            jointwatch_feed::FeedReader::new(bytes.as_slice(), "mem").unwrap(),
            jointwatch_feed::BadRows::Strict,
        )
        .unwrap();
        assert!(feed.rows.len() > 7 * 235, "{}", feed.rows.len());
        assert!(feed.rows.iter().all(|r| r.joints_t_s.is_some()));
        assert!(feed.meta.get("cell").unwrap().contains("stamped apart"));
    }
}
