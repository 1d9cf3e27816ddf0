//! The history service as a maintenance engineer meets it: a cell with a fault runs under
//! `jointwatch history`, and Python's own `sqlite3` reads the database it leaves: each joint's
//! rows, the fault among the events, the commissionings, the schema version; a restart
//! appends, and a kill leaves whole batches.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use crossbeam::channel::Receiver;
use serde_json::Value;

use crate::cli::TempDir;
use crate::pipeline::Cell;
use jointwatch_cell::ready;
use jointwatch_util::child::ChildGuard;

/// Starts `jointwatch history ARGS` and waits until it subscribes to robot `rhist`'s events.
fn start_history(cell: &Cell, args: &[&str]) -> (ChildGuard, Receiver<String>) {
    let before = ready::fault_subscribers(&cell.ipc(), "rhist").unwrap();
    let mut full = vec!["history"];
    full.extend_from_slice(args);
    let started = cell.spawn_lines("history", &full);
    ready::fault_subscribed(&cell.ipc(), "rhist", before, Duration::from_secs(60)).unwrap();
    started
}

/// Runs the emulated robot `rhist` (a random program) with `args` to its end.
fn emulate(cell: &Cell, args: &[&str]) {
    let mut full = vec![
        "produce",
        "emulate",
        "--robot",
        "rhist",
        "--program",
        "random",
    ];
    full.extend_from_slice(args);
    let out = cell.cmd(&full).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// What Python's `sqlite3` reads from `db`: each key with all the rows of its query.
fn read_with_sqlite3(py: &Path, db: &str, queries: &[(&str, &str)]) -> Value {
    let script = "import json, sqlite3, sys\n\
                  c = sqlite3.connect(sys.argv[1])\n\
                  qs = json.loads(sys.argv[2])\n\
                  print(json.dumps({k: c.execute(q).fetchall() for k, q in qs.items()}))";
    let queries: serde_json::Map<String, Value> = queries
        .iter()
        .map(|(k, q)| (k.to_string(), Value::from(*q)))
        .collect();
    let read = Command::new(py)
        .args(["-c", script, db, &Value::Object(queries).to_string()])
        .output()
        .unwrap();
    assert!(
        read.status.success(),
        "{}",
        String::from_utf8_lossy(&read.stderr)
    );
    serde_json::from_slice(&read.stdout).unwrap()
}

/// Runs `history` with configuration `config` (robot `rhist`) beside an emulated cell with a
/// 0.5 deg fault on joint 3; its summary.
fn keep_a_cell(cell: &Cell, db: &str, config: &str, seed: &str) -> Value {
    let args = ["--db", db, "--config", config, "--every-s", "0.5", "--json"];
    let (mut history, rx) = start_history(cell, &args);
    emulate(
        cell,
        &[
            "--seed",
            seed,
            "--fault",
            "joint=3,deg=0.5,at=2",
            "--duration",
            "5",
        ],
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
    let v = read_with_sqlite3(
        &py,
        &db,
        &[
            ("version", "PRAGMA user_version"),
            ("journal", "PRAGMA journal_mode"),
            (
                "rows",
                "SELECT joint, COUNT(*) FROM joint_health WHERE robot = 'rhist' GROUP BY joint",
            ),
            (
                "raised",
                "SELECT joint, offset_deg FROM events WHERE kind = 'raised'",
            ),
            ("events", "SELECT COUNT(*) FROM events"),
            (
                "measured",
                "SELECT COUNT(*) FROM joint_health WHERE samples > 0",
            ),
            (
                "commissionings",
                "SELECT robot, sha256, length(baseline) FROM commissionings ORDER BY t_unix_ms",
            ),
        ],
    );
    // A single value comes as one row of one column.
    let one = |k: &str| v[k][0][0].clone();
    assert_eq!(
        (one("version").as_i64(), one("journal").as_str()),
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
    assert!(one("measured").as_u64().unwrap() > 0, "{v}");
    // The fault, raised on joint 3 in each run, with its offset.
    let raised = v["raised"].as_array().unwrap();
    assert_eq!(raised.len(), 2, "{v}");
    for r in raised {
        assert_eq!(r[0], 3, "{v}");
        assert!((r[1].as_f64().unwrap() - 0.5).abs() < 0.1, "{v}");
    }
    let events = first["store"]["event_rows"].as_u64().unwrap()
        + second["store"]["event_rows"].as_u64().unwrap();
    assert_eq!(one("events").as_u64(), Some(events), "{v}");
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
    let (mut history, _) = start_history(
        &cell,
        &["--db", &db, "--robot", "rhist", "--every-s", "0.2"],
    );
    emulate(&cell, &["--duration", "4"]);
    history.signal(libc::SIGKILL);
    let _ = history.wait_timeout(Duration::from_secs(10));
    let v = read_with_sqlite3(
        &py,
        &db,
        &[
            ("ok", "PRAGMA integrity_check"),
            (
                "per_interval",
                "SELECT COUNT(*) FROM joint_health GROUP BY t_unix_ms",
            ),
        ],
    );
    assert_eq!(v["ok"][0][0], "ok", "{v}");
    let intervals = v["per_interval"].as_array().unwrap();
    assert!(!intervals.is_empty(), "rows written before the kill: {v}");
    assert!(intervals.iter().all(|n| n[0] == 6), "{v}");
}
