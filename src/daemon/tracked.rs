//! The robots' tracked slow change (links' growth, registrations' creep, what the temperatures
//! said) kept across restarts in the daemon's state directory: read before the first sample,
//! saved every minute by a thread of its own (the loop only hands it a copy, never waiting),
//! and once more at the end of the run. A file that cannot be read or written is a warning:
//! the robot is served from the commissioned arm, as without a state directory.

use std::path::{Path, PathBuf};
use std::thread::JoinHandle;

use crossbeam::channel::{Receiver, Sender, TrySendError, bounded};

use jointwatch_detect::baseline::Baseline;
use jointwatch_detect::engine::RobotEngine;
use jointwatch_detect::engine::nuisance::TrackedState;
use jointwatch_detect::tracked_file::{self, Resume};

/// How often each robot's state is saved, ns.
pub(crate) const SAVE_EVERY_NS: u64 = 60_000_000_000;

/// Where one robot's state goes.
#[derive(Debug, Clone)]
struct Slot {
    robot: String,
    path: PathBuf,
    commissioned_from: String,
}

impl Slot {
    fn save(&self, state: &TrackedState) -> Result<(), tracked_file::TrackedFileError> {
        tracked_file::save_for(&self.path, &self.robot, &self.commissioned_from, state)
    }
}

/// The keeper: a slot per robot (none for one without a baseline, or without a directory).
pub(crate) struct TrackedKeeper {
    slots: Vec<Option<Slot>>,
    to_writer: Option<Sender<(usize, TrackedState)>>,
    writer: Option<JoinHandle<()>>,
    next_save_ns: u64,
    /// Saves the loop could not hand over (the writer still busy with the last round).
    skipped: u64,
}

/// The state directory cannot be made.
#[derive(Debug, thiserror::Error)]
#[error("state directory {dir}: {source}")]
pub struct StateDirError {
    /// The directory.
    pub dir: PathBuf,
    /// The cause.
    pub source: std::io::Error,
}

impl TrackedKeeper {
    /// A keeper saving in `dir` (made if missing), none when `None`.
    pub fn new(dir: Option<&Path>) -> Result<Self, StateDirError> {
        if let Some(d) = dir {
            std::fs::create_dir_all(d).map_err(|source| StateDirError {
                dir: d.into(),
                source,
            })?;
        }
        Ok(TrackedKeeper {
            slots: Vec::new(),
            to_writer: None,
            writer: None,
            next_save_ns: 0,
            skipped: 0,
        })
    }

    /// Adds the next robot (in the daemon's order), resuming `engine` from its saved state
    /// when `dir` has one for `baseline`.
    pub fn add(
        &mut self,
        dir: Option<&Path>,
        robot: &str,
        baseline: Option<&Baseline>,
        engine: &mut RobotEngine,
    ) {
        let (Some(dir), Some(b), Some(_)) = (dir, baseline, engine.tracked_state()) else {
            self.slots.push(None);
            return;
        };
        let slot = Slot {
            robot: robot.into(),
            path: tracked_file::path_in(dir, robot),
            commissioned_from: b.source_sha256.clone(),
        };
        match tracked_file::load_for(&slot.path, Some(robot), &slot.commissioned_from) {
            Ok(Resume::From(state, saved_unix_s)) => {
                engine.resume_tracking(&state);
                let n = state.nuisance;
                tracing::info!(
                    robot,
                    file = %slot.path.display(),
                    age_s = unix_now().saturating_sub(saved_unix_s),
                    growth_ppm = 1e6 * n.growth,
                    base_creep_mm = ?&n.base[..3],
                    tool_creep_mm = ?&n.tool[..3],
                    growth_per_k_ppm = state.thermal.slope_per_k().map(|k| 1e6 * k),
                    "the tracked slow change goes on from where it was saved"
                );
            }
            Ok(Resume::Absent) => tracing::info!(
                robot,
                file = %slot.path.display(),
                "no tracked state saved yet: tracking starts from the commissioned arm"
            ),
            Ok(Resume::OtherCommissioning(sha)) => tracing::warn!(
                robot,
                file = %slot.path.display(),
                saved_on = %sha,
                "the tracked state was saved on another commissioning: starting from this \
                 one's arm (the file will be replaced)"
            ),
            Err(e) => tracing::warn!(
                robot,
                "{e}; tracking starts from the commissioned arm (the file will be replaced)"
            ),
        }
        self.slots.push(Some(slot));
    }

    /// Starts the writer, the first save a minute from `now_ns`.
    pub fn start(&mut self, now_ns: u64) {
        self.next_save_ns = now_ns.saturating_add(SAVE_EVERY_NS);
        if self.slots.iter().all(Option::is_none) {
            return;
        }
        let (tx, rx) = bounded(2 * self.slots.len());
        let slots = self.slots.clone();
        self.to_writer = Some(tx);
        self.writer = Some(
            std::thread::Builder::new()
                .name("tracked-state".into())
                .spawn(move || write_all(&slots, &rx))
                .expect("a thread starts"),
        );
    }

    /// Hands every robot's state to the writer once a minute (from the loop: never waits).
    pub fn tick<'a>(&mut self, now_ns: u64, engines: impl Iterator<Item = &'a RobotEngine>) {
        if now_ns < self.next_save_ns {
            return;
        }
        self.next_save_ns = now_ns.saturating_add(SAVE_EVERY_NS);
        let Some(tx) = &self.to_writer else {
            return;
        };
        for (i, engine) in engines.enumerate() {
            let Some(state) = self.slots[i].as_ref().and(engine.tracked_state()) else {
                continue;
            };
            if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) =
                tx.try_send((i, state))
            {
                self.skipped += 1;
            }
        }
    }

    /// Stops the writer and saves every robot's state as it is at the end.
    pub fn finish<'a>(&mut self, engines: impl Iterator<Item = &'a RobotEngine>) {
        self.to_writer = None;
        if let Some(w) = self.writer.take() {
            let _ = w.join();
        }
        for (slot, engine) in self.slots.iter().zip(engines) {
            let (Some(slot), Some(state)) = (slot, engine.tracked_state()) else {
                continue;
            };
            match slot.save(&state) {
                Ok(()) => tracing::info!(
                    robot = %slot.robot,
                    file = %slot.path.display(),
                    growth_ppm = 1e6 * state.nuisance.growth,
                    "tracked state saved"
                ),
                Err(e) => tracing::warn!(robot = %slot.robot, "tracked state not saved: {e}"),
            }
        }
        if self.skipped > 0 {
            tracing::warn!(
                skipped = self.skipped,
                "minute saves skipped while the writer was behind"
            );
        }
    }
}

/// The writer: saves what the loop hands over; a failure is logged once until a save of the
/// same robot works again.
fn write_all(slots: &[Option<Slot>], rx: &Receiver<(usize, TrackedState)>) {
    let mut failing = vec![false; slots.len()];
    for (i, state) in rx {
        let Some(slot) = &slots[i] else {
            continue;
        };
        match slot.save(&state) {
            Ok(()) if failing[i] => {
                failing[i] = false;
                tracing::info!(robot = %slot.robot, "tracked state saved again");
            }
            Ok(()) => {}
            Err(e) if !failing[i] => {
                failing[i] = true;
                tracing::warn!(robot = %slot.robot, "tracked state not saved: {e}");
            }
            Err(_) => {}
        }
    }
}

fn unix_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}
