//! The emulated Motive's NatNet server: answers connects with its description, model-definition
//! requests with the one rigid body it streams, text commands with a response, keeps a list of
//! unicast clients (those that connected or sent a keep-alive within `CLIENT_TIMEOUT_NS`),
//! and sends each frame of data to all of them from its command port, as Motive does in
//! unicast mode, or, set to multicast, to the group only. Its high-resolution clock runs at `CLOCK_HZ` from its own
//! origin and `CLOCK_DRIFT_PPM` slow against CLOCK_MONOTONIC, so that a client must map it.
//!
//! Never blocks: the emulation loop calls [`NatNetServer::poll_commands`] and
//! [`NatNetServer::send`] between its frames; a send that fails is counted, not retried.

use std::io::ErrorKind;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};

use super::encode::{FrameOut, datagram, encode_frame, encode_model_def};
use super::packet::{ServerInfo, Version, msg, split};

/// Ticks per second of the emulated Motive's high-resolution clock.
pub(crate) const CLOCK_HZ: u64 = 10_000_000;
/// Seconds on that clock when the emulation started.
pub(crate) const CLOCK_AT_START_S: f64 = 3_600.5;
/// How fast that clock runs against CLOCK_MONOTONIC, parts per million (slow).
pub(crate) const CLOCK_DRIFT_PPM: f64 = -25.0;
/// A unicast client that has not been heard from for this long is dropped, ns.
pub(crate) const CLIENT_TIMEOUT_NS: u64 = 30_000_000_000;
/// The rigid body's three markers in its own frame, mm (what the model definition lists).
pub(crate) const BODY_MARKERS_MM: [[f64; 3]; 3] =
    [[35.0, 0.0, 0.0], [-20.0, 30.0, 0.0], [-15.0, -30.0, 10.0]];

/// The emulated Motive's clock at `t_s` seconds after the emulation started, ticks.
pub fn ticks_at(t_s: f64) -> u64 {
    ((CLOCK_AT_START_S + t_s * (1.0 + CLOCK_DRIFT_PPM * 1e-6)) * CLOCK_HZ as f64).round() as u64
}

/// Where and how the emulated Motive streams.
#[derive(Debug, Clone)]
pub struct NatNetServe {
    /// The command port's address (`127.0.0.1:1510`; port 0 picks one).
    pub command: SocketAddr,
    /// Also multicast to this group and data port, from this interface.
    pub multicast: Option<(Ipv4Addr, u16, Ipv4Addr)>,
    /// The bitstream version streamed.
    pub version: Version,
    /// The rigid body's name and streaming id.
    pub body: (String, i32),
}

/// What the server did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct NatNetServed {
    /// Frames sent (to every unicast client and the group, one count per frame).
    pub frames: u64,
    /// Datagrams that could not be sent.
    pub send_errors: u64,
    /// Clients that connected.
    pub connects: u64,
    /// Requests it did not understand.
    pub unrecognized: u64,
}

/// A bound emulated Motive.
pub struct NatNetServer {
    cfg: NatNetServe,
    socket: UdpSocket,
    multicast: Option<(UdpSocket, SocketAddr)>,
    clients: Vec<(SocketAddr, u64)>,
    info: ServerInfo,
    buf: Vec<u8>,
    served: NatNetServed,
}

impl NatNetServer {
    /// Binds the command port (and the multicast sender).
    pub fn bind(cfg: NatNetServe) -> std::io::Result<Self> {
        let socket = UdpSocket::bind(cfg.command)?;
        socket.set_nonblocking(true)?;
        let multicast = match cfg.multicast {
            Some((group, port, interface)) => {
                let s = UdpSocket::bind(SocketAddrV4::new(interface, 0))?;
                s.set_multicast_ttl_v4(1)?;
                s.set_multicast_loop_v4(true)?;
                s.set_nonblocking(true)?;
                Some((s, SocketAddr::V4(SocketAddrV4::new(group, port))))
            }
            None => None,
        };
        let (group, port) = cfg
            .multicast
            .map_or(([0; 4], super::packet::DATA_PORT), |(g, p, _)| {
                (g.octets(), p)
            });
        let info = ServerInfo {
            application: "Motive".into(),
            application_version: [3, 1, 0, 0],
            version: cfg.version,
            clock_hz: CLOCK_HZ,
            data_port: port,
            multicast: cfg.multicast.is_some(),
            multicast_group: group,
        };
        Ok(NatNetServer {
            cfg,
            socket,
            multicast,
            clients: Vec::new(),
            info,
            buf: Vec::with_capacity(1024),
            served: NatNetServed::default(),
        })
    }

    /// The command port's address.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// What it did so far.
    pub fn served(&self) -> NatNetServed {
        self.served
    }

    /// Where and how it streams.
    pub fn config(&self) -> &NatNetServe {
        &self.cfg
    }

    /// The rigid body's streaming id.
    pub fn body_id(&self) -> i32 {
        self.cfg.body.1
    }

    /// Unicast clients now subscribed.
    pub fn clients(&self) -> usize {
        self.clients.len()
    }

    /// Answers the requests that arrived (never blocks); `now_ns` is CLOCK_MONOTONIC.
    pub fn poll_commands(&mut self, now_ns: u64) {
        let mut b = [0u8; 2048];
        loop {
            let (n, from) = match self.socket.recv_from(&mut b) {
                Ok(x) => x,
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                // A client that went away makes Linux report its port unreachable here.
                Err(_) => continue,
            };
            let Ok((id, payload)) = split(&b[..n]) else {
                self.served.unrecognized += 1;
                continue;
            };
            match id {
                msg::CONNECT => {
                    self.served.connects += 1;
                    self.heard(from, now_ns);
                    let p = self.info.encode();
                    self.reply(msg::SERVERINFO, &p, from);
                }
                msg::KEEPALIVE => self.heard(from, now_ns),
                msg::REQUEST_MODELDEF => {
                    let (name, id) = &self.cfg.body;
                    let m = BODY_MARKERS_MM.map(|p| p.map(|v| (v / 1000.0) as f32));
                    let p = encode_model_def(name, *id, &m, self.cfg.version);
                    self.reply(msg::MODELDEF, &p, from);
                }
                msg::REQUEST => {
                    let text = String::from_utf8_lossy(payload);
                    let text = text.trim_end_matches('\0');
                    // `Bitstream,X.Y` is the one command a client sends before streaming; the
                    // emulated Motive keeps its own version and says so.
                    let reply = if text.starts_with("Bitstream") {
                        format!("Bitstream,{}", self.cfg.version)
                    } else {
                        "OK".to_string()
                    };
                    let mut p = reply.into_bytes();
                    p.push(0);
                    self.reply(msg::RESPONSE, &p, from);
                }
                msg::DISCONNECT => self.clients.retain(|(a, _)| *a != from),
                _ => {
                    self.served.unrecognized += 1;
                    self.reply(msg::UNRECOGNIZED_REQUEST, &[], from);
                }
            }
        }
        self.clients
            .retain(|(_, t)| now_ns.saturating_sub(*t) < CLIENT_TIMEOUT_NS);
    }

    fn heard(&mut self, from: SocketAddr, now_ns: u64) {
        match self.clients.iter_mut().find(|(a, _)| *a == from) {
            Some(c) => c.1 = now_ns,
            None => self.clients.push((from, now_ns)),
        }
    }

    fn reply(&mut self, id: u16, payload: &[u8], to: SocketAddr) {
        if self.socket.send_to(&datagram(id, payload), to).is_err() {
            self.served.send_errors += 1;
        }
    }

    /// Sends one frame to every client (and the group).
    pub fn send(&mut self, f: &FrameOut) {
        encode_frame(f, &self.cfg.body.0, self.cfg.version, &mut self.buf);
        // A Motive set to multicast sends its frames to the group only; its clients connect
        // for the description and the model definitions.
        if self.multicast.is_none() {
            for (to, _) in &self.clients {
                if self.socket.send_to(&self.buf, to).is_err() {
                    self.served.send_errors += 1;
                }
            }
        }
        if let Some((s, to)) = &self.multicast
            && s.send_to(&self.buf, to).is_err()
        {
            self.served.send_errors += 1;
        }
        self.served.frames += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::natnet::client::{
        BodySelector, NatNetClient, NatNetError, NatNetOptions, RESTART_RUN,
    };
    use std::time::Duration;

    fn serve(version: Version) -> NatNetServer {
        NatNetServer::bind(NatNetServe {
            command: "127.0.0.1:0".parse().unwrap(),
            multicast: None,
            version,
            body: ("tool".into(), 7),
        })
        .unwrap()
    }

    fn options(server: &NatNetServer, body: BodySelector) -> NatNetOptions {
        NatNetOptions {
            server: server.local_addr().unwrap().to_string(),
            multicast: None,
            interface: Ipv4Addr::LOCALHOST,
            body,
            version: None,
            timeout: Duration::from_secs(5),
        }
    }

    /// Runs the server's side in a thread while the client connects.
    fn connect(server: &mut NatNetServer, o: &NatNetOptions) -> Result<NatNetClient, NatNetError> {
        let done = std::sync::atomic::AtomicBool::new(false);
        std::thread::scope(|s| {
            let h = s.spawn(|| {
                let r = NatNetClient::connect(o);
                done.store(true, std::sync::atomic::Ordering::Relaxed);
                r
            });
            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                server.poll_commands(jointwatch_ipc::time::monotonic_ns());
                std::thread::sleep(Duration::from_millis(1));
            }
            h.join().unwrap()
        })
    }

    #[test]
    fn our_client_follows_the_body_by_name_in_every_version() {
        for v in Version::SUPPORTED {
            let mut server = serve(v);
            let o = options(&server, BodySelector::Name("tool".into()));
            let mut c = connect(&mut server, &o).unwrap();
            assert_eq!(
                (c.version(), c.body_id(), c.info().clock_hz),
                (v, 7, CLOCK_HZ)
            );
            assert_eq!(server.clients(), 1);
            let mut got = Vec::new();
            for k in 0..20 {
                server.send(&FrameOut {
                    tracking_valid: k != 5,
                    ..frame(k)
                });
                while got.len() <= k as usize {
                    c.poll(|f, _| got.push(*f));
                }
            }
            assert_eq!(got.len(), 20);
            assert!(
                got.iter()
                    .enumerate()
                    .all(|(k, f)| f.position[0] == k as f32 && f.tracking_valid == (k != 5))
            );
            assert_eq!(c.counts().untracked, 1);
        }
    }

    fn frame(k: i32) -> FrameOut {
        FrameOut {
            frame_number: k,
            body_id: 7,
            tracking_valid: true,
            position: [k as f32, 1.0, 2.0],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            markers: [[0.0; 3]; 3],
            mean_error: 0.0,
            timestamp_s: k as f64 / 250.0,
            ticks: [ticks_at(k as f64 / 250.0); 3],
        }
    }

    /// Sends `frames` and polls the client until every one of them is counted somewhere.
    fn stream(server: &mut NatNetServer, c: &mut NatNetClient, frames: &[i32]) -> Vec<i32> {
        let mut got = Vec::new();
        for &k in frames {
            let before = c.counts().datagrams;
            server.send(&frame(k));
            while c.counts().datagrams == before {
                c.poll(|f, _| got.push(f.frame_number));
            }
        }
        got
    }

    #[test]
    fn a_server_restarted_on_its_port_is_followed_and_a_late_frame_is_not_a_restart() {
        let v = Version { major: 4, minor: 1 };
        let mut server = serve(v);
        let addr = server.local_addr().unwrap();
        let o = options(&server, BodySelector::Id(7));
        let mut c = connect(&mut server, &o).unwrap();
        // A late datagram and a repeated one: out of order, no restart.
        let got = stream(&mut server, &mut c, &[100, 101, 103, 102, 103, 104]);
        assert_eq!(got, [100, 101, 103, 104]);
        assert_eq!((c.counts().out_of_order, c.counts().restarts), (2, 0));
        // Motive restarted on the same port after a few seconds of streaming: numbers from 0,
        // behind the last by less than a jump. The client's keepalive makes it known again.
        drop(server);
        let mut server = NatNetServer::bind(NatNetServe {
            command: addr,
            multicast: None,
            version: v,
            body: ("tool".into(), 7),
        })
        .unwrap();
        while server.clients() == 0 {
            c.poll(|_, _| {});
            server.poll_commands(jointwatch_ipc::time::monotonic_ns());
            std::thread::sleep(Duration::from_millis(5));
        }
        let restarted: Vec<i32> = (0..20).collect();
        let got = stream(&mut server, &mut c, &restarted);
        let run = RESTART_RUN as i32;
        assert_eq!(got, (run - 1..20).collect::<Vec<_>>());
        assert_eq!(c.counts().restarts, 1);
        assert_eq!(c.counts().out_of_order, 2 + u64::from(RESTART_RUN) - 1);
        // Long streaming before it: the first frame far behind starts again at once.
        stream(&mut server, &mut c, &[50_000]);
        let got = stream(&mut server, &mut c, &[0, 1]);
        assert_eq!((got, c.counts().restarts), (vec![0, 1], 2));
    }

    #[test]
    fn datagrams_from_anyone_but_the_server_are_counted_foreign_and_change_nothing() {
        let v = Version { major: 4, minor: 1 };
        let mut server = serve(v);
        let o = options(&server, BodySelector::Id(7));
        let mut c = connect(&mut server, &o).unwrap();
        stream(&mut server, &mut c, &[100, 101]);
        // Another local sender, on its own port, aims at the client's port: a frame numbered
        // i32::MAX (it would blind the client), poses, and model definitions that move the
        // client to another body.
        let client = server.clients[0].0;
        let spoofer = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut buf = Vec::new();
        for k in [i32::MAX, 102, 103] {
            encode_frame(&frame(k), "tool", v, &mut buf);
            spoofer.send_to(&buf, client).unwrap();
        }
        let defs = encode_model_def("other", 9, &[[0.0; 3]; 3], v);
        spoofer
            .send_to(&datagram(msg::MODELDEF, &defs), client)
            .unwrap();
        while c.counts().datagrams < 6 {
            c.poll(|_, _| panic!("a spoofed frame was handed out"));
        }
        assert_eq!(c.counts().foreign, 4);
        // The server's frames still flow, on the same body, numbered on.
        let got = stream(&mut server, &mut c, &[102, 103, 104]);
        assert_eq!((got, c.body_id()), (vec![102, 103, 104], 7));
        let n = c.counts();
        assert_eq!((n.out_of_order, n.model_defs, n.frames), (0, 1, 5));
    }

    #[test]
    fn a_body_that_is_not_streamed_is_an_error_listing_those_that_are() {
        let mut server = serve(Version { major: 4, minor: 1 });
        let o = options(&server, BodySelector::Id(3));
        let e = connect(&mut server, &o).err().unwrap();
        assert!(matches!(e, NatNetError::NoBody { .. }), "{e}");
        assert!(
            e.to_string().contains("id 3") && e.to_string().contains("'tool' (7)"),
            "{e}"
        );
    }
}
