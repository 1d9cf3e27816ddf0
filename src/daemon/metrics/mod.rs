//! An optional Prometheus endpoint on a loopback address: a thread serving `/metrics` from
//! atomics the processing loop updates with each status heartbeat (never per sample). The
//! exposition is prometheus-client's (OpenMetrics text); the HTTP side, with its limits per
//! peer and its deadlines, is [`http`].

pub mod http;
pub mod peer;

pub use http::{Deadlines, serve};

use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric};
use prometheus_client::metrics::MetricType;
use prometheus_client::metrics::counter::ConstCounter;
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::registry::Registry;

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// Figures of one robot, as last published.
#[derive(Debug, Default)]
pub struct RobotGauges {
    /// Robot name.
    pub name: String,
    /// Samples received.
    pub samples: AtomicU64,
    /// Samples rejected.
    pub rejected: AtomicU64,
    /// Samples lost.
    pub lost: AtomicU64,
    /// Events published.
    pub events: AtomicU64,
    /// Producer restarts seen.
    pub restarts: AtomicU64,
    /// Processing time p50, p99, max (ns).
    pub processing_ns: [AtomicU64; 3],
    /// Raised joint (0 none).
    pub raised_joint: AtomicU64,
    /// 1 while the producer is stale.
    pub stale: AtomicU64,
    /// Each joint's estimated offset from its commissioned zero and its standard error, deg,
    /// as `f64` bits (NaN until known).
    pub joint_offset_deg: [AtomicU64; 6],
    /// See `joint_offset_deg`.
    pub joint_offset_se_deg: [AtomicU64; 6],
}

/// All robots' gauges.
#[derive(Debug, Default)]
pub struct MetricsBoard {
    /// One entry per robot, in configuration order.
    pub robots: Vec<RobotGauges>,
}

impl MetricsBoard {
    /// The OpenMetrics text exposition of the board (prometheus-client's encoder), ending in
    /// `# EOF`.
    pub(crate) fn render(self: &Arc<Self>) -> String {
        let mut registry = Registry::default();
        registry.register_collector(Box::new(BoardCollector(self.clone())));
        let mut s = String::new();
        // Writing to a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut s, &registry);
        s
    }
}

/// Reads the board's atomics on each scrape.
#[derive(Debug)]
struct BoardCollector(Arc<MetricsBoard>);

impl Collector for BoardCollector {
    // Long (95 lines): the metric families as data tables (counters, gauges, processing, offsets),
    // each encoded by a short loop over the robots, in exposition order
    fn encode(&self, mut encoder: DescriptorEncoder) -> std::fmt::Result {
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        type Pick = fn(&RobotGauges) -> &AtomicU64;
        let counters: [(&str, &str, Pick); 5] = [
            ("jointwatch_samples", "Pose samples received.", |r| {
                &r.samples
            }),
            (
                "jointwatch_rejected",
                "Pose samples rejected as invalid.",
                |r| &r.rejected,
            ),
            (
                "jointwatch_lost",
                "Pose samples lost (gaps in sequence numbers).",
                |r| &r.lost,
            ),
            ("jointwatch_events", "Fault events published.", |r| {
                &r.events
            }),
            (
                "jointwatch_producer_restarts",
                "Producer restarts seen.",
                |r| &r.restarts,
            ),
        ];
        for (name, help, pick) in counters {
            let mut family = encoder.encode_descriptor(name, help, None, MetricType::Counter)?;
            for r in &self.0.robots {
                let labels = [("robot", r.name.as_str())];
                ConstCounter::new(load(pick(r))).encode(family.encode_family(&labels)?)?;
            }
        }
        let gauges: [(&str, &str, Pick); 2] = [
            (
                "jointwatch_raised_joint",
                "Joint of the raised fault, 0 for none.",
                |r| &r.raised_joint,
            ),
            ("jointwatch_stale", "1 while the producer is silent.", |r| {
                &r.stale
            }),
        ];
        for (name, help, pick) in gauges {
            let mut family = encoder.encode_descriptor(name, help, None, MetricType::Gauge)?;
            for r in &self.0.robots {
                let labels = [("robot", r.name.as_str())];
                ConstGauge::new(load(pick(r)) as i64).encode(family.encode_family(&labels)?)?;
            }
        }
        let mut family = encoder.encode_descriptor(
            "jointwatch_processing_seconds",
            "Per-sample processing time since start, at the quantile (1: the longest).",
            None,
            MetricType::Gauge,
        )?;
        for r in &self.0.robots {
            for (q, a) in ["0.5", "0.99", "1"].iter().zip(&r.processing_ns) {
                let labels = [("robot", r.name.as_str()), ("quantile", q)];
                ConstGauge::new(load(a) as f64 * 1e-9).encode(family.encode_family(&labels)?)?;
            }
        }
        let health: [(&str, &str, bool); 2] = [
            (
                "jointwatch_joint_offset_degrees",
                "Each joint's estimated offset from its commissioned zero, the six estimated together over about a minute (absent until known).",
                false,
            ),
            (
                "jointwatch_joint_offset_stderr_degrees",
                "The standard error of jointwatch_joint_offset_degrees.",
                true,
            ),
        ];
        for (name, help, se) in health {
            let mut family = encoder.encode_descriptor(name, help, None, MetricType::Gauge)?;
            for r in &self.0.robots {
                for j in 0..6 {
                    let (x, e) = (
                        load(&r.joint_offset_deg[j]),
                        load(&r.joint_offset_se_deg[j]),
                    );
                    let (x, e) = (f64::from_bits(x), f64::from_bits(e));
                    // Known once the heartbeat has filled a standard error (never 0 when known).
                    if x.is_finite() && e.is_finite() && e > 0.0 {
                        let joint = (j + 1).to_string();
                        let labels = [("robot", r.name.as_str()), ("joint", joint.as_str())];
                        ConstGauge::new(if se { e } else { x })
                            .encode(family.encode_family(&labels)?)?;
                    }
                }
            }
        }
        Ok(())
    }
}

/// Why the metrics endpoint cannot be served.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    /// The address does not parse.
    #[error("'{address}' is not an address:port ({source})")]
    NotAnAddress {
        /// As given.
        address: String,
        /// The parser's reason.
        source: std::net::AddrParseError,
    },
    /// The address is not a loopback one.
    #[error("'{address}' is not a loopback address; the metrics endpoint is only served locally")]
    NotLoopback {
        /// As given.
        address: String,
    },
    /// It cannot be bound or served.
    #[error("metrics on {address}: {source}")]
    Serve {
        address: SocketAddr,
        /// The system's reason.
        source: std::io::Error,
    },
}

/// Parses and checks a metrics address: it must be a loopback address.
pub(crate) fn parse_loopback(addr: &str) -> Result<SocketAddr, MetricsError> {
    let a: SocketAddr = addr.parse().map_err(|source| MetricsError::NotAnAddress {
        address: addr.into(),
        source,
    })?;
    if !a.ip().is_loopback() {
        return Err(MetricsError::NotLoopback {
            address: addr.into(),
        });
    }
    Ok(a)
}
