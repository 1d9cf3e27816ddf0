//! Says, in the log, that a live source has gone quiet: first after [`SILENT_NS`], then at
//! doubling intervals while it stays so, and once when it is back. The daemon decides
//! whether the robot is stale (from the samples it gets); this only tells the person at the
//! cell PC which input stopped.

/// A source quiet this long is logged, ns.
pub(crate) const SILENT_NS: u64 = 1_000_000_000;

/// One source's silence.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Silence {
    what: &'static str,
    last_heard_ns: u64,
    next_warning_ns: u64,
    warned: bool,
}

impl Silence {
    pub fn new(what: &'static str, now: u64) -> Self {
        Silence {
            what,
            last_heard_ns: now,
            next_warning_ns: now + SILENT_NS,
            warned: false,
        }
    }

    pub fn heard(&mut self, now: u64) {
        if self.warned {
            tracing::info!("{} is back", self.what);
        }
        self.last_heard_ns = now;
        self.next_warning_ns = now + SILENT_NS;
        self.warned = false;
    }

    #[cold]
    fn warn(&mut self, now: u64) {
        let quiet = now - self.last_heard_ns;
        tracing::warn!("nothing from {} for {} ms", self.what, quiet / 1_000_000);
        self.warned = true;
        self.next_warning_ns = now + quiet;
    }

    pub fn check(&mut self, now: u64) {
        if now >= self.next_warning_ns {
            self.warn(now);
        }
    }
}
