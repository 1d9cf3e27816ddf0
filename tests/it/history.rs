//! The history service as a maintenance engineer meets it: a cell with a fault runs under
//! `jointwatch history`, and Python's own `sqlite3` reads the database it leaves: each joint's
//! rows, the fault among the events, the schema version; a restart appends.

use std::process::Command;
use std::time::Duration;

use serde_json::Value;

use crate::cli::TempDir;
use crate::pipeline::Cell;
use jointwatch_cell::ready;

/// Runs `history` with configuration `config` (robot `rhist`) beside an emulated cell with a
/// 0.5 deg fault on joint 3; its summary.
fn keep_a_cell(cell: &Cell, db: &str, config: &str, seed: &str) -> Value {
    let before = ready::fault_subscribers(&cell.ipc(), "rhist").unwrap();
    let (mut history, rx) = cell.spawn_lines(
        "history",
        &[
            "history",
            "--db",
            db,
            "--config",
            config,
            "--every-s",
            "0.5",
            "--json",
        ],
    );
    ready::fault_subscribed(&cell.ipc(), "rhist", before, Duration::from_secs(60)).unwrap();
    let out = cell
        .cmd(&[
            "produce",
            "emulate",
            "--robot",
            "rhist",
            "--program",
            "random",
            "--seed",
            seed,
            "--fault",
            "joint=3,deg=0.5,at=2",
            "--duration",
            "5",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    history.stop(Duration::from_secs(10));
    let line = rx.recv_timeout(Duration::from_secs(10)).expect("a summary");
    serde_json::from_str(&line).unwrap()
}

#[test]
fn a_cells_joint_health_and_fault_are_kept_and_read_back_by_pythons_sqlite3() {
    let Some(py) = crate::third_party::python() else {
        return;
    };
    let cell = Cell::new("history");
    let daemon = cell.daemon("rhist", &["--status-interval-ms", "100"]);
    let dir = TempDir::new("history");
    let db = dir.file("history.db");
    // The daemon's configuration names the robot's commissioned baseline.
    let baseline = dir.file("baseline.json");
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/baseline.json");
    std::fs::copy(shipped, &baseline).unwrap();
    let config = dir.file("jointwatch.toml");
    std::fs::write(
        &config,
        format!("[[robot]]\nname = \"rhist\"\nbaseline = \"{baseline}\"\n"),
    )
    .unwrap();
    let first = keep_a_cell(&cell, &db, &config, "21");
    assert_eq!(first["schema"], "jointwatch.history-summary.v1", "{first}");
    assert!(
        first["store"]["joint_rows"].as_u64().unwrap() >= 6,
        "{first}"
    );
    // Recommissioned between the runs: the new baseline is kept beside the old.
    let text = std::fs::read_to_string(&baseline).unwrap();
    std::fs::write(
        &baseline,
        text.replacen('{', "{\"note\": \"recommissioned\",", 1),
    )
    .unwrap();
    let second = keep_a_cell(&cell, &db, &config, "22");
    drop(daemon);
    let read = Command::new(py)
        .args([
            "-c",
            "import json, sqlite3, sys\n\
             c = sqlite3.connect(sys.argv[1])\n\
             q = lambda s: c.execute(s).fetchall()\n\
             print(json.dumps({\n\
               'version': q('PRAGMA user_version')[0][0],\n\
               'journal': q('PRAGMA journal_mode')[0][0],\n\
               'rows': q('SELECT joint, COUNT(*) FROM joint_health WHERE robot = \"rhist\" GROUP BY joint'),\n\
               'raised': q('SELECT joint, offset_deg FROM events WHERE kind = \"raised\"'),\n\
               'events': q('SELECT COUNT(*) FROM events')[0][0],\n\
               'measured': q('SELECT COUNT(*) FROM joint_health WHERE samples > 0')[0][0],\n\
               'commissionings': q('SELECT robot, sha256, length(baseline) FROM commissionings ORDER BY t_unix_ms'),\n\
             }))",
            &db,
        ])
        .output()
        .unwrap();
    assert!(
        read.status.success(),
        "{}",
        String::from_utf8_lossy(&read.stderr)
    );
    let v: Value = serde_json::from_slice(&read.stdout).unwrap();
    assert_eq!(
        (v["version"].as_i64(), v["journal"].as_str()),
        (Some(2), Some("wal")),
        "{v}"
    );
    // Each commissioning once: the first run's, then the changed one (the second run saw the
    // first's hash in the file and kept only the new one).
    let commissionings = v["commissionings"].as_array().unwrap();
    assert_eq!(commissionings.len(), 2, "{v}");
    assert!(
        commissionings
            .iter()
            .all(|c| c[0] == "rhist" && c[1].as_str().unwrap().len() == 64),
        "{v}"
    );
    assert_ne!(commissionings[0][1], commissionings[1][1], "{v}");
    let once = |s: &Value| s["store"]["commissionings"].as_u64();
    assert_eq!(
        (once(&first), once(&second)),
        (Some(1), Some(1)),
        "{first} {second}"
    );
    // Every joint has its rows, as many as each other; both runs' rows are there (appended).
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 6, "{v}");
    let kept = first["store"]["joint_rows"].as_u64().unwrap()
        + second["store"]["joint_rows"].as_u64().unwrap();
    assert!(
        rows.iter().all(|r| r[1].as_u64().unwrap() * 6 == kept),
        "{v} {first} {second}"
    );
    assert!(v["measured"].as_u64().unwrap() > 0, "{v}");
    // The fault, raised on joint 3 in each run, with its offset.
    let raised = v["raised"].as_array().unwrap();
    assert_eq!(raised.len(), 2, "{v}");
    for r in raised {
        assert_eq!(r[0], 3, "{v}");
        assert!((r[1].as_f64().unwrap() - 0.5).abs() < 0.1, "{v}");
    }
    let events = first["store"]["event_rows"].as_u64().unwrap()
        + second["store"]["event_rows"].as_u64().unwrap();
    assert_eq!(v["events"].as_u64(), Some(events), "{v}");
}

/// A history killed with SIGKILL leaves a sound file holding whole batches (every interval's
/// six joint rows, none torn), which Python's `sqlite3` reads.
#[test]
fn a_history_killed_with_sigkill_leaves_whole_batches() {
    let Some(py) = crate::third_party::python() else {
        return;
    };
    let cell = Cell::new("history-kill");
    let _daemon = cell.daemon("rhist", &["--status-interval-ms", "100"]);
    let dir = TempDir::new("history-kill");
    let db = dir.file("history.db");
    let before = ready::fault_subscribers(&cell.ipc(), "rhist").unwrap();
    let mut history = cell.spawn(
        "history",
        &[
            "history",
            "--db",
            &db,
            "--robot",
            "rhist",
            "--every-s",
            "0.2",
        ],
    );
    ready::fault_subscribed(&cell.ipc(), "rhist", before, Duration::from_secs(60)).unwrap();
    let out = cell
        .cmd(&[
            "produce",
            "emulate",
            "--robot",
            "rhist",
            "--program",
            "random",
            "--duration",
            "4",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    history.signal(libc::SIGKILL);
    let _ = history.wait_timeout(Duration::from_secs(10));
    let read = Command::new(py)
        .args([
            "-c",
            "import json, sqlite3, sys\n\
             c = sqlite3.connect(sys.argv[1])\n\
             q = lambda s: c.execute(s).fetchall()\n\
             print(json.dumps({\n\
               'ok': q('PRAGMA integrity_check')[0][0],\n\
               'per_interval': q('SELECT COUNT(*) FROM joint_health GROUP BY t_unix_ms'),\n\
             }))",
            &db,
        ])
        .output()
        .unwrap();
    assert!(
        read.status.success(),
        "{}",
        String::from_utf8_lossy(&read.stderr)
    );
    let v: Value = serde_json::from_slice(&read.stdout).unwrap();
    assert_eq!(v["ok"], "ok", "{v}");
    let intervals = v["per_interval"].as_array().unwrap();
    assert!(!intervals.is_empty(), "rows written before the kill: {v}");
    assert!(intervals.iter().all(|n| n[0] == 6), "{v}");
}
