//! An optional Prometheus endpoint on a loopback address: a thread serving `/metrics` from
//! atomics the processing loop updates with each status heartbeat (never per sample). The
//! exposition is prometheus-client's (OpenMetrics text); the HTTP side is the few lines a
//! `GET /metrics` needs, each connection on its own thread with a deadline, so that an idle
//! client cannot hold up a scrape.

use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric};
use prometheus_client::metrics::MetricType;
use prometheus_client::metrics::counter::ConstCounter;
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::registry::Registry;

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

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
    pub fn render(self: &Arc<Self>) -> String {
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
        /// The address.
        address: SocketAddr,
        /// The system's reason.
        source: std::io::Error,
    },
}

/// Parses and checks a metrics address: it must be a loopback address.
pub fn parse_loopback(addr: &str) -> Result<SocketAddr, MetricsError> {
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

/// How long one connection may take to send its request and take the answer; a client that
/// is slower is dropped. Prometheus' default scrape timeout is 10 s.
pub const CONNECTION_DEADLINE: Duration = Duration::from_secs(2);

/// Connections served at once; more are answered 503 at once and closed.
pub const MAX_CONNECTIONS: usize = 16;

/// Serves `GET /metrics` on `addr` from a thread, each connection on its own thread with
/// `deadline` to send its request and take the answer, so that idle or slow clients cannot
/// hold up a scrape. Returns the bound address.
pub fn serve(
    addr: SocketAddr,
    board: Arc<MetricsBoard>,
    deadline: Duration,
) -> Result<SocketAddr, MetricsError> {
    let serve_err = |source| MetricsError::Serve {
        address: addr,
        source,
    };
    let listener = TcpListener::bind(addr).map_err(serve_err)?;
    let local = listener.local_addr().map_err(serve_err)?;
    let active = Arc::new(AtomicUsize::new(0));
    std::thread::Builder::new()
        .name("jointwatch-metrics".into())
        .spawn(move || {
            for conn in listener.incoming() {
                let Ok(mut c) = conn else { continue };
                if active.fetch_add(1, Ordering::AcqRel) >= MAX_CONNECTIONS {
                    active.fetch_sub(1, Ordering::AcqRel);
                    let _ = c.set_nonblocking(true);
                    let _ = c.write_all(b"HTTP/1.0 503 Service Unavailable\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
                    continue;
                }
                let (board, active) = (board.clone(), active.clone());
                let spawned = std::thread::Builder::new()
                    .name("jointwatch-metrics-conn".into())
                    .spawn(move || {
                        answer(&mut c, &board, deadline);
                        active.fetch_sub(1, Ordering::AcqRel);
                    });
                if spawned.is_err() {
                    tracing::warn!("metrics: cannot start a thread for a connection");
                }
            }
        })
        .map_err(serve_err)?;
    Ok(local)
}

/// Reads one request (up to its blank line, at most 4 KiB) and answers it, all within
/// `deadline`.
fn answer(c: &mut TcpStream, board: &Arc<MetricsBoard>, deadline: Duration) {
    let until = Instant::now() + deadline;
    let mut buf = [0u8; 4096];
    let mut n = 0;
    while n < buf.len() && !buf[..n].windows(4).any(|w| w == b"\r\n\r\n") {
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() || c.set_read_timeout(Some(left)).is_err() {
            return;
        }
        match c.read(&mut buf[n..]) {
            Ok(0) | Err(_) => break,
            Ok(k) => n += k,
        }
    }
    let req = String::from_utf8_lossy(&buf[..n]);
    let (status, body) = if req.starts_with("GET /metrics") {
        ("200 OK", board.render())
    } else {
        ("404 Not Found", "try /metrics\n".to_string())
    };
    let left = until.saturating_duration_since(Instant::now());
    if left.is_zero() || c.set_write_timeout(Some(left)).is_err() {
        return;
    }
    let _ = write!(
        c,
        "HTTP/1.0 {status}\r\nContent-Type: application/openmetrics-text; version=1.0.0; charset=utf-8\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serves_prometheus_text_on_loopback_only() {
        assert!(parse_loopback("0.0.0.0:9108").is_err());
        let board = Arc::new(MetricsBoard {
            robots: vec![RobotGauges {
                name: "r1".into(),
                ..Default::default()
            }],
        });
        board.robots[0].samples.store(42, Ordering::Relaxed);
        // A long deadline, so that the idle clients below are still held when the scrape is
        // answered: served one after another, the scrape would wait for all of them.
        let addr = serve(
            parse_loopback("127.0.0.1:0").unwrap(),
            board,
            Duration::from_secs(120),
        )
        .unwrap();
        let idle: Vec<TcpStream> = (0..6)
            .map(|i| {
                let mut c = TcpStream::connect(addr).unwrap();
                c.write_all(&b"GET /met"[..i]).unwrap();
                c
            })
            .collect();
        let mut c = TcpStream::connect(addr).unwrap();
        c.write_all(b"GET /metrics HTTP/1.0\r\n\r\n").unwrap();
        let mut out = String::new();
        c.read_to_string(&mut out).unwrap();
        assert!(out.starts_with("HTTP/1.0 200 OK"), "{out}");
        assert!(
            out.contains("jointwatch_samples_total{robot=\"r1\"} 42"),
            "{out}"
        );
        // OpenMetrics as prometheus-client writes it: typed families, the end marker.
        assert!(out.contains("# TYPE jointwatch_samples counter"), "{out}");
        assert!(
            out.contains("jointwatch_processing_seconds{robot=\"r1\",quantile=\"0.99\"} 0.0"),
            "{out}"
        );
        assert!(out.trim_end().ends_with("# EOF"), "{out}");
        for mut i in idle {
            i.set_nonblocking(true).unwrap();
            let e = i.read(&mut [0u8; 16]).unwrap_err();
            assert_eq!(
                e.kind(),
                std::io::ErrorKind::WouldBlock,
                "idle client still waiting"
            );
        }
        // Beyond MAX_CONNECTIONS held at once, a client is told 503 at once. A server of its
        // own: the idle clients above may still be on their way out of the first one's count.
        let addr = serve(
            parse_loopback("127.0.0.1:0").unwrap(),
            Arc::new(MetricsBoard::default()),
            Duration::from_secs(120),
        )
        .unwrap();
        let held: Vec<TcpStream> = (0..MAX_CONNECTIONS)
            .map(|_| TcpStream::connect(addr).unwrap())
            .collect();
        let mut out = String::new();
        let mut extra = TcpStream::connect(addr).unwrap();
        extra.read_to_string(&mut out).unwrap();
        assert!(out.starts_with("HTTP/1.0 503"), "{out}");
        drop(held);
    }
}
