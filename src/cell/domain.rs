//! The cell: its private iceoryx2 domain (what dead runs of the same kind left behind is
//! removed first, its own leftovers when it is dropped) and the commands that run in it.

use std::ffi::OsStr;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use jointwatch_ipc::DomainConfig;

use crate::{CellChild, CellError};

/// A private domain and the `jointwatch` executable its processes run.
pub struct Cell {
    domain: DomainConfig,
    exe: PathBuf,
    log: String,
}

impl Cell {
    /// The domain `<prefix>_<pid>`, or `<prefix>_<pid>_<tag>` when `tag` is not empty; the
    /// leftovers of dead processes' `<prefix>_*` domains are removed first. Its processes log
    /// errors only until [`Cell::log`] says otherwise.
    pub fn new(exe: impl Into<PathBuf>, prefix: &str, tag: &str) -> Self {
        DomainConfig::remove_leftovers_of_dead(prefix, None);
        let name = if tag.is_empty() {
            format!("{prefix}_{}", std::process::id())
        } else {
            format!("{prefix}_{}_{tag}", std::process::id())
        };
        Cell {
            domain: DomainConfig::new(&name),
            exe: exe.into(),
            log: "error".into(),
        }
    }

    /// The log level (`JOINTWATCH_LOG`) of the processes started from now on.
    pub fn log(mut self, level: &str) -> Self {
        self.log = level.into();
        self
    }

    pub fn domain(&self) -> &DomainConfig {
        &self.domain
    }

    /// `jointwatch ARGS...` in the cell's domain: standard input closed, standard output
    /// piped, standard error inherited.
    pub fn command<S: AsRef<OsStr>>(&self, args: &[S]) -> Command {
        let mut c = Command::new(&self.exe);
        c.args(args)
            .env("JOINTWATCH_DOMAIN", &self.domain.domain)
            .env("JOINTWATCH_LOG", &self.log)
            .stdin(Stdio::null())
            .stdout(Stdio::piped());
        c
    }

    /// Starts `jointwatch ARGS...` in the cell, `what` naming it in errors.
    pub fn spawn<S: AsRef<OsStr>>(&self, what: &str, args: &[S]) -> Result<CellChild, CellError> {
        CellChild::spawn(what, &mut self.command(args))
    }
}

impl Drop for Cell {
    fn drop(&mut self) {
        self.domain.remove_leftovers();
    }
}
