//! `bench mqtt`: how long a fault event takes from the daemon's decision to a subscriber of
//! the plant's broker, through `jointwatch bridge mqtt`, at K robots x R Hz, and whether the
//! bridge costs the daemon anything.
//!
//! Two phases on the same load (K `produce emulate` processes, each with a fault switched on
//! and off every second): the first without the bridge, the second with it and a broker
//! subscriber in this process. In the second, this process also subscribes to the same events
//! on iceoryx2: the baseline the MQTT path is compared with. The daemon's own processing
//! percentiles of the two phases are compared too: the bridge must leave them as they were.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::{DomainConfig, RobotName, Status, services};
use serde::Serialize;

use super::{BenchError, Percentiles, child_err};
use jointwatch_cell::{Cell, CellChild};
use jointwatch_util::child::ChildGuard;

/// What to run.
#[derive(Debug, Clone)]
pub struct MqttBenchConfig {
    /// Robots, each with its own producer.
    pub robots: usize,
    /// Each producer's rate, Hz.
    pub rate_hz: f64,
    /// Length of each phase, s.
    pub seconds: f64,
    /// A broker to use; else a mosquitto started on a free loopback port.
    pub broker: Option<String>,
}

/// The daemon's processing in one phase (over its robots).
#[derive(Debug, Clone, Copy, Serialize, Default)]
pub struct DaemonFigures {
    /// Median of the robots' p50 processing time, ns.
    pub p50_ns: u64,
    /// Largest of the robots' p99, ns.
    pub p99_ns: u64,
    /// Samples received.
    pub samples_in: u64,
    /// Samples lost.
    pub lost: u64,
    /// Events published.
    pub events_out: u64,
}

/// The version of [`MqttBenchReport`]'s fields (`docs/events.md`): within one, fields may be
/// added, never removed or retyped.
pub const MQTT_BENCH_REPORT_SCHEMA: &str = "jointwatch.bench-mqtt.v1";

/// What the bench found.
#[derive(Debug, Clone, Serialize)]
pub struct MqttBenchReport {
    /// [`MQTT_BENCH_REPORT_SCHEMA`].
    pub schema: &'static str,
    /// CPU, cores, kernel.
    pub machine: String,
    pub robots: usize,
    /// Rate per robot, Hz.
    pub rate_hz: f64,
    /// Length of each phase, s.
    pub seconds: f64,
    /// The broker used.
    pub broker: String,
    /// The daemon without the bridge.
    pub daemon_alone: DaemonFigures,
    /// The daemon with the bridge.
    pub daemon_bridged: DaemonFigures,
    /// p99 with the bridge over p99 without.
    pub daemon_p99_ratio: f64,
    /// Events this process received on iceoryx2 (second phase).
    pub events_ipc: u64,
    /// Events this process received from the broker (second phase).
    pub events_mqtt: u64,
    /// Events received on iceoryx2 that never came from the broker.
    pub events_missing: u64,
    /// Decision to iceoryx2 subscriber, ns (the baseline).
    pub ipc_latency_ns: Percentiles,
    /// Decision to broker subscriber, ns.
    pub mqtt_latency_ns: Percentiles,
    /// The bridge's CPU time over the second phase, share of one core.
    pub bridge_cpu_share: f64,
    /// Whether the target holds: MQTT p99 under 5 ms, nothing missing.
    pub target_met: bool,
}

/// The target: decision to broker subscriber, p99, ns.
pub const TARGET_P99_NS: u64 = 5_000_000;

fn producer_args(robot: &str, rate_hz: f64, seconds: f64, seed: usize) -> Vec<String> {
    let mut a: Vec<String> = [
        "produce",
        "emulate",
        "--robot",
        robot,
        "--program",
        "random",
        "--rate",
        &rate_hz.to_string(),
        "--seed",
        &(seed + 1).to_string(),
        "--duration",
        &seconds.to_string(),
        "--json",
    ]
    .iter()
    .map(ToString::to_string)
    .collect();
    // A fault on one joint for a second, every other second.
    let joint = seed % 6 + 1;
    let mut t = 1.0;
    while t + 1.0 < seconds {
        a.push("--fault".into());
        a.push(format!("joint={joint},deg=0.5,at={t},until={}", t + 1.0));
        t += 2.0;
    }
    a
}

/// A mosquitto of the bench's own, on a free loopback port.
struct OwnBroker {
    _child: ChildGuard,
    dir: PathBuf,
    url: String,
}

impl Drop for OwnBroker {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn own_broker() -> Result<OwnBroker, BenchError> {
    let bin = ["/usr/sbin/mosquitto", "/usr/bin/mosquitto"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.exists())
        .ok_or_else(|| {
            child_err(
                "mosquitto",
                "not installed (apt-get install mosquitto), and no --broker given",
            )
        })?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map_err(|e| child_err("mosquitto", e))?
        .port();
    let dir = std::env::temp_dir().join(format!("jwbench-mosquitto-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| child_err("mosquitto", e))?;
    let conf = dir.join("mosquitto.conf");
    std::fs::write(
        &conf,
        format!("listener {port} 127.0.0.1\nallow_anonymous true\nuser root\n"),
    )
    .map_err(|e| child_err("mosquitto", e))?;
    let mut cmd = std::process::Command::new(bin);
    cmd.arg("-c")
        .arg(&conf)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    let mut child =
        ChildGuard::spawn("mosquitto", &mut cmd).map_err(|e| child_err("mosquitto", e))?;
    let end = Instant::now() + Duration::from_secs(30);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        if let Some(s) = child.try_status() {
            return Err(child_err("mosquitto", format!("exited at start: {s}")));
        }
        if Instant::now() > end {
            return Err(child_err("mosquitto", "does not accept within 30 s"));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(OwnBroker {
        _child: child,
        dir,
        url: format!("mqtt://127.0.0.1:{port}"),
    })
}

/// Waits for a heartbeat of every robot.
fn wait_heartbeats(
    dom: &DomainConfig,
    names: &[String],
    daemon: &mut CellChild,
) -> Result<(), BenchError> {
    let node = dom.node::<ipc::Service>("jointwatch-bench-mqtt-status")?;
    let subs: Vec<Subscriber<ipc::Service, Status, ()>> = names
        .iter()
        .map(|r| services::status(&node, &RobotName::new(r)?)?.subscriber())
        .collect::<Result<_, jointwatch_ipc::IpcError>>()?;
    let mut heard = vec![false; names.len()];
    let end = Instant::now() + Duration::from_secs(60);
    while heard.iter().any(|h| !h) {
        daemon.check_alive()?;
        if Instant::now() > end {
            return Err(child_err(
                "daemon",
                "no heartbeat of every robot within 60 s",
            ));
        }
        for (s, h) in subs.iter().zip(heard.iter_mut()) {
            while let Ok(Some(_)) = s.receive() {
                *h = true;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

/// The daemon's figures from its summary.
fn figures(summary: &str) -> Result<DaemonFigures, BenchError> {
    let s = super::parse_daemon_summary(summary)?;
    let mut p50: Vec<u64> = s.robots.iter().map(|r| r.processing_ns[0]).collect();
    p50.sort_unstable();
    Ok(DaemonFigures {
        p50_ns: p50.get(p50.len() / 2).copied().unwrap_or(0),
        p99_ns: s
            .robots
            .iter()
            .map(|r| r.processing_ns[2])
            .max()
            .unwrap_or(0),
        samples_in: s.robots.iter().map(|r| r.counters.samples_in).sum(),
        lost: s.robots.iter().map(|r| r.counters.lost).sum(),
        events_out: s.robots.iter().map(|r| r.counters.events_out).sum(),
    })
}

/// Latencies seen by one subscriber: decision time to arrival, and the (robot, seq) seen.
#[derive(Default)]
struct Arrivals {
    hist: Option<Histogram<u64>>,
    seen: std::collections::HashSet<(String, u64)>,
}

impl Arrivals {
    fn record(&mut self, robot: &str, seq: u64, decision_ns: u64) {
        if self.seen.insert((robot.to_string(), seq)) {
            let h = self.hist.get_or_insert_with(super::histogram);
            h.saturating_record(monotonic_ns().saturating_sub(decision_ns).max(1));
        }
    }
}

/// The iceoryx2 baseline subscriber: a WaitSet over every robot's fault events.
fn ipc_subscriber(
    dom: DomainConfig,
    names: Vec<String>,
    out: Arc<Mutex<Arrivals>>,
    stop: Arc<AtomicBool>,
    ready: crossbeam::channel::Sender<()>,
) -> Result<(), BenchError> {
    let node = dom.node::<ipc::Service>("jointwatch-bench-mqtt-ipc")?;
    let mut ports = Vec::new();
    for r in &names {
        let ch = services::fault(&node, &RobotName::new(r)?)?;
        ports.push((ch.subscriber()?, ch.listener()?));
    }
    let ws = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| child_err("waitset", format!("{e:?}")))?;
    let guards = ports
        .iter()
        .map(|(_, l)| ws.attach_notification(l))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| child_err("waitset", format!("{e:?}")))?;
    let tick = ws
        .attach_interval(Duration::from_millis(50))
        .map_err(|e| child_err("waitset", format!("{e:?}")))?;
    let _ = ready.send(());
    while !stop.load(Ordering::Relaxed) {
        let _ = ws.wait_and_process_once(|id| {
            let ticked = id.has_event_from(&tick);
            let mut a = out.lock().unwrap_or_else(|p| p.into_inner());
            for (i, ((s, l), g)) in ports.iter().zip(&guards).enumerate() {
                if ticked || id.has_event_from(g) {
                    let _ = l.try_wait(|_| {});
                    while let Ok(Some(e)) = s.receive() {
                        a.record(&names[i], e.event_seq, e.decision_time_ns);
                    }
                }
            }
            CallbackProgression::Stop
        });
    }
    Ok(())
}

/// The broker subscriber: every robot's event topic of `cell`, and the bridge's presence.
fn mqtt_subscriber(
    url: &str,
    cell: &str,
    out: Arc<Mutex<Arrivals>>,
    online: crossbeam::channel::Sender<()>,
) -> Result<rumqttc::Client, BenchError> {
    let u = jointwatch_bridge::broker::BrokerUrl::parse(url).map_err(|e| child_err("broker", e))?;
    let mut o =
        rumqttc::MqttOptions::new(format!("jwbench-{}", std::process::id()), u.host, u.port);
    o.set_clean_session(true);
    let (client, mut conn) = rumqttc::Client::new(o, 64);
    let presence = jointwatch_bridge::schema::presence_topic(cell);
    client
        .subscribe(
            format!("jointwatch/{cell}/+/event"),
            rumqttc::QoS::AtLeastOnce,
        )
        .and_then(|_| client.subscribe(&presence, rumqttc::QoS::AtLeastOnce))
        .map_err(|e| child_err("broker subscriber", e))?;
    std::thread::spawn(move || {
        for ev in conn.iter() {
            let p = match ev {
                Ok(rumqttc::Event::Incoming(rumqttc::Packet::Publish(p))) => p,
                Ok(_) => continue,
                Err(_) => {
                    std::thread::sleep(Duration::from_millis(100));
                    continue;
                }
            };
            if p.topic == presence {
                if &p.payload[..] == jointwatch_bridge::schema::ONLINE.as_bytes() {
                    let _ = online.send(());
                }
                continue;
            }
            let Ok(m) =
                serde_json::from_slice::<jointwatch_bridge::schema::EventMessage>(&p.payload)
            else {
                continue;
            };
            out.lock().unwrap_or_else(|e| e.into_inner()).record(
                &m.robot,
                m.event.event_seq,
                m.event.decision_time_ns,
            );
        }
    });
    Ok(client)
}

/// The bridge of the second phase: its broker, cell, and the channel its `online` arrives on.
struct BridgeSide<'a> {
    url: &'a str,
    cell: &'a str,
    online: &'a crossbeam::channel::Receiver<()>,
}

/// One phase in `dom`: daemon and producers, with or without the bridge. Returns the daemon's
/// figures and, with the bridge, the bridge's CPU seconds.
fn phase(
    cfg: &MqttBenchConfig,
    dom: &Cell,
    bridge_to: Option<BridgeSide<'_>>,
    mut progress: impl FnMut(&str),
) -> Result<(DaemonFigures, f64), BenchError> {
    let names: Vec<String> = (0..cfg.robots).map(|i| format!("m{i}")).collect();
    // The bridge first: it hears the daemon's start too, as the iceoryx2 baseline does.
    let bridge = match bridge_to {
        Some(b) => {
            let mut a: Vec<String> = [
                "bridge", "mqtt", "--broker", b.url, "--cell", b.cell, "--json",
            ]
            .iter()
            .map(ToString::to_string)
            .collect();
            for r in &names {
                a.extend(["--robot".into(), r.clone()]);
            }
            let mut child = dom.spawn("bridge", &a)?;
            // Its subscribers are up once it says online.
            let end = Instant::now() + Duration::from_secs(30);
            while b.online.recv_timeout(Duration::from_millis(100)).is_err() {
                child.check_alive()?;
                if Instant::now() > end {
                    return Err(child_err("bridge", "not online within 30 s"));
                }
            }
            Some(child)
        }
        None => None,
    };
    let mut args: Vec<String> = vec!["daemon".into(), "--json".into()];
    for r in &names {
        args.extend(["--robot".into(), r.clone()]);
    }
    args.extend(["--stale-after-ms".into(), "5000".into()]);
    let mut daemon = dom.spawn("daemon", &args)?;
    wait_heartbeats(dom.domain(), &names, &mut daemon)?;
    progress(&format!(
        "{} robots at {} Hz for {} s, {}",
        cfg.robots,
        cfg.rate_hz,
        cfg.seconds,
        if bridge.is_some() {
            "with the bridge"
        } else {
            "without the bridge"
        }
    ));
    let cpu0 = bridge
        .as_ref()
        .and_then(|b| super::process_cpu_seconds(b.pid()));
    let producers = names
        .iter()
        .enumerate()
        .map(|(i, r)| {
            dom.spawn(
                &format!("producer {r}"),
                &producer_args(r, cfg.rate_hz, cfg.seconds, i),
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    for p in producers {
        p.finish(Duration::from_secs_f64(cfg.seconds + 60.0))?;
    }
    let cpu = match (&bridge, cpu0) {
        (Some(b), Some(c0)) => super::process_cpu_seconds(b.pid()).map_or(0.0, |c| c - c0),
        _ => 0.0,
    };
    // Events still on their way out.
    std::thread::sleep(Duration::from_millis(500));
    if let Some(b) = bridge {
        b.terminate(Duration::from_secs(10))?;
    }
    let f = figures(&daemon.terminate(Duration::from_secs(10))?)?;
    Ok((f, cpu))
}

/// A phase with this process's iceoryx2 subscriber to every robot's fault events (in both
/// phases, so that they differ only by the bridge): the daemon's figures, the bridge's CPU
/// seconds and what the subscriber saw.
fn observed_phase(
    exe: &Path,
    cfg: &MqttBenchConfig,
    tag: &str,
    side: Option<BridgeSide<'_>>,
    progress: impl FnMut(&str),
) -> Result<(DaemonFigures, f64, Arrivals), BenchError> {
    let dom = Cell::new(exe, "jwbench", tag);
    let names: Vec<String> = (0..cfg.robots).map(|i| format!("m{i}")).collect();
    let ipc = Arc::new(Mutex::new(Arrivals::default()));
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = crossbeam::channel::bounded(1);
    let ipc_thread = {
        let (ipc, stop, d) = (ipc.clone(), stop.clone(), dom.domain().clone());
        std::thread::spawn(move || ipc_subscriber(d, names, ipc, stop, ready_tx))
    };
    if ready_rx.recv_timeout(Duration::from_secs(30)).is_err() {
        stop.store(true, Ordering::Relaxed);
        return Err(match ipc_thread.join() {
            Ok(Err(e)) => e,
            _ => child_err("iceoryx2 subscriber", "not up within 30 s"),
        });
    }
    let result = phase(cfg, &dom, side, progress);
    stop.store(true, Ordering::Relaxed);
    let _ = ipc_thread.join();
    let seen = std::mem::take(&mut *ipc.lock().unwrap_or_else(|p| p.into_inner()));
    let (f, cpu) = result?;
    Ok((f, cpu, seen))
}

/// Runs both phases.
pub fn run(
    exe: &Path,
    cfg: &MqttBenchConfig,
    mut progress: impl FnMut(&str),
) -> Result<MqttBenchReport, BenchError> {
    let own = match &cfg.broker {
        Some(_) => None,
        None => Some(own_broker()?),
    };
    let url = cfg
        .broker
        .clone()
        .or(own.as_ref().map(|o| o.url.clone()))
        .unwrap_or_default();
    let cell = format!("bench{}", std::process::id());
    let mqtt = Arc::new(Mutex::new(Arrivals::default()));
    let (online_tx, online_rx) = crossbeam::channel::unbounded();
    let client = mqtt_subscriber(&url, &cell, mqtt.clone(), online_tx)?;
    let (alone, _, _) = observed_phase(exe, cfg, "mqtt_a", None, &mut progress)?;
    let side = BridgeSide {
        url: &url,
        cell: &cell,
        online: &online_rx,
    };
    let bridged = observed_phase(exe, cfg, "mqtt_b", Some(side), &mut progress);
    let _ = client.disconnect();
    let (bridged, cpu, ipc) = bridged?;

    let mqtt = mqtt.lock().unwrap_or_else(|p| p.into_inner());
    let pct = |a: &Arrivals| a.hist.as_ref().map(Percentiles::of).unwrap_or_default();
    let missing = ipc.seen.difference(&mqtt.seen).count() as u64;
    let mqtt_latency_ns = pct(&mqtt);
    Ok(MqttBenchReport {
        schema: MQTT_BENCH_REPORT_SCHEMA,
        machine: super::machine(),
        robots: cfg.robots,
        rate_hz: cfg.rate_hz,
        seconds: cfg.seconds,
        broker: if own.is_some() {
            format!("{url} (mosquitto started by the bench)")
        } else {
            url.clone()
        },
        daemon_alone: alone,
        daemon_bridged: bridged,
        daemon_p99_ratio: bridged.p99_ns as f64 / alone.p99_ns.max(1) as f64,
        events_ipc: ipc.seen.len() as u64,
        events_mqtt: mqtt.seen.len() as u64,
        events_missing: missing,
        ipc_latency_ns: pct(&ipc),
        bridge_cpu_share: cpu / cfg.seconds.max(1e-9),
        target_met: mqtt_latency_ns.count > 0
            && mqtt_latency_ns.p99 < TARGET_P99_NS
            && missing == 0,
        mqtt_latency_ns,
    })
}
