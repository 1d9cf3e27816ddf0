//! What an emulation serves beside (or instead of) publishing on iceoryx2, opened from its
//! options (`produce emulate --serve-natnet/--serve-rtde/--serve-wt61cl`): an emulated Motive,
//! an emulated UR controller and the WT61CL's serial line, with what each did at the end.

use std::net::{IpAddr, SocketAddr, SocketAddrV4};
use std::path::PathBuf;

use crate::emulator::Emulator;
use crate::natnet::Version;
use crate::natnet::axes::MotiveAxes;
use crate::natnet::server::{NatNetServe, NatNetServer};
use crate::rtde::{ControllerFaults, RtdeServer};
use crate::sensors::wt61cl_serve::Wt61Line;
use crate::served::{Served, Window, controller_source};

/// Why a protocol could not be served.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The named flag's address or device cannot be used.
    #[error("{what}: {why}")]
    Open { what: String, why: String },
}

fn open_err(what: &str, why: impl ToString) -> ServeError {
    ServeError::Open {
        what: what.into(),
        why: why.to_string(),
    }
}

/// What to serve, and what goes wrong when.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// The WT61CL's frames on a pseudo-terminal linked at this path.
    pub wt61cl: Option<PathBuf>,
    /// An emulated Motive's command port.
    pub natnet: Option<SocketAddr>,
    /// Its frames to this multicast group and data port instead of unicast.
    pub natnet_multicast: Option<SocketAddrV4>,
    pub natnet_version: Version,
    /// The rigid body streamed: `NAME:ID`.
    pub natnet_body: String,
    /// When the body is out of view (streamed untracked).
    pub occlusions: Vec<Window>,
    /// When Motive restarts, s.
    pub natnet_restart_at: Option<f64>,
    /// An emulated UR controller's address.
    pub rtde: Option<String>,
    /// Its protective stops.
    pub protective_stops: Vec<Window>,
    pub controller: ControllerFaults,
}

/// The protocols being served: the emulation's [`Served`], and the controller's server.
pub struct Serving {
    pub served: Served,
    pub rtde: Option<RtdeServer>,
    /// One line per protocol: "`<protocol> served at <where>`", as `produce emulate` says it
    /// (a harness waits for these lines).
    pub announced: Vec<String>,
}

impl ServeOptions {
    /// Whether a network protocol is served (then the emulation runs in real time).
    pub fn serves_network(&self) -> bool {
        self.natnet.is_some() || self.rtde.is_some()
    }

    /// Opens every protocol asked for, the controller's on `emulator`'s arm.
    pub fn open(&self, emulator: &Emulator) -> Result<Serving, ServeError> {
        let mut served = Served::new();
        let mut announced = Vec::new();
        served.occlusions = self.occlusions.clone();
        if let Some(path) = &self.wt61cl {
            let line = Wt61Line::open(path).map_err(|e| open_err("--serve-wt61cl", e))?;
            served.imu = Some(line);
            announced.push(format!("WT61CL served at {}", path.display()));
        }
        if let Some(addr) = self.natnet {
            let server = self.natnet_server(addr)?;
            let at = server
                .local_addr()
                .map_err(|e| open_err("--serve-natnet", e))?;
            announced.push(format!("NatNet {} served at {at}", self.natnet_version));
            served.natnet = Some((server, MotiveAxes::default()));
            served.natnet_restart_at = self.natnet_restart_at;
        }
        let rtde = match &self.rtde {
            Some(addr) => {
                let what = format!("--serve-rtde {addr}");
                let source = controller_source(emulator, self.protective_stops.clone())
                    .map_err(|e| open_err(&what, e))?;
                let server =
                    RtdeServer::spawn(addr, served.epoch_ns, self.controller.clone(), source)
                        .map_err(|e| open_err(&what, e))?;
                announced.push(format!("RTDE served at {}", server.local_addr()));
                Some(server)
            }
            None => None,
        };
        Ok(Serving {
            served,
            rtde,
            announced,
        })
    }

    fn natnet_server(&self, addr: SocketAddr) -> Result<NatNetServer, ServeError> {
        let what = format!("--serve-natnet {addr}");
        let (name, id) = self
            .natnet_body
            .rsplit_once(':')
            .and_then(|(n, i)| Some((n.to_string(), i.parse::<i32>().ok()?)))
            .ok_or_else(|| {
                open_err(
                    "--natnet-body",
                    format!("'{}' is not NAME:ID", self.natnet_body),
                )
            })?;
        let IpAddr::V4(interface) = addr.ip() else {
            return Err(open_err(&what, "NatNet is IPv4"));
        };
        NatNetServer::bind(NatNetServe {
            command: addr,
            multicast: self
                .natnet_multicast
                .map(|g| (*g.ip(), g.port(), interface)),
            version: self.natnet_version,
            body: (name, id),
        })
        .map_err(|e| open_err(&what, e))
    }
}

impl Serving {
    /// What each served protocol did, a line each.
    pub fn report(&self) -> Vec<String> {
        let mut lines = Vec::new();
        if let Some((server, _)) = &self.served.natnet {
            let n = server.served();
            lines.push(format!(
                "NatNet: {} frames served, {} connects, {} send errors, {} requests not understood",
                n.frames, n.connects, n.send_errors, n.unrecognized
            ));
        }
        if let Some(line) = &self.served.imu {
            lines.push(format!(
                "WT61CL line {}: {} frames sent, {} dropped (the line was full: nobody reading)",
                line.path().display(),
                line.sent(),
                line.dropped()
            ));
        }
        lines
    }
}
