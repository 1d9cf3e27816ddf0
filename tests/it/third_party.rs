//! jointwatch's protocols against implementations it did not write, run from the pinned Python
//! environment `.ci/run` makes (`.ci/third-party-venv`, from `tests/third_party/requirements.txt`):
//! PyPI `natnet` 0.3.0 and OptiTrack's `natnetsdk` 4.1.1 decode the emulated Motive's stream as
//! our client does, `ur_rtde` 1.6.5 reads the emulated controller as ours does, and `witmotion`
//! decodes our WT61CL frames as our decoder does. Without that environment these tests say so
//! and pass only when `JOINTWATCH_REQUIRE_THIRD_PARTY` is unset (CI sets it).

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::Value;

use crate::decoders::pty;
use crate::pipeline::Cell;
use jointwatch_util::child::ChildGuard;

/// The third-party environment's interpreter.
pub(crate) fn python() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv-third-party/bin/python");
    if p.exists() {
        return Some(p);
    }
    assert!(
        std::env::var_os("JOINTWATCH_REQUIRE_THIRD_PARTY").is_none(),
        "{} is missing: run .ci/third-party-venv",
        p.display()
    );
    eprintln!(
        "SKIPPED: no third-party Python environment ({}); .ci/third-party-venv makes it",
        p.display()
    );
    None
}

fn script(name: &str) -> String {
    format!("{}/tests/third_party/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// The `JSON ` lines of a run's output.
fn json_lines(out: &[u8]) -> Vec<Value> {
    String::from_utf8_lossy(out)
        .lines()
        .filter_map(|l| l.strip_prefix("JSON "))
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Starts `produce emulate ARGS` for robot `tp` (a minute at most) and waits until it serves.
fn serving_emulator(cell: &Cell, args: &[&str]) -> ChildGuard {
    let mut full = vec!["--robot", "tp", "--duration", "60"];
    full.extend_from_slice(args);
    crate::live::serving_emulator(cell, &full, 1)
}

fn as_f32s(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

#[test]
fn natnet_clients_of_others_decode_the_emulated_motive_as_ours_does() {
    let Some(py) = python() else { return };
    let cell = Cell::new("tp_natnet");
    for (version, clients) in [
        ("4.1", &["natnet", "natnetsdk"][..]),
        ("3.1", &["natnet"][..]),
        ("4.0", &["natnet"][..]),
    ] {
        let port = crate::live::free_udp();
        let addr = format!("127.0.0.1:{port}");
        let _emulator = serving_emulator(
            &cell,
            &["--serve-natnet", &addr, "--natnet-version", version],
        );
        let ours = cell
            .cmd(&[
                "sensor",
                "natnet",
                "--server",
                &addr,
                "--rigid-body",
                "1",
                "--count",
                "1500",
                "--seconds",
                "30",
                "--json",
            ])
            .spawn()
            .unwrap();
        let theirs: Vec<_> = clients
            .iter()
            .map(|c| {
                Command::new(&py)
                    .args([
                        "-u",
                        &script("natnet_read.py"),
                        c,
                        "127.0.0.1",
                        &port.to_string(),
                        "1",
                        "100",
                    ])
                    .stdout(Stdio::piped())
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap()
            })
            .collect();
        let ours = ours.wait_with_output().unwrap();
        assert!(ours.status.success(), "sensor natnet failed");
        let ours: Vec<Value> = String::from_utf8_lossy(&ours.stdout)
            .lines()
            .map(|l| serde_json::from_str::<Value>(l).unwrap())
            .filter(|v| v.get("frame").is_some())
            .collect();
        let by_position: HashMap<Vec<u32>, &Value> = ours
            .iter()
            .map(|v| {
                (
                    as_f32s(&v["position"])
                        .iter()
                        .map(|x| x.to_bits())
                        .collect(),
                    v,
                )
            })
            .collect();
        for (c, child) in clients.iter().zip(theirs) {
            let out = child.wait_with_output().unwrap();
            assert!(out.status.success(), "{c} failed");
            let got = json_lines(&out.stdout);
            assert!(got.len() >= 50, "{c} {version}: {} frames", got.len());
            for g in &got {
                let key: Vec<u32> = as_f32s(&g["position"])
                    .iter()
                    .map(|x| x.to_bits())
                    .collect();
                let mine = by_position
                    .get(&key)
                    .unwrap_or_else(|| panic!("{c} {version}: no frame of ours at {g}"));
                // The same pose to the bit (both read the same f32s), and the same frame.
                assert_eq!(
                    as_f32s(&g["orientation_xyzw"]),
                    as_f32s(&mine["orientation_xyzw"]),
                    "{c} {version}"
                );
                if !g["frame"].is_null() && *c == "natnet" {
                    assert_eq!(g["frame"], mine["frame"], "{c} {version}");
                    assert_eq!(g["tracking_valid"], true);
                }
            }
        }
    }
}

/// `ur_rtde` connects to port 30004 only: this is the one test that serves there.
#[test]
fn ur_rtde_reads_the_emulated_controller_as_ours_does() {
    let Some(py) = python() else { return };
    let cell = Cell::new("tp_rtde");
    // A loaded, warming arm: its controller's temperatures and payload change as it runs.
    let _emulator = serving_emulator(
        &cell,
        &[
            "--serve-rtde",
            "127.0.0.1:30004",
            "--payload-cycle",
            "5@10,-20,60/0",
            "--warmup",
            "12,5",
        ],
    );
    let ours = cell
        .cmd(&[
            "sensor",
            "rtde",
            "--controller",
            "127.0.0.1:30004",
            "--count",
            "2500",
            "--seconds",
            "30",
            "--json",
        ])
        .spawn()
        .unwrap();
    // ur_rtde crashes on a reply it cannot read: a subprocess, its exit code checked.
    let theirs = Command::new(&py)
        .args([&script("ur_rtde_read.py"), "127.0.0.1", "300"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert!(
        theirs.status.success(),
        "ur_rtde: {:?} {}",
        theirs.status,
        String::from_utf8_lossy(&theirs.stderr)
    );
    let ours = ours.wait_with_output().unwrap();
    assert!(ours.status.success());
    let ours: Vec<Value> = String::from_utf8_lossy(&ours.stdout)
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|v| v.get("timestamp").is_some())
        .collect();
    let at: HashMap<u64, usize> = ours
        .iter()
        .enumerate()
        .map(|(i, v)| (v["timestamp"].as_f64().unwrap().to_bits(), i))
        .collect();
    let got = json_lines(&theirs.stdout);
    assert!(got.len() >= 100, "{} packages", got.len());
    let mut exact = 0;
    for g in &got {
        let i = *at
            .get(&g["timestamp"].as_f64().unwrap().to_bits())
            .unwrap_or_else(|| panic!("no package of ours at timestamp {}", g["timestamp"]));
        // ur_rtde's getters read its state one at a time: the joints may be the next package's.
        let q = &g["actual_q"];
        let j = if *q == ours[i]["actual_q"] {
            exact += 1;
            i
        } else {
            assert_eq!(*q, ours[i + 1]["actual_q"], "at {}", g["timestamp"]);
            i + 1
        };
        // The controller's signals: ur_rtde's getters read the same package's values, or
        // (read one at a time) the next one's.
        for k in ["joint_temperatures", "payload", "payload_cog"] {
            assert!(
                g[k] == ours[j][k]
                    || g[k] == ours[i][k]
                    || ours.get(j + 1).is_some_and(|o| g[k] == o[k]),
                "{k} at {}: ur_rtde {} against ours {}",
                g["timestamp"],
                g[k],
                ours[j][k]
            );
        }
    }
    assert!(
        exact * 10 >= got.len() * 9,
        "{exact} of {} exact",
        got.len()
    );
    // Real values, not zeros: temperatures near the cell's, each joint's its own.
    let t = as_f32s(&got[0]["joint_temperatures"]);
    assert!(
        t.iter().all(|c| (20.0..45.0).contains(c)) && t[0] != t[1],
        "{t:?}"
    );
}

#[test]
fn witmotion_decodes_our_wt61cl_frames_as_our_decoder_does() {
    use jointwatch_rig::sensors::wt61cl::Wt61Frame;
    let Some(py) = python() else { return };
    let mut line = pty();
    let mut reader = ChildGuard::spawn(
        "witmotion",
        Command::new(&py)
            .args(["-u", &script("witmotion_read.py"), &line.slave_path, "90"])
            .stdout(Stdio::piped())
            .stderr(Stdio::null()),
    )
    .unwrap();
    let mut out = BufReader::new(reader.child_mut().stdout.take().unwrap());
    let mut first = String::new();
    out.read_line(&mut first).unwrap();
    assert_eq!(first.trim(), "READY");
    let frames: Vec<Wt61Frame> = (0..90)
        .map(|k| {
            let x = k as f64;
            let v = [x * 1.37 - 60.0, 179.0 - x * 3.1, (x * 0.77).sin() * 90.0];
            match k % 3 {
                0 => Wt61Frame::Accel {
                    g: v.map(|a| a / 12.0),
                    temp_c: 31.5,
                },
                1 => Wt61Frame::Gyro {
                    dps: v.map(|a| a * 5.0),
                    temp_c: 31.5,
                },
                _ => Wt61Frame::Angle {
                    deg: v,
                    temp_c: 31.5,
                },
            }
        })
        .collect();
    for f in &frames {
        line.master.write_all(&f.encode()).unwrap();
    }
    let mut rest = Vec::new();
    std::io::Read::read_to_end(&mut out, &mut rest).unwrap();
    assert!(
        reader
            .wait_timeout(Duration::from_secs(30))
            .is_some_and(|s| s.success())
    );
    let got = json_lines(&rest);
    assert_eq!(got.len(), 90, "witmotion decoded {} frames", got.len());
    for (f, g) in frames.iter().zip(&got) {
        // Ours: what our decoder reads back from the bytes we sent.
        let mine = Wt61Frame::decode(&f.encode()).unwrap();
        let (kind, v) = match mine {
            Wt61Frame::Accel { g, .. } => ("accel", g),
            Wt61Frame::Gyro { dps, .. } => ("gyro", dps),
            Wt61Frame::Angle { deg, .. } => ("angle", deg),
        };
        assert_eq!(g["kind"], kind);
        for (a, b) in v.iter().zip(g["values"].as_array().unwrap()) {
            assert!((a - b.as_f64().unwrap()).abs() < 1e-9, "{kind}: {a} vs {b}");
        }
    }
}

#[test]
fn witmotion_reads_the_emulated_wt61cl_on_its_serial_line() {
    let Some(py) = python() else { return };
    let cell = Cell::new("tp_wt61cl");
    let dir = std::env::temp_dir().join(format!("jw_tp_wt61cl_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("ttyWT61CL");
    let _emulator = serving_emulator(&cell, &["--serve-wt61cl", link.to_str().unwrap()]);
    let out = Command::new(&py)
        .args([
            "-u",
            &script("witmotion_read.py"),
            link.to_str().unwrap(),
            "120",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got = json_lines(&out.stdout);
    assert_eq!(
        got.len(),
        120,
        "witmotion decoded {} frames; it said: {}",
        got.len(),
        String::from_utf8_lossy(&out.stderr)
    );
    for kind in ["accel", "gyro", "angle"] {
        assert!(
            got.iter().filter(|g| g["kind"] == kind).count() >= 30,
            "{kind}: {got:?}"
        );
    }
    // The sensor on the tool: about 1 g in all, angles within their range.
    for g in got.iter().filter(|g| g["kind"] == "accel") {
        let n: f64 = g["values"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap().powi(2))
            .sum::<f64>()
            .sqrt();
        assert!((0.5..2.0).contains(&n), "{g}");
    }
}
