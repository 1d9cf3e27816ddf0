//! How an emulation's recording is headed (`produce emulate --record`): the feed's metadata
//! lines (model, program, rate, cell, seed, each scheduled fault) and its columns (labels,
//! joint stamps where they come apart, the controller's signals where it reports them).

use jointwatch_feed::{FeedColumns, FeedMeta, SignalColumns};

use super::Emulator;

impl Emulator {
    /// The recording's metadata; `model` and `program` as the user named them.
    pub fn recording_meta(&self, model: &str, program: &str) -> FeedMeta {
        let c = self.config();
        let mut meta = FeedMeta::default();
        meta.push("model", model);
        meta.push("generator", "jointwatch produce emulate");
        meta.push("program", program);
        meta.push("rate_hz", c.rate_hz);
        if !c.cell.is_nominal() {
            meta.push("cell", c.cell.describe());
        }
        meta.push("seed", c.seed);
        for f in &c.faults {
            meta.push(
                "fault",
                format!(
                    "joint={},deg={},at={},until={},ramp={}",
                    f.joint,
                    f.deg,
                    f.at_s,
                    f.until_s.map_or("never".into(), |u| u.to_string()),
                    f.ramp_s
                ),
            );
        }
        meta
    }

    /// The recording's columns: labelled, with what the cell reports.
    pub fn recording_columns(&self) -> FeedColumns {
        let cell = &self.config().cell;
        FeedColumns {
            joint_times: cell.stamp_apart,
            signals: if cell.mechanics.reports_signals() {
                SignalColumns::ALL
            } else {
                SignalColumns::NONE
            },
            ..FeedColumns::LABELLED
        }
    }
}
