//! The commissionings: each robot's baseline file (the daemon's configuration names it), kept
//! whole in the history when first seen and whenever it changes, known by its SHA-256, so that
//! what changed since the last commissioning can be looked at later. Looked at when the
//! service starts and every [`CHECK_EVERY_NS`].

use std::path::PathBuf;

use jointwatch_ipc::RobotName;
use sha2::{Digest, Sha256};

use crate::store::{Row, Store};

/// How often the baselines are looked at, ns.
pub(crate) const CHECK_EVERY_NS: u64 = 60_000_000_000;

/// One robot's baseline and the hash last kept.
struct Watched {
    robot: String,
    path: PathBuf,
    last: Option<String>,
    warned: bool,
}

/// The robots' baselines.
pub(crate) struct Baselines(Vec<Watched>);

impl Baselines {
    /// The robots with a baseline (`paths` beside `robots`), each with the hash the history
    /// last kept for it.
    pub fn new(robots: &[RobotName], paths: &[Option<PathBuf>], store: &Store) -> Self {
        Baselines(
            robots
                .iter()
                .zip(paths)
                .filter_map(|(robot, path)| {
                    Some(Watched {
                        last: store.last_commissioning(robot.as_str()),
                        robot: robot.to_string(),
                        path: path.clone()?,
                        warned: false,
                    })
                })
                .collect(),
        )
    }

    /// Keeps each baseline that is new or changed.
    pub fn check(&mut self, store: &mut Store, t_unix_ms: i64) {
        for w in &mut self.0 {
            let text = match std::fs::read_to_string(&w.path) {
                Ok(t) => t,
                Err(e) => {
                    if !w.warned {
                        tracing::warn!(robot = %w.robot, "cannot read the baseline {}: {e}", w.path.display());
                    }
                    w.warned = true;
                    continue;
                }
            };
            w.warned = false;
            let sha256: String = Sha256::digest(text.as_bytes())
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            if w.last.as_deref() == Some(sha256.as_str()) {
                continue;
            }
            tracing::info!(robot = %w.robot, sha256 = %sha256, "a commissioning kept");
            w.last = Some(sha256.clone());
            store.push(Row::Commissioning {
                robot: w.robot.clone(),
                t_unix_ms,
                sha256,
                path: w.path.display().to_string(),
                baseline: text,
            });
        }
    }
}
