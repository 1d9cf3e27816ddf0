//! Child processes that cannot outlive their parent's interest in them: a guard that asks the
//! child to stop (SIGINT), waits briefly, then kills it. The demo and the cross-process tests
//! start the producer, daemon and watcher through it, so a failing test leaves no process.

use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// A running child, stopped when dropped.
pub struct ChildGuard {
    child: Option<Child>,
    name: String,
}

impl ChildGuard {
    /// Spawns `cmd`.
    pub fn spawn(name: &str, cmd: &mut Command) -> std::io::Result<Self> {
        let child = cmd.spawn()?;
        Ok(ChildGuard {
            child: Some(child),
            name: name.into(),
        })
    }

    /// The child's name in messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Access to the child (for its pipes).
    pub fn child_mut(&mut self) -> &mut Child {
        self.child.as_mut().expect("child present until stopped")
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// Sends a signal.
    pub fn signal(&self, sig: i32) {
        if let Some(c) = &self.child {
            // SAFETY: kill(2) with a pid we own and a valid signal number.
            unsafe {
                libc::kill(c.id() as i32, sig);
            }
        }
    }

    /// Whether it has exited (and its status, if so).
    pub fn try_status(&mut self) -> Option<ExitStatus> {
        self.child
            .as_mut()
            .and_then(|c| c.try_wait().ok().flatten())
    }

    /// Waits up to `timeout` for the child to exit on its own.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let end = Instant::now() + timeout;
        loop {
            if let Some(s) = self.try_status() {
                return Some(s);
            }
            if Instant::now() >= end {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// SIGINT, wait up to `grace`, then SIGKILL; returns the exit status.
    pub fn stop(&mut self, grace: Duration) -> Option<ExitStatus> {
        if let Some(s) = self.try_status() {
            return Some(s);
        }
        self.signal(libc::SIGINT);
        if let Some(s) = self.wait_timeout(grace) {
            return Some(s);
        }
        let c = self.child.as_mut()?;
        let _ = c.kill();
        c.wait().ok()
    }

    /// Waits for exit and takes the child (to read its remaining output).
    pub fn into_child(mut self) -> Child {
        self.child.take().expect("child present")
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if self.child.is_some() {
            self.stop(Duration::from_millis(500));
        }
    }
}
