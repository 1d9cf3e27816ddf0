//! The producers' summaries, and the live inputs they connected to, as the text a person reads
//! (`--json` prints the summaries themselves).

use std::fmt;

use crate::live::LiveSummary;
use crate::natnet::client::{BodySelector, NatNetClient};
use crate::producer::{Delivery, ProducerSummary};
use crate::rtde::RtdeClient;

impl fmt::Display for ProducerSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "produced {} samples for {} in {:.2} s ({:.0} Hz), sensor time span {:.2} s, {} bad rows, ended by {}; final count {}",
            self.samples,
            self.robot,
            self.seconds,
            self.rate_hz,
            self.sensor_span_s,
            self.bad_rows,
            self.ended_by.name(),
            match self.delivery {
                Delivery::Confirmed => "confirmed by the daemon",
                Delivery::NoDaemon => "not sent (no daemon subscribed)",
                Delivery::Unconfirmed =>
                    "not confirmed by the daemon in time: samples still queued may be uncounted",
            }
        )
    }
}

impl fmt::Display for LiveSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = self;
        write!(
            f,
            "live: {} samples for {} in {:.2} s ({} untracked, {} without joints, {} arm not running); \
             NatNet {} frames, {} out of order, {} restarts, {} foreign, {} truncated, {} bad counts, {} other; \
             RTDE {} packages, {} stalls, {} reconnects; clocks: Motive {:+.1} ppm, controller {:+.1} ppm; \
             added latency median {:.0} us, p99 {:.0} us, max {:.0} us; WT61CL {} frames ({} bad), \
             {} samples oriented by it, {} with its attitude stale; final count {}",
            s.samples,
            s.robot,
            s.seconds,
            s.untracked,
            s.joints_stale,
            s.not_running,
            s.natnet.frames,
            s.natnet.out_of_order,
            s.natnet.restarts,
            s.natnet.foreign,
            s.natnet.truncated,
            s.natnet.bad_count,
            s.natnet.other,
            s.rtde.data,
            s.rtde_stalls,
            s.rtde_reconnects,
            s.natnet_drift_ppm,
            s.rtde_drift_ppm,
            s.latency_us[0],
            s.latency_us[1],
            s.latency_us[2],
            s.imu_frames,
            s.imu_bad_frames,
            s.imu_oriented,
            s.imu_stale,
            match s.delivery {
                Delivery::Confirmed => "confirmed by the daemon",
                Delivery::NoDaemon => "not sent (no daemon subscribed)",
                Delivery::Unconfirmed => "not confirmed by the daemon in time",
            }
        )
    }
}

impl NatNetClient {
    /// The server it found: application, bitstream, body and clock, and how frames come.
    pub fn describe(&self, multicast: bool) -> String {
        let info = self.info();
        format!(
            "NatNet: {} {} at {}, bitstream {}, rigid body {}, clock {} Hz, {}",
            info.application,
            info.application_version.map(|v| v.to_string()).join("."),
            self.server(),
            self.version(),
            match self.body() {
                BodySelector::Id(id) => format!("id {id}"),
                BodySelector::Name(n) => format!("'{n}' (id {})", self.body_id()),
            },
            info.clock_hz,
            if multicast { "multicast" } else { "unicast" }
        )
    }
}

impl RtdeClient {
    /// A line for each signal the controller lacks, saying what that leaves out.
    pub fn missing_signal_notes(&self) -> Vec<String> {
        self.missing_signals()
            .iter()
            .map(|m| {
                let what = match m.output {
                    "actual_current_as_torque" => {
                        "the joint torques are left out (give --torque-constants to take them from actual_current)"
                    }
                    "actual_current" => "no torques from the currents either",
                    "joint_temperatures" => "the joint temperatures are left out",
                    "payload" => "the payload is left out",
                    _ => "the payload's centre of gravity is taken as the flange's origin",
                };
                format!(
                    "RTDE: controller {} answers {} for {}: {what}",
                    self.peer(),
                    m.answered,
                    m.output
                )
            })
            .collect()
    }

    /// The controller it found, its rate and when its stream counts as stalled.
    pub fn describe(&self) -> String {
        format!(
            "RTDE: controller {} at {}, {} Hz, a stall after {} ms without data",
            self.controller_version().map(|v| v.to_string()).join("."),
            self.peer(),
            self.frequency_hz(),
            self.stall_after().as_millis()
        )
    }
}
