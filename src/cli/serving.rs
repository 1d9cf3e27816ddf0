//! Starting an emulator that serves its rig's protocols, for the commands that run the live
//! chain (`demo --live`, `bench live`): free loopback ports for it, and a wait until it says
//! it serves them.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::thread::JoinHandle;

use anyhow::{Context, Result, bail};
use jointwatch_util::child::ChildGuard;

/// A loopback address whose UDP (NatNet) or TCP (RTDE) port is free now (the emulator binds it
/// a moment later).
pub fn free_loopback(udp: bool) -> Result<String> {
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

/// Spawns `cmd` (a `produce emulate` with `protocols` `--serve-*` flags) and waits until it
/// has said it serves each; the rest of its standard error is collected by the handle.
pub fn spawn_serving(
    cmd: &mut Command,
    protocols: usize,
) -> Result<(ChildGuard, JoinHandle<Vec<String>>)> {
    cmd.stdout(Stdio::null()).stderr(Stdio::piped());
    let mut em = ChildGuard::spawn("emulator", cmd)?;
    let err = em.child_mut().stderr.take().context("emulator stderr")?;
    let mut lines = BufReader::new(err).lines();
    let mut served = 0;
    while served < protocols {
        match lines.next() {
            Some(Ok(l)) if l.contains(" served at ") => served += 1,
            Some(Ok(_)) => {}
            _ => bail!("the emulator ended before serving its protocols"),
        }
    }
    let rest = std::thread::spawn(move || lines.map_while(Result::ok).collect());
    Ok((em, rest))
}
