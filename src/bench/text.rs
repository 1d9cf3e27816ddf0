//! Each bench report as the text a person reads (`--json` prints the report itself).

use std::fmt;

use crate::latency::LatencyReport;
use crate::mqtt::{self, MqttBenchReport};
use crate::record::{self, RecordBenchReport};
use crate::soak::SoakReport;
use crate::throughput::{self, ThroughputReport};

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

/// "healthy arm", or which joint the bench's samples report off and by how much.
pub fn arm_state(fault_deg: f64) -> String {
    if fault_deg == 0.0 {
        "healthy arm".into()
    } else {
        format!("joint 2 reported {fault_deg} deg off")
    }
}

impl fmt::Display for LatencyReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = self;
        writeln!(
            f,
            "end-to-end latency, sample publish -> event receipt ({} mode, {} Hz per path, an event every {} sample(s), model {}; daemon and baseline side by side)",
            r.mode, r.rate_hz, r.every, r.model
        )?;
        writeln!(
            f,
            "machine: {}{}",
            r.machine,
            if r.pinned {
                "; bench on CPU 0, daemon and relay on CPU 1"
            } else {
                ""
            }
        )?;
        writeln!(
            f,
            "{:<22} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8}",
            "us", "p50", "p90", "p99", "p99.9", "max", "n"
        )?;
        for (name, p) in [
            ("daemon (2 hops + work)", &r.daemon),
            ("raw iceoryx2, 2 hops", &r.baseline),
        ] {
            writeln!(
                f,
                "{:<22} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8}",
                name,
                us(p.p50),
                us(p.p90),
                us(p.p99),
                us(p.p999),
                us(p.max),
                p.count
            )?;
        }
        writeln!(
            f,
            "ratio daemon / baseline: p50 {:.2}x, p90 {:.2}x, p99 {:.2}x",
            r.ratio.p50, r.ratio.p90, r.ratio.p99
        )?;
        writeln!(
            f,
            "split at the decision time stamp, p50 (us): daemon {} + {}, baseline {} + {} (publish -> decision + decision -> receipt)",
            us(r.daemon_hops[0].p50),
            us(r.daemon_hops[1].p50),
            us(r.baseline_hops[0].p50),
            us(r.baseline_hops[1].p50)
        )?;
        let c = &r.daemon_compute;
        writeln!(
            f,
            "daemon compute per sample (ns): p50 {} p90 {} p99 {} p99.9 {} max {}",
            c.p50, c.p90, c.p99, c.p999, c.max
        )?;
        writeln!(
            f,
            "events published/received: daemon {}/{}, baseline {}/{}",
            r.daemon_events[0], r.daemon_events[1], r.baseline_events[0], r.baseline_events[1]
        )?;
        Ok(())
    }
}

impl fmt::Display for MqttBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = self;
        let us = |ns: u64| ns as f64 / 1e3;
        writeln!(
            f,
            "bench mqtt: {} robots at {} Hz, {} s per phase, on {}; broker {}",
            r.robots, r.rate_hz, r.seconds, r.machine, r.broker
        )?;
        let l = &r.mqtt_latency_ns;
        let b = &r.ipc_latency_ns;
        writeln!(
            f,
            "  decision -> broker subscriber: p50 {:.0} us, p99 {:.0} us, max {:.0} us over {} events (target: p99 under {} ms){}",
            us(l.p50),
            us(l.p99),
            us(l.max),
            l.count,
            mqtt::TARGET_P99_NS / 1_000_000,
            if r.target_met { "" } else { "  NOT MET" }
        )?;
        writeln!(
            f,
            "  baseline, decision -> iceoryx2 subscriber (same events): p50 {:.0} us, p99 {:.0} us, max {:.0} us",
            us(b.p50),
            us(b.p99),
            us(b.max)
        )?;
        writeln!(
            f,
            "  events: {} on iceoryx2, {} from the broker, {} missing; the bridge used {:.2}% of a core",
            r.events_ipc,
            r.events_mqtt,
            r.events_missing,
            100.0 * r.bridge_cpu_share
        )?;
        let (a, w) = (&r.daemon_alone, &r.daemon_bridged);
        writeln!(
            f,
            "  daemon processing without / with the bridge: p50 {} / {} ns, p99 {} / {} ns (ratio {:.2}); samples {} / {}, lost {} / {}",
            a.p50_ns,
            w.p50_ns,
            a.p99_ns,
            w.p99_ns,
            r.daemon_p99_ratio,
            a.samples_in,
            w.samples_in,
            a.lost,
            w.lost
        )?;
        Ok(())
    }
}

impl fmt::Display for SoakReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = self;
        writeln!(
            f,
            "soak: {} robots at {} Hz for {:.1} min on {}",
            r.robots,
            r.rate_hz,
            r.seconds / 60.0,
            r.machine
        )?;
        writeln!(
            f,
            "  samples: sent {} = received {} + lost {} (+ {} counted nowhere); {} producer sessions, {} ended with their final count",
            r.sent, r.received, r.lost, r.unaccounted, r.producer_sessions, r.sessions_ended
        )?;
        let c = &r.connection;
        writeln!(
            f,
            "  connections iceoryx2 left down and the daemon repaired: {} subscribers made anew, {} listeners made anew ({} samples found by a sweep, unannounced); {} final counts unconfirmed",
            c.resubscribed, c.listener_renewed, c.unwoken_samples, r.unconfirmed
        )?;
        if let Some((a, b)) = r.first_last() {
            writeln!(
                f,
                "  daemon, minute {:.0} -> {:.0}: RSS {} -> {} KiB, fds {} -> {}, processing p99 since start {} -> {} ns",
                a.minute, b.minute, a.rss_kib, b.rss_kib, a.fds, b.fds, a.p99_ns, b.p99_ns
            )?;
        }
        Ok(())
    }
}

impl fmt::Display for ThroughputReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = self;
        let s = &r.saturated;
        writeln!(
            f,
            "daemon throughput ({} mode, model {}, {})",
            r.mode,
            r.model,
            arm_state(r.fault_deg)
        )?;
        writeln!(
            f,
            "machine: {}{}",
            r.machine,
            if r.pinned {
                "; publisher on CPU 0, daemon on CPU 1"
            } else {
                ""
            }
        )?;
        writeln!(
            f,
            "saturated (median of {} rounds): {} robots, {:.0} samples/s ({} samples in {:.2} s), {} sequence gaps, daemon CPU {:.0}% of a core, processing p50 {} ns p99 {} ns",
            r.daemon_rounds.len(),
            s.robots,
            s.samples_per_s,
            s.samples,
            s.seconds,
            s.lost,
            100.0 * s.daemon_cpu_share,
            s.processing_ns[0],
            s.processing_ns[1]
        )?;
        let rates = |v: &[throughput::Saturated]| {
            v.iter()
                .map(|s| format!("{:.0}", s.samples_per_s))
                .collect::<Vec<_>>()
                .join(", ")
        };
        writeln!(
            f,
            "baseline, raw iceoryx2 relay in the same rounds: {} samples/s; daemon: {}; ratio daemon / baseline (median): {:.2}",
            rates(&r.baseline_rounds),
            rates(&r.daemon_rounds),
            r.ratio_to_baseline
        )?;
        writeln!(
            f,
            "lost over all daemon rounds: {}; robots left with a raised fault: {} of {}",
            r.daemon_rounds.iter().map(|s| s.lost).sum::<u64>(),
            s.raised_robots,
            s.robots
        )?;
        if let Some(n) = &r.nominal {
            writeln!(
                f,
                "nominal: {} robots at {} Hz for {:.1} s: daemon CPU {:.2}% of a core ({:.0} ns per sample), {} samples, {} gaps",
                n.robots,
                n.rate_hz,
                n.seconds,
                100.0 * n.daemon_cpu_share,
                n.cpu_ns_per_sample,
                n.samples,
                n.lost
            )?;
        }
        Ok(())
    }
}

impl fmt::Display for RecordBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = self;
        writeln!(
            f,
            "bench record: {} robots at {} Hz for {} s on {}",
            r.robots, r.rate_hz, r.seconds, r.machine
        )?;
        writeln!(
            f,
            "  samples: sent {}, recorded {}, lost {}; recorder CPU {:.2}% of one core (target: under {:.0}%){}",
            r.sent,
            r.recorded,
            r.lost,
            100.0 * r.recorder_cpu_share,
            100.0 * record::TARGET_CPU_SHARE,
            if r.target_met { "" } else { "  NOT MET" }
        )?;
        writeln!(
            f,
            "  file: {} bytes, {:.0} bytes per sample",
            r.bytes, r.bytes_per_sample
        )?;
        Ok(())
    }
}
