//! MCAP recordings end to end: `produce emulate --record F.mcap` and `jointwatch convert` give
//! back the CSV feed's rows byte for byte, a cut file keeps the rows before the cut and names
//! its offset, `jointwatch record` captures a running cell (samples, events, status) that
//! `diagnose` and `produce replay` read back, and PyPI `mcap` 1.6.0 reads the channels,
//! schemas, counts and first and last messages that were written.

use std::process::Stdio;

use iceoryx2::prelude::*;
use serde_json::Value;

use crate::cli::{TempDir, jw};
use crate::pipeline::{Cell, finish};

fn emulate_args(out: &str) -> Vec<String> {
    emulate_for(out, "3")
}

fn emulate_for(out: &str, seconds: &str) -> Vec<String> {
    [
        "produce",
        "emulate",
        "--robot",
        "rec1",
        "--max-rate",
        "--duration",
        seconds,
        "--seed",
        "5",
        "--fault",
        "joint=2,deg=0.4,at=1,until=2",
        // The controller's signals ride along: the same bytes through MCAP too.
        "--controller-signals",
        "--payload-cycle",
        "0/5@0,0,60",
        "--record",
        out,
    ]
    .iter()
    .map(ToString::to_string)
    .collect()
}

fn ok(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stderr).to_string()
}

#[test]
fn an_mcap_recording_gives_back_the_csv_feed_byte_for_byte() {
    let dir = TempDir::new("mcap_same");
    let cell = Cell::new("mcap_same");
    let (csv, mcap, back, again, back2) = (
        dir.file("a.csv"),
        dir.file("a.mcap"),
        dir.file("b.csv"),
        dir.file("c.mcap"),
        dir.file("c.csv"),
    );
    // The same emulated run recorded both ways (rows depend on the seed, not on timing).
    for f in [&csv, &mcap] {
        let a = emulate_args(f);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        ok(&cell.cmd(&a).stderr(Stdio::piped()).output().unwrap());
    }
    ok(&jw(&["convert", &mcap, &back], ""));
    assert_eq!(std::fs::read(&csv).unwrap(), std::fs::read(&back).unwrap());
    // CSV -> MCAP -> CSV.
    ok(&jw(&["convert", &csv, &again, "--robot", "rec1"], ""));
    ok(&jw(&["convert", &again, &back2], ""));
    assert_eq!(std::fs::read(&csv).unwrap(), std::fs::read(&back2).unwrap());
    // diagnose reads the MCAP as it reads the CSV.
    let d_csv = jw(&["diagnose", &csv, "--json"], "");
    let d_mcap = jw(&["diagnose", &mcap, "--json"], "");
    ok(&d_csv);
    ok(&d_mcap);
    let lines = |o: &std::process::Output| -> Vec<Value> {
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let (a, b) = (lines(&d_csv), lines(&d_mcap));
    assert_eq!(a, b, "the same events and summary");
    assert!(
        a.iter().any(|e| e["kind"] == "raised" && e["joint"] == 2),
        "{a:?}"
    );
}

#[test]
fn a_cut_mcap_file_names_its_offset_and_keeps_the_rows_before() {
    let dir = TempDir::new("mcap_cut");
    let cell = Cell::new("mcap_cut");
    let mcap = dir.file("a.mcap");
    // 12 s (3000 rows): several chunks, so that a cut keeps some.
    let a = emulate_for(&mcap, "12");
    let a: Vec<&str> = a.iter().map(String::as_str).collect();
    ok(&cell.cmd(&a).stderr(Stdio::piped()).output().unwrap());
    let bytes = std::fs::read(&mcap).unwrap();
    let cut = dir.file("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 5]).unwrap();
    let out = jw(&["convert", &cut, &dir.file("cut.csv")], "");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("stops making sense at byte offset") && err.contains("truncated"),
        "{err}"
    );
    let rows = std::fs::read_to_string(dir.file("cut.csv")).unwrap();
    let n = rows
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("t_s"))
        .count();
    assert!(n > 200 && n < 3000, "{n} rows kept of 3000");
    // The rows kept are the recording's first ones.
    let full = jw(&["convert", &mcap, &dir.file("full.csv")], "");
    ok(&full);
    let full_rows = std::fs::read_to_string(dir.file("full.csv")).unwrap();
    assert!(
        full_rows.starts_with(&rows),
        "the kept rows are a prefix of the whole"
    );
    // diagnose goes on with what is there (the damage counted as one bad row), --strict stops.
    let d = jw(&["diagnose", &cut], "");
    let said = ok(&d);
    assert!(said.contains("byte offset"), "{said}");
    let strict = jw(&["diagnose", "--strict", &cut], "");
    assert_eq!(strict.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&strict.stderr).contains("byte offset"));
    // Not MCAP at all, and a file with nothing of ours.
    std::fs::write(dir.file("junk.mcap"), b"junk").unwrap();
    let out = jw(&["diagnose", &dir.file("junk.mcap")], "");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not an MCAP file"));
}

/// The third-party environment's reader, or None where it is missing.
fn pypi_mcap(file: &str) -> Option<Value> {
    let py = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv-third-party/bin/python");
    if !py.exists() {
        assert!(
            std::env::var_os("JOINTWATCH_REQUIRE_THIRD_PARTY").is_none(),
            "{} is missing: run .ci/third-party-venv",
            py.display()
        );
        eprintln!("SKIPPED: PyPI mcap check (no .venv-third-party)");
        return None;
    }
    let out = std::process::Command::new(py)
        .arg(format!(
            "{}/tests/third_party/mcap_read.py",
            env!("CARGO_MANIFEST_DIR")
        ))
        .arg(file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix("JSON "))
        .expect("a JSON line");
    Some(serde_json::from_str(line).unwrap())
}

/// A feed CSV's data rows as numbers.
fn csv_rows(path: &str) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("t_s"))
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect()
}

#[test]
fn a_recorded_cell_is_read_back_by_pypi_mcap_diagnose_and_replay() {
    let dir = TempDir::new("mcap_record");
    let cell = Cell::new("mcap_record");
    let daemon = cell.daemon("rec1", &[]);
    let out = dir.file("cell.mcap");
    let (rec, rec_out) = cell.spawn_lines(
        "record",
        &[
            "record",
            "--robot",
            "rec1",
            "--robot",
            "rec2",
            "-o",
            &out,
            "--json",
            "--view-rate",
            "0",
        ],
    );
    // Ready once its pose subscribers are up: the samples keep no history.
    crate::pipeline::wait_for_ports(
        &cell.ipc(),
        "rec2",
        "the recorder's subscriber",
        |pose, _| pose.data.dynamic_config().number_of_subscribers() >= 1,
    );
    let produced = cell
        .cmd(&[
            "produce",
            "emulate",
            "--robot",
            "rec1",
            "--duration",
            "4",
            "--fault",
            "joint=3,deg=0.5,at=1,until=2.5",
            "--controller-signals",
        ])
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    ok(&produced);
    let events = finish(daemon);
    rec.signal(libc::SIGINT);
    // Its summary: the line that reads as one (the channel ends when the recorder does).
    let s: jointwatch_record::RecordSummary = rec_out
        .iter()
        .find_map(|l| serde_json::from_str(&l).ok())
        .expect("the recorder's summary");
    assert_eq!(s.schema, jointwatch_record::RECORD_SUMMARY_SCHEMA);
    let r1 = &s.robots[0];
    assert_eq!(r1.robot, "rec1");
    assert_eq!(r1.samples, 1000, "{s:?}");
    assert_eq!(r1.lost, 0, "{s:?}");
    assert_eq!(s.robots[1].samples, 0, "{s:?}");
    assert!(r1.events >= 3, "{s:?}: {events:?}");

    // The controller's signals came over the wire into the recording.
    let back =
        jointwatch_feed::FeedReader::open_robot(std::path::Path::new(&out), Some("rec1")).unwrap();
    assert_eq!(back.signal_columns(), jointwatch_feed::SignalColumns::ALL);
    // diagnose reads rec1's feed back and finds the fault.
    let d = jw(&["diagnose", &out, "--feed-robot", "rec1", "--json"], "");
    ok(&d);
    let dj: Vec<Value> = String::from_utf8_lossy(&d.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(
        dj.iter().any(|e| e["kind"] == "raised" && e["joint"] == 3),
        "{dj:?}"
    );
    // Two robots in the file: which one must be said.
    let amb = jw(&["diagnose", &out], "");
    assert_eq!(amb.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&amb.stderr).contains("--feed-robot"));
    // produce replay publishes it.
    let replayed = cell
        .cmd(&[
            "produce",
            "replay",
            &out,
            "--robot",
            "rec9",
            "--feed-robot",
            "rec1",
            "--max-rate",
        ])
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let said = ok(&replayed);
    assert!(said.contains("1000 samples"), "{said}");

    // PyPI mcap reads the channels, schemas, counts and first and last messages written.
    let csv = dir.file("cell.csv");
    ok(&jw(&["convert", &out, &csv, "--feed-robot", "rec1"], ""));
    let rows = csv_rows(&csv);
    let Some(py) = pypi_mcap(&out) else { return };
    let ch = &py["channels"];
    for (topic, schema, n) in [
        ("/rec1/feed", "jointwatch.FeedRow", 1000),
        ("/rec1/pose", "foxglove.PoseInFrame", 1000),
        ("/rec1/pose_model", "foxglove.PoseInFrame", 1000),
        ("/rec1/joints", "jointwatch.JointState", 1000),
        ("/rec1/residual", "jointwatch.Residual", 1000),
        ("/rec1/events", "foxglove.Log", r1.events),
        ("/rec1/event", "jointwatch.Event", r1.events),
        ("/rec1/status", "jointwatch.Status", r1.statuses),
        ("/rec2/feed", "jointwatch.FeedRow", 0),
    ] {
        let c = &ch[topic];
        assert_eq!(c["schema"], schema, "{topic}: {c}");
        assert_eq!(c["schema_title"], schema, "{topic}: {c}");
        assert_eq!(
            (
                c["message_encoding"].as_str(),
                c["schema_encoding"].as_str()
            ),
            (Some("json"), Some("jsonschema"))
        );
        assert_eq!(c["count"], n, "{topic}: {c}");
        assert_eq!(c["count_statistics"], n, "{topic}: {c}");
    }
    // First and last rows: PyPI's decoding of the feed channel against our CSV of it (six
    // decimals), and the measured pose in metres.
    for (msg, row) in [("first", &rows[0]), ("last", rows.last().unwrap())] {
        let f = &ch["/rec1/feed"][msg];
        assert!(
            (f["t_s"].as_f64().unwrap() - row[0]).abs() < 1e-6,
            "{msg}: {f} vs {row:?}"
        );
        for k in 0..6 {
            assert!(
                (f["pose"][k].as_f64().unwrap() - row[1 + k]).abs() < 1e-6,
                "{msg}: {f}"
            );
            assert!(
                (f["q"][k].as_f64().unwrap() - row[7 + k]).abs() < 1e-6,
                "{msg}: {f}"
            );
        }
        // The pose view is in metres to the micrometre.
        let p = &ch["/rec1/pose"][msg]["pose"]["position"];
        assert!(
            (p["x"].as_f64().unwrap() * 1e3 - row[1]).abs() < 1e-3,
            "{msg}: {p}"
        );
        assert!(
            (p["z"].as_f64().unwrap() * 1e3 - row[3]).abs() < 1e-3,
            "{msg}: {p}"
        );
    }
    let first_event = ch["/rec1/events"]["first"]["message"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(
        first_event.contains("FAULT RAISED on joint 3"),
        "{first_event}"
    );
    assert_eq!(ch["/rec1/events"]["first"]["level"], 4);
    // The same event in its one JSON form, as PyPI's reader decodes it, read as the type.
    let event: jointwatch_ipc::record::EventRecord =
        serde_json::from_value(ch["/rec1/event"]["first"].clone()).unwrap();
    assert_eq!(
        (event.kind, event.joint),
        (
            jointwatch_ipc::record::KindName::Known(jointwatch_ipc::EventKind::Raised),
            3
        ),
        "{event:?}"
    );
    assert!(
        py["metadata"][0]["metadata"]["pairs"]
            .as_str()
            .unwrap()
            .contains("jointwatch record")
    );
}

#[test]
fn the_record_bench_accounts_for_every_sample() {
    let r = crate::bench::report_allowing_a_missed_target(&[
        "bench",
        "record",
        "--robots",
        "2",
        "--rate",
        "500",
        "--seconds",
        "2",
        "--json",
    ]);
    assert_eq!(r["sent"], 2 * 2 * 500, "{r}");
    assert_eq!(r["recorded"], r["sent"], "{r}");
    assert_eq!(r["lost"], 0, "{r}");
    assert!(r["bytes"].as_u64().unwrap() > 0, "{r}");
}
