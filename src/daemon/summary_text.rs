//! The daemon's summary as the text a person reads when it stops (`--json` prints the summary
//! itself): per robot what came in and went out, and why the daemon ended.

use std::fmt;

use crate::DaemonSummary;

impl fmt::Display for DaemonSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for r in &self.robots {
            let c = &r.counters;
            writeln!(
                f,
                "{}: {} samples, {} rejected, {} lost, {} restarts, {} events; state {} (joint {}); processing p50 {} ns, p99 {} ns, max {} ns",
                r.robot,
                c.samples_in,
                c.rejected,
                c.lost,
                c.restarts,
                c.events_out,
                r.state.name(),
                r.raised_joint,
                r.processing_ns[0],
                r.processing_ns[2],
                r.processing_ns[4]
            )?;
            writeln!(
                f,
                "{}: sent {} = received {} + lost {}; {} producer sessions ended with their final count, the others are counted to their last sequence number",
                r.robot,
                c.samples_in + c.lost,
                c.samples_in,
                c.lost,
                c.sessions_ended
            )?;
        }
        if let Some(m) = &self.metrics {
            match &m.error {
                None => writeln!(f, "metrics: served on {}", m.listen)?,
                Some(e) => writeln!(f, "metrics: not served ({e})")?,
            }
        }
        writeln!(
            f,
            "daemon ended by {} after {:.1} s",
            self.ended_by.name(),
            self.seconds
        )
    }
}
