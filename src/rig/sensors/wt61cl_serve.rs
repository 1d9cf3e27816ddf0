//! The emulated WT61CL on a serial line: a pseudo-terminal whose other end is linked at a path
//! of the user's choice (`produce emulate --serve-wt61cl PATH`), so that a reader that opens a
//! serial device (ours, or anyone's) gets the emulator's frames as a USB adapter would deliver
//! them. Writing never blocks the producer: when nobody reads and the line's buffer is full, the
//! frame is dropped and counted.

use std::io::Write;
use std::os::fd::FromRawFd;
use std::path::{Path, PathBuf};

use super::wt61cl::FRAME_LEN;

/// Why the line cannot be set up.
#[derive(Debug, thiserror::Error)]
pub enum Wt61LineError {
    /// No pseudo-terminal could be opened.
    #[error("WT61CL line: cannot open a pseudo-terminal: {0}")]
    Pty(std::io::Error),
    /// The link could not be made.
    #[error("WT61CL line: cannot link {path} to the pseudo-terminal: {source}")]
    Link {
        /// The path asked for.
        path: PathBuf,
        /// The system's reason.
        source: std::io::Error,
    },
}

/// The serving end of the line.
pub struct Wt61Line {
    master: std::fs::File,
    /// The terminal end, held open so that the line stays up between readers.
    _terminal: std::fs::File,
    link: PathBuf,
    sent: u64,
    dropped: u64,
}

impl Wt61Line {
    /// Opens a pseudo-terminal and links `path` to its terminal end (replacing a link left
    /// there by an earlier run; anything else at `path` is an error).
    pub fn open(path: &Path) -> Result<Self, Wt61LineError> {
        let (mut master, mut terminal) = (0, 0);
        // SAFETY: openpty writes two descriptors; no name, termios or window size is passed.
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut terminal,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        if rc != 0 {
            return Err(Wt61LineError::Pty(std::io::Error::last_os_error()));
        }
        // SAFETY: both descriptors were just opened and are owned here alone.
        let (master, terminal) = unsafe {
            (
                std::fs::File::from_raw_fd(master),
                std::fs::File::from_raw_fd(terminal),
            )
        };
        use std::os::fd::AsRawFd;
        // Raw mode, as a USB serial adapter's line is: a pseudo-terminal starts canonical and
        // echoing, and the echo of frames nobody reads back fills the master's side until the
        // line stalls (every frame then dropped) even after a reader opens it.
        // SAFETY: tcgetattr/cfmakeraw/tcsetattr on a descriptor owned here, with a termios
        // this function owns.
        let raw = unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            let ok = libc::tcgetattr(terminal.as_raw_fd(), &mut t) == 0;
            libc::cfmakeraw(&mut t);
            ok && libc::tcsetattr(terminal.as_raw_fd(), libc::TCSANOW, &t) == 0
        };
        if !raw {
            return Err(Wt61LineError::Pty(std::io::Error::last_os_error()));
        }
        // SAFETY: fcntl on a descriptor owned here; O_NONBLOCK so that a write never waits.
        let nonblocking = unsafe {
            let fl = libc::fcntl(master.as_raw_fd(), libc::F_GETFL);
            libc::fcntl(master.as_raw_fd(), libc::F_SETFL, fl | libc::O_NONBLOCK)
        };
        if nonblocking != 0 {
            return Err(Wt61LineError::Pty(std::io::Error::last_os_error()));
        }
        let target = std::fs::read_link(format!("/proc/self/fd/{}", terminal.as_raw_fd()))
            .map_err(Wt61LineError::Pty)?;
        if std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink()) {
            let _ = std::fs::remove_file(path);
        }
        std::os::unix::fs::symlink(&target, path).map_err(|source| Wt61LineError::Link {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Wt61Line {
            master,
            _terminal: terminal,
            link: path.to_path_buf(),
            sent: 0,
            dropped: 0,
        })
    }

    /// The path readers open.
    pub fn path(&self) -> &Path {
        &self.link
    }

    /// Sends one frame, or counts it dropped when the line's buffer is full.
    pub fn send(&mut self, frame: &[u8; FRAME_LEN]) {
        match self.master.write(frame) {
            Ok(n) if n == FRAME_LEN => self.sent += 1,
            // A part written is a frame the reader's decoder will skip: dropped all the same.
            _ => self.dropped += 1,
        }
    }

    /// Frames sent whole.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Frames dropped because the line's buffer was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

impl Drop for Wt61Line {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.link);
    }
}
