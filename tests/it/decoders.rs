//! Every decoder and file reader against random and mutated input: the feed CSV, model JSON,
//! baseline JSON, daemon TOML and the WT61CL byte stream. None may panic or hang; each either
//! accepts the input or says why not, and a valid input still decodes to what it holds.

use std::io::Cursor;
use std::path::Path;

use jointwatch_daemon::DaemonConfig;
use jointwatch_detect::baseline::Baseline;
use jointwatch_detect::model_file::ModelFile;
use jointwatch_feed::FeedReader;
use jointwatch_rig::sensors::wt61cl::{Decoder, FRAME_LEN, Wt61Frame};
use proptest::prelude::*;

use crate::support::repo_path;

const FEED: &str = "# jointwatch feed v1\n# model: ur10\nt_s,x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,label,fault_deg\n0.000,612.0,-256.1,815.3,180.0,0.0,90.0,0.0,-90.0,90.0,0.0,0.0,0.0,0,0\n0.004,612.1,-256.0,815.2,179.9,0.1,90.0,0.1,-90.1,90.1,0.0,0.1,0.0,0,0\n0.008,612.2,-255.9,815.1,179.8,0.2,90.1,0.2,-90.2,90.2,0.1,0.2,0.1,3,0.5\n";

const CONFIG: &str = "domain = \"cell7\"\nmode = \"event\"\nstale_after_ms = 250\n[decision]\nraise_after = 5\nclear_after = 25\nswitch_after = 25\n[[robot]]\nname = \"robot1\"\nmodel = \"builtin:residual\"\n";

/// One edit of a text: replace, insert or delete a byte, or cut it short.
#[derive(Debug, Clone)]
enum Edit {
    Replace(usize, u8),
    Insert(usize, u8),
    Delete(usize),
    Truncate(usize),
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let one = prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Replace(i, b)),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Insert(i, b)),
        any::<usize>().prop_map(Edit::Delete),
        any::<usize>().prop_map(Edit::Truncate),
    ];
    prop::collection::vec(one, 1..8)
}

fn mutate(text: &str, edits: &[Edit]) -> Vec<u8> {
    let mut b = text.as_bytes().to_vec();
    for e in edits {
        let n = b.len().max(1);
        match *e {
            Edit::Replace(i, v) if !b.is_empty() => b[i % n] = v,
            Edit::Insert(i, v) => b.insert(i % (b.len() + 1), v),
            Edit::Delete(i) if !b.is_empty() => {
                b.remove(i % n);
            }
            Edit::Truncate(i) => b.truncate(i % n),
            _ => {}
        }
    }
    b
}

/// Reads a feed to its end; returns (good, bad) rows, or None when the header is refused.
fn read_feed(bytes: &[u8]) -> Option<(usize, usize)> {
    let mut r = FeedReader::new(Cursor::new(bytes), "fuzz.csv").ok()?;
    let _ = r.to_ur();
    let (mut good, mut bad) = (0, 0);
    while let Some(row) = r.next_row() {
        match row {
            Ok(row) => {
                assert!(row.t_s.is_finite() && row.pose.iter().all(|v| v.is_finite()));
                good += 1;
            }
            Err(jointwatch_util::table::TableError::Row(_)) => bad += 1,
            Err(_) => break,
        }
    }
    let _ = r.check_usable(0.01);
    Some((good, bad))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn feeds_decode_or_say_why(e in edits()) {
        let bytes = mutate(FEED, &e);
        if let Some((good, bad)) = read_feed(&bytes) {
            let lines = bytes.split(|&b| b == b'\n').count();
            prop_assert!(good + bad <= lines);
        }
    }

    #[test]
    fn random_bytes_as_a_feed(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        let _ = read_feed(&bytes);
    }

    #[test]
    fn daemon_configs_parse_or_say_why(e in edits()) {
        let bytes = mutate(CONFIG, &e);
        let text = String::from_utf8_lossy(&bytes);
        if let Err(err) = DaemonConfig::parse(&text, Path::new("fuzz.toml")) {
            prop_assert!(err.to_string().contains("fuzz.toml"), "{err}");
        }
    }

    #[test]
    fn wt61cl_streams_resynchronise(
        frames in prop::collection::vec(
            (prop::array::uniform3(-180.0f64..180.0), prop::array::uniform3(-16.0f64..16.0)), 1..12),
        noise in prop::collection::vec(any::<u8>(), 0..64),
        at in any::<usize>(),
    ) {
        // Valid frames with random bytes spliced in at one place: every frame after the noise
        // still decodes; no byte is unaccounted for.
        let encoded: Vec<[u8; FRAME_LEN]> = frames
            .iter()
            .enumerate()
            .map(|(i, (angle, acc))| {
                if i % 2 == 0 {
                    Wt61Frame::Angle { deg: *angle, temp_c: 25.0 }.encode()
                } else {
                    Wt61Frame::Accel { g: *acc, temp_c: 25.0 }.encode()
                }
            })
            .collect();
        let cut = at % (encoded.len() + 1);
        let mut stream: Vec<u8> = encoded[..cut].iter().flatten().copied().collect();
        stream.extend(&noise);
        stream.extend(encoded[cut..].iter().flatten());
        let mut d = Decoder::default();
        let mut got = Vec::new();
        d.feed(&stream, |f| got.push(f.encode()));
        prop_assert_eq!(&got[..cut.min(got.len())], &encoded[..cut], "the frames before the noise");
        // After the noise the decoder finds the frames again: a false header in the noise can
        // cost the first one or two after it, no more.
        let after = &encoded[cut..];
        let found = after.iter().filter(|f| got[cut.min(got.len())..].contains(f)).count();
        prop_assert!(found + 2 >= after.len(), "{found} of {} frames after the noise", after.len());
        prop_assert!(d.bad_frames <= noise.len() as u64 + 2);
    }

    #[test]
    fn wt61cl_random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        let mut d = Decoder::default();
        let mut n = 0u64;
        d.feed(&bytes, |_| n += 1);
        prop_assert!(n * FRAME_LEN as u64 <= bytes.len() as u64);
    }
}

fn shipped(rel: &str) -> String {
    std::fs::read_to_string(repo_path(rel)).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(150))]

    #[test]
    fn model_files_load_or_say_why(e in edits()) {
        let text = shipped("models/residual-w50.json");
        let bytes = mutate(&text, &e);
        let text = String::from_utf8_lossy(&bytes);
        match ModelFile::from_json(&text, "fuzz.json") {
            Ok(m) => {
                // Whatever validates can be made ready for the hot path, or is refused.
                let _ = jointwatch_detect::engine::InferenceModel::new(&m, [0; 32], "fuzz.json");
            }
            Err(err) => prop_assert!(err.to_string().contains("fuzz.json"), "{err}"),
        }
    }

    #[test]
    fn baselines_load_or_say_why(e in edits()) {
        let text = shipped("tests/data/baseline.json");
        let bytes = mutate(&text, &e);
        let text = String::from_utf8_lossy(&bytes);
        if let Err(err) = Baseline::from_json(&text, "fuzz-baseline.json") {
            prop_assert!(err.to_string().contains("fuzz-baseline.json"), "{err}");
        }
    }
}

/// The unmutated inputs decode: the mutations above start from something valid.
#[test]
fn the_seeds_of_the_mutations_are_valid() {
    assert_eq!(read_feed(FEED.as_bytes()), Some((3, 0)));
    DaemonConfig::parse(CONFIG, Path::new("c.toml")).unwrap();
    ModelFile::from_json(&shipped("models/residual-w50.json"), "m").unwrap();
    Baseline::from_json(&shipped("tests/data/baseline.json"), "b").unwrap();
}

/// The JSON lines a successful run printed.
fn json_output(out: &std::process::Output) -> Vec<serde_json::Value> {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// A pseudo-terminal: the master side to write the "sensor's" bytes into, the slave's path for
/// the reader, and the slave's descriptor kept open so that the line stays up.
pub(crate) struct Pty {
    pub(crate) master: std::fs::File,
    pub(crate) slave_path: String,
    _slave: std::fs::File,
}

pub(crate) fn pty() -> Pty {
    use std::os::fd::FromRawFd;
    let (mut master, mut slave) = (0, 0);
    // SAFETY: openpty writes two descriptors; the name, termios and window size are not asked for.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: ttyname on a descriptor just opened; the static buffer is copied out at once.
    let name = unsafe { std::ffi::CStr::from_ptr(libc::ttyname(slave)) };
    Pty {
        slave_path: name.to_string_lossy().into_owned(),
        // SAFETY: both descriptors are ours alone from here on.
        master: unsafe { std::fs::File::from_raw_fd(master) },
        _slave: unsafe { std::fs::File::from_raw_fd(slave) },
    }
}

/// The serial-port reader on a pseudo-terminal (what a USB serial adapter looks like to it):
/// frames of every kind arrive decoded, with noise and a corrupted frame between them counted
/// and skipped.
#[test]
fn the_wt61cl_reader_decodes_frames_arriving_on_a_serial_line() {
    use jointwatch_rig::sensors::wt61cl_port::Wt61Port;
    use std::io::Write;
    let mut line = pty();
    let mut port = Wt61Port::open(&line.slave_path).unwrap();
    let sent: Vec<Wt61Frame> = (0..60)
        .map(|k| {
            let x = k as f64;
            match k % 3 {
                0 => Wt61Frame::Angle {
                    deg: [x * 2.5 - 70.0, 45.0 - x, 179.0 - 5.0 * x],
                    temp_c: 24.5,
                },
                1 => Wt61Frame::Accel {
                    g: [0.01 * x, -1.0, 0.5],
                    temp_c: 24.5,
                },
                _ => Wt61Frame::Gyro {
                    dps: [x, -x, 1000.0 - x],
                    temp_c: 24.5,
                },
            }
        })
        .collect();
    // Line noise first, a stray header byte in it.
    let mut bytes = vec![0x00, 0x13, 0x55];
    for (k, f) in sent.iter().enumerate() {
        let mut b = f.encode();
        if k == 30 {
            // A frame hit by line noise: its checksum no longer fits.
            b[4] ^= 0x20;
        }
        bytes.extend_from_slice(&b);
    }
    line.master.write_all(&bytes).unwrap();
    let expected: Vec<Wt61Frame> = sent
        .iter()
        .enumerate()
        .filter(|(k, _)| *k != 30)
        .map(|(_, f)| Wt61Frame::decode(&f.encode()).unwrap())
        .collect();
    let mut got = Vec::new();
    let waited = std::time::Instant::now();
    while got.len() < expected.len() {
        assert!(
            waited.elapsed() < std::time::Duration::from_secs(60),
            "{} of {} frames",
            got.len(),
            expected.len()
        );
        port.poll(|f, t| {
            assert!(t > 0);
            got.push(f);
        })
        .unwrap();
    }
    assert_eq!(got, expected);
    let c = port.counts();
    // Bad: the 11 bytes from the stray header on, and the corrupted frame.
    assert_eq!((c.frames, c.bad_frames), (59, 2), "{c:?}");
    assert_eq!(c.bytes, bytes.len() as u64);
    assert!(c.skipped_bytes >= 3, "{c:?}");
    // A device that is not there is named.
    let e = Wt61Port::open("/dev/jointwatch-no-such-tty")
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("/dev/jointwatch-no-such-tty") && e.contains("115200 8N1"),
        "{e}"
    );
}

/// `jointwatch sensor wt61cl` on a line that keeps sending (as the sensor does, about 100 Hz):
/// the frames as JSON, then the counts; a line that stays silent is exit 2 with what to check.
#[test]
fn sensor_wt61cl_prints_what_the_line_carries_and_names_a_silent_device() {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let mut line = pty();
    let mut child = Command::new(env!("CARGO_BIN_EXE_jointwatch"))
        .args(["sensor", "wt61cl", "--device", &line.slave_path])
        .args(["--count", "3", "--seconds", "60", "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let angle = Wt61Frame::Angle {
        deg: [10.0, -20.0, 30.0],
        temp_c: 25.0,
    };
    let waited = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(
            waited.elapsed() < std::time::Duration::from_secs(60),
            "no end"
        );
        line.master.write_all(&angle.encode()).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let out = child.wait_with_output().unwrap();
    let lines = json_output(&out);
    assert_eq!(lines.len(), 4, "{lines:?}");
    for l in &lines[..3] {
        assert_eq!(l["type"], "angle");
        let v: Vec<f64> = serde_json::from_value(l["values"].clone()).unwrap();
        assert!(
            (v[0] - 10.0).abs() < 0.01 && (v[1] + 20.0).abs() < 0.01,
            "{l}"
        );
    }
    assert_eq!(lines[3]["type"], "counts");
    assert!(lines[3]["frames"].as_u64().unwrap() >= 3, "{}", lines[3]);
    // Nothing on the line: exit 2 and what to check.
    let quiet = pty();
    let out = Command::new(env!("CARGO_BIN_EXE_jointwatch"))
        .args([
            "sensor",
            "wt61cl",
            "--device",
            &quiet.slave_path,
            "--seconds",
            "0.2",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains(&quiet.slave_path) && e.contains("115200"), "{e}");
}

/// The emulated rig's WT61CL on a serial line (`produce emulate --serve-wt61cl PATH`) read by
/// the serial reader (`sensor wt61cl --device PATH`): all three frame kinds arrive, the attitude
/// one within the emulator's range.
#[test]
fn the_emulated_wt61cl_serves_its_frames_on_a_serial_line() {
    use std::process::Command;
    let cell = crate::pipeline::Cell::new("wt61_serve");
    let dir = crate::cli::TempDir::new("wt61serve");
    let link = dir.0.join("wt61cl");
    let link_s = link.display().to_string();
    let mut producer = cell.spawn(
        "producer",
        &[
            "produce",
            "emulate",
            "--robot",
            "w1",
            "--duration",
            "600",
            "--serve-wt61cl",
            &link_s,
        ],
    );
    let waited = std::time::Instant::now();
    while !link.exists() {
        assert!(
            waited.elapsed() < std::time::Duration::from_secs(60),
            "no {link_s}"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let out = Command::new(env!("CARGO_BIN_EXE_jointwatch"))
        .args(["sensor", "wt61cl", "--device", &link_s, "--count", "30"])
        .args(["--seconds", "60", "--json"])
        .output()
        .unwrap();
    producer.stop(std::time::Duration::from_secs(2));
    let lines = json_output(&out);
    for kind in ["angle", "accel", "gyro"] {
        assert!(
            lines.iter().any(|l| l["type"] == kind),
            "no {kind}: {lines:?}"
        );
    }
    for l in lines.iter().filter(|l| l["type"] == "angle") {
        let v: Vec<f64> = serde_json::from_value(l["values"].clone()).unwrap();
        assert!(v.iter().all(|a| a.abs() <= 180.0), "{l}");
    }
    let counts = lines.last().unwrap();
    assert_eq!(counts["type"], "counts");
    assert_eq!(counts["bad_frames"], 0, "{counts}");
}
