//! The whole limit study: its cells in turn with progress on stderr, and its JSON form.

use serde::Serialize;

use super::report::{self, CellFigures, NAMES};
use super::{CellLimit, LimitSettings, run_cell};
use crate::study::Setup;
use crate::study::mismatch::Condition;

/// Every cell's runs and figures, in the order of the cells.
#[derive(Debug, Serialize)]
pub struct LimitStudy {
    pub settings: LimitSettings,
    /// The detectors, in the order of every per-detector array.
    pub detectors: [&'static str; NAMES.len()],
    pub figures: Vec<CellFigures>,
    pub cells: Vec<CellLimit>,
}

/// Runs `cells` in turn on `setup`, handing each cell's figures to `each` as they come.
pub fn run_cells(
    setup: &Setup,
    cells: &[Condition],
    s: &LimitSettings,
    mut each: impl FnMut(&CellFigures),
) -> anyhow::Result<LimitStudy> {
    let mut study = LimitStudy {
        settings: *s,
        detectors: NAMES,
        figures: Vec::new(),
        cells: Vec::new(),
    };
    for (i, cell) in cells.iter().enumerate() {
        let t0 = std::time::Instant::now();
        let progress = |what: &str| {
            eprintln!(
                "[{}/{}] {}: {what} ({:.0} s)",
                i + 1,
                cells.len(),
                cell.name,
                t0.elapsed().as_secs_f64()
            )
        };
        eprintln!(
            "[{}/{}] {}: {}",
            i + 1,
            cells.len(),
            cell.name,
            cell.description
        );
        let r = run_cell(setup, cell, s, &progress)
            .map_err(|e| anyhow::anyhow!("cell {}: commissioning failed: {e}", cell.name))?;
        if r.oracle_missed > 0 {
            eprintln!(
                "{}: the oracle saw {} fewer projections than the engine made (poses released together)",
                cell.name, r.oracle_missed
            );
        }
        let f = report::figures(&r);
        each(&f);
        study.figures.push(f);
        study.cells.push(r);
    }
    Ok(study)
}
