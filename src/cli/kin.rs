//! `jointwatch kin fk|ik|model`: kinematics as CSV filters (stdin to stdout, one output row per
//! input row, or one per IK solution), and printing a model as an editable TOML file.

use std::io::{BufRead, BufWriter, Write};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use jointwatch_kin::Pose;
use jointwatch_kin::rotation::orthonormalize;
use jointwatch_kin::{EulerPaper, RobotModel};
use jointwatch_util::table::{TableError, TableReader};
use nalgebra::{Matrix3, Translation3};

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
        KinCommand::Fk(a) => fk(&RobotModel::resolve(&a.model)?, stdin, stdout),
        KinCommand::Ik(a) => ik(
            &RobotModel::resolve(&a.model.model)?,
            stdin,
            stdout,
            a.allow_unreachable,
        ),
        KinCommand::Model(a) => {
            print!("{}", RobotModel::resolve(&a.model)?.to_toml());
            Ok(ExitCode::SUCCESS)
        }
        KinCommand::ImportUrCalibration(a) => import(&a),
    }
}

fn import(a: &ImportArgs) -> Result<ExitCode> {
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
    Ok(ExitCode::SUCCESS)
}

fn columns<R: BufRead>(t: &TableReader<R>, names: &[&str]) -> Result<Vec<usize>, TableError> {
    names.iter().map(|n| t.require(n)).collect()
}

fn fk(model: &RobotModel, input: impl BufRead, mut out: impl Write) -> Result<ExitCode> {
    let mut t = TableReader::new(input, "stdin")?;
    let qcols = columns(&t, &jointwatch_feed::JOINT_COLUMNS)?;
    writeln!(
        out,
        "x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,r00,r01,r02,r10,r11,r12,r20,r21,r22"
    )?;
    while let Some(rec) = t.next_record() {
        let rec = rec?;
        let mut q = [0.0; 6];
        for (i, &c) in qcols.iter().enumerate() {
            q[i] = t.number(&rec, c)?;
        }
        let pose = model.fk(&q);
        let p = pose.translation.vector;
        let r = pose.rotation;
        let e = EulerPaper::from_rotation(&r);
        write!(
            out,
            "{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
            p.x, p.y, p.z, e.roll_deg, e.pitch_deg, e.yaw_deg
        )?;
        for i in 0..3 {
            for j in 0..3 {
                write!(out, ",{:.9}", r[(i, j)])?;
            }
        }
        writeln!(out)?;
    }
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

const R_COLUMNS: [&str; 9] = [
    "r00", "r01", "r02", "r10", "r11", "r12", "r20", "r21", "r22",
];

fn ik(
    model: &RobotModel,
    input: impl BufRead,
    mut out: impl Write,
    allow_unreachable: bool,
) -> Result<ExitCode> {
    let mut t = TableReader::new(input, "stdin")?;
    let pcols = columns(&t, &["x_mm", "y_mm", "z_mm"])?;
    let rcols = if R_COLUMNS.iter().all(|c| t.column(c).is_some()) {
        Some(columns(&t, &R_COLUMNS)?)
    } else {
        None
    };
    let ecols = match rcols {
        Some(_) => None,
        None => Some(
            columns(&t, &["roll_deg", "pitch_deg", "yaw_deg"])
                .context("ik needs either r00..r22 or roll_deg,pitch_deg,yaw_deg")?,
        ),
    };
    writeln!(out, "case,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg")?;
    let mut case = 0usize;
    let mut unreachable = 0usize;
    let mut first_unreachable: Option<usize> = None;
    while let Some(rec) = t.next_record() {
        let rec = rec?;
        let p: Vec<f64> = pcols
            .iter()
            .map(|&c| t.number(&rec, c))
            .collect::<Result<_, _>>()?;
        let rot = if let Some(rc) = &rcols {
            let v: Vec<f64> = rc
                .iter()
                .map(|&c| t.number(&rec, c))
                .collect::<Result<_, _>>()?;
            let m = Matrix3::from_row_slice(&v);
            orthonormalize(&m, 1e-3).ok_or_else(|| {
                t.error(
                    rec.line,
                    Some("r00"),
                    "r00..r22 is not a rotation matrix (not orthonormal to 1e-3, or a reflection)",
                )
            })?
        } else {
            let ec = ecols.as_ref().expect("either matrix or Euler columns");
            let e = EulerPaper {
                roll_deg: t.number(&rec, ec[0])?,
                pitch_deg: t.number(&rec, ec[1])?,
                yaw_deg: t.number(&rec, ec[2])?,
            };
            e.to_rotation()
        };
        let pose = Pose::from_parts(Translation3::new(p[0], p[1], p[2]), rot);
        let sols = model.ik(&pose)?;
        if sols.is_empty() {
            unreachable += 1;
            first_unreachable.get_or_insert(rec.line);
            tracing::warn!("stdin line {}: pose is out of reach, no solution", rec.line);
        }
        for s in sols.as_slice() {
            writeln!(
                out,
                "{case},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
                s[0], s[1], s[2], s[3], s[4], s[5]
            )?;
        }
        case += 1;
    }
    out.flush()?;
    if let Some(line) = first_unreachable {
        let what = format!(
            "{unreachable} of {case} poses had no solution, the first on stdin line {line}"
        );
        if !allow_unreachable {
            anyhow::bail!("{what} (--allow-unreachable to accept)");
        }
        tracing::warn!("{what}");
    }
    Ok(ExitCode::SUCCESS)
}
