//! The controller's own signals beside the joints: the joint torques, the joint temperatures
//! and the payload it is set to, each group optional (a controller or a recording may lack
//! any of them). Their feed columns and physical ranges, their reading from a row (a group all
//! empty is absent, a group partly empty or out of range is a bad row), and their place on
//! the wire sample.

use jointwatch_ipc::{PoseSample, flags};

use jointwatch_kin::Payload;
use jointwatch_util::table::{LineError, Record, TableReader};

/// The joint torque columns (Nm).
pub(crate) const TORQUE_COLUMNS: [&str; 6] = [
    "tau1_nm", "tau2_nm", "tau3_nm", "tau4_nm", "tau5_nm", "tau6_nm",
];
/// The joint temperature columns (deg C).
pub(crate) const TEMPERATURE_COLUMNS: [&str; 6] = [
    "temp1_c", "temp2_c", "temp3_c", "temp4_c", "temp5_c", "temp6_c",
];
/// The payload columns: mass (kg), centre of gravity in the flange frame (mm).
pub(crate) const PAYLOAD_COLUMNS: [&str; 4] = [
    "payload_kg",
    "payload_cog_x_mm",
    "payload_cog_y_mm",
    "payload_cog_z_mm",
];

/// Largest joint torque taken, Nm (a UR10's largest joint is rated 330 Nm).
pub const MAX_TORQUE_NM: f64 = 1000.0;
/// The joint temperatures taken, deg C.
pub const TEMPERATURE_RANGE_C: (f64, f64) = (-40.0, 150.0);
/// Largest payload taken, kg.
pub const MAX_PAYLOAD_KG: f64 = 100.0;
/// Largest distance of the payload's centre of gravity from the flange on any axis, mm.
pub const MAX_COG_MM: f64 = 2000.0;

/// What the controller reports besides the joints, each group where it is known.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControllerSignals {
    /// Joint torques, Nm (what the drives apply: RTDE `actual_current_as_torque`).
    pub torques_nm: Option<[f64; 6]>,
    /// Joint temperatures, deg C.
    pub temperatures_c: Option<[f64; 6]>,
    /// The payload the controller is set to.
    pub payload: Option<Payload>,
}

impl ControllerSignals {
    /// None of them.
    pub const NONE: ControllerSignals = ControllerSignals {
        torques_nm: None,
        temperatures_c: None,
        payload: None,
    };

    /// The groups of a wire sample its flags say are valid.
    pub(crate) fn of_sample(s: &PoseSample) -> Self {
        let has = |f: u32| s.flags & f != 0;
        ControllerSignals {
            torques_nm: has(flags::TORQUES_VALID).then_some(s.joint_torques_nm),
            temperatures_c: has(flags::TEMPERATURES_VALID).then_some(s.joint_temperatures_c),
            payload: has(flags::PAYLOAD_VALID).then_some(Payload {
                mass_kg: s.payload_kg,
                cog_mm: s.payload_cog_mm,
            }),
        }
    }

    /// Writes the known groups into a wire sample, with their flags.
    pub fn put_into(&self, s: &mut PoseSample) {
        if let Some(t) = self.torques_nm {
            s.joint_torques_nm = t;
            s.flags |= flags::TORQUES_VALID;
        }
        if let Some(t) = self.temperatures_c {
            s.joint_temperatures_c = t;
            s.flags |= flags::TEMPERATURES_VALID;
        }
        if let Some(p) = self.payload {
            s.payload_kg = p.mass_kg;
            s.payload_cog_mm = p.cog_mm;
            s.flags |= flags::PAYLOAD_VALID;
        }
    }
}

/// Which signal groups a feed has columns for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SignalColumns {
    /// `tau1_nm..tau6_nm`.
    pub torques: bool,
    /// `temp1_c..temp6_c`.
    pub temperatures: bool,
    /// `payload_kg`, `payload_cog_{x,y,z}_mm`.
    pub payload: bool,
}

impl SignalColumns {
    /// None of them.
    pub const NONE: SignalColumns = SignalColumns {
        torques: false,
        temperatures: false,
        payload: false,
    };
    /// All three groups.
    pub const ALL: SignalColumns = SignalColumns {
        torques: true,
        temperatures: true,
        payload: true,
    };

    /// The groups any of `rows` has.
    pub fn of<'a>(signals: impl IntoIterator<Item = &'a ControllerSignals>) -> Self {
        let mut c = SignalColumns::NONE;
        for s in signals {
            c.torques |= s.torques_nm.is_some();
            c.temperatures |= s.temperatures_c.is_some();
            c.payload |= s.payload.is_some();
        }
        c
    }

    /// The header names of the groups, in the feed's order.
    pub fn names(&self) -> impl Iterator<Item = &'static str> {
        let pick =
            |on: bool, names: &'static [&'static str]| names.iter().copied().filter(move |_| on);
        pick(self.torques, &TORQUE_COLUMNS)
            .chain(pick(self.temperatures, &TEMPERATURE_COLUMNS))
            .chain(pick(self.payload, &PAYLOAD_COLUMNS))
    }
}

/// Where a feed's signal columns are.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct SignalIndex {
    torques: Option<[usize; 6]>,
    temperatures: Option<[usize; 6]>,
    payload: Option<[usize; 4]>,
}

impl SignalIndex {
    /// Finds the groups in a header; a group only partly there is an error naming the first
    /// column it lacks.
    pub fn find<R: std::io::BufRead>(
        table: &TableReader<R>,
    ) -> Result<Self, jointwatch_util::table::TableError> {
        Ok(SignalIndex {
            torques: group(table, &TORQUE_COLUMNS)?,
            temperatures: group(table, &TEMPERATURE_COLUMNS)?,
            payload: group(table, &PAYLOAD_COLUMNS)?,
        })
    }

    /// Which groups the feed has.
    pub fn columns(&self) -> SignalColumns {
        SignalColumns {
            torques: self.torques.is_some(),
            temperatures: self.temperatures.is_some(),
            payload: self.payload.is_some(),
        }
    }

    /// The signals of a row: a group whose cells are all empty is absent; one partly empty,
    /// not a number or out of its physical range makes the row bad.
    pub fn parse<R: std::io::BufRead>(
        &self,
        t: &TableReader<R>,
        rec: &Record,
    ) -> Result<ControllerSignals, LineError> {
        let torques = self
            .torques
            .map(|c| {
                cells(t, rec, &c, |_, v| {
                    in_range(v, -MAX_TORQUE_NM, MAX_TORQUE_NM, "Nm")
                })
            })
            .transpose()?
            .flatten();
        let (lo, hi) = TEMPERATURE_RANGE_C;
        let temperatures = self
            .temperatures
            .map(|c| cells(t, rec, &c, |_, v| in_range(v, lo, hi, "deg C")))
            .transpose()?
            .flatten();
        let payload = self
            .payload
            .map(|c| {
                cells(t, rec, &c, |i, v| {
                    if i == 0 {
                        in_range(v, 0.0, MAX_PAYLOAD_KG, "kg")
                    } else {
                        in_range(v, -MAX_COG_MM, MAX_COG_MM, "mm")
                    }
                })
            })
            .transpose()?
            .flatten()
            .map(|v: [f64; 4]| Payload {
                mass_kg: v[0],
                cog_mm: [v[1], v[2], v[3]],
            });
        Ok(ControllerSignals {
            torques_nm: torques,
            temperatures_c: temperatures,
            payload,
        })
    }
}

fn group<R: std::io::BufRead, const N: usize>(
    table: &TableReader<R>,
    names: &[&str; N],
) -> Result<Option<[usize; N]>, jointwatch_util::table::TableError> {
    let found: [Option<usize>; N] = std::array::from_fn(|i| table.column(names[i]));
    if found.iter().all(Option::is_none) {
        return Ok(None);
    }
    let mut at = [0; N];
    for (i, f) in found.iter().enumerate() {
        at[i] = match f {
            Some(c) => *c,
            None => return Err(table.require(names[i]).unwrap_err()),
        };
    }
    Ok(Some(at))
}

fn in_range(v: f64, lo: f64, hi: f64, unit: &str) -> Result<f64, String> {
    if (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "{v} {unit} is out of the physical range [{lo}, {hi}]"
        ))
    }
}

/// One group's cells: `None` when all are empty, else every one a number in range.
fn cells<R: std::io::BufRead, const N: usize>(
    t: &TableReader<R>,
    rec: &Record,
    cols: &[usize; N],
    check: impl Fn(usize, f64) -> Result<f64, String>,
) -> Result<Option<[f64; N]>, LineError> {
    let empty = |c: usize| rec.field(c).trim().is_empty();
    if cols.iter().all(|&c| empty(c)) {
        return Ok(None);
    }
    let name = |c: usize| t.header()[c].as_str();
    if let Some(&c) = cols.iter().find(|&&c| empty(c)) {
        let given = cols.iter().find(|&&c| !empty(c)).map_or("", |&g| name(g));
        return Err(t.error(
            rec.line,
            Some(name(c)),
            format!(
                "is empty while {given} is given: a group of columns is all there or all empty"
            ),
        ));
    }
    let mut out = [0.0; N];
    for (i, &c) in cols.iter().enumerate() {
        let v = t.number(rec, c)?;
        out[i] = check(i, v).map_err(|m| t.error(rec.line, Some(name(c)), m))?;
    }
    Ok(Some(out))
}

#[cfg(test)]
mod tests {
    use super::super::{BadRows, Feed, FeedColumns, FeedMeta, FeedReader, FeedRow, feed_bytes};
    use super::*;

    fn row(t_s: f64, signals: ControllerSignals) -> FeedRow {
        FeedRow {
            t_s,
            pose: [612.0, -256.1, 815.3, 180.0, 0.0, 90.0],
            q: Some([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]),
            joints_t_s: None,
            label: None,
            fault_deg: None,
            signals,
        }
    }

    fn loaded() -> ControllerSignals {
        ControllerSignals {
            torques_nm: Some([0.25, -121.5, -40.125, 3.0, -0.5, 0.0]),
            temperatures_c: Some([31.5, 33.25, 32.0, 29.0, 29.5, 28.75]),
            payload: Some(Payload {
                mass_kg: 5.0,
                cog_mm: [0.0, 12.5, 60.0],
            }),
        }
    }

    fn cols(signals: SignalColumns) -> FeedColumns {
        FeedColumns {
            joints: true,
            joint_times: false,
            labels: false,
            signals,
        }
    }

    fn read(text: &[u8], policy: BadRows) -> Result<Feed, crate::FeedError> {
        Feed::from_reader(FeedReader::new(text, "mem")?, policy)
    }

    #[test]
    fn signal_columns_are_named_as_documented_and_read_back() {
        let rows = [
            row(0.0, loaded()),
            // A row whose controller said nothing of its torques: empty cells, read as absent.
            row(
                0.004,
                ControllerSignals {
                    torques_nm: None,
                    ..loaded()
                },
            ),
        ];
        let bytes = feed_bytes(&FeedMeta::default(), cols(SignalColumns::ALL), &rows);
        let text = String::from_utf8(bytes.clone()).unwrap();
        let header = text.lines().nth(1).unwrap();
        assert!(
            header.ends_with(
                "q6_deg,tau1_nm,tau2_nm,tau3_nm,tau4_nm,tau5_nm,tau6_nm,temp1_c,temp2_c,temp3_c,temp4_c,temp5_c,temp6_c,payload_kg,payload_cog_x_mm,payload_cog_y_mm,payload_cog_z_mm"
            ),
            "{header}"
        );
        let f = read(&bytes, BadRows::Strict).unwrap();
        assert_eq!(f.signals, SignalColumns::ALL);
        assert_eq!(f.rows, rows);
        // A feed without them stays valid and has none.
        let plain = feed_bytes(&FeedMeta::default(), cols(SignalColumns::NONE), &rows);
        let f = read(&plain, BadRows::Strict).unwrap();
        assert_eq!(f.signals, SignalColumns::NONE);
        assert!(f.rows.iter().all(|r| r.signals == ControllerSignals::NONE));
    }

    #[test]
    fn partly_present_non_finite_or_unphysical_signals_are_bad_rows_named() {
        let good = feed_bytes(
            &FeedMeta::default(),
            cols(SignalColumns::ALL),
            &[row(0.0, loaded())],
        );
        let text = String::from_utf8(good).unwrap();
        let data = text.lines().last().unwrap().to_string();
        let cells: Vec<&str> = data.split(',').collect();
        let at = |name: &str| 13 + SignalColumns::ALL.names().position(|n| n == name).unwrap();
        let with = |name: &str, v: &str| {
            let mut c = cells.clone();
            c[at(name)] = v;
            c.join(",")
        };
        let mut bad = text.clone();
        let cases = [
            (
                with("tau3_nm", ""),
                "tau3_nm",
                "is empty while tau1_nm is given",
            ),
            (with("temp2_c", "nan"), "temp2_c", "not a finite number"),
            (
                with("tau2_nm", "5000"),
                "tau2_nm",
                "out of the physical range",
            ),
            (
                with("temp6_c", "-300"),
                "temp6_c",
                "out of the physical range",
            ),
            (
                with("payload_kg", "-1"),
                "payload_kg",
                "out of the physical range",
            ),
            (
                with("payload_cog_z_mm", "1e9"),
                "payload_cog_z_mm",
                "out of the physical range",
            ),
        ];
        for (i, (line, ..)) in cases.iter().enumerate() {
            // Each bad row at its own time, after the good one.
            let t = format!("{:.6}", 0.004 * (i + 1) as f64);
            bad += &format!("{t}{}\n", &line[line.find(',').unwrap()..]);
        }
        let f = read(bad.as_bytes(), BadRows::Skip).unwrap();
        assert_eq!((f.rows.len(), f.bad_rows), (1, cases.len()));
        for (msg, (_, column, why)) in f.bad_row_examples.iter().zip(&cases) {
            assert!(
                msg.contains(&format!("column {column}")) && msg.contains(why),
                "{msg}"
            );
        }
        // A header with part of a group is an error naming the first column it lacks.
        let half = text.replace(",temp4_c", ",t4");
        let e = FeedReader::new(half.as_bytes(), "mem")
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("temp4_c") && e.contains("missing"), "{e}");
    }
}
