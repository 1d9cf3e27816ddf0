//! A robot's tracked slow change saved on disk: the file a restarted daemon, or the next
//! `diagnose` of the same cell, goes on from, so that neither starts again from the
//! commissioned arm on a cell that crept or warmed since (`docs/commissioning.md`, "Across
//! restarts"). One small JSON file per robot, replaced whole (written beside it, then renamed
//! over it), and tied to the commissioning it was tracked on: a state saved for another
//! baseline is not used.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::baseline::Baseline;
use crate::engine::nuisance::TrackedState;

/// The format's name, in every file.
pub(crate) const FORMAT: &str = "jointwatch-tracked-state";
/// The format's version.
pub(crate) const VERSION: u32 = 1;

/// The file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct TrackedFile {
    /// Always [`FORMAT`].
    pub format: String,
    /// [`VERSION`].
    pub version: u32,
    /// The robot it was tracked on.
    pub robot: String,
    /// The SHA-256 of the recording its baseline was commissioned from.
    pub commissioned_from_sha256: String,
    /// When it was saved, s since the Unix epoch.
    pub saved_unix_s: u64,
    pub state: TrackedState,
}

/// What a saved file gives a starting engine.
#[derive(Debug, Clone, PartialEq)]
pub enum Resume {
    /// No file: the commissioned state.
    Absent,
    /// A file for another commissioning (its recording's SHA-256): not used.
    OtherCommissioning(String),
    /// The state to go on from, and when it was saved (s since the epoch).
    From(TrackedState, u64),
}

/// Why a file cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum TrackedFileError {
    /// Reading or writing failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not a tracked-state file, or a broken one.
    #[error("{path}: not a jointwatch tracked state: {source}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
    /// Another format or version.
    #[error(
        "{path}: format {found} version {version}, this build reads {FORMAT} version {VERSION}"
    )]
    Version {
        /// The file.
        path: PathBuf,
        /// Its format name.
        found: String,
        version: u32,
    },
    /// Numbers that are not finite or beyond what the tracker ever holds.
    #[error("{path}: the state is out of range (a tracker never holds it); remove the file")]
    Implausible {
        /// The file.
        path: PathBuf,
    },
    /// Saved for another robot.
    #[error("{path}: saved for robot {found}, not {robot}")]
    OtherRobot {
        /// The file.
        path: PathBuf,
        /// The robot it names.
        found: String,
        /// The robot asked for.
        robot: String,
    },
}

/// The file of `robot` in the directory `dir`.
pub fn path_in(dir: &Path, robot: &str) -> PathBuf {
    dir.join(format!("{robot}.tracked.json"))
}

/// Reads `path` on `baseline`, for `robot` when given (a file saved for another is an error).
pub fn load(
    path: &Path,
    robot: Option<&str>,
    baseline: &Baseline,
) -> Result<Resume, TrackedFileError> {
    load_for(path, robot, &baseline.source_sha256)
}

/// [`load`] for the commissioning whose recording has SHA-256 `commissioned_from`.
pub fn load_for(
    path: &Path,
    robot: Option<&str>,
    commissioned_from: &str,
) -> Result<Resume, TrackedFileError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Resume::Absent),
        Err(source) => {
            return Err(TrackedFileError::Io {
                path: path.into(),
                source,
            });
        }
    };
    let at = || path.to_path_buf();
    // The format first, so that a newer file says so rather than failing on its fields.
    #[derive(Deserialize)]
    struct Head {
        format: String,
        version: u32,
    }
    let head: Head = serde_json::from_str(&text)
        .map_err(|source| TrackedFileError::Parse { path: at(), source })?;
    if head.format != FORMAT || head.version != VERSION {
        return Err(TrackedFileError::Version {
            path: at(),
            found: head.format,
            version: head.version,
        });
    }
    let f: TrackedFile = serde_json::from_str(&text)
        .map_err(|source| TrackedFileError::Parse { path: at(), source })?;
    if let Some(robot) = robot
        && f.robot != robot
    {
        return Err(TrackedFileError::OtherRobot {
            path: at(),
            found: f.robot,
            robot: robot.into(),
        });
    }
    if !f.state.is_plausible() {
        return Err(TrackedFileError::Implausible { path: at() });
    }
    if f.commissioned_from_sha256 != commissioned_from {
        return Ok(Resume::OtherCommissioning(f.commissioned_from_sha256));
    }
    Ok(Resume::From(f.state, f.saved_unix_s))
}

/// Saves `state` of `robot` on `baseline` to `path`, replacing it whole: written to a new file
/// beside it (never through a link someone left there), flushed to disk, renamed over it.
pub fn save(
    path: &Path,
    robot: &str,
    baseline: &Baseline,
    state: &TrackedState,
) -> Result<(), TrackedFileError> {
    save_for(path, robot, &baseline.source_sha256, state)
}

/// [`save`] for the commissioning whose recording has SHA-256 `commissioned_from`.
pub fn save_for(
    path: &Path,
    robot: &str,
    commissioned_from: &str,
    state: &TrackedState,
) -> Result<(), TrackedFileError> {
    let f = TrackedFile {
        format: FORMAT.into(),
        version: VERSION,
        robot: robot.into(),
        commissioned_from_sha256: commissioned_from.into(),
        saved_unix_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
        state: *state,
    };
    let mut text = serde_json::to_string_pretty(&f).expect("plain data serializes");
    text.push('\n');
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".{}.tmp", std::process::id()));
    let tmp = PathBuf::from(tmp);
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| TrackedFileError::Io { path: p, source }
    };
    // A leftover of this pid's earlier life (a crash between write and rename) goes first.
    let _ = std::fs::remove_file(&tmp);
    let mut out = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .map_err(io(&tmp))?;
    let written = out.write_all(text.as_bytes()).and_then(|()| out.sync_all());
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(&tmp)(e));
    }
    std::fs::rename(&tmp, path).map_err(io(path))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::nuisance::Nuisance;

    fn state() -> TrackedState {
        TrackedState {
            nuisance: Nuisance {
                growth: 1.234_567_890_123e-4,
                base: [0.1, -0.2, 0.3, 0.01, -0.02],
                tool: [-0.05, 0.06, 0.07, 0.003, -0.004],
            },
            thermal: Default::default(),
        }
    }

    #[test]
    fn a_saved_state_reads_back_bit_for_bit_for_its_commissioning_only() {
        let dir = std::env::temp_dir().join(format!("jw-tracked-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = path_in(&dir, "arm1");
        assert_eq!(load_for(&path, Some("arm1"), "aa").unwrap(), Resume::Absent);
        save_for(&path, "arm1", "aa", &state()).unwrap();
        match load_for(&path, Some("arm1"), "aa").unwrap() {
            Resume::From(s, _) => assert_eq!(s, state()),
            other => panic!("{other:?}"),
        }
        // Any robot when none is asked for; another robot's name is an error naming both.
        assert!(matches!(load_for(&path, None, "aa"), Ok(Resume::From(..))));
        let e = load_for(&path, Some("arm2"), "aa").unwrap_err().to_string();
        assert!(e.contains("arm1") && e.contains("arm2"), "{e}");
        assert_eq!(
            load_for(&path, Some("arm1"), "bb").unwrap(),
            Resume::OtherCommissioning("aa".into())
        );
        // Replaced whole, nothing left beside it.
        save_for(&path, "arm1", "aa", &state()).unwrap();
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
        // A newer version, a broken file and an impossible state each say what they are.
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(&path, text.replace("\"version\": 1", "\"version\": 9")).unwrap();
        let e = load_for(&path, None, "aa").unwrap_err().to_string();
        assert!(
            e.contains("version 9") && e.contains("arm1.tracked.json"),
            "{e}"
        );
        std::fs::write(&path, &text[..text.len() / 2]).unwrap();
        assert!(matches!(
            load_for(&path, None, "aa"),
            Err(TrackedFileError::Parse { .. })
        ));
        std::fs::write(&path, text.replace("0.3,", "300.0,")).unwrap();
        assert!(matches!(
            load_for(&path, None, "aa"),
            Err(TrackedFileError::Implausible { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
