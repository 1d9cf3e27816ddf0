//! The NatNet client: says hello on Motive's command port, reads its description (bitstream
//! version, clock frequency), asks for the model definitions to find the rigid body by id or
//! name, then takes frames of data as they come: over unicast on the command socket (kept
//! alive every `KEEPALIVE_NS`) or from the multicast group on the data port, on an interface
//! of choice. Each frame is stamped with the CLOCK_MONOTONIC time of its arrival.
//!
//! Only the server is listened to: a datagram from another source is counted foreign and
//! dropped unread. Streaming is non-blocking into one fixed datagram buffer: no allocation
//! per packet. Bad
//! datagrams are counted by [`FrameError`] kind, frames older than the last one (UDP may
//! reorder) as out of order, and neither yields a frame, unless the numbers have started
//! again (a restarted Motive: far behind, or a run of frames behind that follow each other),
//! which is logged, counted and followed. A frame whose params say the models changed makes
//! the client ask for the definitions again.

use std::io::ErrorKind;
use std::net::{IpAddr, Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::os::fd::{AsRawFd, FromRawFd, RawFd};
use std::time::{Duration, Instant};

use jointwatch_ipc::time::monotonic_ns;
use serde::Serialize;

use super::encode::datagram;
use super::packet::{
    BodyFrame, FrameError, MAX_DATAGRAM, PARAM_MODELS_CHANGED, ServerInfo, Version, decode_frame,
    decode_rigid_bodies, msg, split,
};

/// A unicast client's keep-alive period, ns.
pub(crate) const KEEPALIVE_NS: u64 = 1_000_000_000;
/// A frame this many numbers behind the last is the server's stream starting again (Motive
/// restarted: its numbers start low), at once.
pub(crate) const RESTART_JUMP: i64 = 10_000;
/// Or this many frames in a row behind the last, each after the one before: a stream that
/// started again not long before the last frame's number.
pub(crate) const RESTART_RUN: u32 = 8;

/// Which rigid body to follow.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BodySelector {
    /// By streaming id.
    Id(i32),
    /// By the name Motive gives it.
    Name(String),
}

impl std::str::FromStr for BodySelector {
    type Err = std::convert::Infallible;
    /// A number is an id; anything else a name.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s.parse::<i32>() {
            Ok(id) => BodySelector::Id(id),
            Err(_) => BodySelector::Name(s.to_string()),
        })
    }
}

impl std::fmt::Display for BodySelector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BodySelector::Id(id) => write!(f, "id {id}"),
            BodySelector::Name(n) => write!(f, "'{n}'"),
        }
    }
}

/// How to reach Motive.
#[derive(Debug, Clone)]
pub struct NatNetOptions {
    /// Motive's command port: `host` or `host:port` (1510 by default).
    pub server: String,
    /// Receive from this multicast group and data port instead of unicast.
    pub multicast: Option<(Ipv4Addr, u16)>,
    /// The local interface (its address) to receive on and to join the group on.
    pub interface: Ipv4Addr,
    /// The rigid body.
    pub body: BodySelector,
    /// Decode as this bitstream version instead of the one the server reports.
    pub version: Option<Version>,
    /// How long each set-up step may take.
    pub timeout: Duration,
}

/// Errors of a NatNet connection; each names the server (and the body).
#[derive(Debug, thiserror::Error)]
pub enum NatNetError {
    /// The address does not resolve.
    #[error("NatNet server {server}: cannot resolve the address")]
    Resolve {
        /// As given.
        server: String,
    },
    /// A socket could not be set up.
    #[error("NatNet server {server}: {what}: {source}")]
    Socket {
        server: String,
        /// What failed.
        what: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// No reply in time.
    #[error(
        "NatNet server {server}: no {what} within {timeout:?} (is Motive streaming, and to this address?)"
    )]
    Timeout {
        server: String,
        /// What it waited for.
        what: &'static str,
        /// How long.
        timeout: Duration,
    },
    /// A bitstream version not decoded here.
    #[error(
        "NatNet server {server}: streams NatNet {version}, which is not supported (3.0, 3.1, 4.0, 4.1)"
    )]
    Version { server: String, version: Version },
    /// The rigid body is not in the model definitions.
    #[error(
        "NatNet server {server}: rigid body {body} is not in the stream (Motive describes: {described})"
    )]
    NoBody {
        server: String,
        /// The body asked for.
        body: BodySelector,
        /// The bodies it has, `name (id)`.
        described: String,
    },
    /// A reply that could not be read.
    #[error("NatNet server {server}: {what}: {source}")]
    Decode {
        server: String,
        /// The message.
        what: &'static str,
        /// Why.
        #[source]
        source: FrameError,
    },
}

/// What a client has received.
#[derive(Debug, Clone, Copy, Default, Serialize, serde::Deserialize, PartialEq, Eq)]
pub struct NatNetCounts {
    /// Datagrams received.
    pub datagrams: u64,
    /// Bytes received.
    pub bytes: u64,
    /// Frames of data handed out (the body in them, tracked or not).
    pub frames: u64,
    /// Frames that did not hold the body.
    pub(crate) without_body: u64,
    /// Frames in which the body was not tracked (handed out, flagged).
    pub untracked: u64,
    /// Frames numbered at or before the last one.
    pub out_of_order: u64,
    /// Datagrams too short for their layout.
    pub truncated: u64,
    /// Datagrams with an impossible count or size.
    pub bad_count: u64,
    /// Datagrams that are not NatNet, or messages not expected while streaming.
    pub other: u64,
    /// Model definitions received.
    pub(crate) model_defs: u64,
    /// Datagrams from anyone but the server (its host, from its command or data port on
    /// unicast; its host on multicast), dropped unread.
    pub foreign: u64,
    /// Times the frame numbers started again (the server restarted; `RESTART_JUMP`,
    /// `RESTART_RUN`). Not a bucket of datagrams: the frame that shows it is counted as any
    /// other, and the run before it as out of order.
    pub restarts: u64,
}

/// A connected NatNet client.
pub struct NatNetClient {
    server: String,
    server_addr: SocketAddr,
    command: UdpSocket,
    data: Option<UdpSocket>,
    info: ServerInfo,
    version: Version,
    body: BodySelector,
    body_id: i32,
    buf: Box<[u8; MAX_DATAGRAM]>,
    counts: NatNetCounts,
    last_frame: Option<i32>,
    /// The last frame behind `last_frame`, and how many in a row came so.
    behind: Option<(i32, u32)>,
    last_keepalive_ns: u64,
}

impl NatNetClient {
    /// Connects: description, model definitions, the body's id; then the stream flows.
    // Long (86 lines): the handshake in order: sockets, the client, hello and server description,
    // version check, model definitions; each step uses the client the one before built
    pub fn connect(o: &NatNetOptions) -> Result<Self, NatNetError> {
        let server = o.server.clone();
        let server_addr = resolve(&o.server).ok_or_else(|| NatNetError::Resolve {
            server: server.clone(),
        })?;
        let sock_err = |what: &str| {
            let server = server.clone();
            let what = what.to_string();
            move |source| NatNetError::Socket {
                server,
                what,
                source,
            }
        };
        let local = if server_addr.ip().is_loopback() {
            Ipv4Addr::LOCALHOST
        } else {
            o.interface
        };
        let command = UdpSocket::bind(SocketAddrV4::new(local, 0))
            .map_err(sock_err("binding the command socket"))?;
        command
            .set_nonblocking(true)
            .map_err(sock_err("the command socket"))?;
        let data = match o.multicast {
            Some((group, port)) => Some(multicast_socket(group, port, o.interface).map_err(
                sock_err(&format!("joining {group}:{port} on {}", o.interface)),
            )?),
            None => None,
        };
        let mut c = NatNetClient {
            server,
            server_addr,
            command,
            data,
            info: ServerInfo {
                application: String::new(),
                application_version: [0; 4],
                version: Version { major: 0, minor: 0 },
                clock_hz: 0,
                data_port: 0,
                multicast: false,
                multicast_group: [0; 4],
            },
            version: Version { major: 0, minor: 0 },
            body: o.body.clone(),
            body_id: 0,
            buf: Box::new([0; MAX_DATAGRAM]),
            counts: NatNetCounts::default(),
            last_frame: None,
            behind: None,
            last_keepalive_ns: monotonic_ns(),
        };
        // The hello OptiTrack's client sends: "Ping", padded, with the version it speaks.
        let mut hello = vec![0u8; 270];
        hello[..4].copy_from_slice(b"Ping");
        hello[265..269].copy_from_slice(&[4, 1, 0, 0]);
        let p = c.request(
            msg::CONNECT,
            &hello,
            msg::SERVERINFO,
            "server description",
            o.timeout,
        )?;
        c.info = ServerInfo::decode(&p).map_err(|source| NatNetError::Decode {
            server: c.server.clone(),
            what: "server description",
            source,
        })?;
        c.version = o.version.unwrap_or(c.info.version);
        if !c.version.is_supported() {
            return Err(NatNetError::Version {
                server: c.server.clone(),
                version: c.version,
            });
        }
        let p = c.request(
            msg::REQUEST_MODELDEF,
            &[],
            msg::MODELDEF,
            "model definitions",
            o.timeout,
        )?;
        c.resolve_body(&p)?;
        Ok(c)
    }

    fn resolve_body(&mut self, p: &[u8]) -> Result<(), NatNetError> {
        self.counts.model_defs += 1;
        let bodies =
            decode_rigid_bodies(p, self.version).map_err(|source| NatNetError::Decode {
                server: self.server.clone(),
                what: "model definitions",
                source,
            })?;
        let hit = bodies.iter().find(|(name, id)| match &self.body {
            BodySelector::Id(want) => id == want,
            BodySelector::Name(want) => name == want,
        });
        match hit {
            Some((_, id)) => {
                self.body_id = *id;
                Ok(())
            }
            None => Err(NatNetError::NoBody {
                server: self.server.clone(),
                body: self.body.clone(),
                described: if bodies.is_empty() {
                    "no rigid bodies".into()
                } else {
                    bodies
                        .iter()
                        .map(|(n, i)| format!("'{n}' ({i})"))
                        .collect::<Vec<_>>()
                        .join(", ")
                },
            }),
        }
    }

    /// Sends `id` and waits for a reply of `want`, resending every half second.
    fn request(
        &mut self,
        id: u16,
        payload: &[u8],
        want: u16,
        what: &'static str,
        timeout: Duration,
    ) -> Result<Vec<u8>, NatNetError> {
        let until = Instant::now() + timeout;
        let mut next_send = Instant::now();
        loop {
            if Instant::now() >= next_send {
                let _ = self
                    .command
                    .send_to(&datagram(id, payload), self.server_addr);
                next_send = Instant::now() + Duration::from_millis(500);
            }
            match self.command.recv_from(&mut self.buf[..]) {
                Ok((_, from)) if !self.is_the_servers(from, false) => {
                    self.foreign(from);
                    continue;
                }
                Ok((n, _)) => {
                    if let Ok((got, p)) = split(&self.buf[..n])
                        && got == want
                    {
                        return Ok(p.to_vec());
                    }
                    continue;
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => {}
                Err(_) => {}
            }
            if Instant::now() >= until {
                return Err(NatNetError::Timeout {
                    server: self.server.clone(),
                    what,
                    timeout,
                });
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// The server's description.
    pub fn info(&self) -> &ServerInfo {
        &self.info
    }

    /// The bitstream version decoded.
    pub fn version(&self) -> Version {
        self.version
    }

    /// The rigid body's streaming id.
    pub fn body_id(&self) -> i32 {
        self.body_id
    }

    /// The rigid body as it was asked for.
    pub fn body(&self) -> &BodySelector {
        &self.body
    }

    /// The server as given.
    pub fn server(&self) -> &str {
        &self.server
    }

    /// What was received so far.
    pub fn counts(&self) -> NatNetCounts {
        self.counts
    }

    /// The sockets frames arrive on, for `poll(2)`.
    pub(crate) fn raw_fds(&self) -> [Option<RawFd>; 2] {
        [
            Some(self.command.as_raw_fd()),
            self.data.as_ref().map(|d| d.as_raw_fd()),
        ]
    }

    /// Reads every datagram that has arrived (never blocks), handing each frame of the body to
    /// `on_frame` with its arrival time (CLOCK_MONOTONIC ns); returns how many.
    pub fn poll(&mut self, mut on_frame: impl FnMut(&BodyFrame, u64)) -> usize {
        let now = monotonic_ns();
        if self.data.is_none() && now.saturating_sub(self.last_keepalive_ns) >= KEEPALIVE_NS {
            self.last_keepalive_ns = now;
            let keepalive = [msg::KEEPALIVE as u8, 0, 0, 0];
            let _ = self.command.send_to(&keepalive, self.server_addr);
        }
        let mut handed = 0;
        for which in 0..2 {
            loop {
                let sock = if which == 0 {
                    Some(&self.command)
                } else {
                    self.data.as_ref()
                };
                let Some(sock) = sock else { break };
                let (n, from) = match sock.recv_from(&mut self.buf[..]) {
                    Ok(x) => x,
                    Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                    // ICMP port unreachable from an earlier send: the server is not up yet.
                    Err(_) => break,
                };
                let t_ns = monotonic_ns();
                self.counts.datagrams += 1;
                self.counts.bytes += n as u64;
                if !self.is_the_servers(from, which == 1) {
                    self.foreign(from);
                    continue;
                }
                handed += self.take(n, t_ns, &mut on_frame) as usize;
            }
        }
        handed
    }

    /// One datagram of `n` bytes in the buffer.
    fn take(&mut self, n: usize, t_ns: u64, on_frame: &mut impl FnMut(&BodyFrame, u64)) -> bool {
        let (id, payload) = match split(&self.buf[..n]) {
            Ok(x) => x,
            Err(e) => {
                self.count_error(e);
                return false;
            }
        };
        match id {
            msg::FRAMEOFDATA => match decode_frame(payload, self.version, self.body_id) {
                Ok(f) => {
                    if let Some(last) = self.last_frame
                        && f.frame_number <= last
                        && !self.started_again(f.frame_number, last)
                    {
                        self.counts.out_of_order += 1;
                        return false;
                    }
                    self.last_frame = Some(f.frame_number);
                    self.behind = None;
                    if f.params & PARAM_MODELS_CHANGED != 0 {
                        let _ = self
                            .command
                            .send_to(&datagram(msg::REQUEST_MODELDEF, &[]), self.server_addr);
                    }
                    if !f.found {
                        self.counts.without_body += 1;
                        return false;
                    }
                    if !f.tracking_valid {
                        self.counts.untracked += 1;
                    }
                    self.counts.frames += 1;
                    on_frame(&f, t_ns);
                    true
                }
                Err(e) => {
                    self.count_error(e);
                    false
                }
            },
            msg::MODELDEF => {
                let p = payload.to_vec();
                if let Err(e) = self.resolve_body(&p) {
                    tracing::warn!("{e}; following id {} still", self.body_id);
                }
                false
            }
            msg::MESSAGESTRING => {
                let text = String::from_utf8_lossy(payload);
                tracing::info!(server = %self.server, "NatNet message: {}", text.trim_end_matches('\0'));
                false
            }
            msg::SERVERINFO | msg::RESPONSE => false,
            _ => {
                self.counts.other += 1;
                false
            }
        }
    }

    /// Whether a datagram from `from` is the server's: on unicast its address, or its host's
    /// data port; on the multicast group (`multicast`), its host.
    fn is_the_servers(&self, from: SocketAddr, multicast: bool) -> bool {
        let host = from.ip() == self.server_addr.ip();
        host && (multicast
            || from.port() == self.server_addr.port()
            || from.port() == self.info.data_port)
    }

    /// Counts a datagram that is not the server's; the first is logged with its source.
    fn foreign(&mut self, from: SocketAddr) {
        self.counts.foreign += 1;
        if self.counts.foreign == 1 {
            tracing::warn!(
                server = %self.server,
                "NatNet datagram from {from}, not the server: dropped (each such is counted as foreign)"
            );
        }
    }

    /// Whether frame `n`, at or before the `last` one, is the server's stream starting again:
    /// far behind it, or the [`RESTART_RUN`]-th in a row behind it, each after the one before
    /// (a late or repeated datagram is neither).
    fn started_again(&mut self, n: i32, last: i32) -> bool {
        let run = match self.behind {
            Some((prev, run)) if n > prev => run + 1,
            _ => 1,
        };
        self.behind = Some((n, run));
        if i64::from(last) - i64::from(n) <= RESTART_JUMP && run < RESTART_RUN {
            return false;
        }
        self.counts.restarts += 1;
        tracing::warn!(
            server = %self.server,
            "NatNet frame numbers started again at {n} after {last}: the server restarted; following the new numbers"
        );
        true
    }

    fn count_error(&mut self, e: FrameError) {
        match e {
            FrameError::Truncated => self.counts.truncated += 1,
            FrameError::BadCount => self.counts.bad_count += 1,
            FrameError::NotNatNet => self.counts.other += 1,
        }
    }
}

impl Drop for NatNetClient {
    fn drop(&mut self) {
        let _ = self
            .command
            .send_to(&datagram(msg::DISCONNECT, &[]), self.server_addr);
    }
}

/// `host[:port]`, the protocol's port when not given.
fn resolve(addr: &str) -> Option<SocketAddr> {
    jointwatch_util::net::resolve_with_default_port(addr, super::packet::COMMAND_PORT, |a| {
        matches!(a.ip(), IpAddr::V4(_))
    })
}

/// A UDP socket bound to `group` and the data port with address reuse (Motive's clients share
/// the port), joined to `group` on `interface`. Bound to the group, not to any address, it is
/// given only datagrams sent to the group (Linux): a datagram sent to the data port on this
/// host's own address, from the server's host or not, never reaches it.
fn multicast_socket(group: Ipv4Addr, port: u16, interface: Ipv4Addr) -> std::io::Result<UdpSocket> {
    // SAFETY: plain socket calls on a descriptor this function owns until it hands it to
    // `UdpSocket`, which then owns and closes it.
    let sock = unsafe {
        let fd = libc::socket(libc::AF_INET, libc::SOCK_DGRAM | libc::SOCK_CLOEXEC, 0);
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let one: libc::c_int = 1;
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_REUSEADDR,
            (&one as *const libc::c_int).cast(),
            size_of::<libc::c_int>() as libc::socklen_t,
        );
        UdpSocket::from_raw_fd(fd)
    };
    let addr: libc::sockaddr_in = libc::sockaddr_in {
        sin_family: libc::AF_INET as libc::sa_family_t,
        sin_port: port.to_be(),
        sin_addr: libc::in_addr {
            s_addr: u32::from(group).to_be(),
        },
        sin_zero: [0; 8],
    };
    // SAFETY: `addr` is a valid sockaddr_in for the call's duration.
    let rc = unsafe {
        libc::bind(
            sock.as_raw_fd(),
            (&addr as *const libc::sockaddr_in).cast(),
            size_of::<libc::sockaddr_in>() as libc::socklen_t,
        )
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    sock.join_multicast_v4(&group, &interface)?;
    sock.set_nonblocking(true)?;
    Ok(sock)
}
