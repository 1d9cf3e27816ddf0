//! Section 5 re-run on the emulated rig: the paper's network, trained on the noise-free
//! simulation (Table IV's 250 Hz / 0.5 deg cell), tested on measurements of the emulated cell
//! (the arm as it really is, seen in the camera frame through eq. 14-15 with realistic optical
//! noise, orientation from the WT61CL as in the paper, or from the optical rigid body), with
//! 0.5 deg offsets at 250 Hz; the residual-window model on the same measurements beside it.

use serde::Serialize;

use crate::emulated_dataset::{EmulatedDatasetSpec, ProgramSpec};
use crate::paper::table4::{Table4Options, fit_cell};
use crate::train::evaluate;
use jointwatch_detect::model_file::ModelFile;
use jointwatch_detect::score::Evaluation;
use jointwatch_nn::TrainerKind;
use jointwatch_rig::emulator::OrientationSource;
use jointwatch_rig::sensors::imu::ImuNoise;
use jointwatch_rig::sensors::optitrack::OpticalNoise;

/// The paper's experimental psi (section 5).
pub const PAPER_EXPERIMENT_PSI: f64 = 97.87;

/// One model on one kind of measurement.
#[derive(Debug, Clone, Serialize)]
pub struct ExperimentCase {
    /// Which model.
    pub model: String,
    /// Orientation source of the measurements.
    pub orientation: String,
    /// Scores (per sample for the paper's network, per window for the residual model).
    pub eval: Evaluation,
}

#[derive(Debug, Clone, Serialize)]
pub struct Experiment {
    pub cases: Vec<ExperimentCase>,
    /// The paper's network on its own simulated test split, for reference.
    pub(crate) simulated_test: Evaluation,
    /// Samples per class in the emulated measurements.
    pub samples_per_class: usize,
    /// Wall time, s.
    pub seconds: f64,
}

/// Runs the experiment. `residual` is the residual-window model to compare.
pub fn run(o: &Table4Options, residual: &ModelFile, residual_name: &str) -> Experiment {
    let started = std::time::Instant::now();
    let (fitted, _) = fit_cell(250.0, 0.5, TrainerKind::Lm, o);
    let paper_net = fitted.model;
    let mut cases = Vec::new();
    let mut per_class = 0;
    for orientation in [OrientationSource::Imu, OrientationSource::Optical] {
        // The real arm is the manufacturer's UR10 (d4 = 163.941 mm) driven along the paper's
        // trajectory: what the paper's simulation (Table I's d4 = 163.9 mm) did not model is
        // part of the gap, as it would be on a real cell.
        let spec = EmulatedDatasetSpec {
            program: ProgramSpec::Paper,
            model: "ur10".into(),
            rate_hz: 250.0,
            duration_s: 4.0,
            fault_deg: vec![0.5],
            onset_s: None,
            optical: OpticalNoise::default(),
            imu: ImuNoise::default(),
            orientation,
            cell: Default::default(),
            seed: o.seed + 500,
        };
        let rows = spec.generate().expect("valid spec");
        per_class = rows.len() / 7;
        let name = format!("{orientation:?}").to_lowercase();
        cases.push(ExperimentCase {
            model: "paper network (trained on the simulation)".into(),
            orientation: name.clone(),
            eval: evaluate(&paper_net, &rows),
        });
        cases.push(ExperimentCase {
            model: format!("residual-window model ({residual_name})"),
            orientation: name,
            eval: evaluate(residual, &rows),
        });
    }
    Experiment {
        cases,
        simulated_test: paper_net.metrics["test"].clone(),
        samples_per_class: per_class,
        seconds: started.elapsed().as_secs_f64(),
    }
}

/// Writes `report.md` into `dir`.
// Long (88 lines): the report's Markdown sections in the order they appear (method, results,
// confusion per case, the paper's claim, the residual model); each a few lines
pub fn write(dir: &std::path::Path, e: &Experiment, command: &str) -> anyhow::Result<()> {
    use std::fmt::Write as _;
    std::fs::create_dir_all(dir)?;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Section 5: the experiment, re-run on the emulated rig\n"
    );
    let _ = writeln!(
        s,
        "Command: `{command}`  \nWall time: {:.0} s; machine: {}.\n",
        e.seconds,
        crate::paper::machine_description()
    );
    let _ = writeln!(
        s,
        "The paper's 6-13-6 network is trained on the noise-free simulation (Table IV, 250 Hz, 0.5 deg, LM) and tested on measurements of the emulated cell: the manufacturer's UR10 (d4 = 163.941 mm, where the simulation used Table I's 163.9) runs the paper's trajectory, each of the seven classes for 4 s ({} samples at 250 Hz) with 0.5 deg offsets; the tool is seen by the emulated OptiTrack V120:Trio in the camera frame (eq. 14 re-orthonormalised, eq. 15; 0.5 mm along / 0.12 mm across the line of sight) and converted back to the base frame; the orientation comes from the WT61CL (0.05/0.1 deg, drifting yaw, aligned once at start) as in the paper, or from the optical rigid body (0.05 deg). The residual-window model sees the same measurements with the reported joints (scored per window: its first 49 samples per class give no window).\n",
        e.samples_per_class
    );
    let _ = writeln!(
        s,
        "| model | orientation | psi | top-1 (7 classes) | false alarms |\n|---|---|---:|---:|---:|"
    );
    let _ = writeln!(
        s,
        "| the paper (experiment) | WT61CL | {PAPER_EXPERIMENT_PSI:.2} | not reported | not reported |"
    );
    let _ = writeln!(
        s,
        "| paper network on its simulated test split | simulation | {:.2} | {:.2} | {:.2}% |",
        100.0 * e.simulated_test.psi,
        100.0 * e.simulated_test.top1,
        100.0 * e.simulated_test.false_alarm_rate.unwrap_or(0.0)
    );
    for c in &e.cases {
        let _ = writeln!(
            s,
            "| {} | {} | {:.2} | {:.2} | {:.2}% |",
            c.model,
            c.orientation,
            100.0 * c.eval.psi,
            100.0 * c.eval.top1,
            100.0 * c.eval.false_alarm_rate.unwrap_or(0.0)
        );
    }
    for c in &e.cases {
        let _ = writeln!(
            s,
            "\n### {}, orientation from {}\n\n```\n{}```",
            c.model,
            c.orientation,
            c.eval.to_text()
        );
    }
    let paper_imu = e
        .cases
        .iter()
        .find(|c| c.model.starts_with("paper") && c.orientation == "imu");
    if let Some(p) = paper_imu {
        let _ = writeln!(
            s,
            "\n## Against the paper's claim\n\nThe paper reports psi = {PAPER_EXPERIMENT_PSI:.2}% for its network on the real rig. Here the same network, trained on simulation, scores psi = {:.2}% and top-1 = {:.2}% on the emulated measurements with the WT61CL attitude: {}. psi near 91.67% is what a network that outputs nothing scores; top-1 shows how many samples it actually names right. A network that learned one trajectory's exact poses cannot absorb sensor noise of the size of the offsets' signature, nor the yaw of an IMU that drifts, nor a model difference of 0.04 mm; the residual model, which compares each pose with the kinematic model at the reported joints, is built for exactly that.",
            100.0 * p.eval.psi,
            100.0 * p.eval.top1,
            if 100.0 * p.eval.psi >= PAPER_EXPERIMENT_PSI - 1.0 {
                "the paper's figure is reproduced within a point"
            } else {
                "the paper's figure is not reproduced"
            }
        );
    }
    let res = |o: &str| {
        e.cases
            .iter()
            .find(|c| c.model.starts_with("residual") && c.orientation == o)
    };
    if let (Some(opt), Some(imu)) = (res("optical"), res("imu")) {
        let _ = writeln!(
            s,
            "\nThe residual-window model scores top-1 {:.2}% with the optical orientation and {:.2}% with the WT61CL's, where it calls {:.1}% of healthy windows faulty. That is not noise: the WT61CL reports at 100 Hz and its last reading is held until the next camera frame, so while the arm turns its attitude lags by up to 10 ms, an orientation error of up to 0.6 deg at 60 deg/s, and the residual model rightly sees the pose disagree with the kinematics. A cell that takes its orientation from the attitude sensor must time-align it to the camera and commission with it; the optical rigid body (the default) needs neither.",
            100.0 * opt.eval.top1,
            100.0 * imu.eval.top1,
            100.0 * imu.eval.false_alarm_rate.unwrap_or(0.0)
        );
    }
    std::fs::write(dir.join("report.md"), s)?;
    Ok(())
}
