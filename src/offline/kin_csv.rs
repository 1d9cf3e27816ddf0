//! Kinematics as CSV filters (`jointwatch kin fk|ik`): a table in, one output row per input
//! row, or one per inverse-kinematics solution; errors name the line and column.

use std::io::{BufRead, Write};

use anyhow::{Context, Result};
use jointwatch_kin::Pose;
use jointwatch_kin::rotation::orthonormalize;
use jointwatch_kin::{EulerPaper, RobotModel};
use jointwatch_util::table::{TableError, TableReader};
use nalgebra::{Matrix3, Translation3};

fn columns<R: BufRead>(t: &TableReader<R>, names: &[&str]) -> Result<Vec<usize>, TableError> {
    names.iter().map(|n| t.require(n)).collect()
}

/// Forward kinematics of each row's q1_deg..q6_deg: position, paper Euler angles and the
/// rotation matrix, a row each.
pub fn fk(model: &RobotModel, input: impl BufRead, mut out: impl Write) -> Result<()> {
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
    Ok(())
}

const R_COLUMNS: [&str; 9] = [
    "r00", "r01", "r02", "r10", "r11", "r12", "r20", "r21", "r22",
];

/// Inverse kinematics of each row's pose (position and a rotation matrix or paper Euler
/// angles): every solution, numbered by its input row. Poses out of reach are an error unless
/// `allow_unreachable`.
// Long (80 lines): one pass over the records owns the case count and the unreachable tally;
// the column choice (matrix or Euler) made once is read in every row
pub fn ik(
    model: &RobotModel,
    input: impl BufRead,
    mut out: impl Write,
    allow_unreachable: bool,
) -> Result<()> {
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
    Ok(())
}
