//! The RTDE client: connects to a UR controller (or anything that speaks RTDE on its port),
//! negotiates protocol version 2, reads the controller's version, sets up the output recipe
//! `RECIPE` at the asked frequency, with the controller's signals (torques, temperatures,
//! payload) that it has (a signal it answers `NOT_FOUND` is left out, never fatal), starts
//! it, then decodes the data packages as they come, each stamped with the CLOCK_MONOTONIC
//! time of the read that completed it.
//!
//! The set-up is blocking with a deadline; streaming is non-blocking (the live producer
//! polls the socket beside the others) into a fixed buffer: no allocation per packet. Text
//! messages are logged and counted; packets of other types, of another recipe or of the wrong
//! length are counted and skipped; a corrupt size field ends the connection (RTDE over TCP
//! cannot re-synchronise), as the controller closing it does, and so does a stream that
//! stalls: no data package for [`RtdeClient::stall_after`] (by default twenty package
//! periods, at least 100 ms) while the socket stays open.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::os::fd::{AsRawFd, RawFd};
use std::time::{Duration, Instant};

use jointwatch_ipc::time::monotonic_ns;
use serde::Serialize;

use super::packet::{
    ControllerState, Framed, Kind, MAX_FREQUENCY_HZ, MAX_PACKET, PROTOCOL_VERSION, RECIPE,
    RECIPE_TYPES, Recipe, SIGNAL_OUTPUTS, Writer, decode_text, frame, signal,
};
use jointwatch_feed::ControllerSignals;
use jointwatch_kin::Payload;

/// Errors of an RTDE connection; each names the controller.
#[derive(Debug, thiserror::Error)]
pub enum RtdeError {
    /// The address does not resolve.
    #[error("RTDE controller {peer}: cannot resolve the address")]
    Resolve {
        /// The address as given.
        peer: String,
    },
    /// The TCP connection failed.
    #[error("RTDE controller {peer}: cannot connect: {source}")]
    Connect {
        /// The controller.
        peer: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A set-up step got no reply in time.
    #[error("RTDE controller {peer}: no reply to {step} within {timeout:?}")]
    Timeout {
        /// The controller.
        peer: String,
        /// The request.
        step: &'static str,
        /// How long it waited.
        timeout: Duration,
    },
    /// The controller refused a request.
    #[error("RTDE controller {peer}: {step} refused")]
    Refused {
        /// The controller.
        peer: String,
        /// The request.
        step: &'static str,
    },
    /// The controller does not offer an output of the recipe, or not with the expected type.
    #[error("RTDE controller {peer}: output '{field}' is {got} (expected {want})")]
    Recipe {
        /// The controller.
        peer: String,
        /// The output.
        field: &'static str,
        /// Its type in the reply (`NOT_FOUND`, `IN_USE`, another type, or missing).
        got: String,
        /// The expected type.
        want: &'static str,
    },
    /// A reply that does not follow the protocol.
    #[error("RTDE controller {peer}: {detail}")]
    Protocol {
        /// The controller.
        peer: String,
        /// What was wrong.
        detail: String,
    },
    /// The controller closed the connection.
    #[error("RTDE controller {peer}: connection closed")]
    Closed {
        /// The controller.
        peer: String,
    },
    /// The connection stayed open and no data package came.
    #[error(
        "RTDE controller {peer}: no data package for {silent_ms} ms (the stream stalled with \
         the connection open; stall limit {limit_ms} ms)"
    )]
    Stalled {
        /// The controller.
        peer: String,
        /// How long nothing came, ms.
        silent_ms: u64,
        limit_ms: u64,
    },
    /// Reading or writing failed.
    #[error("RTDE controller {peer}: {source}")]
    Io {
        /// The controller.
        peer: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// What a connection has received.
#[derive(Debug, Clone, Copy, Default, Serialize, serde::Deserialize, PartialEq, Eq)]
pub struct RtdeCounts {
    /// Bytes read.
    pub bytes: u64,
    /// Data packages of the recipe decoded.
    pub data: u64,
    /// Text messages.
    pub texts: u64,
    /// Data packages of another recipe id.
    pub(crate) other_recipe: u64,
    /// Data packages whose length is not the recipe's.
    pub(crate) bad_length: u64,
    /// Packets of a type not expected while streaming.
    pub(crate) unexpected: u64,
}

/// What to ask a controller for besides `RECIPE`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SignalRequest {
    /// Each joint's torque constant, Nm/A: where the controller lacks
    /// `actual_current_as_torque`, its `actual_current` times these stands for the torques.
    /// UR publishes no such constants: a cell that needs them measures them.
    pub torque_constants_nm_per_a: Option<[f64; 6]>,
}

/// The controller's signals out of a connection's packages, by its recipe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalDecoder {
    recipe: Recipe,
    torque_constants_nm_per_a: Option<[f64; 6]>,
}

impl SignalDecoder {
    /// Which signal groups the packages carry.
    pub fn columns(&self) -> jointwatch_feed::SignalColumns {
        let has = |i: usize| self.recipe.signals[i];
        jointwatch_feed::SignalColumns {
            torques: has(signal::TORQUE) || has(signal::CURRENT),
            temperatures: has(signal::TEMPERATURES),
            payload: has(signal::PAYLOAD),
        }
    }

    /// The signals of a package: torques (or currents times the torque constants),
    /// temperatures, payload (its centre of gravity in mm), where the recipe has them.
    pub fn signals(&self, s: &ControllerState) -> ControllerSignals {
        let has = |i: usize| self.recipe.signals[i];
        let torques_nm = if has(signal::TORQUE) {
            Some(s.torques_nm)
        } else {
            match (has(signal::CURRENT), self.torque_constants_nm_per_a) {
                (true, Some(k)) => Some(std::array::from_fn(|j| s.currents_a[j] * k[j])),
                _ => None,
            }
        };
        ControllerSignals {
            torques_nm,
            temperatures_c: has(signal::TEMPERATURES).then_some(s.temperatures_c),
            payload: has(signal::PAYLOAD).then(|| Payload {
                mass_kg: s.payload_kg,
                cog_mm: if has(signal::PAYLOAD_COG) {
                    s.payload_cog_m.map(|v| v * 1e3)
                } else {
                    [0.0; 3]
                },
            }),
        }
    }
}

/// A signal the controller did not give: its output name and what it answered.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct MissingSignal {
    /// The RTDE output.
    pub output: &'static str,
    /// `NOT_FOUND`, or the type it answered instead of the expected one.
    pub answered: String,
}

/// A started RTDE output stream.
pub struct RtdeClient {
    stream: TcpStream,
    peer: String,
    buf: Box<[u8; 2 * MAX_PACKET]>,
    len: usize,
    recipe_id: u8,
    recipe: Recipe,
    request: SignalRequest,
    missing: Vec<MissingSignal>,
    controller_version: [u32; 4],
    frequency_hz: f64,
    counts: RtdeCounts,
    /// When the last data package (or the start) was read, and how long a silence may last.
    last_data_ns: u64,
    stall_after_ns: u64,
}

/// The default stall limit at `frequency_hz`: twenty package periods, at least 100 ms (a UR
/// controller's output thread is real-time: a late package is milliseconds late, not tens).
pub(crate) fn default_stall_after(frequency_hz: f64) -> Duration {
    Duration::from_secs_f64((20.0 / frequency_hz.max(1.0)).max(0.1))
}

impl RtdeClient {
    /// Connects to `addr` (`host` or `host:port`; the port defaults to 30004) and starts the
    /// recipe at `frequency_hz` with every signal the controller has, each set-up step
    /// waiting at most `timeout`.
    pub fn connect(addr: &str, frequency_hz: f64, timeout: Duration) -> Result<Self, RtdeError> {
        Self::connect_with(addr, frequency_hz, timeout, SignalRequest::default())
    }

    /// [`Self::connect`], with `request` saying how to stand in for missing signals.
    pub fn connect_with(
        addr: &str,
        frequency_hz: f64,
        timeout: Duration,
        request: SignalRequest,
    ) -> Result<Self, RtdeError> {
        let peer = addr.to_string();
        let sock = resolve(addr).ok_or_else(|| RtdeError::Resolve { peer: peer.clone() })?;
        let stream =
            TcpStream::connect_timeout(&sock, timeout).map_err(|source| RtdeError::Connect {
                peer: peer.clone(),
                source,
            })?;
        let _ = stream.set_nodelay(true);
        let mut c = RtdeClient {
            stream,
            peer,
            buf: Box::new([0; 2 * MAX_PACKET]),
            len: 0,
            recipe_id: 0,
            recipe: Recipe::WITH_SIGNALS,
            request,
            missing: Vec::new(),
            controller_version: [0; 4],
            frequency_hz: frequency_hz.clamp(1.0, MAX_FREQUENCY_HZ),
            counts: RtdeCounts::default(),
            last_data_ns: 0,
            stall_after_ns: 0,
        };
        c.set_stall_after(default_stall_after(c.frequency_hz));
        let mut w = Writer::default();
        c.send(
            w.start(Kind::RequestProtocolVersion)
                .u16(PROTOCOL_VERSION)
                .finish(),
        )?;
        let p = c.reply(
            Kind::RequestProtocolVersion,
            "the protocol version request",
            timeout,
        )?;
        if p.first() != Some(&1) {
            return Err(RtdeError::Refused {
                peer: c.peer.clone(),
                step: "protocol version 2",
            });
        }
        c.send(w.start(Kind::GetUrControlVersion).finish())?;
        let p = c.reply(
            Kind::GetUrControlVersion,
            "the controller version request",
            timeout,
        )?;
        if p.len() < 16 {
            return Err(c.protocol(format!("controller version reply of {} bytes", p.len())));
        }
        c.controller_version =
            std::array::from_fn(|i| u32::from_be_bytes(p[4 * i..4 * i + 4].try_into().unwrap()));
        c.set_up_outputs(timeout)?;
        c.send(w.start(Kind::Start).finish())?;
        let p = c.reply(Kind::Start, "start", timeout)?;
        if p.first() != Some(&1) {
            return Err(RtdeError::Refused {
                peer: c.peer.clone(),
                step: "start",
            });
        }
        c.stream.set_nonblocking(true).map_err(|e| c.io(e))?;
        c.last_data_ns = monotonic_ns();
        Ok(c)
    }

    /// How long the stream may go without a data package before [`Self::poll`] calls it
    /// stalled.
    pub fn stall_after(&self) -> Duration {
        Duration::from_nanos(self.stall_after_ns)
    }

    /// Sets the stall limit (at least a millisecond).
    pub fn set_stall_after(&mut self, limit: Duration) {
        self.stall_after_ns = (limit.as_nanos() as u64).max(1_000_000);
    }

    /// Sets up the outputs: [`RECIPE`] and the signals; the signals the controller lacks are
    /// noted and the set-up is asked again without them (a controller refuses a recipe with
    /// an unknown name). A lacking `actual_current_as_torque` is stood in for by
    /// `actual_current` when the request has torque constants.
    fn set_up_outputs(&mut self, timeout: Duration) -> Result<(), RtdeError> {
        for _ in 0..3 {
            let mut w = Writer::default();
            let names = self.recipe.names();
            self.send(
                w.start(Kind::SetupOutputs)
                    .f64(self.frequency_hz)
                    .bytes(names.as_bytes())
                    .finish(),
            )?;
            let p = self.reply(Kind::SetupOutputs, "the output set-up", timeout)?;
            if self.check_recipe(&p)? {
                return Ok(());
            }
        }
        Err(self.protocol("the output set-up did not settle in three tries".into()))
    }

    /// Checks a set-up reply: `Ok(true)` when the recipe stands, `Ok(false)` when signals
    /// were dropped from it (ask again), an error when one of [`RECIPE`] is missing.
    fn check_recipe(&mut self, p: &[u8]) -> Result<bool, RtdeError> {
        let Some((&id, types)) = p.split_first() else {
            return Err(self.protocol("empty output set-up reply".into()));
        };
        let types = String::from_utf8_lossy(types);
        let mut got = types.split(',');
        for (field, want) in RECIPE.iter().zip(RECIPE_TYPES) {
            let g = got.next().unwrap_or("missing");
            if g != want {
                return Err(RtdeError::Recipe {
                    peer: self.peer.clone(),
                    field,
                    got: g.to_string(),
                    want,
                });
            }
        }
        let mut dropped = false;
        for i in self.recipe.present().collect::<Vec<_>>() {
            let (output, want, _) = SIGNAL_OUTPUTS[i];
            let g = got.next().unwrap_or("missing");
            if g != want {
                self.recipe.signals[i] = false;
                self.missing.push(MissingSignal {
                    output,
                    answered: g.to_string(),
                });
                dropped = true;
                if i == signal::TORQUE && self.request.torque_constants_nm_per_a.is_some() {
                    self.recipe.signals[signal::CURRENT] = true;
                }
            }
        }
        if dropped {
            return Ok(false);
        }
        if id == 0 {
            return Err(RtdeError::Refused {
                peer: self.peer.clone(),
                step: "the output recipe",
            });
        }
        self.recipe_id = id;
        Ok(true)
    }

    /// The signals the controller did not give (each named once, at the set-up).
    pub fn missing_signals(&self) -> &[MissingSignal] {
        &self.missing
    }

    /// The recipe streaming.
    pub fn recipe(&self) -> Recipe {
        self.recipe
    }

    /// Which signal groups this connection's packages carry.
    pub fn signal_columns(&self) -> jointwatch_feed::SignalColumns {
        self.signal_decoder().columns()
    }

    /// What turns this connection's packages into the controller's signals (a copy, to use
    /// while the client polls).
    pub fn signal_decoder(&self) -> SignalDecoder {
        SignalDecoder {
            recipe: self.recipe,
            torque_constants_nm_per_a: self.request.torque_constants_nm_per_a,
        }
    }

    /// The signals of a package of this connection (see [`SignalDecoder::signals`]).
    pub fn signals(&self, s: &ControllerState) -> ControllerSignals {
        self.signal_decoder().signals(s)
    }

    /// The controller's version: major, minor, bugfix, build.
    pub fn controller_version(&self) -> [u32; 4] {
        self.controller_version
    }

    /// The output frequency asked for, Hz.
    pub fn frequency_hz(&self) -> f64 {
        self.frequency_hz
    }

    /// The controller as given.
    pub fn peer(&self) -> &str {
        &self.peer
    }

    /// What was received so far.
    pub fn counts(&self) -> RtdeCounts {
        self.counts
    }

    /// The socket, for `poll(2)`.
    pub(crate) fn raw_fd(&self) -> RawFd {
        self.stream.as_raw_fd()
    }

    /// Reads what has arrived (never blocks) and hands each data package to `on_state` with
    /// its arrival time (CLOCK_MONOTONIC ns). Returns the number handed out; an error when the
    /// connection ended, its stream is corrupt, or it stalled ([`RtdeError::Stalled`]: the
    /// caller closes it).
    pub fn poll(
        &mut self,
        mut on_state: impl FnMut(&ControllerState, u64),
    ) -> Result<usize, RtdeError> {
        let mut handed = 0;
        loop {
            let n = match self.stream.read(&mut self.buf[self.len..]) {
                Ok(0) => {
                    return Err(RtdeError::Closed {
                        peer: self.peer.clone(),
                    });
                }
                Ok(n) => n,
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(self.io(e)),
            };
            let t_ns = monotonic_ns();
            self.counts.bytes += n as u64;
            self.len += n;
            handed += self.drain(t_ns, &mut on_state)?;
        }
        if handed == 0 {
            let silent = monotonic_ns().saturating_sub(self.last_data_ns);
            if silent > self.stall_after_ns {
                return Err(RtdeError::Stalled {
                    peer: self.peer.clone(),
                    silent_ms: silent / 1_000_000,
                    limit_ms: self.stall_after_ns / 1_000_000,
                });
            }
        }
        Ok(handed)
    }

    /// Decodes the whole packets held; keeps a partial one.
    fn drain(
        &mut self,
        t_ns: u64,
        on_state: &mut impl FnMut(&ControllerState, u64),
    ) -> Result<usize, RtdeError> {
        let (mut at, mut handed) = (0, 0);
        loop {
            match frame(&self.buf[at..self.len]) {
                Framed::Partial => break,
                Framed::Corrupt(size) => {
                    return Err(self.protocol(format!("corrupt stream: packet size {size}")));
                }
                Framed::Packet { kind, payload, len } => {
                    match Kind::of(kind) {
                        Some(Kind::DataPackage) => {
                            match ControllerState::decode_recipe(payload, &self.recipe) {
                                Some((id, s)) if id == self.recipe_id => {
                                    self.counts.data += 1;
                                    self.last_data_ns = t_ns;
                                    handed += 1;
                                    on_state(&s, t_ns);
                                }
                                Some(_) => self.counts.other_recipe += 1,
                                None => self.counts.bad_length += 1,
                            }
                        }
                        Some(Kind::TextMessage) => {
                            self.counts.texts += 1;
                            log_text(&self.peer, payload);
                        }
                        _ => self.counts.unexpected += 1,
                    }
                    at += len;
                }
            }
        }
        self.buf.copy_within(at..self.len, 0);
        self.len -= at;
        Ok(handed)
    }

    /// Pauses the stream (best effort: the connection is about to close).
    pub fn pause(&mut self) {
        let mut w = Writer::default();
        let _ = self.stream.write_all(w.start(Kind::Pause).finish());
    }

    fn send(&mut self, bytes: &[u8]) -> Result<(), RtdeError> {
        self.stream.write_all(bytes).map_err(|e| self.io(e))
    }

    /// Waits for the reply of `kind` (logging text messages that come first).
    fn reply(
        &mut self,
        kind: Kind,
        step: &'static str,
        timeout: Duration,
    ) -> Result<Vec<u8>, RtdeError> {
        let until = Instant::now() + timeout;
        loop {
            match frame(&self.buf[..self.len]) {
                Framed::Corrupt(size) => {
                    return Err(
                        self.protocol(format!("corrupt reply to {step}: packet size {size}"))
                    );
                }
                Framed::Packet {
                    kind: k,
                    payload,
                    len,
                } => {
                    let payload = payload.to_vec();
                    self.buf.copy_within(len..self.len, 0);
                    self.len -= len;
                    if k == kind as u8 {
                        return Ok(payload);
                    }
                    if k == Kind::TextMessage as u8 {
                        self.counts.texts += 1;
                        log_text(&self.peer, &payload);
                    } else {
                        self.counts.unexpected += 1;
                    }
                    continue;
                }
                Framed::Partial => {}
            }
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(RtdeError::Timeout {
                    peer: self.peer.clone(),
                    step,
                    timeout,
                });
            }
            self.stream
                .set_read_timeout(Some(left))
                .map_err(|e| self.io(e))?;
            match self.stream.read(&mut self.buf[self.len..]) {
                Ok(0) => {
                    return Err(RtdeError::Closed {
                        peer: self.peer.clone(),
                    });
                }
                Ok(n) => {
                    self.counts.bytes += n as u64;
                    self.len += n;
                }
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(self.io(e)),
            }
        }
    }

    fn io(&self, source: std::io::Error) -> RtdeError {
        RtdeError::Io {
            peer: self.peer.clone(),
            source,
        }
    }

    fn protocol(&self, detail: String) -> RtdeError {
        RtdeError::Protocol {
            peer: self.peer.clone(),
            detail,
        }
    }
}

/// `host[:port]`, the protocol's port when not given.
fn resolve(addr: &str) -> Option<SocketAddr> {
    jointwatch_util::net::resolve_with_default_port(addr, super::packet::PORT, |_| true)
}

#[cold]
fn log_text(peer: &str, payload: &[u8]) {
    match decode_text(payload) {
        Some((msg, source, level)) if level <= 1 => {
            tracing::warn!(controller = peer, source, level, "RTDE message: {msg}")
        }
        Some((msg, source, level)) => {
            tracing::info!(controller = peer, source, level, "RTDE message: {msg}")
        }
        None => tracing::warn!(controller = peer, "RTDE text message of a malformed layout"),
    }
}
