//! Deployment: the installer into a staging root, `systemd-analyze verify` on every unit, the
//! daemon unit's security exposure, the sd_notify protocol (READY once the ports are up; watchdog
//! pings that follow the processing loop: none while the daemon is stopped), and `config check`.

use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use jointwatch_util::child::ChildGuard;

use crate::cli::{TempDir, jw};
use crate::support::repo_path;

fn install(dest: &Path, args: &[&str]) -> std::process::Output {
    Command::new(repo_path("deploy/install.sh"))
        .args(["--binary", env!("CARGO_BIN_EXE_jointwatch")])
        .args(args)
        .env("DESTDIR", dest)
        .output()
        .expect("install.sh runs")
}

#[test]
fn the_installer_stages_everything_idempotently_and_uninstalls() {
    let tmp = TempDir::new("install");
    let dest = tmp.0.join("root");
    let out = install(&dest, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "usr/bin/jointwatch",
        "usr/lib/systemd/system/jointwatch-daemon.service",
        "usr/lib/systemd/system/jointwatch-producer@.service",
        "usr/lib/systemd/system/jointwatch-producer.target",
        "usr/lib/systemd/system/jointwatch-bridge-mqtt.service",
        "usr/lib/systemd/system/jointwatch-bridge-zenoh.service",
        "usr/lib/systemd/system/jointwatch-history.service",
        "etc/jointwatch/zenoh.json5",
        "usr/lib/sysusers.d/jointwatch.conf",
        "usr/lib/tmpfiles.d/jointwatch.conf",
        "etc/jointwatch/jointwatch.toml",
        "etc/jointwatch/ipc.env",
        "usr/share/jointwatch/models/residual-w50.json",
        "usr/share/doc/jointwatch/deploy/README.md",
    ] {
        assert!(dest.join(f).exists(), "{f} missing");
    }
    let mode = std::fs::metadata(dest.join("usr/bin/jointwatch"))
        .unwrap()
        .permissions()
        .mode();
    assert_eq!(mode & 0o777, 0o755);
    // The installed example configuration is valid.
    let cfg = dest.join("etc/jointwatch/jointwatch.toml");
    let out = jw(&["config", "check", cfg.to_str().unwrap()], "");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("name = \"robot1\""));
    // Again: the edited configuration stays, a new example lands beside it.
    std::fs::write(
        &cfg,
        std::fs::read_to_string(&cfg)
            .unwrap()
            .replace("robot1", "cell7"),
    )
    .unwrap();
    assert!(install(&dest, &[]).status.success());
    assert!(std::fs::read_to_string(&cfg).unwrap().contains("cell7"));
    assert!(dest.join("etc/jointwatch/jointwatch.toml.example").exists());
    // Uninstall keeps the configuration; purge removes it.
    assert!(install(&dest, &["--uninstall"]).status.success());
    assert!(
        !dest.join("usr/bin/jointwatch").exists()
            && !dest
                .join("usr/lib/systemd/system/jointwatch-daemon.service")
                .exists()
    );
    assert!(cfg.exists());
    assert!(install(&dest, &["--uninstall", "--purge"]).status.success());
    assert!(!dest.join("etc/jointwatch").exists());
}

#[test]
fn every_unit_passes_systemd_analyze_verify_and_the_daemon_is_hardened() {
    let tmp = TempDir::new("verify");
    let dest = tmp.0.join("root");
    assert!(install(&dest, &[]).status.success());
    // verify resolves the units' dependencies (sysinit.target ...) inside the root: give it the
    // host's stock units beside ours.
    let units = dest.join("usr/lib/systemd/system");
    for e in std::fs::read_dir("/usr/lib/systemd/system")
        .expect("systemd's units are on this machine")
        .flatten()
    {
        let to = units.join(e.file_name());
        if !to.exists() && e.path().is_file() {
            let _ = std::fs::copy(e.path(), to);
        }
    }
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(format!("--root={}", dest.display()))
        .args([
            "/usr/lib/systemd/system/jointwatch-daemon.service",
            "/usr/lib/systemd/system/jointwatch-producer@robot1.service",
            "/usr/lib/systemd/system/jointwatch-producer.target",
            "/usr/lib/systemd/system/jointwatch-bridge-mqtt.service",
            "/usr/lib/systemd/system/jointwatch-bridge-zenoh.service",
            "/usr/lib/systemd/system/jointwatch-history.service",
        ])
        .output()
        .expect("systemd-analyze is installed (.ci/run installs systemd)");
    let said =
        String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && said.trim().is_empty(),
        "systemd-analyze verify: {said}"
    );
    // What the docs promise the units do: restarted without a start limit, each start preceded
    // by the root step that makes the domain's management segment the cell's own.
    for unit in [
        "jointwatch-daemon.service",
        "jointwatch-producer@.service",
        "jointwatch-bridge-mqtt.service",
        "jointwatch-bridge-zenoh.service",
        "jointwatch-history.service",
    ] {
        let text = std::fs::read_to_string(repo_path(&format!("deploy/systemd/{unit}"))).unwrap();
        let unit_section = &text[..text.find("[Service]").unwrap()];
        let keys: Vec<&str> = text.lines().map(str::trim).collect();
        assert!(
            unit_section
                .lines()
                .any(|l| l.trim() == "StartLimitIntervalSec=0"),
            "{unit}"
        );
        assert!(keys.contains(&"Restart=on-failure"), "{unit}");
        assert!(
            keys.contains(&"ExecStartPre=+/usr/bin/jointwatch ipc prepare --user jointwatch"),
            "{unit}"
        );
    }
    for (unit, limit) in [
        ("jointwatch-daemon.service", 30),
        ("jointwatch-producer@.service", 30),
        ("jointwatch-bridge-mqtt.service", 30),
        ("jointwatch-bridge-zenoh.service", 30),
        ("jointwatch-history.service", 30),
    ] {
        let out = Command::new("systemd-analyze")
            .args(["security", "--offline=yes", &format!("--threshold={limit}")])
            .arg(repo_path(&format!("deploy/systemd/{unit}")))
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        let overall = text
            .lines()
            .find(|l| l.contains("Overall exposure level"))
            .unwrap_or("")
            .to_string();
        assert!(
            out.status.success(),
            "{unit}: exposure above {}: {overall}",
            limit as f64 / 10.0
        );
        println!("{unit}: {overall}");
    }
}

/// The daemon as systemd's `Type=notify` with `WatchdogSec=` sees it, without systemd: a
/// datagram socket stands in for `$NOTIFY_SOCKET`. READY once the ports are up, watchdog
/// pings while the loop runs, none while the process is stopped (SIGSTOP: a hung loop, as far
/// as systemd can tell), pings again once it continues, STOPPING and a clean exit on SIGTERM.
/// The pings come from the processing loop itself (`Watchdog::progress`, called once per loop
/// turn), not from a timer thread that would go on pinging for a hung loop.
#[test]
fn the_daemon_speaks_sd_notify_and_its_watchdog_pings_follow_its_loop() {
    let tmp = TempDir::new("notify");
    let sock_path = tmp.0.join("notify.sock");
    let sock = UnixDatagram::bind(&sock_path).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let domain = format!("jwt_notify_{}", std::process::id());
    jointwatch_ipc::DomainConfig::remove_leftovers_of_dead("jwt_notify", None);
    let mut daemon_cmd = Command::new(env!("CARGO_BIN_EXE_jointwatch"));
    daemon_cmd
        .args(["daemon", "--robot", "n1"])
        .env("JOINTWATCH_DOMAIN", &domain)
        .env("JOINTWATCH_LOG", "error")
        .env("NOTIFY_SOCKET", &sock_path)
        .env("WATCHDOG_USEC", "400000");
    let mut daemon = ChildGuard::spawn("daemon", &mut daemon_cmd).unwrap();
    let mut buf = [0u8; 512];
    // The messages until one contains `what` (a minute at most: a loaded machine is slow, a
    // daemon that never says it is broken).
    let wait_for = |what: &str| -> Vec<String> {
        let mut buf = [0u8; 512];
        let mut seen = Vec::new();
        let waited = Instant::now();
        while waited.elapsed() < Duration::from_secs(60) {
            if let Ok(n) = sock.recv(&mut buf) {
                seen.push(String::from_utf8_lossy(&buf[..n]).into_owned());
                if seen.last().is_some_and(|m| m.contains(what)) {
                    return seen;
                }
            }
        }
        panic!("no {what} within a minute; got {seen:?}");
    };
    let first = wait_for("READY=1");
    assert_eq!(first.len(), 1, "READY is the first word: {first:?}");
    let mut producer_cmd = Command::new(env!("CARGO_BIN_EXE_jointwatch"));
    producer_cmd
        .args(["produce", "emulate", "--robot", "n1", "--duration", "600"])
        .env("JOINTWATCH_DOMAIN", &domain)
        .env("JOINTWATCH_LOG", "error");
    let mut producer = ChildGuard::spawn("producer", &mut producer_cmd).unwrap();
    for _ in 0..3 {
        wait_for("WATCHDOG=1");
    }
    // Stopped, it sends nothing: what was on its way is read first.
    daemon.signal(libc::SIGSTOP);
    while sock.recv(&mut buf).is_ok() {}
    let mut quiet = 0;
    while quiet < 5 {
        match sock.recv(&mut buf) {
            Ok(n) => panic!(
                "a stopped daemon sent {:?}",
                String::from_utf8_lossy(&buf[..n])
            ),
            Err(_) => quiet += 1,
        }
    }
    // Continued, its loop pings again.
    daemon.signal(libc::SIGCONT);
    wait_for("WATCHDOG=1");
    daemon.signal(libc::SIGTERM);
    let last = wait_for("STOPPING=1");
    assert!(
        last.iter()
            .all(|m| m.contains("WATCHDOG=1") || m.contains("STOPPING=1")),
        "{last:?}"
    );
    let status = daemon.wait_timeout(Duration::from_secs(60));
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
    producer.stop(Duration::from_secs(1));
    drop(daemon);
    jointwatch_ipc::DomainConfig::new(&domain).remove_leftovers();
}

#[test]
fn config_check_names_the_key_and_line() {
    let tmp = TempDir::new("cfgcheck");
    let f = tmp.file("j.toml");
    std::fs::write(&f, "mode = \"event\"\nstale_after_ms = 250\nstatus_intervall_ms = 1000\n[[robot]]\nname = \"r1\"\n").unwrap();
    let out = jw(&["config", "check", &f], "");
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("line 3") && e.contains("status_intervall_ms"),
        "{e}"
    );
    std::fs::write(&f, "stale_after_ms = 0\n[[robot]]\nname = \"r1\"\n").unwrap();
    let e = String::from_utf8_lossy(&jw(&["config", "check", &f], "").stderr).to_string();
    assert!(e.contains("line 1: stale_after_ms"), "{e}");
    std::fs::write(
        &f,
        "[[robot]]\nname = \"r1\"\nmodel = \"/nonexistent.json\"\n",
    )
    .unwrap();
    let e = String::from_utf8_lossy(&jw(&["config", "check", &f], "").stderr).to_string();
    assert!(
        e.contains("robot r1") && e.contains("nonexistent.json"),
        "{e}"
    );
    // Models that can never work: a negative threshold, a scaling whose min is its max. Both
    // `config check` and the daemon refuse them before joining any domain.
    let shipped: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(crate::support::repo_path("models/residual-w50.json")).unwrap(),
    )
    .unwrap();
    let mut negative = shipped.clone();
    negative["features"]["threshold"] = serde_json::json!(-1.0);
    let mut flat = shipped.clone();
    flat["input_scaling"]["max"][2] = flat["input_scaling"]["min"][2].clone();
    for (name, model, why) in [
        (
            "negative.json",
            negative,
            "features.threshold -1 must be a positive number",
        ),
        ("flat.json", flat, "input_scaling of input 2 has min"),
    ] {
        let m = tmp.file(name);
        std::fs::write(&m, serde_json::to_string(&model).unwrap()).unwrap();
        std::fs::write(&f, format!("[[robot]]\nname = \"r1\"\nmodel = \"{m}\"\n")).unwrap();
        for args in [
            vec!["config", "check", f.as_str()],
            vec![
                "daemon",
                "--config",
                f.as_str(),
                "--domain",
                "jw_never_joined",
            ],
        ] {
            let out = jw(&args, "");
            let e = String::from_utf8_lossy(&out.stderr).to_string();
            assert_eq!(out.status.code(), Some(2), "{args:?}: {e}");
            assert!(e.contains(name) && e.contains(why), "{args:?}: {e}");
        }
    }
    let left = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with("jw_never_joined_")
        })
        .count();
    assert_eq!(
        left, 0,
        "a daemon that refused its configuration joined the domain"
    );
}
