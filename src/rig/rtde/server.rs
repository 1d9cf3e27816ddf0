//! An emulated UR controller's RTDE server: accepts any number of clients, answers the
//! protocol-version, controller-version, output set-up, start and pause requests as a UR
//! e-Series controller does (unknown outputs come back `NOT_FOUND`, input set-ups are
//! refused), and streams each started client's recipe at its frequency on the controller's
//! clock: seconds since the controller started, which runs `CLOCK_DRIFT_PPM` fast against
//! CLOCK_MONOTONIC so that a client must track drift as it would on a real cell.
//!
//! The joints come from a source the caller gives (the emulator's motion program), evaluated
//! at each package's own instant. Each client is served by its own thread, which never
//! blocks the emulation. This is the emulator's side, not the hot path.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;
#[cfg(test)]
use std::time::Instant;

use jointwatch_ipc::time::monotonic_ns;

use super::packet::{
    ControllerState, Framed, Kind, MAX_FREQUENCY_HZ, MAX_PACKET, PROTOCOL_VERSION, Writer, frame,
};

/// The controller's version the emulated one reports (an e-Series, software 5.12).
pub(crate) const CONTROLLER_VERSION: [u32; 4] = [5, 12, 0, 1_101_534];
/// How long the emulated controller had been up when the emulation started, s.
pub(crate) const UPTIME_AT_START_S: f64 = 8_143.25;
/// How fast the controller's clock runs against CLOCK_MONOTONIC, parts per million.
pub(crate) const CLOCK_DRIFT_PPM: f64 = 40.0;
/// A restarted controller refuses connections this long, s.
pub(crate) const RESTART_DOWN_S: f64 = 1.0;
/// Its clock when it takes connections again, s (it counts from its own start).
pub(crate) const UPTIME_AFTER_RESTART_S: f64 = 0.75;

/// What the emulated arm reports at an instant: joints (rad, rad/s) and modes; the server
/// fills in the timestamp.
pub(crate) type StateSource = Box<dyn FnMut(f64) -> ControllerState + Send>;

/// The outputs the emulated controller offers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Output {
    Timestamp,
    ActualQ,
    ActualQd,
    TargetQ,
    TargetQd,
    RobotMode,
    SafetyMode,
    RuntimeState,
    RobotStatusBits,
    SafetyStatusBits,
    SpeedScaling,
    ActualCurrentAsTorque,
    ActualCurrent,
    JointTemperatures,
    Payload,
    PayloadCog,
}

impl Output {
    fn of(name: &str) -> Option<Output> {
        Some(match name {
            "timestamp" => Output::Timestamp,
            "actual_q" => Output::ActualQ,
            "actual_qd" => Output::ActualQd,
            "target_q" => Output::TargetQ,
            "target_qd" => Output::TargetQd,
            "robot_mode" => Output::RobotMode,
            "safety_mode" => Output::SafetyMode,
            "runtime_state" => Output::RuntimeState,
            "robot_status_bits" => Output::RobotStatusBits,
            "safety_status_bits" => Output::SafetyStatusBits,
            "speed_scaling" | "target_speed_fraction" => Output::SpeedScaling,
            "actual_current_as_torque" => Output::ActualCurrentAsTorque,
            "actual_current" => Output::ActualCurrent,
            "joint_temperatures" => Output::JointTemperatures,
            "payload" => Output::Payload,
            "payload_cog" => Output::PayloadCog,
            _ => return None,
        })
    }

    fn type_name(self) -> &'static str {
        match self {
            Output::Timestamp | Output::SpeedScaling | Output::Payload => "DOUBLE",
            Output::ActualQ
            | Output::ActualQd
            | Output::TargetQ
            | Output::TargetQd
            | Output::ActualCurrentAsTorque
            | Output::ActualCurrent
            | Output::JointTemperatures => "VECTOR6D",
            Output::PayloadCog => "VECTOR3D",
            Output::RobotMode | Output::SafetyMode => "INT32",
            Output::RuntimeState | Output::RobotStatusBits | Output::SafetyStatusBits => "UINT32",
        }
    }

    fn encode(self, s: &ControllerState, w: &mut Writer) {
        match self {
            Output::Timestamp => {
                w.f64(s.timestamp_s);
            }
            Output::ActualQ | Output::TargetQ => s.q_rad.iter().for_each(|v| {
                w.f64(*v);
            }),
            Output::ActualQd | Output::TargetQd => s.qd_rad_s.iter().for_each(|v| {
                w.f64(*v);
            }),
            Output::RobotMode => {
                w.u32(s.robot_mode as u32);
            }
            Output::SafetyMode => {
                w.u32(s.safety_mode as u32);
            }
            Output::RuntimeState => {
                w.u32(s.runtime_state);
            }
            // Power on, program running.
            Output::RobotStatusBits => {
                w.u32(0b11);
            }
            // Normal mode.
            Output::SafetyStatusBits => {
                w.u32(1);
            }
            Output::SpeedScaling => {
                w.f64(1.0);
            }
            Output::ActualCurrentAsTorque => s.torques_nm.iter().for_each(|v| {
                w.f64(*v);
            }),
            Output::ActualCurrent => s.currents_a.iter().for_each(|v| {
                w.f64(*v);
            }),
            Output::JointTemperatures => s.temperatures_c.iter().for_each(|v| {
                w.f64(*v);
            }),
            Output::Payload => {
                w.f64(s.payload_kg);
            }
            Output::PayloadCog => s.payload_cog_m.iter().for_each(|v| {
                w.f64(*v);
            }),
        }
    }
}

/// The controller's clock at CLOCK_MONOTONIC `t_ns`, for an emulation started at `epoch_ns`
/// whose controller restarts `restart_at_s` into it (its clock then starts again).
pub(crate) fn controller_time_s(epoch_ns: u64, t_ns: u64, restart_at_s: Option<f64>) -> f64 {
    let t = (t_ns as f64 - epoch_ns as f64) * 1e-9;
    match restart_at_s {
        Some(r) if t >= r => {
            UPTIME_AFTER_RESTART_S + (t - r - RESTART_DOWN_S) * (1.0 + CLOCK_DRIFT_PPM * 1e-6)
        }
        _ => UPTIME_AT_START_S + t * (1.0 + CLOCK_DRIFT_PPM * 1e-6),
    }
}

/// What the emulated controller does besides serving, as a real one may.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ControllerFaults {
    /// It restarts this far into the emulation, s: drops every client, refuses new ones for
    /// `RESTART_DOWN_S`, and its clock starts again.
    pub restart_at_s: Option<f64>,
    /// The outputs it does not know (an older controller): it answers them `NOT_FOUND`.
    pub lacks: Vec<String>,
    /// Spans `(at, until)`, s, in which it sends its clients no data package while their
    /// connections stay open (a real-time thread overrun, a switch that holds the link).
    pub stalls: Vec<(f64, f64)>,
}

/// A running emulated RTDE server.
pub struct RtdeServer {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    sent: Arc<AtomicU64>,
    clients: Arc<AtomicU64>,
    accept: Option<JoinHandle<()>>,
}

impl RtdeServer {
    /// Listens on `addr` (port 0 picks one); each client's joints come from a fresh
    /// `make_source()`, evaluated at seconds since `epoch_ns` (CLOCK_MONOTONIC); `faults`
    /// says what goes wrong when.
    pub fn spawn(
        addr: &str,
        epoch_ns: u64,
        faults: ControllerFaults,
        make_source: impl Fn() -> StateSource + Send + 'static,
    ) -> std::io::Result<Self> {
        let restart_at_s = faults.restart_at_s;
        let lacks: Arc<[String]> = faults.lacks.into();
        let stalls: Arc<[(f64, f64)]> = faults.stalls.into();
        let listener = TcpListener::bind(addr)?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let sent = Arc::new(AtomicU64::new(0));
        let clients = Arc::new(AtomicU64::new(0));
        let (s, n, c) = (stop.clone(), sent.clone(), clients.clone());
        let accept = std::thread::Builder::new()
            .name("rtde-accept".into())
            .spawn(move || {
                let mut threads = Vec::new();
                while !s.load(Ordering::Relaxed) {
                    let t = monotonic_ns().saturating_sub(epoch_ns) as f64 * 1e-9;
                    let down = restart_at_s.is_some_and(|r| t >= r && t < r + RESTART_DOWN_S);
                    match listener.accept() {
                        // Restarting: the connection is taken and dropped at once.
                        Ok((stream, _)) if down => drop(stream),
                        Ok((stream, peer)) => {
                            c.fetch_add(1, Ordering::Relaxed);
                            tracing::info!(%peer, "RTDE client connected");
                            let (s, n, source) = (s.clone(), n.clone(), make_source());
                            let (lacks, stalls) = (lacks.clone(), stalls.clone());
                            threads.push(std::thread::spawn(move || {
                                let mut session = Session::new(stream, epoch_ns, source, s, n);
                                session.lacks = lacks;
                                session.stalls = stalls;
                                session.clock_restart_s = restart_at_s;
                                session.ends_at_s = restart_at_s.filter(|r| t < *r);
                                if let Err(e) = session.run() {
                                    tracing::info!(%peer, "RTDE client gone: {e}");
                                }
                            }));
                        }
                        Err(e) if e.kind() == ErrorKind::WouldBlock => {
                            std::thread::sleep(Duration::from_millis(5))
                        }
                        Err(e) => {
                            tracing::warn!("RTDE server: accept failed: {e}");
                            std::thread::sleep(Duration::from_millis(50))
                        }
                    }
                }
                for t in threads {
                    let _ = t.join();
                }
            })?;
        Ok(RtdeServer {
            addr,
            stop,
            sent,
            clients,
            accept: Some(accept),
        })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Data packages sent so far, to all clients.
    pub fn sent(&self) -> u64 {
        self.sent.load(Ordering::Relaxed)
    }

    /// Clients that connected so far.
    pub fn clients(&self) -> u64 {
        self.clients.load(Ordering::Relaxed)
    }
}

impl Drop for RtdeServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.accept.take() {
            let _ = t.join();
        }
    }
}

/// One client's connection.
struct Session {
    stream: TcpStream,
    epoch_ns: u64,
    source: StateSource,
    stop: Arc<AtomicBool>,
    sent: Arc<AtomicU64>,
    buf: Vec<u8>,
    w: Writer,
    recipe: Vec<Output>,
    frequency_hz: f64,
    streaming: bool,
    next_tick: u64,
    /// When the controller's clock starts again.
    clock_restart_s: Option<f64>,
    /// When the controller restarts under this session (it then ends).
    ends_at_s: Option<f64>,
    /// Outputs this controller does not know.
    lacks: Arc<[String]>,
    /// When it sends no data, s.
    stalls: Arc<[(f64, f64)]>,
}

impl Session {
    fn new(
        stream: TcpStream,
        epoch_ns: u64,
        source: StateSource,
        stop: Arc<AtomicBool>,
        sent: Arc<AtomicU64>,
    ) -> Self {
        let _ = stream.set_nodelay(true);
        Session {
            stream,
            epoch_ns,
            source,
            stop,
            sent,
            buf: Vec::with_capacity(2 * MAX_PACKET),
            w: Writer::default(),
            recipe: Vec::new(),
            frequency_hz: MAX_FREQUENCY_HZ,
            streaming: false,
            next_tick: 0,
            clock_restart_s: None,
            ends_at_s: None,
            lacks: Arc::from([]),
            stalls: Arc::from([]),
        }
    }

    fn run(&mut self) -> std::io::Result<()> {
        let mut chunk = [0u8; 1024];
        while !self.stop.load(Ordering::Relaxed) {
            let t = monotonic_ns().saturating_sub(self.epoch_ns) as f64 * 1e-9;
            if self.ends_at_s.is_some_and(|r| t >= r) {
                return Err(std::io::Error::new(
                    ErrorKind::ConnectionAborted,
                    "the controller restarts",
                ));
            }
            // Streaming: look for requests without waiting, then sleep to the next tick (a
            // socket timeout would round the wait up to the kernel's tick, milliseconds late).
            self.stream.set_nonblocking(self.streaming)?;
            if !self.streaming {
                self.stream
                    .set_read_timeout(Some(Duration::from_millis(50)))?;
            }
            match self.stream.read(&mut chunk) {
                Ok(0) => return Err(ErrorKind::UnexpectedEof.into()),
                Ok(n) => {
                    self.buf.extend_from_slice(&chunk[..n]);
                    self.requests()?;
                    continue;
                }
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            }
            if self.streaming {
                let due = self.tick_time_ns(self.next_tick);
                let now = monotonic_ns();
                if due > now {
                    std::thread::sleep(Duration::from_nanos((due - now).min(5_000_000)));
                    continue;
                }
                self.send_data()?;
            }
        }
        Ok(())
    }

    /// The CLOCK_MONOTONIC instant of output tick `k` (the controller's clock runs fast, so
    /// its ticks come a little early on the PC's).
    fn tick_time_ns(&self, k: u64) -> u64 {
        let t = k as f64 / self.frequency_hz / (1.0 + CLOCK_DRIFT_PPM * 1e-6);
        self.epoch_ns + (t * 1e9) as u64
    }

    fn send_data(&mut self) -> std::io::Result<()> {
        let t_ns = self.tick_time_ns(self.next_tick);
        self.next_tick += 1;
        let t_s = (t_ns - self.epoch_ns) as f64 * 1e-9;
        if self
            .stalls
            .iter()
            .any(|&(at, until)| t_s >= at && t_s < until)
        {
            return Ok(());
        }
        let mut s = (self.source)(t_s);
        s.timestamp_s = controller_time_s(self.epoch_ns, t_ns, self.clock_restart_s);
        self.w.start(Kind::DataPackage).u8(1);
        for o in &self.recipe {
            o.encode(&s, &mut self.w);
        }
        self.stream.write_all(self.w.finish())?;
        self.sent.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    fn requests(&mut self) -> std::io::Result<()> {
        loop {
            let (kind, payload, len) = match frame(&self.buf) {
                Framed::Partial => return Ok(()),
                Framed::Corrupt(size) => {
                    return Err(std::io::Error::new(
                        ErrorKind::InvalidData,
                        format!("corrupt request: size {size}"),
                    ));
                }
                Framed::Packet { kind, payload, len } => (kind, payload.to_vec(), len),
            };
            self.buf.drain(..len);
            self.answer(kind, &payload)?;
        }
    }

    fn answer(&mut self, kind: u8, p: &[u8]) -> std::io::Result<()> {
        let reply: &[u8] = match Kind::of(kind) {
            Some(Kind::RequestProtocolVersion) => {
                let v = p.get(..2).map(|b| u16::from_be_bytes([b[0], b[1]]));
                let ok = v == Some(PROTOCOL_VERSION);
                self.w
                    .start(Kind::RequestProtocolVersion)
                    .u8(ok as u8)
                    .finish()
            }
            Some(Kind::GetUrControlVersion) => {
                self.w.start(Kind::GetUrControlVersion);
                for v in CONTROLLER_VERSION {
                    self.w.u32(v);
                }
                self.w.finish()
            }
            Some(Kind::SetupOutputs) => {
                let freq = p
                    .get(..8)
                    .map(|b| f64::from_be_bytes(b.try_into().unwrap()));
                let names = String::from_utf8_lossy(p.get(8..).unwrap_or(&[])).into_owned();
                // ur_rtde ends its list with a comma; the controller takes that as no name.
                let outputs: Vec<Option<Output>> = names
                    .split(',')
                    .filter(|n| !n.is_empty())
                    .map(|n| Output::of(n).filter(|_| !self.lacks.iter().any(|l| l == n)))
                    .collect();
                let types: Vec<&str> = outputs
                    .iter()
                    .map(|o| o.map_or("NOT_FOUND", Output::type_name))
                    .collect();
                let ok = freq.is_some_and(|f| f > 0.0 && f <= MAX_FREQUENCY_HZ)
                    && outputs.iter().all(Option::is_some);
                if ok {
                    self.frequency_hz = freq.unwrap_or(MAX_FREQUENCY_HZ);
                    self.recipe = outputs.into_iter().flatten().collect();
                }
                self.w
                    .start(Kind::SetupOutputs)
                    .u8(ok as u8)
                    .bytes(types.join(",").as_bytes())
                    .finish()
            }
            Some(Kind::SetupInputs) => self
                .w
                .start(Kind::SetupInputs)
                .u8(0)
                .bytes(b"IN_USE")
                .finish(),
            Some(Kind::Start) => {
                let ok = !self.recipe.is_empty();
                if ok && !self.streaming {
                    self.streaming = true;
                    // The next whole tick of the controller's output clock.
                    let t = (monotonic_ns().saturating_sub(self.epoch_ns)) as f64 * 1e-9;
                    self.next_tick =
                        (t * (1.0 + CLOCK_DRIFT_PPM * 1e-6) * self.frequency_hz).ceil() as u64;
                }
                self.w.start(Kind::Start).u8(ok as u8).finish()
            }
            Some(Kind::Pause) => {
                self.streaming = false;
                self.w.start(Kind::Pause).u8(1).finish()
            }
            Some(Kind::TextMessage) => return Ok(()),
            _ => self
                .w
                .start(Kind::TextMessage)
                .text(&format!("unknown package type {kind}"), "RTDE", 1)
                .finish(),
        };
        self.stream.write_all(reply)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rtde::client::{RtdeClient, RtdeError};

    fn source() -> StateSource {
        Box::new(|t| ControllerState {
            q_rad: [t, -t, 0.5, 0.0, 1.0, 2.0],
            robot_mode: 7,
            safety_mode: 1,
            runtime_state: 2,
            ..ControllerState::default()
        })
    }

    #[test]
    fn our_client_streams_the_recipe_from_the_emulated_controller() {
        let epoch = monotonic_ns();
        let server =
            RtdeServer::spawn("127.0.0.1:0", epoch, ControllerFaults::default(), source).unwrap();
        let addr = server.local_addr().to_string();
        let mut c = RtdeClient::connect(&addr, 500.0, Duration::from_secs(5)).unwrap();
        assert_eq!(c.controller_version(), CONTROLLER_VERSION);
        assert!(c.missing_signals().is_empty());
        assert_eq!(c.signal_columns(), jointwatch_feed::SignalColumns::ALL);
        let mut got: Vec<(ControllerState, u64)> = Vec::new();
        while got.len() < 50 {
            c.poll(|s, t| got.push((*s, t))).unwrap();
            std::thread::sleep(Duration::from_millis(1));
        }
        for w in got.windows(2) {
            let dt = w[1].0.timestamp_s - w[0].0.timestamp_s;
            // One tick of the controller's 500 Hz clock apart, consecutive.
            assert!((dt - 0.002).abs() < 1e-9, "{dt}");
        }
        for (s, arrival) in &got {
            assert!(s.is_running());
            // The joints are the source's at the package's instant on the PC's clock, which
            // the controller's clock reads ahead of by its uptime and drift.
            let t = (s.timestamp_s - UPTIME_AT_START_S) / (1.0 + CLOCK_DRIFT_PPM * 1e-6);
            assert!((s.q_rad[0] - t).abs() < 1e-6, "{} vs {t}", s.q_rad[0]);
            assert!(*arrival >= epoch + (t * 1e9) as u64);
        }
        assert_eq!(c.counts().data as usize, got.len());
        assert_eq!(server.clients(), 1);
    }

    fn loaded_source() -> StateSource {
        Box::new(|t| ControllerState {
            q_rad: [t, -t, 0.5, 0.0, 1.0, 2.0],
            robot_mode: 7,
            safety_mode: 1,
            runtime_state: 2,
            torques_nm: [0.0, -100.0, -30.0, 2.0, 1.0, 0.0],
            currents_a: [0.0, -8.0, -2.5, 0.25, 0.125, 0.0],
            temperatures_c: [30.0, 31.0, 32.0, 33.0, 34.0, 35.0],
            payload_kg: 5.0,
            payload_cog_m: [0.0, 0.0, 0.06],
            ..ControllerState::default()
        })
    }

    fn first_package(c: &mut RtdeClient) -> ControllerState {
        loop {
            let mut got = None;
            c.poll(|s, _| got = Some(*s)).unwrap();
            if let Some(s) = got {
                return s;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    #[test]
    fn signals_a_controller_lacks_are_named_and_left_out_or_stood_in_for() {
        use crate::rtde::client::SignalRequest;
        let epoch = monotonic_ns();
        let lacks = vec![
            "actual_current_as_torque".to_string(),
            "payload_cog".to_string(),
        ];
        let faults = ControllerFaults {
            lacks,
            ..ControllerFaults::default()
        };
        let server = RtdeServer::spawn("127.0.0.1:0", epoch, faults, loaded_source).unwrap();
        let addr = server.local_addr().to_string();
        // Without torque constants: no torques, the rest as the controller gives them.
        let mut c = RtdeClient::connect(&addr, 500.0, Duration::from_secs(5)).unwrap();
        let missing: Vec<&str> = c.missing_signals().iter().map(|m| m.output).collect();
        assert_eq!(missing, ["actual_current_as_torque", "payload_cog"]);
        assert!(
            c.missing_signals()
                .iter()
                .all(|m| m.answered == "NOT_FOUND")
        );
        let first = first_package(&mut c);
        let sig = c.signals(&first);
        assert_eq!(sig.torques_nm, None);
        assert_eq!(
            sig.temperatures_c,
            Some([30.0, 31.0, 32.0, 33.0, 34.0, 35.0])
        );
        assert_eq!(
            sig.payload.map(|p| (p.mass_kg, p.cog_mm)),
            Some((5.0, [0.0; 3]))
        );
        // With them: the currents times the constants.
        let request = SignalRequest {
            torque_constants_nm_per_a: Some([13.0, 12.5, 12.0, 8.0, 8.0, 8.0]),
        };
        let mut c =
            RtdeClient::connect_with(&addr, 500.0, Duration::from_secs(5), request).unwrap();
        let first = first_package(&mut c);
        let sig = c.signals(&first);
        assert_eq!(sig.torques_nm, Some([0.0, -100.0, -30.0, 2.0, 1.0, 0.0]));
        // A controller that lacks one of the six needed outputs is an error naming it.
        let faults = ControllerFaults {
            lacks: vec!["actual_q".into()],
            ..ControllerFaults::default()
        };
        let server = RtdeServer::spawn("127.0.0.1:0", epoch, faults, loaded_source).unwrap();
        let e = RtdeClient::connect(
            &server.local_addr().to_string(),
            500.0,
            Duration::from_secs(5),
        )
        .err()
        .unwrap();
        assert!(e.to_string().contains("'actual_q' is NOT_FOUND"), "{e}");
    }

    #[test]
    fn a_stream_that_stops_with_the_connection_open_is_a_stall() {
        let epoch = monotonic_ns();
        let faults = ControllerFaults {
            stalls: vec![(0.3, 600.0)],
            ..ControllerFaults::default()
        };
        let server = RtdeServer::spawn("127.0.0.1:0", epoch, faults, source).unwrap();
        let addr = server.local_addr().to_string();
        let mut c = RtdeClient::connect(&addr, 500.0, Duration::from_secs(5)).unwrap();
        assert_eq!(c.stall_after(), Duration::from_millis(100));
        c.set_stall_after(Duration::from_millis(50));
        let mut handed = 0;
        let give_up = Instant::now() + Duration::from_secs(60);
        let e = loop {
            match c.poll(|_, _| handed += 1) {
                Ok(_) => assert!(Instant::now() < give_up, "no stall reported"),
                Err(e) => break e,
            }
            std::thread::sleep(Duration::from_millis(1));
        };
        // (Data came first unless the set-up took longer than the emulator's first 0.3 s.)
        tracing::debug!(handed, "before the stall");
        match &e {
            RtdeError::Stalled {
                peer,
                silent_ms,
                limit_ms,
            } => {
                assert_eq!(peer, &addr);
                assert!(*silent_ms >= 50, "{e}");
                assert_eq!(*limit_ms, 50);
            }
            other => panic!("not a stall: {other}"),
        }
        assert!(e.to_string().contains("stalled"), "{e}");
    }

    #[test]
    fn a_controller_that_is_not_there_is_an_error_naming_it() {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap().to_string();
        drop(l);
        let e = RtdeClient::connect(&addr, 500.0, Duration::from_secs(2))
            .err()
            .unwrap();
        assert!(matches!(e, RtdeError::Connect { .. }), "{e}");
        assert!(e.to_string().contains(&addr), "{e}");
    }
}
