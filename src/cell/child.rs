//! A process of the cell: stopped when dropped; its standard output read as a JSON summary
//! once it ends, or as lines while it runs.

use std::io::{BufRead, BufReader, Read};
use std::process::{Command, ExitStatus};
use std::time::Duration;

use crossbeam::channel::{Receiver, unbounded};
use jointwatch_util::child::ChildGuard;
use serde::de::DeserializeOwned;

use crate::CellError;

/// A running child of the cell.
pub struct CellChild {
    guard: ChildGuard,
    what: String,
}

impl CellChild {
    /// Starts `cmd`, `what` naming it in errors.
    pub fn spawn(what: &str, cmd: &mut Command) -> Result<Self, CellError> {
        let guard = ChildGuard::spawn(what, cmd).map_err(|e| CellError::child(what, e))?;
        Ok(CellChild {
            guard,
            what: what.into(),
        })
    }

    pub fn pid(&self) -> u32 {
        self.guard.pid()
    }

    /// The guard, for its pipes and signals.
    pub(crate) fn guard(&mut self) -> &mut ChildGuard {
        &mut self.guard
    }

    /// The guard alone, for a caller that manages the process itself.
    pub fn into_guard(self) -> ChildGuard {
        self.guard
    }

    /// Fails when it has already exited.
    pub fn check_alive(&mut self) -> Result<(), CellError> {
        match self.guard.try_status() {
            Some(s) => Err(CellError::child(&self.what, format!("exited early ({s})"))),
            None => Ok(()),
        }
    }

    /// Whether it has exited, and how.
    pub fn try_status(&mut self) -> Option<ExitStatus> {
        self.guard.try_status()
    }

    /// Its standard output, a line at a time on a channel, read by a thread of its own.
    pub fn lines(&mut self) -> Result<Receiver<String>, CellError> {
        let out = self.guard.child_mut().stdout.take().ok_or_else(|| {
            CellError::child(&self.what, "its standard output is not piped or is taken")
        })?;
        let (tx, rx) = unbounded();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Ok(rx)
    }

    /// Asks it to end (SIGTERM), waits up to `timeout`, and returns its stdout; an exit that
    /// is not a success is an error.
    pub fn terminate(self, timeout: Duration) -> Result<String, CellError> {
        self.guard.signal(libc::SIGTERM);
        self.finish(timeout)
    }

    /// Asks it to stop (SIGINT, then SIGKILL after `grace`) and returns what it printed,
    /// whatever its exit.
    pub fn stop(mut self, grace: Duration) -> Result<String, CellError> {
        self.guard.stop(grace);
        self.read_stdout()
    }

    /// Waits for it to end by itself (up to `timeout`) and returns its stdout; an exit that
    /// is not a success is an error, and so is one that does not come.
    pub fn finish(mut self, timeout: Duration) -> Result<String, CellError> {
        let Some(status) = self.guard.wait_timeout(timeout) else {
            // Asked to end, it prints what it counted: say that with the error.
            self.guard.stop(Duration::from_secs(5));
            let out = self.read_stdout().unwrap_or_default();
            return Err(CellError::child(
                &self.what,
                format!(
                    "did not end by itself; asked to, it reported: {}",
                    out.trim()
                ),
            ));
        };
        let out = self.read_stdout()?;
        if !status.success() {
            return Err(CellError::child(&self.what, format!("ended with {status}")));
        }
        Ok(out)
    }

    fn read_stdout(&mut self) -> Result<String, CellError> {
        let mut out = String::new();
        if let Some(o) = self.guard.child_mut().stdout.as_mut() {
            o.read_to_string(&mut out)
                .map_err(|e| CellError::child(&self.what, e))?;
        }
        Ok(out)
    }
}

/// The last JSON object line of `out`, what `what` printed, as a `T`.
pub fn parse_summary<T: DeserializeOwned>(what: &str, out: &str) -> Result<T, CellError> {
    let line = out.lines().rev().find(|l| l.starts_with('{')).unwrap_or("");
    serde_json::from_str(line)
        .map_err(|e| CellError::child(what, format!("unreadable summary ({e}): {out:?}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    struct Count {
        samples: u64,
    }

    #[test]
    fn a_summary_is_the_last_json_line_and_a_bad_one_names_the_child() {
        let out = "progress\n{\"samples\": 1}\nmore\n{\"samples\": 7}\n";
        assert_eq!(parse_summary::<Count>("daemon", out).unwrap().samples, 7);
        let e = parse_summary::<Count>("producer", "no json here\n").unwrap_err();
        assert!(
            e.to_string().starts_with("producer: unreadable summary"),
            "{e}"
        );
    }

    #[test]
    fn a_childs_lines_arrive_and_its_summary_is_read_when_it_ends() {
        let c = CellChild::spawn(
            "echo",
            Command::new("/bin/sh")
                .args(["-c", "echo one; echo '{\"samples\": 3}'"])
                .stdout(std::process::Stdio::piped()),
        )
        .unwrap();
        let out = c.finish(Duration::from_secs(30)).unwrap();
        assert_eq!(parse_summary::<Count>("echo", &out).unwrap().samples, 3);
        let mut c = CellChild::spawn(
            "lines",
            Command::new("/bin/sh")
                .args(["-c", "echo a; echo b"])
                .stdout(std::process::Stdio::piped()),
        )
        .unwrap();
        let rx = c.lines().unwrap();
        let got: Vec<String> = rx.iter().collect();
        assert_eq!(got, ["a", "b"]);
        let failing = CellChild::spawn("false", &mut Command::new("/bin/false")).unwrap();
        let e = failing.finish(Duration::from_secs(30)).unwrap_err();
        assert!(e.to_string().starts_with("false: ended with"), "{e}");
    }
}
