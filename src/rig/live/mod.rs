//! The live producer: reads the cell's own protocols (the rigid body over NatNet, the
//! controller's joints over RTDE, optionally the WT61CL on its serial port) in one thread that
//! waits on all their sockets at once, puts every source's time stamps on CLOCK_MONOTONIC
//! ([`clock`]), pairs each pose with the joints at its camera's mid-exposure instant less the
//! commissioned stream delay ([`pairing`]), and publishes the sample.
//!
//! What cannot be measured is published flagged, never dropped and never as a pose: a rigid
//! body out of tracking ([`flags::POSE_UNTRACKED`]), joints that cannot be paired within
//! `JOINT_WAIT_NS` ([`flags::JOINTS_STALE`]), an arm that is not running
//! ([`flags::ARM_NOT_RUNNING`]); the daemon counts those and goes stale if they last. A
//! controller that drops the connection is reconnected with a doubling back-off, logged. In
//! steady state nothing is allocated per packet: fixed buffers, a fixed queue of poses
//! waiting for their joints, a histogram of the added latency allocated once.

pub mod clock;
pub mod pairing;

use std::time::Duration;

use hdrhistogram::Histogram;
use jointwatch_ipc::flags;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::{PoseSample, signal};
use serde::Serialize;

use crate::emulator::OrientationSource;
use crate::natnet::BodyFrame;
use crate::natnet::axes::MotiveAxes;
use crate::natnet::client::{NatNetClient, NatNetCounts};
use crate::producer::{DRAIN_DEADLINE, Delivery, PosePublisher, ProducerError};
use crate::rtde::{RtdeClient, RtdeCounts};
use crate::sensors::imu::ImuAligner;
use crate::sensors::optitrack::OpticalTracker;
use crate::sensors::wt61cl::Wt61Frame;
use crate::sensors::wt61cl_port::Wt61Port;
use clock::ClockMap;
use jointwatch_feed::wire::quaternion_wxyz;
use jointwatch_feed::{FeedRow, RowSink};
use jointwatch_util::ring::Ring;
use pairing::{JointHistory, Paired};

/// A WT61CL attitude older than this is not used, ns (the sensor sends at 100 Hz).
pub(crate) const IMU_STALE_NS: u64 = 100_000_000;
/// How long a pose waits for the joints at its instant before it goes out flagged, ns.
pub(crate) const JOINT_WAIT_NS: u64 = 20_000_000;
/// Poses that can wait at once (20 ms of a 1 kHz camera).
const WAITING: usize = 32;
/// The longest wait in one `poll(2)`, ms: the loop also looks for signals and deadlines.
const POLL_MS: i32 = 5;
/// How long each step of a reconnection may take.
const RECONNECT_TIMEOUT: Duration = Duration::from_secs(2);
/// Reconnection back-off, ns: from the first to the last.
const BACKOFF_NS: (u64, u64) = (250_000_000, 4_000_000_000);

/// The controller's connection and how to make it again.
pub struct Controller {
    /// The address (`host[:port]`).
    pub addr: String,
    /// The output frequency asked for, Hz.
    pub frequency_hz: f64,
    /// The connection, when up.
    pub client: Option<RtdeClient>,
    /// How to stand in for signals the controller lacks (kept for reconnections).
    pub request: crate::rtde::SignalRequest,
    /// The stall limit, where not the client's default (kept for reconnections).
    pub stall_after: Option<Duration>,
}

/// How the live producer turns what it reads into samples.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// Motive's axes and units against the cell frame.
    pub axes: MotiveAxes,
    /// The believed camera registration and marker body (eq. 14, the tool offset).
    pub tracker: OpticalTracker,
    /// The commissioned stream delay: the pose shows the arm this long before its stamp, ns.
    pub stream_delay_ns: i64,
    /// Stop after this long (run until a signal when `None`).
    pub duration: Option<Duration>,
    /// Where the published orientation comes from (the WT61CL needs a port).
    pub orientation: OrientationSource,
}

/// The version of [`LiveSummary`]'s fields (`docs/events.md`): within one, fields may be
/// added, never removed or retyped.
pub const LIVE_SUMMARY_SCHEMA: &str = "jointwatch.live-summary.v1";

/// What a live run did.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize)]
pub struct LiveSummary {
    /// [`LIVE_SUMMARY_SCHEMA`].
    #[serde(default)]
    pub schema: String,
    /// Robot name.
    pub robot: String,
    /// Samples published, flagged ones included.
    pub samples: u64,
    /// Of those: the body untracked.
    pub untracked: u64,
    /// Of those: no joints paired.
    pub joints_stale: u64,
    /// Of those: the arm not running.
    pub not_running: u64,
    /// Poses dropped because more were waiting for their joints than the queue holds.
    pub waiting_overflow: u64,
    /// Wall time, s.
    pub seconds: f64,
    /// NatNet frames received and what was skipped.
    pub natnet: NatNetCounts,
    /// RTDE packages received and what was skipped (the last connection's and before).
    pub rtde: RtdeCounts,
    /// Times the controller's stream stalled with its connection open (each closed and made
    /// again).
    pub rtde_stalls: u64,
    /// Times the controller connection was made again.
    pub rtde_reconnects: u64,
    /// WT61CL frames decoded and bad.
    pub imu_frames: u64,
    /// WT61CL bad frames.
    pub imu_bad_frames: u64,
    /// Samples whose orientation came from the WT61CL (`orientation = imu`).
    pub imu_oriented: u64,
    /// Samples that kept the optical orientation because the WT61CL's attitude was stale.
    pub imu_stale: u64,
    /// Motive's clock against CLOCK_MONOTONIC, ppm.
    pub natnet_drift_ppm: f64,
    /// The controller's clock against CLOCK_MONOTONIC, ppm.
    pub rtde_drift_ppm: f64,
    /// Added latency from a frame's arrival to its sample's publication, measurable samples
    /// only: median, p99, max, us.
    pub latency_us: [f64; 3],
    /// Whether the daemon confirmed the final count.
    pub delivery: Delivery,
}

/// Errors of a live run.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// Publishing failed.
    #[error(transparent)]
    Producer(#[from] ProducerError),
    /// Recording failed.
    #[error("recording: {0}")]
    Record(#[from] std::io::Error),
}

/// Says, in the log, that a source has gone quiet: first after [`SILENT_NS`], then at doubling
/// intervals while it stays so, and once when it is back.
#[derive(Debug, Clone, Copy)]
struct Silence {
    what: &'static str,
    last_heard_ns: u64,
    next_warning_ns: u64,
    warned: bool,
}

/// A source quiet this long is logged, ns.
const SILENT_NS: u64 = 1_000_000_000;

impl Silence {
    fn new(what: &'static str, now: u64) -> Self {
        Silence {
            what,
            last_heard_ns: now,
            next_warning_ns: now + SILENT_NS,
            warned: false,
        }
    }

    fn heard(&mut self, now: u64) {
        if self.warned {
            tracing::info!("{} is back", self.what);
        }
        self.last_heard_ns = now;
        self.next_warning_ns = now + SILENT_NS;
        self.warned = false;
    }

    #[cold]
    fn warn(&mut self, now: u64) {
        let quiet = now - self.last_heard_ns;
        tracing::warn!("nothing from {} for {} ms", self.what, quiet / 1_000_000);
        self.warned = true;
        self.next_warning_ns = now + quiet;
    }

    fn check(&mut self, now: u64) {
        if now >= self.next_warning_ns {
            self.warn(now);
        }
    }
}

/// A pose waiting for its joints.
#[derive(Debug, Clone, Copy, Default)]
struct Waiting {
    frame: BodyFrame,
    arrival_ns: u64,
    instant_ns: u64,
    /// The first frame after Motive restarted.
    restarted: bool,
}

/// Runs until a signal or the duration: reads, pairs, publishes (and records).
// Long (247 lines): one loop owns the clocks, the pairing ring, the RTDE reconnection and the
// silences that every step reads and writes; the summary is read off that state
pub fn run_live(
    natnet: &mut NatNetClient,
    controller: &mut Controller,
    mut imu: Option<&mut Wt61Port>,
    opts: &LiveOptions,
    out: &mut PosePublisher,
    mut record: Option<&mut dyn RowSink>,
) -> Result<LiveSummary, LiveError> {
    let start = monotonic_ns();
    let mut s = LiveSummary {
        schema: LIVE_SUMMARY_SCHEMA.into(),
        ..LiveSummary::default()
    };
    let mut lat = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).expect("valid bounds");
    let (mut motive, mut ctrl) = (ClockMap::default(), ClockMap::default());
    let mut joints = JointHistory::default();
    let mut waiting: Ring<Waiting, WAITING> = Ring::default();
    // The number of the last frame the client handed out.
    let mut last_handed: Option<i32> = None;
    let clock_hz = natnet.info().clock_hz.max(1) as f64;
    let mut backoff = BACKOFF_NS.0;
    let mut retry_at = 0u64;
    let mut connecting: Option<
        crossbeam::channel::Receiver<Result<RtdeClient, crate::rtde::RtdeError>>,
    > = None;
    let mut rtde_before = RtdeCounts::default();
    let mut first_sensor_ns: Option<u64> = None;
    let mut overflowed = 0u64;
    let mut last_flush_ns = start;
    let mut attitude: Option<([f64; 3], u64)> = None;
    let mut natnet_quiet = Silence::new("the NatNet server (no frame of the rigid body)", start);
    let mut imu_quiet = Silence::new("the WT61CL", start);
    let mut aligner = ImuAligner::default();
    let robot_id = out.robot_id();
    loop {
        let now = monotonic_ns();
        if signal::termination_requested(out.node())
            || opts
                .duration
                .is_some_and(|d| now - start >= d.as_nanos() as u64)
        {
            break;
        }
        let imu_readable = wait_readable(natnet, controller, imu.as_deref());
        // The controller first: its joints may be what a waiting pose needs.
        if let Some(c) = controller.client.as_mut() {
            let decoder = c.signal_decoder();
            let polled = c.poll(|st, t| {
                ctrl.add(st.timestamp_s, t);
                if let Some(at) = ctrl.to_monotonic(st.timestamp_s) {
                    let q = st.q_rad.map(f64::to_degrees);
                    joints.push(at, q, st.is_running(), decoder.signals(st));
                }
            });
            if let Err(e) = polled {
                if matches!(e, crate::rtde::RtdeError::Stalled { .. }) {
                    s.rtde_stalls += 1;
                }
                tracing::warn!("{e}; reconnecting");
                rtde_before = add_counts(rtde_before, c.counts());
                controller.client = None;
                joints.clear();
                retry_at = monotonic_ns() + backoff;
            }
        } else if let Some(attempt) = connecting.as_ref() {
            // A connection attempt runs in its own thread, so that the poses keep flowing
            // (flagged) however long the controller takes to answer.
            match attempt.try_recv() {
                Ok(Ok(mut c)) => {
                    if let Some(d) = controller.stall_after {
                        c.set_stall_after(d);
                    }
                    tracing::info!(controller = %controller.addr, "RTDE connected again");
                    s.rtde_reconnects += 1;
                    backoff = BACKOFF_NS.0;
                    controller.client = Some(c);
                    connecting = None;
                }
                Ok(Err(e)) => {
                    tracing::warn!("{e}; next try in {} ms", backoff / 1_000_000);
                    retry_at = monotonic_ns() + backoff;
                    backoff = (backoff * 2).min(BACKOFF_NS.1);
                    connecting = None;
                }
                Err(_) => {}
            }
        } else if monotonic_ns() >= retry_at {
            let (tx, rx) = crossbeam::channel::bounded(1);
            let (addr, hz, request) = (
                controller.addr.clone(),
                controller.frequency_hz,
                controller.request,
            );
            std::thread::spawn(move || {
                let _ = tx.send(RtdeClient::connect_with(
                    &addr,
                    hz,
                    RECONNECT_TIMEOUT,
                    request,
                ));
            });
            connecting = Some(rx);
        }
        if let Some(port) = imu.as_deref_mut()
            && imu_readable
            && let Err(e) = port.poll(|f, t| {
                if let Wt61Frame::Angle { deg, .. } = f {
                    attitude = Some((deg, t));
                }
            })
        {
            tracing::warn!("{e}");
        }
        let now = monotonic_ns();
        let frames_before = natnet.counts().frames;
        if imu.is_some() {
            match attitude {
                Some((_, t)) if now.saturating_sub(t) < SILENT_NS => imu_quiet.heard(t),
                _ => imu_quiet.check(now),
            }
        }
        natnet.poll(|f, t| {
            motive.add(f.transmit_ticks as f64 / clock_hz, t);
            let exposure = motive
                .to_monotonic(f.mid_exposure_ticks as f64 / clock_hz)
                .unwrap_or(t);
            let instant = (exposure as i64 - opts.stream_delay_ns).max(0) as u64;
            // The client hands frames in order of their numbers, except the first after a
            // restart of Motive.
            let restarted = last_handed.is_some_and(|l| f.frame_number <= l);
            last_handed = Some(f.frame_number);
            if waiting.is_full() {
                // No room: the oldest waiter is dropped, and counted (a restart it marked
                // passes to the next).
                let dropped = waiting.pop_oldest().is_some_and(|w| w.restarted);
                overflowed += 1;
                if let Some(next) = waiting.oldest_mut() {
                    next.restarted |= dropped;
                }
            }
            waiting.push(Waiting {
                frame: *f,
                arrival_ns: t,
                instant_ns: instant,
                restarted,
            });
        });
        if natnet.counts().frames > frames_before {
            natnet_quiet.heard(monotonic_ns());
        } else {
            natnet_quiet.check(monotonic_ns());
        }
        // Publish, oldest first, what is ready: paired, or waited long enough.
        while let Some(&w) = waiting.oldest() {
            let now = monotonic_ns();
            let paired = joints.at(w.instant_ns);
            if paired == Paired::NotYet && now.saturating_sub(w.arrival_ns) < JOINT_WAIT_NS {
                break;
            }
            waiting.pop_oldest();
            let mut sample = sample_of(&w, paired, robot_id, opts);
            if opts.orientation == OrientationSource::Imu
                && sample.flags & flags::POSE_UNTRACKED == 0
            {
                // The WT61CL's latest attitude, its yaw aligned once to the optical one; an
                // attitude older than IMU_STALE_NS leaves the optical orientation in place.
                match attitude {
                    Some((deg, t)) if w.arrival_ns.saturating_sub(t) < IMU_STALE_NS => {
                        let [qw, qx, qy, qz] = sample.orientation_wxyz;
                        let optical = nalgebra::UnitQuaternion::from_quaternion(
                            nalgebra::Quaternion::new(qw, qx, qy, qz),
                        )
                        .to_rotation_matrix();
                        sample.orientation_wxyz =
                            quaternion_wxyz(&aligner.orientation(&deg, &optical));
                        sample.flags =
                            (sample.flags & !flags::ORIENTATION_OPTICAL) | flags::ORIENTATION_IMU;
                        s.imu_oriented += 1;
                    }
                    _ => s.imu_stale += 1,
                }
            }
            let first = *first_sensor_ns.get_or_insert(sample.sensor_time_ns);
            let mut published = sample;
            out.send(|seq, t| {
                published.seq = seq;
                published.publish_time_ns = t;
                published
            })?;
            s.samples += 1;
            s.untracked += (sample.flags & flags::POSE_UNTRACKED != 0) as u64;
            s.joints_stale += (sample.flags & flags::JOINTS_STALE != 0) as u64;
            s.not_running += (sample.flags & flags::ARM_NOT_RUNNING != 0) as u64;
            // The latency the pipeline adds in steady state: poses that had to wait for their
            // joints (an outage) go out flagged and are not timed.
            if sample.flags & flags::NOT_MEASURABLE == 0 {
                let waited = published.publish_time_ns.saturating_sub(w.arrival_ns);
                let _ = lat.record(waited.max(1));
            }
            if let Some(w) = record.as_deref_mut()
                && sample.flags & flags::NOT_MEASURABLE == 0
            {
                // The joints are paired at the pose's time: one stamp per row.
                w.write_row(&FeedRow {
                    joints_t_s: None,
                    ..jointwatch_feed::wire::row_from_sample(&sample, first)
                })?;
                // Handed to the OS (an MCAP chunk closed) once a second: a killed producer
                // loses at most the last second of its recording.
                let now = monotonic_ns();
                if now.saturating_sub(last_flush_ns) >= 1_000_000_000 {
                    last_flush_ns = now;
                    w.flush()?;
                }
            }
        }
    }
    s.seconds = (monotonic_ns() - start) as f64 * 1e-9;
    s.waiting_overflow = overflowed;
    s.natnet = natnet.counts();
    s.rtde = add_counts(
        rtde_before,
        controller
            .client
            .as_ref()
            .map(RtdeClient::counts)
            .unwrap_or_default(),
    );
    if let Some(c) = controller.client.as_mut() {
        c.pause();
    }
    if let Some(p) = imu.as_deref() {
        let c = p.counts();
        (s.imu_frames, s.imu_bad_frames) = (c.frames, c.bad_frames);
    }
    s.natnet_drift_ppm = motive.drift_ppm();
    s.rtde_drift_ppm = ctrl.drift_ppm();
    s.latency_us = [0.5, 0.99, 1.0].map(|q| lat.value_at_quantile(q) as f64 / 1e3);
    if let Some(w) = record {
        w.flush()?;
    }
    s.delivery = out.finish(DRAIN_DEADLINE)?;
    Ok(s)
}

/// The sample of a pose and what its joints turned out to be.
fn sample_of(w: &Waiting, paired: Paired, robot_id: u32, opts: &LiveOptions) -> PoseSample {
    let mut s = PoseSample {
        robot_id,
        flags: if w.restarted {
            flags::ORIENTATION_OPTICAL | flags::SOURCE_RESTARTED
        } else {
            flags::ORIENTATION_OPTICAL
        },
        sensor_time_ns: w.instant_ns,
        ..PoseSample::default()
    };
    if w.frame.tracking_valid {
        let body = opts
            .axes
            .to_cell(w.frame.position, w.frame.orientation_xyzw);
        let flange = opts.tracker.flange_in_base(&body);
        let p = flange.translation.vector;
        s.position_mm = [p.x, p.y, p.z];
        s.orientation_wxyz = quaternion_wxyz(&flange.rotation);
    } else {
        s.flags |= flags::POSE_UNTRACKED;
        s.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
    }
    match paired {
        Paired::Joints(q, running, signals) => {
            s.flags |= flags::JOINTS_VALID;
            s.joints_deg = q;
            signals.put_into(&mut s);
            if !running {
                s.flags |= flags::ARM_NOT_RUNNING;
            }
        }
        Paired::NotYet | Paired::Unpairable => s.flags |= flags::JOINTS_STALE,
    }
    s
}

fn add_counts(a: RtdeCounts, b: RtdeCounts) -> RtdeCounts {
    RtdeCounts {
        bytes: a.bytes + b.bytes,
        data: a.data + b.data,
        texts: a.texts + b.texts,
        other_recipe: a.other_recipe + b.other_recipe,
        bad_length: a.bad_length + b.bad_length,
        unexpected: a.unexpected + b.unexpected,
    }
}

/// Waits up to [`POLL_MS`] for any input to become readable; whether the serial port is.
fn wait_readable(natnet: &NatNetClient, controller: &Controller, imu: Option<&Wt61Port>) -> bool {
    let mut fds = [libc::pollfd {
        fd: -1,
        events: libc::POLLIN,
        revents: 0,
    }; 4];
    let [a, b] = natnet.raw_fds();
    let sources = [
        a,
        b,
        controller.client.as_ref().map(RtdeClient::raw_fd),
        imu.map(Wt61Port::raw_fd),
    ];
    for (p, fd) in fds.iter_mut().zip(sources) {
        p.fd = fd.unwrap_or(-1);
    }
    // SAFETY: `fds` is a valid array of pollfd for the call; negative descriptors are ignored.
    unsafe {
        libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, POLL_MS);
    }
    fds[3].revents & libc::POLLIN != 0
}
