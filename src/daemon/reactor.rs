//! The daemon's wake-up multiplexer: epoll over the robots' wake-up listeners, with a
//! preallocated event array so that waiting allocates nothing (iceoryx2 0.10's WaitSet allocates
//! on every wait).

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};

/// Most descriptors reported per wait.
const MAX_EVENTS: usize = 64;

/// An epoll instance.
pub struct Reactor {
    epfd: OwnedFd,
    events: [libc::epoll_event; MAX_EVENTS],
}

/// What a wait returned.
pub enum Woken<'a> {
    /// These tokens are readable.
    Ready(&'a [libc::epoll_event]),
    /// The timeout passed.
    Timeout,
    /// A signal interrupted the wait.
    Interrupted,
}

impl Reactor {
    /// A new, empty reactor.
    pub fn new() -> io::Result<Self> {
        // SAFETY: plain syscall; the result is checked.
        let fd = unsafe { libc::epoll_create1(libc::EPOLL_CLOEXEC) };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: `fd` is a fresh descriptor we own.
        let epfd = unsafe { OwnedFd::from_raw_fd(fd) };
        Ok(Reactor {
            epfd,
            events: [libc::epoll_event { events: 0, u64: 0 }; MAX_EVENTS],
        })
    }

    /// Watches `fd` for readability, reporting it with `token`.
    pub fn add(&mut self, fd: i32, token: u64) -> io::Result<()> {
        self.ctl(libc::EPOLL_CTL_ADD, fd, token)
    }

    /// Stops watching `fd`.
    pub fn remove(&mut self, fd: i32) -> io::Result<()> {
        self.ctl(libc::EPOLL_CTL_DEL, fd, 0)
    }

    fn ctl(&mut self, op: i32, fd: i32, token: u64) -> io::Result<()> {
        let mut ev = libc::epoll_event {
            events: libc::EPOLLIN as u32,
            u64: token,
        };
        // SAFETY: valid epoll fd, caller-provided fd, event struct on the stack (ignored for
        // DEL, but it must not be null on old kernels).
        let rc = unsafe { libc::epoll_ctl(self.epfd.as_raw_fd(), op, fd, &mut ev) };
        if rc < 0 {
            Err(io::Error::last_os_error())
        } else {
            Ok(())
        }
    }

    /// Waits up to `timeout_ms` (-1 forever).
    #[inline]
    pub fn wait(&mut self, timeout_ms: i32) -> io::Result<Woken<'_>> {
        // SAFETY: the events buffer is ours and MAX_EVENTS long.
        let n = unsafe {
            libc::epoll_wait(
                self.epfd.as_raw_fd(),
                self.events.as_mut_ptr(),
                MAX_EVENTS as i32,
                timeout_ms,
            )
        };
        if n < 0 {
            let e = io::Error::last_os_error();
            return if e.kind() == io::ErrorKind::Interrupted {
                Ok(Woken::Interrupted)
            } else {
                Err(e)
            };
        }
        Ok(if n == 0 {
            Woken::Timeout
        } else {
            Woken::Ready(&self.events[..n as usize])
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reports_a_readable_pipe_until_it_is_removed_and_times_out_otherwise() {
        let mut fds = [0i32; 2];
        // SAFETY: a pipe for the test; closed below.
        assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
        let mut r = Reactor::new().unwrap();
        r.add(fds[0], 7).unwrap();
        assert!(matches!(r.wait(10).unwrap(), Woken::Timeout));
        // SAFETY: writing one byte to our pipe.
        assert_eq!(unsafe { libc::write(fds[1], b"x".as_ptr().cast(), 1) }, 1);
        match r.wait(1000).unwrap() {
            Woken::Ready(ev) => assert_eq!({ ev[0].u64 }, 7),
            _ => panic!("pipe should be readable"),
        }
        r.remove(fds[0]).unwrap();
        assert!(
            matches!(r.wait(10).unwrap(), Woken::Timeout),
            "a removed descriptor wakes nobody"
        );
        // SAFETY: closing our descriptors.
        unsafe {
            libc::close(fds[0]);
            libc::close(fds[1]);
        }
    }
}
