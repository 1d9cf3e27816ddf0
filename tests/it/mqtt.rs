//! `jointwatch bridge mqtt` against a real broker: Debian's `mosquitto`, started by each test on
//! a free loopback port, and what arrives read by an independent client, `mosquitto_sub`.
//! A fault raised and cleared arrives in order, the last will fires on kill -9, a broker
//! restart loses nothing within the buffer and names what it dropped beyond it, and a broker
//! that is not there, refuses the login or cannot be trusted is an error that names it.
//! Without mosquitto these tests say so and pass only when `JOINTWATCH_REQUIRE_THIRD_PARTY` is
//! unset (CI installs it and sets it).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crossbeam::channel::{Receiver, unbounded};
use iceoryx2::prelude::*;
use jointwatch_ipc::{EventKind, FaultEvent, RobotName, services};
use jointwatch_util::child::ChildGuard;
use serde_json::Value;

use crate::cli::TempDir;
use crate::live::free_tcp;
use crate::pipeline::{Cell, assert_consecutive_event_seqs};

/// The broker and its command-line client, or None (test skipped) where they are missing.
fn mosquitto() -> Option<PathBuf> {
    let found = ["/usr/sbin/mosquitto", "/usr/bin/mosquitto"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.exists());
    let sub = Command::new("mosquitto_sub").arg("--help").output().is_ok();
    if let (Some(m), true) = (&found, sub) {
        return Some(m.clone());
    }
    assert!(
        std::env::var_os("JOINTWATCH_REQUIRE_THIRD_PARTY").is_none(),
        "mosquitto or mosquitto_sub is missing: apt-get install mosquitto mosquitto-clients"
    );
    eprintln!("SKIPPED: no mosquitto broker (apt-get install mosquitto mosquitto-clients)");
    None
}

/// Lines of a child's pipe, on a channel.
fn lines_of(pipe: impl std::io::Read + Send + 'static) -> Receiver<String> {
    let (tx, rx) = unbounded();
    std::thread::spawn(move || {
        for l in BufReader::new(pipe).lines().map_while(Result::ok) {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    rx
}

/// Waits for a line containing `what`; panics with what came instead.
fn wait_for(rx: &Receiver<String>, what: &str, seen: &mut Vec<String>) -> String {
    let end = Instant::now() + Duration::from_secs(60);
    while let Ok(l) = rx.recv_deadline(end) {
        seen.push(l.clone());
        if l.contains(what) {
            return l;
        }
    }
    panic!(
        "no line with {what:?} within 60 s; got:\n{}",
        seen.join("\n")
    );
}

/// A mosquitto on a loopback port of its own, its files in a temporary directory.
struct Broker {
    bin: PathBuf,
    conf: PathBuf,
    port: u16,
    child: Option<ChildGuard>,
}

impl Broker {
    /// Starts a broker with `extra` configuration lines (TLS, passwords) after the listener.
    fn start(bin: &Path, dir: &Path, extra: &str) -> Broker {
        let port = free_tcp();
        let conf = dir.join("mosquitto.conf");
        std::fs::write(
            &conf,
            format!(
                "listener {port} 127.0.0.1\nuser root\npersistence true\npersistence_location {}/\n{extra}\n",
                dir.display()
            ),
        )
        .unwrap();
        let mut b = Broker {
            bin: bin.into(),
            conf,
            port,
            child: None,
        };
        b.restart();
        b
    }

    /// (Re)starts it on the same port and persistence, and waits until it accepts.
    fn restart(&mut self) {
        let mut c = Command::new(&self.bin);
        c.arg("-c")
            .arg(&self.conf)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        self.child = Some(ChildGuard::spawn("mosquitto", &mut c).expect("mosquitto starts"));
        let end = Instant::now() + Duration::from_secs(30);
        while std::net::TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            if let Some(s) = self.child.as_mut().unwrap().try_status() {
                panic!("mosquitto exited at start: {s}");
            }
            assert!(
                Instant::now() < end,
                "mosquitto does not accept within 30 s"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Stops it cleanly (SIGTERM: it saves its persistent sessions) and waits for the exit.
    fn stop(&mut self) {
        if let Some(mut c) = self.child.take() {
            c.signal(libc::SIGTERM);
            assert!(
                c.wait_timeout(Duration::from_secs(10)).is_some(),
                "mosquitto did not stop"
            );
        }
    }

    fn url(&self, scheme: &str) -> String {
        format!("{scheme}://127.0.0.1:{}", self.port)
    }
}

/// `mosquitto_sub` on `jointwatch/#` with a persistent session (QoS 1: what is published while
/// it reconnects after a broker restart is kept for it), once its subscription is acknowledged.
fn subscriber(broker: &Broker, extra: &[&str]) -> (ChildGuard, Receiver<String>) {
    // Line-buffered: mosquitto_sub flushes the messages it prints, not its debug lines.
    let mut c = Command::new("stdbuf");
    c.args([
        "-oL",
        "mosquitto_sub",
        "-h",
        "127.0.0.1",
        "-p",
        &broker.port.to_string(),
    ])
    .args(["-t", "jointwatch/#", "-q", "1", "-v", "-d", "-c"])
    .args(["-i", &format!("jwt-sub-{}", broker.port)])
    .args(extra)
    .stdin(Stdio::null())
    .stdout(Stdio::piped())
    .stderr(Stdio::null());
    let mut g = ChildGuard::spawn("mosquitto_sub", &mut c).expect("mosquitto_sub starts");
    let rx = lines_of(g.child_mut().stdout.take().unwrap());
    wait_for(&rx, "received SUBACK", &mut Vec::new());
    (g, rx)
}

/// The bridge, its log lines on a channel.
fn bridge(cell: &Cell, args: &[&str]) -> (ChildGuard, Receiver<String>) {
    let mut full = vec!["bridge", "mqtt"];
    full.extend_from_slice(args);
    let mut c = cell.cmd(&full);
    c.env("JOINTWATCH_LOG", "warn,jointwatch=debug")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut g = ChildGuard::spawn("bridge", &mut c).unwrap();
    let rx = lines_of(g.child_mut().stderr.take().unwrap());
    (g, rx)
}

/// A message `mosquitto_sub -v` printed: topic and payload.
fn message(line: &str) -> Option<(String, String)> {
    if line.starts_with("Client ") {
        return None;
    }
    let (t, p) = line.split_once(' ')?;
    t.starts_with("jointwatch/").then(|| (t.into(), p.into()))
}

/// The event payloads on `topic` among `lines`.
fn events_on(lines: &[String], topic: &str) -> Vec<Value> {
    lines
        .iter()
        .filter_map(|l| message(l))
        .filter(|(t, _)| t == topic)
        .map(|(_, p)| serde_json::from_str(&p).unwrap())
        .collect()
}

#[test]
fn a_fault_raised_and_cleared_reaches_the_broker_in_order_and_the_will_fires_on_kill_9() {
    let Some(bin) = mosquitto() else { return };
    let dir = TempDir::new("mqtt_order");
    let broker = Broker::start(&bin, dir.0.as_path(), "allow_anonymous true");
    let (_sub, rx) = subscriber(&broker, &[]);
    let cell = Cell::new("mqtt_order");
    let daemon = cell.daemon("r1", &[]);
    let (mut bridge, _log) = bridge(
        &cell,
        &[
            "--broker",
            &broker.url("mqtt"),
            "--cell",
            "c7",
            "--robot",
            "r1",
        ],
    );
    let mut seen = Vec::new();
    wait_for(&rx, "jointwatch/c7/bridge online", &mut seen);
    let out = cell
        .cmd(&[
            "produce",
            "emulate",
            "--robot",
            "r1",
            "--duration",
            "5",
            "--fault",
            "joint=3,deg=0.5,at=1,until=3",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    wait_for(&rx, "\"kind\":\"session_ended\"", &mut seen);
    let events = events_on(&seen, "jointwatch/c7/r1/event");
    let kinds: Vec<&str> = events.iter().map(|e| e["kind"].as_str().unwrap()).collect();
    let at = |k: &str| {
        kinds
            .iter()
            .position(|x| *x == k)
            .unwrap_or_else(|| panic!("no {k} in {kinds:?}"))
    };
    assert!(
        at("raised") < at("cleared") && at("cleared") < at("session_ended"),
        "{kinds:?}"
    );
    let raised = &events[at("raised")];
    assert_eq!(raised["joint"], 3);
    assert!(
        (raised["offset_deg"].as_f64().unwrap() - 0.5).abs() < 0.05,
        "{raised}"
    );
    assert_eq!(raised["schema"], "jointwatch.mqtt.v1");
    assert_eq!(raised["cell"], "c7");
    assert_consecutive_event_seqs(&events);
    let statuses = events_on(&seen, "jointwatch/c7/r1/status");
    assert!(
        statuses
            .iter()
            .any(|s| s["state"] == "faulty" && s["joint"] == 3),
        "{statuses:?}"
    );
    assert!(statuses.iter().all(|s| s["daemon"] == "alive"));

    // The status is retained: a client that comes later gets the latest at once.
    let late = Command::new("mosquitto_sub")
        .args(["-h", "127.0.0.1", "-p", &broker.port.to_string()])
        .args(["-t", "jointwatch/c7/r1/status", "-C", "1", "-W", "10"])
        .output()
        .unwrap();
    let retained: Value = serde_json::from_slice(&late.stdout).expect("a retained status");
    assert_eq!(retained["robot"], "r1");

    // kill -9: no goodbye, so the broker publishes the last will.
    bridge.signal(libc::SIGKILL);
    bridge.wait_timeout(Duration::from_secs(10));
    wait_for(&rx, "jointwatch/c7/bridge offline", &mut seen);
    drop(daemon);
}

/// Plays the daemon for one robot: publishes fault events with chosen sequence numbers.
struct FakeDaemon {
    _node: Node<ipc::Service>,
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, FaultEvent, ()>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
}

impl FakeDaemon {
    fn new(cell: &Cell, robot: &str) -> Self {
        let node = cell.ipc().node::<ipc::Service>("fake-daemon").unwrap();
        let ch = services::fault(&node, &RobotName::new(robot).unwrap()).unwrap();
        FakeDaemon {
            publisher: ch.exclusive_publisher(&node, || "taken".into()).unwrap(),
            notifier: ch.notifier().unwrap(),
            _node: node,
        }
    }

    fn publish(&self, seq: u64, kind: EventKind, joint: u32) {
        let e = FaultEvent {
            robot_id: 0,
            kind: kind as u32,
            event_seq: seq,
            joint,
            second_opinion_joint: u32::MAX,
            offset_deg: f64::NAN,
            scores: [0.0; 7],
            trigger_seq: seq,
            trigger_sensor_time_ns: 0,
            trigger_publish_time_ns: 0,
            decision_time_ns: jointwatch_ipc::time::monotonic_ns(),
        };
        self.publisher.send_copy(e).unwrap();
        let _ = self.notifier.notify();
    }
}

#[test]
fn a_broker_restart_loses_nothing_within_the_buffer_and_names_what_it_dropped_beyond() {
    let Some(bin) = mosquitto() else { return };
    let dir = TempDir::new("mqtt_restart");
    let mut broker = Broker::start(&bin, dir.0.as_path(), "allow_anonymous true");
    let (_sub, rx) = subscriber(&broker, &[]);
    let cell = Cell::new("mqtt_restart");
    let daemon = FakeDaemon::new(&cell, "r1");
    let (_bridge, log) = bridge(
        &cell,
        &[
            "--broker",
            &broker.url("mqtt"),
            "--cell",
            "c1",
            "--robot",
            "r1",
            "--buffer",
            "4",
        ],
    );
    let mut seen = Vec::new();
    let mut logged = Vec::new();
    wait_for(&rx, "jointwatch/c1/bridge online", &mut seen);
    daemon.publish(0, EventKind::DaemonStarted, 0);
    wait_for(&rx, "\"event_seq\":0", &mut seen);

    // Away within the buffer: three events, all sent on return.
    broker.stop();
    wait_for(&log, "reconnecting", &mut logged);
    daemon.publish(1, EventKind::Raised, 2);
    daemon.publish(2, EventKind::Estimate, 2);
    daemon.publish(3, EventKind::Cleared, 2);
    wait_for(&log, "event #3 cleared taken", &mut logged);
    broker.restart();
    wait_for(&rx, "\"event_seq\":3", &mut seen);

    // Away beyond it: seven events into a buffer of four; the three oldest are dropped, said
    // so in the log and, on return, on the event topic ahead of the four kept.
    broker.stop();
    wait_for(&log, "reconnecting", &mut logged);
    for seq in 4..=10 {
        daemon.publish(seq, EventKind::Estimate, 2);
    }
    wait_for(&log, "event #10 estimate taken", &mut logged);
    assert!(
        logged
            .iter()
            .any(|l| l.contains("dropped event #6 of robot r1 (3 dropped so far)")),
        "{logged:?}"
    );
    broker.restart();
    wait_for(&rx, "\"event_seq\":10", &mut seen);

    // As a consumer does: a repeat of an event already seen is QoS 1's at-least-once (here the
    // broker redelivering to its persistent subscriber what it had not seen acknowledged
    // before it stopped), told by its sequence number.
    let mut events = events_on(&seen, "jointwatch/c1/r1/event");
    let mut last_seq: Option<u64> = None;
    events.retain(|e| match e["event_seq"].as_u64() {
        Some(s) if last_seq.is_some_and(|l| s <= l) => false,
        Some(s) => {
            last_seq = Some(s);
            true
        }
        None => true,
    });
    let got: Vec<String> = events
        .iter()
        .map(|e| match e["kind"].as_str().unwrap() {
            "bridge_dropped" => format!(
                "dropped {}..{} ({})",
                e["first_event_seq"], e["last_event_seq"], e["count"]
            ),
            k => format!("{} {k}", e["event_seq"]),
        })
        .collect();
    assert_eq!(
        got,
        [
            "0 daemon_started",
            "1 raised",
            "2 estimate",
            "3 cleared",
            "dropped 4..6 (3)",
            "7 estimate",
            "8 estimate",
            "9 estimate",
            "10 estimate",
        ],
        "{seen:?}"
    );
}

/// A CA and a server certificate for 127.0.0.1 (openssl), and a password file
/// (mosquitto_passwd) with user `cell` / `s3cret`.
fn tls_and_password(dir: &Path) -> String {
    let run = |args: &[&str]| {
        let out = Command::new(args[0])
            .args(&args[1..])
            .current_dir(dir)
            .output()
            .unwrap_or_else(|e| panic!("{}: {e}", args[0]));
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    run(&[
        "openssl",
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=jointwatch test CA",
        "-addext",
        "basicConstraints=critical,CA:TRUE",
        "-addext",
        "keyUsage=keyCertSign,cRLSign",
    ]);
    run(&[
        "openssl",
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "server.key",
        "-out",
        "server.csr",
        "-subj",
        "/CN=localhost",
    ]);
    std::fs::write(
        dir.join("ext.cnf"),
        "subjectAltName=IP:127.0.0.1,DNS:localhost\nbasicConstraints=CA:FALSE\nkeyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth\n",
    )
    .unwrap();
    run(&[
        "openssl",
        "x509",
        "-req",
        "-in",
        "server.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        "server.pem",
        "-days",
        "2",
        "-extfile",
        "ext.cnf",
    ]);
    run(&["mosquitto_passwd", "-c", "-b", "passwd", "cell", "s3cret"]);
    let d = dir.display();
    format!(
        "cafile {d}/ca.pem\ncertfile {d}/server.pem\nkeyfile {d}/server.key\nallow_anonymous false\npassword_file {d}/passwd"
    )
}

#[test]
fn a_broker_not_there_refusing_the_login_or_untrusted_is_an_error_naming_it() {
    let Some(bin) = mosquitto() else { return };
    let cell = Cell::new("mqtt_errors");
    let fails = |args: &[&str], want: &[&str]| {
        let mut full = vec!["bridge", "mqtt", "--cell", "c1", "--robot", "r1"];
        full.extend_from_slice(args);
        let out = cell.cmd(&full).stderr(Stdio::piped()).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        for w in want {
            assert!(err.contains(w), "{args:?}: wanted {w:?} in: {err}");
        }
        assert!(!err.contains("panicked"), "{err}");
    };
    let nobody = format!("mqtt://127.0.0.1:{}", free_tcp());
    fails(&["--broker", &nobody], &[&nobody, "cannot reach it"]);
    fails(
        &["--broker", "http://broker"],
        &["broker URL 'http://broker'", "unknown scheme"],
    );
    fails(
        &["--broker", "mqtt://u:p@broker"],
        &["credentials do not go in the URL"],
    );

    let dir = TempDir::new("mqtt_tls");
    let extra = tls_and_password(dir.0.as_path());
    let broker = Broker::start(&bin, dir.0.as_path(), &extra);
    let url = broker.url("mqtts");
    let ca = dir.0.as_path().join("ca.pem").display().to_string();
    let pw = dir.0.as_path().join("pw");
    std::fs::write(&pw, "wrong\n").unwrap();
    let pw = pw.display().to_string();
    fails(
        &[
            "--broker",
            &url,
            "--ca-file",
            &ca,
            "--username",
            "cell",
            "--password-file",
            &pw,
        ],
        &[&url, "refused the login"],
    );
    fails(
        &[
            "--broker",
            &url,
            "--username",
            "cell",
            "--password",
            "s3cret",
        ],
        &[&url, "TLS"],
    );
    fails(
        &["--broker", &broker.url("mqtt"), "--ca-file", &ca],
        &["needs an mqtts:// URL"],
    );

    // The right CA and password: the bridge is online, as an independent client sees it.
    let (_sub, rx) = subscriber(&broker, &["--cafile", &ca, "-u", "cell", "-P", "s3cret"]);
    std::fs::write(dir.0.as_path().join("pw"), "s3cret\n").unwrap();
    let (_bridge, _log) = bridge(
        &cell,
        &[
            "--broker",
            &url,
            "--cell",
            "c1",
            "--robot",
            "r1",
            "--ca-file",
            &ca,
            "--username",
            "cell",
            "--password-file",
            &pw,
        ],
    );
    wait_for(&rx, "jointwatch/c1/bridge online", &mut Vec::new());
}

/// A broker whose certificate is self-signed with CA:TRUE (what `openssl req -x509` makes by
/// default), given as its own CA: rustls refuses a CA certificate as the server's, and the
/// error says so and what to make instead. The TLS server is OpenSSL's `s_server`.
#[test]
fn a_self_signed_ca_certificate_as_the_brokers_own_is_refused_with_the_remedy() {
    let dir = TempDir::new("mqtt_ca_true");
    let made = Command::new("openssl")
        .args(["req", "-x509", "-newkey", "rsa:2048", "-nodes"])
        .args(["-keyout", "key.pem", "-out", "cert.pem", "-days", "2"])
        .args([
            "-subj",
            "/CN=127.0.0.1",
            "-addext",
            "subjectAltName=IP:127.0.0.1",
        ])
        .current_dir(&dir.0)
        .output()
        .expect("openssl runs");
    assert!(made.status.success());
    let port = free_tcp().to_string();
    let mut server = Command::new("openssl");
    server
        .args([
            "s_server", "-accept", &port, "-cert", "cert.pem", "-key", "key.pem",
        ])
        .current_dir(&dir.0)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    let mut server = ChildGuard::spawn("openssl s_server", &mut server).unwrap();
    let mut out = BufReader::new(server.child_mut().stdout.take().unwrap()).lines();
    while !out
        .next()
        .expect("s_server starts")
        .unwrap()
        .contains("ACCEPT")
    {}
    std::thread::spawn(move || out.for_each(drop));
    let cell = Cell::new("mqtt_ca_true");
    let url = format!("mqtts://127.0.0.1:{port}");
    let ca = dir.file("cert.pem");
    let err = cell.fails(&[
        "bridge",
        "mqtt",
        "--cell",
        "c1",
        "--robot",
        "r1",
        "--broker",
        &url,
        "--ca-file",
        &ca,
    ]);
    assert!(
        err.contains(&url) && err.contains("CaUsedAsEndEntity") && err.contains("CA:FALSE"),
        "{err}"
    );
}

#[test]
fn the_mqtt_bench_times_every_event_through_the_broker_beside_iceoryx2() {
    if mosquitto().is_none() {
        return;
    }
    let r = crate::bench::report_allowing_a_missed_target(&[
        "bench",
        "mqtt",
        "--robots",
        "2",
        "--seconds",
        "5",
        "--json",
    ]);
    let ipc = r["events_ipc"].as_u64().unwrap();
    assert!(
        ipc >= 6,
        "two robots, two faults each, raised and cleared: {r}"
    );
    assert_eq!(r["events_mqtt"].as_u64().unwrap(), ipc, "{r}");
    assert_eq!(r["events_missing"], 0, "{r}");
    assert_eq!(r["mqtt_latency_ns"]["count"].as_u64().unwrap(), ipc, "{r}");
    for phase in ["daemon_alone", "daemon_bridged"] {
        assert_eq!(r[phase]["samples_in"], 2 * 5 * 250, "{phase}: {r}");
        assert_eq!(r[phase]["lost"], 0, "{phase}: {r}");
    }
}

#[test]
fn the_mqtt_section_of_the_daemon_configuration_is_checked_and_read() {
    let dir = TempDir::new("mqtt_config");
    let file = dir.file("jointwatch.toml");
    let write = |mqtt: &str| {
        std::fs::write(&file, format!("[[robot]]\nname = \"r1\"\n[mqtt]\n{mqtt}\n")).unwrap()
    };
    let check = |want: &[&str]| {
        let out = crate::cli::jw(&["config", "check", &file], "");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        for w in want {
            assert!(err.contains(w), "wanted {w:?} in: {err}");
        }
    };
    write("broker = \"http://x\"\ncell = \"c1\"");
    check(&["mqtt.broker", "unknown scheme 'http'"]);
    write("broker = \"mqtt://x\"\ncell = \"a/b\"");
    check(&["line 5: mqtt.cell", "cannot be an MQTT topic level"]);
    write("broker = \"mqtt://x\"\ncell = \"c1\"\nbufer = 3");
    check(&["unknown field `bufer`"]);
    // The bridge takes broker, cell and robots from the file.
    let nobody = format!("mqtt://127.0.0.1:{}", free_tcp());
    write(&format!("broker = \"{nobody}\"\ncell = \"c1\""));
    let cell = Cell::new("mqtt_config");
    let err = cell.fails(&["bridge", "mqtt", "--config", &file]);
    assert!(
        err.contains(&nobody) && err.contains("cannot reach it"),
        "{err}"
    );
}
