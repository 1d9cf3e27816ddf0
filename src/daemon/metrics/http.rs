//! The metrics endpoint's HTTP side: the few lines a `GET /metrics` needs. Each connection is
//! served on its own thread, so that one client cannot hold up another's scrape; a client must
//! send its request head within [`Deadlines::head`] and take the answer within
//! [`Deadlines::whole`]; one peer (the local user owning the client's socket, see [`peer`])
//! holds at most `MAX_PER_PEER` connections and all together `MAX_CONNECTIONS`: beyond
//! either a client is answered 503 at once and closed. So slow or idle connections from one
//! user cannot starve another's scrapes.

use std::collections::HashMap;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::peer::{self, Peer};
use super::{MetricsBoard, MetricsError};

/// How long a client has for its request and for the answer.
#[derive(Debug, Clone, Copy)]
pub struct Deadlines {
    /// From the connection to the end of the request head (Prometheus sends it at once).
    pub head: Duration,
    /// From the connection to the answer taken. Prometheus' default scrape timeout is 10 s.
    pub whole: Duration,
}

impl Default for Deadlines {
    fn default() -> Self {
        Deadlines {
            head: Duration::from_millis(500),
            whole: Duration::from_secs(2),
        }
    }
}

/// Connections served at once, all peers together.
pub(crate) const MAX_CONNECTIONS: usize = 32;

/// Connections one peer may hold at once.
pub(crate) const MAX_PER_PEER: usize = 4;

/// A refused client is logged at most this often.
const WARN_EVERY: Duration = Duration::from_secs(60);

/// The connections held, by peer.
#[derive(Default)]
struct Slots {
    by_peer: HashMap<Peer, usize>,
    total: usize,
    refused: u64,
    warned_at: Option<Instant>,
}

/// A connection's place, given back when it ends.
struct Slot {
    slots: Arc<Mutex<Slots>>,
    peer: Peer,
}

impl Drop for Slot {
    fn drop(&mut self) {
        let mut s = self.slots.lock().unwrap_or_else(|p| p.into_inner());
        s.total -= 1;
        if let Some(n) = s.by_peer.get_mut(&self.peer) {
            *n -= 1;
            if *n == 0 {
                s.by_peer.remove(&self.peer);
            }
        }
    }
}

/// Takes a place for `peer`, or says why not (logged at most every [`WARN_EVERY`]).
fn take(slots: &Arc<Mutex<Slots>>, peer: Peer) -> Option<Slot> {
    let mut s = slots.lock().unwrap_or_else(|p| p.into_inner());
    let held = s.by_peer.get(&peer).copied().unwrap_or(0);
    if held < MAX_PER_PEER && s.total < MAX_CONNECTIONS {
        s.total += 1;
        *s.by_peer.entry(peer).or_insert(0) += 1;
        return Some(Slot {
            slots: slots.clone(),
            peer,
        });
    }
    s.refused += 1;
    if s.warned_at.is_none_or(|t| t.elapsed() >= WARN_EVERY) {
        s.warned_at = Some(Instant::now());
        tracing::warn!(
            %peer,
            held,
            total = s.total,
            refused = s.refused,
            "metrics: a connection refused (503): {} per peer, {} in all",
            MAX_PER_PEER,
            MAX_CONNECTIONS
        );
    }
    None
}

/// Serves `GET /metrics` on `addr` from a thread (see the module). Returns the bound address.
pub fn serve(
    addr: SocketAddr,
    board: Arc<MetricsBoard>,
    deadlines: Deadlines,
) -> Result<SocketAddr, MetricsError> {
    let serve_err = |source| MetricsError::Serve {
        address: addr,
        source,
    };
    let listener = TcpListener::bind(addr).map_err(serve_err)?;
    let local = listener.local_addr().map_err(serve_err)?;
    let slots = Arc::new(Mutex::new(Slots::default()));
    std::thread::Builder::new()
        .name("jointwatch-metrics".into())
        .spawn(move || {
            for conn in listener.incoming() {
                let Ok(mut c) = conn else { continue };
                let started = Instant::now();
                let who = c.peer_addr().map_or(Peer::Address(local.ip()), |client| {
                    peer::of(client, local)
                });
                let Some(slot) = take(&slots, who) else {
                    let _ = c.set_nonblocking(true);
                    let _ = c.write_all(b"HTTP/1.0 503 Service Unavailable\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
                    continue;
                };
                let board = board.clone();
                let spawned = std::thread::Builder::new()
                    .name("jointwatch-metrics-conn".into())
                    .spawn(move || {
                        answer(&mut c, &board, started, deadlines);
                        drop(slot);
                    });
                if spawned.is_err() {
                    tracing::warn!("metrics: cannot start a thread for a connection");
                }
            }
        })
        .map_err(serve_err)?;
    Ok(local)
}

/// Reads one request head (up to its blank line, at most 4 KiB) and answers it, within the
/// deadlines from `started`.
fn answer(c: &mut TcpStream, board: &Arc<MetricsBoard>, started: Instant, d: Deadlines) {
    let mut buf = [0u8; 4096];
    let mut n = 0;
    while n < buf.len() && !buf[..n].windows(4).any(|w| w == b"\r\n\r\n") {
        let left = d.head.saturating_sub(started.elapsed());
        if left.is_zero() || c.set_read_timeout(Some(left)).is_err() {
            return;
        }
        match c.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            // Too slow, or gone: closed unanswered.
            Err(_) => return,
        }
    }
    let req = String::from_utf8_lossy(&buf[..n]);
    let (status, body) = if req.starts_with("GET /metrics") {
        ("200 OK", board.render())
    } else {
        ("404 Not Found", "try /metrics\n".to_string())
    };
    let left = d.whole.saturating_sub(started.elapsed());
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
    use crate::metrics::{RobotGauges, parse_loopback};
    use std::sync::atomic::Ordering;

    fn board() -> Arc<MetricsBoard> {
        let board = Arc::new(MetricsBoard {
            robots: vec![RobotGauges {
                name: "r1".into(),
                ..Default::default()
            }],
        });
        board.robots[0].samples.store(42, Ordering::Relaxed);
        board
    }

    fn scrape(addr: SocketAddr) -> String {
        let mut c = TcpStream::connect(addr).unwrap();
        c.write_all(b"GET /metrics HTTP/1.0\r\n\r\n").unwrap();
        let mut out = String::new();
        c.read_to_string(&mut out).unwrap();
        out
    }

    #[test]
    fn serves_prometheus_text_beside_idle_clients() {
        // Long deadlines, so that the idle clients below are still held when the scrape is
        // answered: served one after another, the scrape would wait for all of them.
        let long = Deadlines {
            head: Duration::from_secs(120),
            whole: Duration::from_secs(120),
        };
        let addr = serve(parse_loopback("127.0.0.1:0").unwrap(), board(), long).unwrap();
        let idle: Vec<TcpStream> = (0..MAX_PER_PEER - 1)
            .map(|i| {
                let mut c = TcpStream::connect(addr).unwrap();
                c.write_all(&b"GET /met"[..i]).unwrap();
                c
            })
            .collect();
        let out = scrape(addr);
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
    }

    #[test]
    fn one_peer_holds_at_most_its_share_and_a_slow_head_is_closed() {
        let long = Deadlines {
            head: Duration::from_secs(120),
            whole: Duration::from_secs(120),
        };
        let addr = serve(parse_loopback("127.0.0.1:0").unwrap(), board(), long).unwrap();
        // This process's user holds its share: one more is told 503 at once.
        let held: Vec<TcpStream> = (0..MAX_PER_PEER)
            .map(|_| {
                let mut c = TcpStream::connect(addr).unwrap();
                c.write_all(b"G").unwrap();
                c
            })
            .collect();
        // (The accept thread takes them in order: the last held one is counted before the
        // next is looked at.)
        // (It sends nothing: a request left unread could turn the close into a reset.)
        let mut out = String::new();
        TcpStream::connect(addr)
            .unwrap()
            .read_to_string(&mut out)
            .unwrap();
        assert!(out.starts_with("HTTP/1.0 503"), "{out}");
        drop(held);
        // A client that sends no head within the head deadline is closed unanswered.
        let short = Deadlines {
            head: Duration::from_millis(50),
            whole: Duration::from_secs(120),
        };
        let addr = serve(parse_loopback("127.0.0.1:0").unwrap(), board(), short).unwrap();
        let mut slow = TcpStream::connect(addr).unwrap();
        slow.write_all(b"GET /met").unwrap();
        let mut out = Vec::new();
        slow.read_to_end(&mut out).unwrap();
        assert!(out.is_empty(), "{}", String::from_utf8_lossy(&out));
    }
}
