//! systemd integration: READY once the ports are up, and watchdog pings only while the
//! processing loop makes progress (a stalled loop stops pinging, and systemd restarts it).

use std::time::Duration;

use jointwatch_ipc::time::monotonic_ns;
use sd_notify::NotifyState;

/// Talks to systemd through `$NOTIFY_SOCKET` (no-op when it is not set).
#[derive(Debug)]
pub struct Watchdog {
    period_ns: Option<u64>,
    last_ping_ns: u64,
    pings: u64,
}

impl Watchdog {
    /// Reads `$WATCHDOG_USEC` / `$WATCHDOG_PID`; pings at half the period.
    pub fn from_env() -> Self {
        Watchdog {
            period_ns: sd_notify::watchdog_enabled().map(|d| d.as_nanos() as u64 / 2),
            last_ping_ns: 0,
            pings: 0,
        }
    }

    /// One that never pings (tests, benchmarks).
    pub fn disabled() -> Self {
        Watchdog {
            period_ns: None,
            last_ping_ns: 0,
            pings: 0,
        }
    }

    /// The ping period, if the watchdog is on.
    pub fn period(&self) -> Option<Duration> {
        self.period_ns.map(Duration::from_nanos)
    }

    /// Watchdog pings sent.
    pub fn pings(&self) -> u64 {
        self.pings
    }

    /// Tells systemd the daemon is ready (ports are up), with its `status` line.
    pub fn ready(&mut self, status: &str) {
        if let Err(e) = sd_notify::notify(&[NotifyState::Ready, NotifyState::Status(status)]) {
            tracing::warn!("sd_notify READY failed: {e}");
        }
        self.last_ping_ns = monotonic_ns();
    }

    /// Called by the loop when it did work (or woke on its interval): pings when due.
    #[inline]
    pub fn progress(&mut self) {
        let Some(p) = self.period_ns else { return };
        let now = monotonic_ns();
        if now.saturating_sub(self.last_ping_ns) >= p {
            self.last_ping_ns = now;
            self.pings += 1;
            if let Err(e) = sd_notify::notify(&[NotifyState::Watchdog]) {
                tracing::warn!("sd_notify WATCHDOG failed: {e}");
            }
        }
    }

    /// Tells systemd the daemon is stopping.
    pub fn stopping(&mut self) {
        let _ = sd_notify::notify(&[NotifyState::Stopping]);
    }
}
