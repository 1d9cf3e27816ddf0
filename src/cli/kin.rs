//! `jointwatch kin fk|ik|model`: kinematics as CSV filters (stdin to stdout, one output row per
//! input row, or one per IK solution), and printing a model as an editable TOML file.

use std::io::BufWriter;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use jointwatch_kin::RobotModel;
use jointwatch_offline::kin_csv;

#[derive(Debug, Subcommand)]
pub enum KinCommand {
    /// Forward kinematics. Reads CSV with q1_deg..q6_deg on stdin; writes
    /// x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,r00..r22 on stdout.
    Fk(ModelArg),
    /// Inverse kinematics. Reads x_mm,y_mm,z_mm and r00..r22 or roll_deg,pitch_deg,yaw_deg on
    /// stdin; writes case,q1_deg..q6_deg, one row per solution (case = 0-based input row).
    /// A pose out of reach gets no rows, a message naming its line, and exit code 2 at the end
    /// (unless --allow-unreachable).
    Ik(IkArgs),
    /// Print a model as TOML: the starting point for a calibrated model file.
    Model(ModelArg),
    /// Read a UR controller's calibration.conf (its [mounting] deltas) into a model file: the
    /// arm as its factory calibration has it, a starting point for `commission --model`.
    ImportUrCalibration(ImportArgs),
}

#[derive(Debug, Args)]
pub struct ImportArgs {
    /// The controller's calibration file (on the controller: /root/.urcontrol/calibration.conf).
    file: std::path::PathBuf,
    /// The nominal model the deltas are added to (UR controller convention).
    #[arg(long, default_value = "ur10")]
    nominal: String,
    /// Where to write the model (TOML); `-` for stdout.
    #[arg(short, long)]
    output: std::path::PathBuf,
}

#[derive(Debug, Args)]
pub struct IkArgs {
    #[command(flatten)]
    model: ModelArg,
    /// Exit 0 when some poses have no solution (each is still reported on stderr).
    #[arg(long)]
    allow_unreachable: bool,
}

#[derive(Debug, Args)]
pub struct ModelArg {
    /// Kinematic model: ur10 (UR controller convention), ur10-paper (the paper's), or a .toml/.json file.
    #[arg(long, default_value = "ur10")]
    model: String,
}

pub fn run(cmd: KinCommand) -> Result<ExitCode> {
    let stdin = std::io::stdin().lock();
    let stdout = BufWriter::new(std::io::stdout().lock());
    match cmd {
        KinCommand::Fk(a) => kin_csv::fk(&RobotModel::resolve(&a.model)?, stdin, stdout)?,
        KinCommand::Ik(a) => kin_csv::ik(
            &RobotModel::resolve(&a.model.model)?,
            stdin,
            stdout,
            a.allow_unreachable,
        )?,
        KinCommand::Model(a) => print!("{}", RobotModel::resolve(&a.model)?.to_toml()),
        KinCommand::ImportUrCalibration(a) => import(&a)?,
    }
    Ok(ExitCode::SUCCESS)
}

fn import(a: &ImportArgs) -> Result<()> {
    use jointwatch_detect::calib::ur_calibration::UrCalibration;
    let nominal = RobotModel::resolve(&a.nominal)?.in_ur_convention()?;
    let cal = UrCalibration::load(&a.file)?;
    let name = a.file.file_name().map_or_else(
        || a.file.display().to_string(),
        |n| n.to_string_lossy().into(),
    );
    let model = cal.apply(&nominal, &name);
    model.validate()?;
    let text = model.to_toml();
    if a.output.as_os_str() == "-" {
        print!("{text}");
    } else {
        std::fs::write(&a.output, &text)
            .with_context(|| format!("cannot write {}", a.output.display()))?;
        let at_tool = {
            let q = [0.0, -90.0, 90.0, -90.0, -90.0, 0.0];
            (model.fk(&q).translation.vector - nominal.fk(&q).translation.vector).norm()
        };
        eprintln!(
            "wrote {} ({} plus the factory deltas of {}; calibration_status {}; at q = (0, -90, 90, -90, -90, 0) the flange is {at_tool:.2} mm from the nominal one)",
            a.output.display(),
            nominal.name,
            a.file.display(),
            cal.status.map_or("absent".into(), |s| s.to_string())
        );
    }
    Ok(())
}
