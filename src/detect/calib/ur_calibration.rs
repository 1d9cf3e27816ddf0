//! The UR controller's own calibration file, `calibration.conf`: its `[mounting]` section holds
//! the factory's `delta_theta`, `delta_a`, `delta_d`, `delta_alpha` (six values each, rad and m,
//! added to the nominal DH table) and `calibration_status`. Read into a model file, it is a
//! starting point for commissioning and a check of it. Other sections and keys are ignored.

use std::path::Path;

use jointwatch_kin::{JointConvention, RobotModel};

/// The four delta rows of a calibration file, as the controller stores them (rad, m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UrCalibration {
    /// Added to each joint's zero, rad.
    pub(crate) delta_theta: [f64; 6],
    /// Added to each a, m.
    pub delta_a: [f64; 6],
    /// Added to each d, m.
    pub(crate) delta_d: [f64; 6],
    /// Added to each twist, rad.
    pub(crate) delta_alpha: [f64; 6],
    /// `calibration_status` when present (2: linearised).
    pub status: Option<i64>,
}

/// What is wrong with a calibration file.
#[derive(Debug, thiserror::Error)]
pub enum UrCalibrationError {
    /// It cannot be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A line or value is malformed.
    #[error("{path}, line {line}, key {key}: {message}")]
    Value {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A required key is missing.
    #[error(
        "{path}: section [mounting] has no {key} (it needs delta_theta, delta_a, delta_d and delta_alpha)"
    )]
    Missing {
        /// The file.
        path: String,
        key: &'static str,
    },
}

const KEYS: [&str; 4] = ["delta_theta", "delta_a", "delta_d", "delta_alpha"];

impl UrCalibration {
    /// Reads a file.
    pub fn load(path: &Path) -> Result<Self, UrCalibrationError> {
        let text = jointwatch_util::files::read_text_bounded(path).map_err(|source| {
            UrCalibrationError::Io {
                path: path.display().to_string(),
                source,
            }
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses the text of a file; `name` names it in errors.
    // Long (83 lines): one line loop owns the section, the continued list, the rows and the status
    // it fills; each key's parsing reports against the same line number
    pub fn parse(text: &str, name: &str) -> Result<Self, UrCalibrationError> {
        let err = |line: usize, key: &str, message: String| UrCalibrationError::Value {
            path: name.to_string(),
            line,
            key: key.to_string(),
            message,
        };
        let mut section = String::new();
        let mut rows: [Option<[f64; 6]>; 4] = [None; 4];
        let mut status = None;
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
        while let Some((n, raw)) = lines.next() {
            let line = strip_comment(raw).trim();
            if line.is_empty() {
                continue;
            }
            if let Some(s) = line.strip_prefix('[').and_then(|s| s.strip_suffix(']')) {
                section = s.trim().to_string();
                continue;
            }
            let Some((key, value)) = line.split_once('=') else {
                return Err(err(n, line, "is not 'key = value'".into()));
            };
            let key = key.trim();
            if section != "mounting" {
                continue;
            }
            let mut value = value.trim().to_string();
            // A bracketed list may go on over several lines.
            if value.starts_with('[') {
                while !value.contains(']') {
                    let Some((_, more)) = lines.next() else {
                        return Err(err(n, key, "the list is not closed with ']'".into()));
                    };
                    value.push(' ');
                    value.push_str(strip_comment(more).trim());
                }
            }
            if let Some(k) = KEYS.iter().position(|k| *k == key) {
                let inner = value.trim().trim_start_matches('[').trim_end_matches(']');
                let nums: Vec<&str> = inner
                    .split(|c: char| c == ',' || c.is_whitespace())
                    .filter(|s| !s.is_empty())
                    .collect();
                if nums.len() != 6 {
                    return Err(err(n, key, format!("needs 6 values, has {}", nums.len())));
                }
                let mut row = [0.0; 6];
                for (i, s) in nums.iter().enumerate() {
                    row[i] = match s.parse::<f64>() {
                        Ok(v) if v.is_finite() => v,
                        _ => {
                            return Err(err(
                                n,
                                key,
                                format!("value {} '{s}' is not a finite number", i + 1),
                            ));
                        }
                    };
                }
                rows[k] = Some(row);
            } else if key == "calibration_status" {
                status = Some(
                    value
                        .parse::<i64>()
                        .map_err(|_| err(n, key, format!("'{value}' is not an integer")))?,
                );
            }
        }
        let take = |k: usize| {
            rows[k].ok_or(UrCalibrationError::Missing {
                path: name.to_string(),
                key: KEYS[k],
            })
        };
        Ok(UrCalibration {
            delta_theta: take(0)?,
            delta_a: take(1)?,
            delta_d: take(2)?,
            delta_alpha: take(3)?,
            status,
        })
    }

    /// The nominal model with the deltas added (mm, deg), in the UR controller's joint
    /// convention.
    pub fn apply(&self, nominal: &RobotModel, source: &str) -> RobotModel {
        let mut m = nominal.clone();
        for (i, j) in m.joints.iter_mut().enumerate() {
            j.offset_deg += self.delta_theta[i].to_degrees();
            j.a_mm += 1e3 * self.delta_a[i];
            j.d_mm += 1e3 * self.delta_d[i];
            j.alpha_deg += self.delta_alpha[i].to_degrees();
        }
        m.name = format!("{} calibrated ({source})", nominal.name);
        m.description = format!(
            "{} with the controller's factory calibration from {source} (calibration_status {})",
            nominal.name,
            self.status.map_or("absent".into(), |s| s.to_string())
        );
        m.convention = Some(JointConvention::Ur);
        m
    }
}

fn strip_comment(line: &str) -> &str {
    line.split(['#', ';']).next().unwrap_or("")
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = "# written by the controller\n[mounting]\ndelta_theta = [ 1.0e-4, -0.0171, 0.0370, 0.0542, 1.4e-07, 1.5e-05 ]\ndelta_a = [ 4.6e-05, -0.000125, 0.00186,\n  9.9e-05, 4.2e-06, 0 ]\ndelta_d = [0.000656, 1.444, 0.854, -2.298, -1.57e-05, 1.9e-05]\ndelta_alpha = [ 0.000212, -0.00725, -0.0134, 0.00135, -0.00126, 0 ]\njoint_checksum = [ -1, -1, -1, -1, -1, -1 ]\ncalibration_status = 2\n\n[other]\ndelta_theta = nonsense\n";

    #[test]
    fn reads_the_mounting_section_and_adds_it_to_the_nominal_table() {
        let c = UrCalibration::parse(FILE, "mem").unwrap();
        assert_eq!(c.status, Some(2));
        assert_eq!(c.delta_a[2], 0.00186);
        let m = c.apply(&RobotModel::ur10(), "mem");
        assert!((m.joints[1].d_mm - 1444.0).abs() < 1e-9);
        assert!((m.joints[2].offset_deg - 0.0370f64.to_degrees()).abs() < 1e-12);
        assert_eq!(m.joint_convention().unwrap(), JointConvention::Ur);
        m.validate().unwrap();
    }

    #[test]
    fn errors_name_the_line_and_key() {
        let bad = FILE.replace("1.444", "abc");
        let e = UrCalibration::parse(&bad, "cal.conf")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cal.conf, line 6, key delta_d") && e.contains("'abc'"),
            "{e}"
        );
        let short = FILE.replace("0.000656, ", "");
        let e = UrCalibration::parse(&short, "c").unwrap_err().to_string();
        assert!(e.contains("needs 6 values, has 5"), "{e}");
        let missing = FILE.replace("delta_alpha", "delta_beta");
        let e = UrCalibration::parse(&missing, "c").unwrap_err().to_string();
        assert!(e.contains("no delta_alpha"), "{e}");
    }
}
