//! An emulator that serves its rig's protocols (`produce emulate --serve-natnet/--serve-rtde`),
//! for the live chain (`demo --live`, `bench live`, the tests): free loopback ports for it, and
//! a wait until it says it serves each.

use std::ffi::OsStr;
use std::io::{BufRead, BufReader};
use std::process::Stdio;
use std::thread::JoinHandle;

use crate::{Cell, CellChild, CellError};

/// A loopback address whose UDP (NatNet) or TCP (RTDE) port is free now (the emulator binds it
/// a moment later).
pub fn free_loopback(udp: bool) -> std::io::Result<String> {
    let port = if udp {
        std::net::UdpSocket::bind("127.0.0.1:0")?
            .local_addr()?
            .port()
    } else {
        std::net::TcpListener::bind("127.0.0.1:0")?
            .local_addr()?
            .port()
    };
    Ok(format!("127.0.0.1:{port}"))
}

impl Cell {
    /// Starts `jointwatch ARGS...` (a `produce emulate` with `protocols` `--serve-*` flags) and
    /// waits until it has said it serves each; the rest of its standard error is collected by
    /// the handle.
    pub fn spawn_serving<S: AsRef<OsStr>>(
        &self,
        args: &[S],
        protocols: usize,
    ) -> Result<(CellChild, JoinHandle<Vec<String>>), CellError> {
        let mut cmd = self.command(args);
        cmd.stdout(Stdio::null()).stderr(Stdio::piped());
        let mut em = CellChild::spawn("emulator", &mut cmd)?;
        let err = em
            .guard()
            .child_mut()
            .stderr
            .take()
            .ok_or_else(|| CellError::child("emulator", "no standard error"))?;
        let mut lines = BufReader::new(err).lines();
        let mut served = 0;
        while served < protocols {
            match lines.next() {
                Some(Ok(l)) if l.contains(" served at ") => served += 1,
                Some(Ok(_)) => {}
                _ => {
                    return Err(CellError::child(
                        "emulator",
                        "ended before serving its protocols",
                    ));
                }
            }
        }
        let rest = std::thread::spawn(move || lines.map_while(Result::ok).collect());
        Ok((em, rest))
    }
}
