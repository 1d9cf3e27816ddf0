//! Telling that the daemon is gone: each status heartbeat carries its period; a consumer that
//! hears none for [`SILENT_AFTER_PERIODS`] periods reports the daemon silent, and back when
//! heartbeats return. A monitor takes the heartbeats it receives and is asked, now and then
//! (every 100 ms is plenty), whether anything changed.

use crate::wire::Status;

/// Heartbeat periods without one after which the daemon counts as silent.
pub const SILENT_AFTER_PERIODS: u64 = 3;
/// The period assumed before the first heartbeat says its own, ms (the daemon's default).
pub const DEFAULT_PERIOD_MS: u64 = 1000;

/// A change in the daemon's liveness.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Liveness {
    /// No heartbeat for three periods (`heard`: whether one ever came).
    Silent {
        /// Whether any heartbeat was ever received.
        heard: bool,
        /// Since when nothing was heard (the last heartbeat's arrival, or the start), ns.
        since_ns: u64,
    },
    /// Heartbeats again after a silence.
    Back,
}

/// Follows one robot's heartbeats.
#[derive(Debug, Clone, Copy)]
pub struct HeartbeatMonitor {
    last_ns: u64,
    period_ns: u64,
    heard: bool,
    silent: bool,
}

impl HeartbeatMonitor {
    /// A monitor started at `now_ns` (the silence of a daemon that never answers counts from
    /// here).
    pub fn new(now_ns: u64) -> Self {
        HeartbeatMonitor {
            last_ns: now_ns,
            period_ns: DEFAULT_PERIOD_MS * 1_000_000,
            heard: false,
            silent: false,
        }
    }

    /// A heartbeat arrived at `now_ns`; `Back` when it ends a silence. A heartbeat the
    /// status service kept from before (a late joiner gets the newest) counts from its own
    /// time, so that a daemon that died before the consumer started is still reported silent.
    pub fn heartbeat(&mut self, s: &Status, now_ns: u64) -> Option<Liveness> {
        if s.interval_ms > 0 {
            self.period_ns = u64::from(s.interval_ms) * 1_000_000;
        }
        self.last_ns = s.time_ns.min(now_ns);
        self.heard = true;
        let fresh = now_ns.saturating_sub(self.last_ns) < SILENT_AFTER_PERIODS * self.period_ns;
        if self.silent && fresh {
            self.silent = false;
            return Some(Liveness::Back);
        }
        None
    }

    /// `Silent` the first time three periods pass without a heartbeat.
    pub fn check(&mut self, now_ns: u64) -> Option<Liveness> {
        if self.silent
            || now_ns.saturating_sub(self.last_ns) < SILENT_AFTER_PERIODS * self.period_ns
        {
            return None;
        }
        self.silent = true;
        Some(Liveness::Silent {
            heard: self.heard,
            since_ns: self.last_ns,
        })
    }

    /// Whether the daemon counts as silent now.
    pub fn is_silent(&self) -> bool {
        self.silent
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn beat(t: u64, ms: u32) -> Status {
        Status {
            robot_id: 1,
            state: 1,
            seq: 0,
            time_ns: t,
            samples_in: 0,
            rejected: 0,
            lost: 0,
            events_out: 0,
            joint: 0,
            interval_ms: ms,
            processing_ns: [0; 4],
            model_name: [0; 32],
            model_sha256: [0; 32],
            joint_offset_deg: [f64::NAN; 6],
            joint_offset_se_deg: [f64::NAN; 6],
        }
    }

    #[test]
    fn silent_after_three_periods_back_with_the_next_heartbeat() {
        let ms = 1_000_000;
        let mut m = HeartbeatMonitor::new(0);
        assert_eq!(m.heartbeat(&beat(0, 100), 0), None);
        assert_eq!(m.check(250 * ms), None);
        assert_eq!(
            m.check(300 * ms),
            Some(Liveness::Silent {
                heard: true,
                since_ns: 0
            })
        );
        assert_eq!(m.check(400 * ms), None, "once per silence");
        assert_eq!(
            m.heartbeat(&beat(500 * ms, 100), 500 * ms),
            Some(Liveness::Back)
        );
        assert_eq!(m.heartbeat(&beat(600 * ms, 100), 600 * ms), None);
        // A daemon that never answers: silent after three default periods.
        let mut quiet = HeartbeatMonitor::new(0);
        assert_eq!(quiet.check(2999 * ms), None);
        assert!(matches!(
            quiet.check(3000 * ms),
            Some(Liveness::Silent { heard: false, .. })
        ));
        // A stale heartbeat kept from a dead daemon: silent at once.
        let mut late = HeartbeatMonitor::new(10_000 * ms);
        assert_eq!(late.heartbeat(&beat(1000 * ms, 100), 10_000 * ms), None);
        assert!(late.check(10_000 * ms).is_some());
    }
}
