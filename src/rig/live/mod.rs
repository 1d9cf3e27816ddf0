//! The live producer: reads the cell's own protocols (the rigid body over NatNet, the
//! controller's joints over RTDE, optionally the WT61CL on its serial port) in one thread that
//! waits on all their sockets at once, puts every source's time stamps on CLOCK_MONOTONIC
//! ([`clock`]), pairs each pose with the joints at its camera's mid-exposure instant (a
//! [`JointTrack`]), and publishes the sample. The commissioned stream delay is not applied
//! here: the daemon applies it, from the robot's baseline.
//!
//! One loop over the sources: the controller (`controller`, reconnected with a doubling
//! back-off, logged), the WT61CL (`attitude`), the camera (`poses`), then the poses whose
//! joints are known go out. What cannot be measured is published flagged, never dropped and
//! never as a pose: a rigid body out of tracking ([`flags::POSE_UNTRACKED`]), joints that
//! cannot be paired within `JOINT_WAIT_NS` ([`flags::JOINTS_STALE`]), an arm that is not
//! running ([`flags::ARM_NOT_RUNNING`]); the daemon counts those and goes stale if they last.
//! In steady state nothing is allocated per packet: fixed buffers, a fixed queue of poses
//! waiting for their joints, a histogram of the added latency allocated once.

mod attitude;
pub mod clock;
mod controller;
mod poses;
mod silence;

use std::time::Duration;

use hdrhistogram::Histogram;
use jointwatch_feed::joint_track::{JointTrack, JointsAt};
use jointwatch_feed::wire::quaternion_wxyz;
use jointwatch_feed::{FeedRow, RowSink};
use jointwatch_ipc::flags;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::{PoseSample, signal};
use serde::Serialize;

use crate::emulator::OrientationSource;
use crate::natnet::axes::MotiveAxes;
use crate::natnet::client::{NatNetClient, NatNetCounts};
use crate::producer::{DRAIN_DEADLINE, Delivery, PosePublisher, ProducerError};
use crate::rtde::RtdeCounts;
use crate::sensors::optitrack::OpticalTracker;
use crate::sensors::wt61cl_port::Wt61Port;
use attitude::Attitude;
pub use controller::Controller;
use controller::ControllerLink;
use poses::{PoseQueue, Waiting};

/// How long a pose waits for the joints at its instant before it goes out flagged, ns.
pub(crate) const JOINT_WAIT_NS: u64 = 20_000_000;
/// The longest wait in one `poll(2)`, ms: the loop also looks for signals and deadlines.
const POLL_MS: i32 = 5;

/// How the live producer turns what it reads into samples.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// Motive's axes and units against the cell frame.
    pub axes: MotiveAxes,
    /// The believed camera registration and marker body (eq. 14, the tool offset).
    pub tracker: OpticalTracker,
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

/// What goes out, and how long it took.
struct Outgoing<'a, 'r> {
    out: &'a mut PosePublisher,
    record: Option<&'a mut (dyn RowSink + 'r)>,
    s: LiveSummary,
    latency: Histogram<u64>,
    first_sensor_ns: Option<u64>,
    last_flush_ns: u64,
}

/// Runs until a signal or the duration: reads, pairs, publishes (and records).
pub fn run_live(
    natnet: &mut NatNetClient,
    controller: &mut Controller,
    mut imu: Option<&mut Wt61Port>,
    opts: &LiveOptions,
    out: &mut PosePublisher,
    record: Option<&mut dyn RowSink>,
) -> Result<LiveSummary, LiveError> {
    let start = monotonic_ns();
    let mut link = ControllerLink::new(controller);
    let mut poses = PoseQueue::new(natnet, start);
    let mut attitude = Attitude::new(start);
    let mut joints = JointTrack::default();
    let mut o = Outgoing {
        out,
        record,
        s: LiveSummary {
            schema: LIVE_SUMMARY_SCHEMA.into(),
            ..LiveSummary::default()
        },
        latency: Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("valid bounds"),
        first_sensor_ns: None,
        last_flush_ns: start,
    };
    let until = opts.duration.map(|d| start + d.as_nanos() as u64);
    while !signal::termination_requested(o.out.node()) && until.is_none_or(|u| monotonic_ns() < u) {
        let imu_readable = wait_readable(natnet, &link, imu.as_deref());
        // The controller first: its joints may be what a waiting pose needs.
        link.poll(&mut joints);
        if let Some(port) = imu.as_deref_mut() {
            attitude.poll(port, imu_readable, monotonic_ns());
        }
        poses.poll(natnet, monotonic_ns());
        // Publish, oldest first, what is ready: paired, or waited long enough.
        while let Some(w) = poses.oldest() {
            let paired = joints.at(w.instant_ns, 0);
            if paired == JointsAt::NotYet
                && monotonic_ns().saturating_sub(w.arrival_ns) < JOINT_WAIT_NS
            {
                break;
            }
            poses.pop();
            let sample = sample_of(&w, paired, o.out.robot_id(), opts, &mut attitude);
            o.publish(sample, w.arrival_ns)?;
        }
    }
    let mut s = o.finish()?;
    s.seconds = (monotonic_ns() - start) as f64 * 1e-9;
    s.waiting_overflow = poses.overflowed();
    s.natnet = natnet.counts();
    s.natnet_drift_ppm = poses.drift_ppm();
    let link = link.finish();
    (s.rtde, s.rtde_stalls, s.rtde_reconnects) = (link.rtde, link.stalls, link.reconnects);
    s.rtde_drift_ppm = link.drift_ppm;
    if let Some(p) = imu.as_deref() {
        let c = p.counts();
        (s.imu_frames, s.imu_bad_frames) = (c.frames, c.bad_frames);
    }
    (s.imu_oriented, s.imu_stale) = (attitude.oriented, attitude.stale);
    s.delivery = o.out.finish(DRAIN_DEADLINE)?;
    Ok(s)
}

impl Outgoing<'_, '_> {
    /// Publishes a sample (and records it, when measurable), counting its flags and, in
    /// steady state, the latency the pipeline added since its frame arrived.
    fn publish(&mut self, sample: PoseSample, arrival_ns: u64) -> Result<(), LiveError> {
        let first = *self.first_sensor_ns.get_or_insert(sample.sensor_time_ns);
        let mut published = sample;
        self.out.send(|seq, t| {
            published.seq = seq;
            published.publish_time_ns = t;
            published
        })?;
        let s = &mut self.s;
        s.samples += 1;
        s.untracked += (sample.flags & flags::POSE_UNTRACKED != 0) as u64;
        s.joints_stale += (sample.flags & flags::JOINTS_STALE != 0) as u64;
        s.not_running += (sample.flags & flags::ARM_NOT_RUNNING != 0) as u64;
        // Poses that had to wait for their joints (an outage) go out flagged and are not
        // timed.
        if sample.flags & flags::NOT_MEASURABLE != 0 {
            return Ok(());
        }
        let waited = published.publish_time_ns.saturating_sub(arrival_ns);
        let _ = self.latency.record(waited.max(1));
        if let Some(w) = self.record.as_deref_mut() {
            // The joints are paired at the pose's time: one stamp per row.
            w.write_row(&FeedRow {
                joints_t_s: None,
                ..jointwatch_feed::wire::row_from_sample(&sample, first)
            })?;
            // Handed to the OS (an MCAP chunk closed) once a second: a killed producer loses
            // at most the last second of its recording.
            let now = monotonic_ns();
            if now.saturating_sub(self.last_flush_ns) >= 1_000_000_000 {
                self.last_flush_ns = now;
                w.flush()?;
            }
        }
        Ok(())
    }

    /// The summary so far, the recording handed to the OS.
    fn finish(&mut self) -> Result<LiveSummary, LiveError> {
        let mut s = self.s.clone();
        s.latency_us = [0.5, 0.99, 1.0].map(|q| self.latency.value_at_quantile(q) as f64 / 1e3);
        if let Some(w) = self.record.as_deref_mut() {
            w.flush()?;
        }
        Ok(s)
    }
}

/// The sample of a pose and what its joints turned out to be, its orientation the WT61CL's
/// where asked for and fresh.
fn sample_of(
    w: &Waiting,
    paired: JointsAt,
    robot_id: u32,
    opts: &LiveOptions,
    attitude: &mut Attitude,
) -> PoseSample {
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
        let imu = (opts.orientation == OrientationSource::Imu)
            .then(|| attitude.orient(&flange.rotation, w.arrival_ns))
            .flatten();
        s.orientation_wxyz = quaternion_wxyz(imu.as_ref().unwrap_or(&flange.rotation));
        if imu.is_some() {
            s.flags = (s.flags & !flags::ORIENTATION_OPTICAL) | flags::ORIENTATION_IMU;
        }
    } else {
        s.flags |= flags::POSE_UNTRACKED;
        s.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
    }
    match paired {
        JointsAt::Joints(r) => {
            s.flags |= flags::JOINTS_VALID;
            s.joints_deg = r.q_deg;
            r.signals.put_into(&mut s);
            if !r.running {
                s.flags |= flags::ARM_NOT_RUNNING;
            }
        }
        JointsAt::NotYet | JointsAt::Unpairable => s.flags |= flags::JOINTS_STALE,
    }
    s
}

/// Waits up to [`POLL_MS`] for any input to become readable; whether the serial port is.
fn wait_readable(natnet: &NatNetClient, link: &ControllerLink, imu: Option<&Wt61Port>) -> bool {
    let mut fds = [libc::pollfd {
        fd: -1,
        events: libc::POLLIN,
        revents: 0,
    }; 4];
    let [a, b] = natnet.raw_fds();
    let sources = [a, b, link.raw_fd(), imu.map(Wt61Port::raw_fd)];
    for (p, fd) in fds.iter_mut().zip(sources) {
        p.fd = fd.unwrap_or(-1);
    }
    // SAFETY: `fds` is a valid array of pollfd for the call; negative descriptors are ignored.
    unsafe {
        libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, POLL_MS);
    }
    fds[3].revents & libc::POLLIN != 0
}
