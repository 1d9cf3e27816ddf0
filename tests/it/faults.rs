//! Fault injection on the running processes, as a deployment meets it: signals that are not a
//! request to end (SIGCONT, SIGSTOP and SIGCONT), against the one that is (SIGTERM). Each test
//! in its own iceoryx2 domain, its processes behind guards that kill them on drop.

use std::time::Duration;

use serde_json::Value;

use crate::pipeline::{Cell, wait_line};
use jointwatch_util::child::ChildGuard;

fn samples_in(v: &Value) -> u64 {
    v["samples_in"].as_u64().unwrap_or(0)
}

/// A stopped and continued process, or one that merely gets a SIGCONT (a debugger's attach,
/// `kill -CONT`), goes on: producer, daemon and watcher. Only SIGTERM ends each, with exit 0.
#[test]
fn only_a_termination_request_ends_producer_daemon_and_watcher() {
    let cell = Cell::new("signals");
    let mut daemon = cell.daemon("rsig", &["--status-interval-ms", "100"]);
    let (mut watch, rx) = cell.watch(&["--robot", "rsig", "--json"]);
    let mut producer = cell.spawn(
        "producer",
        &[
            "produce",
            "emulate",
            "--robot",
            "rsig",
            "--program",
            "random",
            "--json",
        ],
    );
    let first = wait_line(&rx, Duration::from_secs(30), |v| {
        v["type"] == "status" && samples_in(v) > 0
    })
    .expect("the watcher sees the daemon's heartbeats with samples");
    for g in [&producer, &daemon, &watch] {
        g.signal(libc::SIGCONT);
        g.signal(libc::SIGSTOP);
        g.signal(libc::SIGCONT);
        g.signal(libc::SIGCONT);
    }
    // Everything still runs: the watcher reports heartbeats with more samples, and later ones.
    let later = wait_line(&rx, Duration::from_secs(30), |v| {
        v["type"] == "status" && samples_in(v) > samples_in(&first) + 250
    })
    .expect("samples keep flowing after the signals");
    assert!(producer.try_status().is_none(), "the producer runs on");
    assert!(daemon.try_status().is_none(), "the daemon runs on");
    assert!(watch.try_status().is_none(), "the watcher runs on");
    assert!(samples_in(&later) > samples_in(&first));
    // SIGTERM ends each, cleanly.
    for (name, g) in [
        ("producer", &mut producer),
        ("watcher", &mut watch),
        ("daemon", &mut daemon),
    ] {
        g.signal(libc::SIGTERM);
        let s = g
            .wait_timeout(Duration::from_secs(10))
            .unwrap_or_else(|| panic!("{name} ends on SIGTERM"));
        assert!(s.success(), "{name}: {s}");
    }
    let out = producer.into_child().wait_with_output().unwrap();
    let summary: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["ended_by"], "signal", "{summary}");
}

/// A robot has one producer and one daemon: a second of either is refused with exit code 2
/// and a message that says which robot, and the first goes on undisturbed. A killed producer or
/// daemon leaves its place to the next one (its dead ports are cleaned up).
#[test]
fn a_second_producer_or_daemon_is_refused_and_a_killed_one_replaced() {
    let cell = Cell::new("dups");
    let mut daemon = cell.daemon("rdup", &["--status-interval-ms", "100"]);
    let (_watch, rx) = cell.watch(&["--robot", "rdup", "--json"]);
    let mut producer = cell.spawn(
        "producer",
        &[
            "produce",
            "emulate",
            "--robot",
            "rdup",
            "--program",
            "random",
        ],
    );
    wait_line(&rx, Duration::from_secs(30), |v| {
        v["type"] == "status" && samples_in(v) > 0
    })
    .expect("samples flow");
    let second = cell
        .cmd(&["produce", "emulate", "--robot", "rdup", "--duration", "1"])
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    assert_eq!(second.status.code(), Some(2));
    let e = String::from_utf8_lossy(&second.stderr);
    assert!(
        e.contains("robot rdup is already produced by another process"),
        "{e}"
    );
    let second = cell
        .cmd(&["daemon", "--robot", "rdup"])
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    assert_eq!(second.status.code(), Some(2));
    let e = String::from_utf8_lossy(&second.stderr);
    assert!(
        e.contains("robot rdup is already served by another daemon"),
        "{e}"
    );
    // The first pair runs on, nothing lost.
    let now = wait_line(&rx, Duration::from_secs(30), |v| v["type"] == "status").unwrap();
    assert_eq!(now["lost"], 0, "{now}");
    assert!(producer.try_status().is_none() && daemon.try_status().is_none());
    // Killed, each is replaced by a new one.
    producer.signal(libc::SIGKILL);
    producer.wait_timeout(Duration::from_secs(5)).unwrap();
    daemon.signal(libc::SIGKILL);
    daemon.wait_timeout(Duration::from_secs(5)).unwrap();
    let _daemon = cell.daemon("rdup", &["--status-interval-ms", "100"]);
    let _producer = cell.spawn(
        "producer",
        &[
            "produce",
            "emulate",
            "--robot",
            "rdup",
            "--program",
            "random",
        ],
    );
    wait_line(&rx, Duration::from_secs(30), |v| {
        v["type"] == "status" && samples_in(v) > 50 && v["seq"].as_u64().unwrap_or(99) < 50
    })
    .expect("the new daemon's heartbeats with the new producer's samples reach the watcher");
}

/// A watcher learns that the daemon is gone: no heartbeat for three of its periods prints
/// `daemon_silent` (and, with `--exit-on-fault`, exits with code 4), heartbeats again print
/// `daemon_back`. A watcher started after the daemon died is told at once.
#[test]
fn watchers_are_told_when_the_daemon_falls_silent_and_when_it_is_back() {
    let cell = Cell::new("silent");
    let mut daemon = cell.daemon("rsil", &["--status-interval-ms", "100"]);
    let (_watch, rx) = cell.watch(&["--robot", "rsil", "--json"]);
    let mut strict = cell.spawn("strict", &["watch", "--robot", "rsil", "--exit-on-fault"]);
    wait_line(&rx, Duration::from_secs(30), |v| v["type"] == "status").expect("heartbeats");
    daemon.signal(libc::SIGKILL);
    daemon.wait_timeout(Duration::from_secs(5)).unwrap();
    let silent = wait_line(&rx, Duration::from_secs(30), |v| {
        v["type"] == "daemon_silent"
    })
    .expect("the watcher reports the silence");
    assert_eq!(silent["heard"], true, "{silent}");
    let code = strict
        .wait_timeout(Duration::from_secs(30))
        .expect("strict watcher exits");
    assert_eq!(code.code(), Some(4), "{code}");
    // A watcher that starts now gets the dead daemon's last heartbeat (kept by the service)
    // and is told at once.
    let (_late, late_rx) = cell.spawn_lines("late", &["watch", "--robot", "rsil", "--json"]);
    wait_line(&late_rx, Duration::from_secs(30), |v| {
        v["type"] == "daemon_silent"
    })
    .expect("a late watcher learns the daemon is silent");
    let _daemon = cell.daemon("rsil", &["--status-interval-ms", "100"]);
    wait_line(&rx, Duration::from_secs(30), |v| v["type"] == "daemon_back")
        .expect("the watcher reports the daemon back");
}

/// A consumer run by hand on a cell PC, without flags, joins the domain and root the units
/// use, from the cell's settings file (`JOINTWATCH_IPC_ENV` points the test at its own).
#[test]
fn consumers_without_flags_join_the_domain_of_the_installed_settings() {
    use std::process::{Command, Stdio};
    let dir = crate::cli::TempDir::new("settings");
    let root = dir.0.join("iceoryx2");
    std::fs::create_dir_all(&root).unwrap();
    let domain = format!("jwt_settings_{}", std::process::id());
    let settings = dir.0.join("ipc.env");
    std::fs::write(
        &settings,
        format!(
            "# as deploy/etc/ipc.env\nJOINTWATCH_DOMAIN={domain}\nJOINTWATCH_ICEORYX_ROOT={}\n",
            root.display()
        ),
    )
    .unwrap();
    let run = |args: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_jointwatch"));
        c.args(args)
            .env_remove("JOINTWATCH_DOMAIN")
            .env_remove("JOINTWATCH_ICEORYX_ROOT")
            .env("JOINTWATCH_IPC_ENV", &settings)
            .env("JOINTWATCH_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null());
        jointwatch_util::child::ChildGuard::spawn(args[0], &mut c).unwrap()
    };
    let _daemon = run(&["daemon", "--robot", "rset", "--status-interval-ms", "100"]);
    let mut watch = run(&["watch", "--robot", "rset", "--json"]);
    let out = watch.child_mut().stdout.take().unwrap();
    let (tx, rx) = crossbeam::channel::unbounded();
    std::thread::spawn(move || {
        use std::io::BufRead;
        for l in std::io::BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    let _producer = run(&[
        "produce",
        "emulate",
        "--robot",
        "rset",
        "--program",
        "random",
        "--fault",
        "joint=4,deg=0.5,at=1",
    ]);
    wait_line(&rx, Duration::from_secs(60), |v| {
        v["kind"] == "raised" && v["joint"] == 4
    })
    .expect("the watcher, started without flags, sees the daemon raise joint 4");
    // Everything lived under the settings' root.
    assert!(std::fs::read_dir(&root).unwrap().next().is_some());
    drop(_producer);
    drop(_daemon);
    jointwatch_ipc::DomainConfig {
        domain,
        root_path: Some(root.display().to_string()),
    }
    .remove_leftovers();
}

/// Another local user who creates the domain's management segment first (mode 0600) keeps
/// every process of the cell out: each says which file and what to do, and `ipc prepare` (run
/// as root by the units) takes it back for the service user, mode 0600. Needs root (to act as
/// two users); elsewhere it says so and checks nothing.
#[test]
fn a_management_segment_taken_by_another_user_is_named_and_taken_back() {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    use std::process::Command;
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 || Command::new("setpriv").arg("--help").output().is_err() {
        eprintln!("skipped: needs root and setpriv to act as two local users");
        return;
    }
    // What a crashed earlier run of this test left behind.
    jointwatch_ipc::DomainConfig::remove_leftovers_of_dead("jwt_mgmt", None);
    const SERVICE_UID: &str = "65534"; // nobody
    const OTHER_UID: &str = "4242";
    let dir = crate::cli::TempDir::new("mgmt");
    let root = dir.0.join("iceoryx2");
    std::fs::create_dir_all(&root).unwrap();
    std::os::unix::fs::chown(&dir.0, Some(65534), None).unwrap();
    std::os::unix::fs::chown(&root, Some(65534), None).unwrap();
    let domain = jointwatch_ipc::DomainConfig {
        domain: format!("jwt_mgmt_{}", std::process::id()),
        root_path: Some(root.display().to_string()),
    };
    // The segment's name as iceoryx2 makes it, learnt from a scratch domain.
    // (This process is root: it trusts no root in a directory the service user owns.)
    let scratch_dir = crate::cli::TempDir::new("mgmt_scratch");
    let scratch = jointwatch_ipc::DomainConfig {
        domain: format!("{}x", domain.domain),
        root_path: Some(scratch_dir.0.join("iceoryx2").display().to_string()),
    };
    drop(
        scratch
            .node::<iceoryx2::service::ipc::Service>("probe")
            .unwrap(),
    );
    let probe = jointwatch_ipc::ownership::segment_path(&scratch.domain).unwrap();
    let tail = probe.file_name().unwrap().to_str().unwrap()[scratch.domain.len()..].to_string();
    scratch.remove_leftovers();
    let segment = format!("/dev/shm/{}{tail}", domain.domain);
    let as_user = |uid: &str, args: &[&str]| {
        Command::new("setpriv")
            .args(["--reuid", uid, "--regid", uid, "--clear-groups"])
            .arg(env!("CARGO_BIN_EXE_jointwatch"))
            .args(args)
            .args(["--domain", &domain.domain, "--iceoryx-root"])
            .arg(&root)
            .env("JOINTWATCH_LOG", "error")
            .output()
            .unwrap()
    };
    // The other user gets there first: an empty segment only it may open, or sixteen bytes
    // of garbage anyone may (which iceoryx2 alone reports as UnableToGenerateUniqueNodeId).
    // Each process of the cell names the file, its owner and what to do; so does root.
    for (made_by, mode) in [
        ("umask 077; : > {segment}", "0600"),
        ("umask 000; head -c 16 /dev/urandom > {segment}", "0666"),
    ] {
        let made = Command::new("setpriv")
            .args(["--reuid", OTHER_UID, "--regid", OTHER_UID, "--clear-groups"])
            .args(["sh", "-c", &made_by.replace("{segment}", &segment)])
            .status()
            .unwrap();
        assert!(made.success());
        for (uid, args) in [
            (SERVICE_UID, &["watch", "--robot", "rm"][..]),
            (
                SERVICE_UID,
                &["produce", "emulate", "--robot", "rm", "--duration", "0.2"][..],
            ),
            ("0", &["watch", "--robot", "rm"][..]),
        ] {
            let out = as_user(uid, args);
            let e = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{args:?}: {e}");
            assert!(
                e.contains(&segment)
                    && e.contains("belongs to uid 4242")
                    && e.contains(&format!("mode {mode}"))
                    && e.contains("ipc prepare"),
                "{args:?}: {e}"
            );
        }
        if mode == "0600" {
            std::fs::remove_file(&segment).unwrap();
        }
    }
    // Prepared as the units do it, the segment is the service user's, private, and usable.
    let out = Command::new(env!("CARGO_BIN_EXE_jointwatch"))
        .args([
            "ipc",
            "prepare",
            "--user",
            "nobody",
            "--domain",
            &domain.domain,
        ])
        .arg("--iceoryx-root")
        .arg(&root)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("owned by uid 4242"));
    let md = std::fs::metadata(&segment).unwrap();
    assert_eq!((md.uid(), md.permissions().mode() & 0o777), (65534, 0o600));
    let out = as_user(
        SERVICE_UID,
        &["produce", "emulate", "--robot", "rm", "--duration", "0.2"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The other user can neither open nor truncate it now.
    let out = Command::new("setpriv")
        .args(["--reuid", OTHER_UID, "--regid", OTHER_UID, "--clear-groups"])
        .args(["sh", "-c", &format!(": > {segment}")])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert_eq!(std::fs::metadata(&segment).unwrap().len(), 16);
    domain.remove_leftovers();
}

/// An iceoryx2 root that others may write, or that another user made (the default
/// `/tmp/iceoryx2` is open to whoever creates it first), would let that user delete the cell's
/// service files under a running daemon: every process refuses it, naming the directory, its
/// owner and mode, and what to do. The other user's part needs root; elsewhere it is skipped.
#[test]
fn an_iceoryx2_root_others_may_write_or_another_user_made_is_refused() {
    use std::os::unix::fs::PermissionsExt;
    let dir = crate::cli::TempDir::new("untrusted_root");
    let root = dir.0.join("iceoryx2");
    std::fs::create_dir_all(root.join("services")).unwrap();
    let domain = format!("jwt_root_{}", std::process::id());
    // (A process that is not refused is killed by its guard, and fails the test.)
    let run = |args: &[&str]| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_jointwatch"));
        c.args(args)
            .args(["--domain", &domain, "--iceoryx-root"])
            .arg(&root)
            .env("JOINTWATCH_LOG", "error")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped());
        let mut g = jointwatch_util::child::ChildGuard::spawn("untrusted", &mut c).unwrap();
        g.wait_timeout(Duration::from_secs(60))
            .expect("the process ends by itself");
        g.into_child().wait_with_output().unwrap()
    };
    let refused = |why: &str| {
        for args in [
            &["watch", "--robot", "rr"][..],
            &["produce", "emulate", "--robot", "rr", "--duration", "0.2"][..],
            &["daemon", "--robot", "rr"][..],
        ] {
            let out = run(args);
            let e = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{args:?}: {e}");
            assert!(
                e.contains(&root.display().to_string()) && e.contains(why),
                "{args:?}: {e}"
            );
            assert!(e.contains("--iceoryx-root"), "{args:?}: {e}");
        }
    };
    std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o777)).unwrap();
    refused("mode 0777");
    std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o750)).unwrap();
    std::fs::set_permissions(
        root.join("services"),
        std::fs::Permissions::from_mode(0o773),
    )
    .unwrap();
    refused("mode 0773");
    std::fs::set_permissions(
        root.join("services"),
        std::fs::Permissions::from_mode(0o750),
    )
    .unwrap();
    // Made private, the same root serves.
    let out = run(&["produce", "emulate", "--robot", "rr", "--duration", "0.2"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        std::os::unix::fs::chown(&root, Some(4242), Some(4242)).unwrap();
        refused("owner uid 4242");
    } else {
        eprintln!("another user's root: skipped (needs root to make one)");
    }
    jointwatch_ipc::DomainConfig {
        domain: domain.clone(),
        root_path: Some(root.display().to_string()),
    }
    .remove_leftovers();
}

/// One scrape of `addr`: its status line, or why there was none.
fn scrape(addr: &str) -> Result<String, String> {
    use std::io::{Read, Write};
    let mut c = std::net::TcpStream::connect(addr).map_err(|e| e.to_string())?;
    c.write_all(b"GET /metrics HTTP/1.0\r\n\r\n")
        .map_err(|e| e.to_string())?;
    let mut out = String::new();
    c.read_to_string(&mut out).map_err(|e| e.to_string())?;
    Ok(out.lines().next().unwrap_or("").to_string())
}

/// The metrics endpoint is for whoever watches the cell: a port already taken leaves the daemon
/// serving without it (said in its log, its status and its summary), and another local user's
/// slow connections cannot starve the scrapes (a limit per user, a deadline for the request
/// head). The other user's part needs root; elsewhere it is skipped.
#[test]
fn metrics_survive_a_taken_port_and_another_users_slow_connections() {
    use std::io::{BufRead, BufReader};
    use std::process::{Command, Stdio};
    let cell = Cell::new("metrics");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let at = taken.local_addr().unwrap().to_string();
    let d = crate::pipeline::finish(cell.daemon("rmt", &["--metrics-listen", &at]));
    let metrics = d.metrics.expect("the endpoint asked for");
    assert!(!metrics.served, "{metrics:?}");
    let why = metrics.error.as_deref().unwrap();
    assert!(why.contains(&at) && why.contains("in use"), "{why}");
    drop(taken);
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 || Command::new("setpriv").arg("--help").output().is_err() {
        eprintln!("another user's slow connections: skipped (needs root and setpriv)");
        return;
    }
    let port = crate::live::free_tcp();
    let at = format!("127.0.0.1:{port}");
    let daemon = cell.daemon("rms", &["--metrics-listen", &at]);
    let waited = std::time::Instant::now();
    while scrape(&at).is_err() {
        assert!(
            waited.elapsed() < Duration::from_secs(60),
            "metrics never served"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    // uid 4242 keeps 40 connections open, each one byte into its request, made again every
    // 0.3 s.
    let script = format!(
        "trap '' PIPE; first=1; while :; do fds=(); for i in $(seq 40); do \
         if exec {{fd}}<>/dev/tcp/127.0.0.1/{port}; then printf G >&$fd 2>/dev/null; \
         fds+=($fd); fi; done 2>/dev/null; [ $first = 1 ] && echo held; first=0; sleep 0.3; \
         for fd in \"${{fds[@]}}\"; do exec {{fd}}>&-; done; done"
    );
    let mut attacker = Command::new("setpriv");
    attacker
        .args(["--reuid", "4242", "--regid", "4242", "--clear-groups"])
        .args(["bash", "-c", &script])
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    let mut attacker = ChildGuard::spawn("slow clients", &mut attacker).unwrap();
    let mut lines = BufReader::new(attacker.child_mut().stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "held");
    let answered: Vec<Result<String, String>> = (0..32).map(|_| scrape(&at)).collect();
    drop(attacker);
    let ok = answered
        .iter()
        .filter(|r| r.as_deref().is_ok_and(|l| l.starts_with("HTTP/1.0 200")))
        .count();
    assert_eq!(ok, 32, "{answered:?}");
    let d = crate::pipeline::finish(daemon);
    assert!(d.metrics.as_ref().is_some_and(|m| m.served), "{d:?}");
}

/// An output path where another user planted a symbolic link (in /tmp, say) is refused, for
/// each command that writes a feed or a recording, and the file it points to is left as it was.
#[test]
fn outputs_are_not_written_through_a_planted_symbolic_link() {
    let cell = Cell::new("planted_link");
    let dir = crate::cli::TempDir::new("planted_link");
    let victim = dir.file("victim");
    std::fs::write(&victim, b"keep").unwrap();
    let feed = dir.file("feed.csv");
    cell.succeeds(&["dataset", "--freq", "50", "--fault-deg", "1", "-o", &feed]);
    for (name, args) in [
        (
            "d.csv",
            vec!["dataset", "--freq", "50", "--fault-deg", "1", "-o"],
        ),
        ("c.mcap", vec!["convert", "--robot", "rl", &feed]),
        (
            "p.csv",
            vec![
                "produce",
                "emulate",
                "--robot",
                "rl",
                "--duration",
                "0.2",
                "--record",
            ],
        ),
        (
            "r.mcap",
            vec!["record", "--robot", "rl", "--duration", "0.2", "-o"],
        ),
    ] {
        let link = dir.file(name);
        std::os::unix::fs::symlink(&victim, &link).unwrap();
        let mut args = args.clone();
        args.push(&link);
        let e = cell.fails(&args);
        assert!(
            e.contains(&link) && e.contains("symbolic link"),
            "{args:?}: {e}"
        );
        assert_eq!(std::fs::read(&victim).unwrap(), b"keep", "{args:?}");
    }
}

/// Every sample a producer sends is counted by the daemon as received or lost, also the ones
/// still queued when a producer at full speed exits (iceoryx2 discards those): the producer's
/// final count closes each session, and the daemon confirms it.
#[test]
fn every_sample_sent_is_counted_as_received_or_lost() {
    let cell = Cell::new("accounting");
    let daemon = cell.daemon("racc", &[]);
    let (_watch, rx) = cell.watch(&["--robot", "racc", "--json"]);
    let mut sent = 0;
    for seed in ["1", "2"] {
        let out = cell
            .cmd(&[
                "produce",
                "emulate",
                "--robot",
                "racc",
                "--program",
                "random",
                "--seed",
                seed,
                "--max-rate",
                "--duration",
                "90",
                "--json",
            ])
            .output()
            .unwrap();
        assert!(out.status.success());
        let s: jointwatch_rig::producer::ProducerSummary =
            serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(s.schema, jointwatch_rig::producer::PRODUCER_SUMMARY_SCHEMA);
        assert_eq!(
            s.delivery,
            jointwatch_rig::producer::Delivery::Confirmed,
            "{s:?}"
        );
        sent += s.samples;
        let n = s.samples;
        wait_line(&rx, Duration::from_secs(30), |v| {
            v["kind"] == "session_ended" && v["trigger_seq"] == n
        })
        .expect("watchers see the session end with its count");
    }
    assert_eq!(sent, 45_000);
    let summary = crate::pipeline::finish(daemon);
    let c = &summary.robots[0].counters;
    let (received, lost) = (c.samples_in, c.lost);
    assert_eq!(received + lost, sent, "{c:?}");
    assert_eq!(c.sessions_ended, 2, "{c:?}");
    assert_eq!(
        c.restarts, 0,
        "a session after a clean end is no restart: {c:?}"
    );
}

/// A recording is handed to the OS at least once a second, so that a producer killed with
/// SIGKILL leaves what it recorded up to then; a recording that cannot be written ends the run
/// with exit code 2, naming the file, and the samples sent are still accounted for.
#[test]
fn recordings_survive_a_kill_and_a_full_disk_fails_the_run_cleanly() {
    let cell = Cell::new("record");
    let dir = crate::cli::TempDir::new("record");
    let file = dir.file("rec.csv");
    let daemon = cell.daemon("rrec", &["--status-interval-ms", "100"]);
    let (_watch, rx) = cell.watch(&["--robot", "rrec", "--json"]);
    // 20 Hz: two seconds of rows fit in the write buffer, so only flushing puts them on disk.
    let producer = cell.spawn(
        "producer",
        &[
            "produce", "emulate", "--robot", "rrec", "--rate", "20", "--record", &file,
        ],
    );
    let seen = wait_line(&rx, Duration::from_secs(60), |v| {
        v["type"] == "status" && samples_in(v) >= 30
    })
    .expect("samples flow");
    producer.signal(libc::SIGKILL);
    drop(producer);
    let text = std::fs::read_to_string(&file).unwrap();
    let rows = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("t_s"))
        .count();
    assert!(
        rows >= 10,
        "{rows} rows on disk after {} samples were sent",
        samples_in(&seen)
    );
    drop(daemon);
    // A full disk: the run fails, naming the file.
    let daemon = cell.daemon("rfull", &[]);
    let out = cell
        .cmd(&[
            "produce",
            "emulate",
            "--robot",
            "rfull",
            "--max-rate",
            "--duration",
            "60",
            "--record",
            "/dev/full",
        ])
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{e}");
    assert!(
        e.contains("--record /dev/full") && e.contains("No space left on device"),
        "{e}"
    );
    let summary = crate::pipeline::finish(daemon);
    assert_eq!(summary.robots[0].counters.sessions_ended, 1, "{summary:?}");
}

/// Entries a domain holds in /dev/shm and under the default iceoryx2 root.
fn entries_of(domain: &str) -> usize {
    let prefix = format!("{domain}_");
    [
        "/dev/shm",
        "/tmp/iceoryx2",
        "/tmp/iceoryx2/services",
        "/tmp/iceoryx2/nodes",
    ]
    .iter()
    .filter_map(|d| std::fs::read_dir(d).ok())
    .flat_map(|d| d.flatten())
    .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
    .count()
}

fn producer_args(robot: &str) -> Vec<&str> {
    vec![
        "produce",
        "emulate",
        "--robot",
        robot,
        "--program",
        "random",
    ]
}

/// Killed with SIGKILL and restarted twenty times each, the producer, the daemon (under a
/// persistent fault) and a watcher leave a cell that works and holds no more shared-memory
/// entries than one clean run does: a consumer sees each new daemon announce itself and raise
/// the fault once, samples flow after each new producer, and a new watcher hears the daemon.
#[test]
fn kill_9_and_restart_twenty_times_each_leaves_a_working_clean_cell() {
    const ROUNDS: usize = 20;
    let cell = Cell::new("kill9");
    let domain = cell.ipc().domain;
    let mut faulty = producer_args("rk9");
    faulty.extend(["--fault", "joint=3,deg=0.5,at=0"]);
    // One clean run: what a domain holds after its processes end normally.
    {
        let daemon = cell.daemon("rk9", &["--status-interval-ms", "100"]);
        let (mut watch, rx) = cell.watch(&["--robot", "rk9", "--json"]);
        let mut producer = cell.spawn("producer", &faulty);
        wait_line(&rx, Duration::from_secs(60), |v| {
            v["kind"] == "raised" && v["joint"] == 3
        })
        .expect("the fault is raised");
        producer.stop(Duration::from_secs(5));
        watch.stop(Duration::from_secs(5));
        crate::pipeline::finish(daemon);
    }
    let clean = entries_of(&domain);

    let (watch, rx) = cell.watch(&["--robot", "rk9", "--json"]);
    let mut producer = cell.spawn("producer", &faulty);
    // The daemon, killed under a persistent fault: each new one starts, then raises it once.
    let mut daemon = cell.daemon("rk9", &["--status-interval-ms", "100"]);
    for round in 0..ROUNDS {
        let mut seen = Vec::new();
        let raised = wait_line(&rx, Duration::from_secs(60), |v| {
            if let Some(k) = v["kind"].as_str() {
                seen.push(k.to_string());
            }
            v["kind"] == "raised"
        });
        assert_eq!(
            raised.map(|v| v["joint"].clone()),
            Some(3.into()),
            "round {round}: {seen:?}"
        );
        let started = seen.iter().position(|k| k == "daemon_started");
        assert!(
            started.is_some(),
            "round {round}: daemon_started first: {seen:?}"
        );
        daemon.signal(libc::SIGKILL);
        daemon.wait_timeout(Duration::from_secs(10)).unwrap();
        daemon = cell.spawn(
            "daemon",
            &[
                "daemon",
                "--robot",
                "rk9",
                "--json",
                "--status-interval-ms",
                "100",
            ],
        );
    }
    // Once raised, a fault is not raised again by the same daemon.
    let later = crate::pipeline::json_lines(&rx, Duration::from_secs(1));
    assert!(
        later.iter().filter(|v| v["kind"] == "raised").count() <= 1,
        "{later:?}"
    );

    // The producer: each new one's samples reach the daemon.
    for round in 0..ROUNDS {
        let before = wait_line(&rx, Duration::from_secs(60), |v| v["type"] == "status")
            .map(|v| samples_in(&v))
            .unwrap();
        producer.signal(libc::SIGKILL);
        producer.wait_timeout(Duration::from_secs(10)).unwrap();
        producer = cell.spawn("producer", &producer_args("rk9"));
        // More than a second of samples (250 Hz), so that restarts are not two sources.
        wait_line(&rx, Duration::from_secs(60), |v| {
            v["type"] == "status" && samples_in(v) > before + 300
        })
        .unwrap_or_else(|| panic!("round {round}: no samples from the new producer"));
    }
    let status = wait_line(&rx, Duration::from_secs(60), |v| v["type"] == "status").unwrap();
    assert!(
        daemon.try_status().is_none(),
        "the daemon runs on: {status}"
    );

    // The watcher: each new one hears the daemon.
    watch.signal(libc::SIGKILL);
    for round in 0..ROUNDS {
        let (mut w, wrx) = cell.spawn_lines("watch", &["watch", "--robot", "rk9", "--json"]);
        wait_line(&wrx, Duration::from_secs(60), |v| v["type"] == "status")
            .unwrap_or_else(|| panic!("round {round}: the new watcher hears nothing"));
        w.signal(libc::SIGKILL);
        w.wait_timeout(Duration::from_secs(10)).unwrap();
    }
    // Everything ends normally now; what the killed ones left is cleaned up by then.
    producer.stop(Duration::from_secs(5));
    let (mut w, wrx) = cell.spawn_lines("watch", &["watch", "--robot", "rk9", "--json"]);
    wait_line(&wrx, Duration::from_secs(60), |v| v["type"] == "status").unwrap();
    w.stop(Duration::from_secs(5));
    crate::pipeline::finish(daemon);
    let left = entries_of(&domain);
    assert!(
        left <= clean,
        "{left} entries left, {clean} after one clean run"
    );
}

/// A producer whose wake-ups never reach the daemon (iceoryx2 connects a notifier to a
/// listener once and gives up silently when that fails) is still heard, while another robot
/// keeps the daemon busy with wake-ups of its own: every robot is swept whether or not it
/// woke the daemon, and a robot whose samples keep coming unannounced gets a new listener.
/// Here the producer publishes without ever notifying until its final count.
#[test]
fn samples_that_come_without_wake_ups_are_still_received_and_counted() {
    use jointwatch_ipc::RobotName;
    let cell = Cell::new("unwoken");
    let daemon = cell.daemon("rbusy", &["--robot", "rquiet"]);
    let _busy = cell.spawn(
        "busy producer",
        &[
            "produce",
            "emulate",
            "--robot",
            "rbusy",
            "--program",
            "random",
            "--rate",
            "1000",
        ],
    );
    let robot = RobotName::new("rquiet").unwrap();
    let mut out = jointwatch_rig::producer::PosePublisher::new(&cell.ipc(), &robot).unwrap();
    let id = robot.id();
    const SENT: u64 = 3000;
    let mut t = 1_000_000_000u64;
    for _ in 0..SENT {
        t += 1_000_000;
        out.send_quiet(|seq, _| crate::pipeline::still_pose(id, seq, t))
            .unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(
        out.finish(Duration::from_secs(30)).unwrap(),
        jointwatch_rig::producer::Delivery::Confirmed
    );
    let summary = crate::pipeline::finish(daemon);
    let quiet = summary.robots.iter().find(|r| r.robot == "rquiet").unwrap();
    let c = &quiet.counters;
    let received = c.samples_in;
    assert_eq!(received + c.lost, SENT, "{c:?}");
    assert!(
        received > jointwatch_ipc::services::qos::POSE_BUFFER as u64,
        "more than the one bufferful the final wake-up finds: {quiet:?}"
    );
    let repairs = &quiet.connection;
    assert!(repairs.unwoken_samples > 0, "{quiet:?}");
    assert!(repairs.listener_renewed >= 1, "{quiet:?}");
}

/// A daemon asked to end the moment its ports are up (before its loop first looked for a
/// request) ends cleanly with its summary: iceoryx2 installs its signal handlers at the first
/// look, and a request before that used to kill the process outright.
#[test]
fn a_daemon_stopped_as_soon_as_it_is_up_ends_cleanly_with_its_summary() {
    let cell = Cell::new("early_term");
    for round in 0..5 {
        let mut daemon = cell.daemon("rearly", &[]);
        daemon.signal(libc::SIGTERM);
        let status = daemon.wait_timeout(Duration::from_secs(30));
        assert!(
            status.is_some_and(|s| s.success()),
            "round {round}: {status:?}"
        );
        let out = daemon.into_child().wait_with_output().unwrap();
        let s: Value = serde_json::from_slice(&out.stdout)
            .unwrap_or_else(|e| panic!("round {round}: no summary ({e})"));
        assert_eq!(s["ended_by"], "signal", "round {round}: {s}");
    }
}

/// A producer that hears no answer to its end of session sends it again: the daemon answers
/// every copy on the session service (with the count and what of it never came) and counts
/// the session, and its losses, once.
#[test]
fn a_repeated_end_of_session_is_answered_each_time_and_counted_once() {
    use iceoryx2::prelude::*;
    use jointwatch_ipc::{RobotName, SessionControl, SessionKind, services};
    let cell = Cell::new("session-repeat");
    let daemon = cell.daemon("rsend", &[]);
    let robot = RobotName::new("rsend").unwrap();
    let id = robot.id();
    let mut out = jointwatch_rig::producer::PosePublisher::new(&cell.ipc(), &robot).unwrap();
    for k in 0..10u64 {
        out.send(|seq, _| crate::pipeline::still_pose(id, seq, 1_000_000_000 + k * 4_000_000))
            .unwrap();
    }
    let node = cell.ipc().node::<ipc::Service>("session-probe").unwrap();
    let session = services::session(&node, &robot).unwrap();
    let (tx, rx) = (
        session.shared_publisher().unwrap(),
        session.subscriber().unwrap(),
    );
    let wake_daemon = services::pose(&node, &robot).unwrap().notifier().unwrap();
    // The session says it sent 15: five never came.
    let end = SessionControl {
        robot_id: id,
        kind: SessionKind::End as u32,
        count: 15,
        ..SessionControl::default()
    };
    let mut answers = Vec::new();
    for _ in 0..3 {
        tx.send_copy(end).unwrap();
        wake_daemon.notify().unwrap();
        let until = std::time::Instant::now() + Duration::from_secs(30);
        let answer = loop {
            match rx.receive().unwrap() {
                Some(m) if m.kind() == Some(SessionKind::Ended) => break *m,
                Some(_) => continue,
                None => {}
            }
            assert!(std::time::Instant::now() < until, "no answer");
            std::thread::sleep(Duration::from_millis(2));
        };
        answers.push(answer);
    }
    assert!(
        answers
            .iter()
            .all(|a| (a.robot_id, a.count, a.lost) == (id, 15, 5)),
        "{answers:?}"
    );
    drop(out);
    let summary = crate::pipeline::finish(daemon);
    let c = &summary.robots[0].counters;
    assert_eq!(
        (c.samples_in, c.lost, c.sessions_ended),
        (10, 5, 1),
        "{c:?}"
    );
}
