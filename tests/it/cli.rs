//! The `jointwatch` binary as a user runs it: kinematics filters, dataset, train, eval; their
//! error messages and exit codes; byte-for-byte determinism.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

/// Runs the binary with `args`, feeding `stdin`.
pub fn jw(args: &[&str], stdin: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_jointwatch"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary runs");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    child.wait_with_output().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A fresh temporary directory for one test, removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(name: &str) -> Self {
        let p = std::env::temp_dir().join(format!("jw-it-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }
    pub fn file(&self, name: &str) -> String {
        self.0.join(name).display().to_string()
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn fk_then_ik_round_trips_through_csv() {
    let out = jw(
        &["kin", "fk", "--model", "ur10-paper"],
        "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n30,-120,130,-30,40,30\n0,-90,90,0,0,0\n",
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    let fk = text(&out.stdout);
    let lines: Vec<&str> = fk.lines().collect();
    assert_eq!(lines.len(), 3);
    assert!(lines[0].starts_with("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,r00"));
    let x: f64 = lines[1].split(',').next().unwrap().parse().unwrap();
    assert!((x - 572.7).abs() < 1e-3, "{}", lines[1]);
    // Feed FK's output (it has both r.. and Euler columns) back to IK.
    let out = jw(&["kin", "ik", "--model", "ur10-paper"], &fk);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let ik = text(&out.stdout);
    assert!(ik.starts_with("case,q1_deg"));
    let case0: Vec<&str> = ik.lines().skip(1).filter(|l| l.starts_with("0,")).collect();
    assert!(case0.len() >= 2 && case0.len() <= 8);
    assert!(
        case0
            .iter()
            .any(|l| l
                .starts_with("0,30.000000,-120.000000,130.000000,-30.000000,40.000000,30.000000")),
        "{ik}"
    );
    // Euler-only input works too.
    let out = jw(
        &["kin", "ik", "--model", "ur10-paper"],
        "x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n572.7,59.837,473.358,165.557,64.975,121.313\n",
    );
    assert!(out.status.success());
    assert!(text(&out.stdout).lines().count() > 1);
    // A pose out of reach is named and fails the run; the reachable ones still get their rows.
    let poses =
        "x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n5000,0,0,0,0,0\n612,-256.1,815.3,180,0,90\n";
    let out = jw(&["kin", "ik"], poses);
    assert_eq!(out.status.code(), Some(2));
    let e = text(&out.stderr);
    assert!(e.contains("stdin line 2: pose is out of reach"), "{e}");
    assert!(e.contains("1 of 2 poses had no solution"), "{e}");
    assert!(
        text(&out.stdout)
            .lines()
            .skip(1)
            .all(|l| l.starts_with("1,"))
    );
    assert!(text(&out.stdout).lines().count() > 1);
    let out = jw(&["kin", "ik", "--allow-unreachable"], poses);
    assert!(out.status.success());
}

#[test]
fn malformed_rows_name_the_line_and_column() {
    let out = jw(
        &["kin", "fk"],
        "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n0,0,0,0,0,0\n0,abc,0,0,0,0\n",
    );
    assert_eq!(out.status.code(), Some(2));
    let e = text(&out.stderr);
    assert!(
        e.contains("stdin: line 3, column q2_deg: cannot parse 'abc'"),
        "{e}"
    );
    let out = jw(&["kin", "fk"], "q1_deg,q2_deg\n0,0\n");
    assert!(text(&out.stderr).contains("column q3_deg: required column is missing"));
    let out = jw(
        &["kin", "ik"],
        "x_mm,y_mm,z_mm,r00,r01,r02,r10,r11,r12,r20,r21,r22\n500,0,500,2,0,0,0,1,0,0,0,1\n",
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("line 2, column r00: r00..r22 is not a rotation matrix"));
    let out = jw(&["kin", "fk", "--model", "nosuch"], "");
    assert!(text(&out.stderr).contains("unknown kinematic model 'nosuch'"));
}

#[test]
fn a_calibrated_model_file_is_accepted() {
    let dir = TempDir::new("model");
    let out = jw(&["kin", "model", "--model", "ur10"], "");
    let toml = text(&out.stdout).replace("163.941", "164.0");
    let path = dir.file("cell7.toml");
    std::fs::write(&path, toml).unwrap();
    let out = jw(
        &["kin", "fk", "--model", &path],
        "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n0,0,0,0,0,0\n",
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stdout)
            .lines()
            .nth(1)
            .unwrap()
            .contains(",-256.200000,"),
        "{}",
        text(&out.stdout)
    );
}

fn dataset(dir: &TempDir, name: &str, extra: &[&str]) -> String {
    let f = dir.file(name);
    let mut args = vec!["dataset", "--freq", "50", "--fault-deg", "1", "-o", &f];
    args.extend_from_slice(extra);
    let out = jw(&args, "");
    assert!(out.status.success(), "{}", text(&out.stderr));
    f
}

#[test]
fn datasets_and_models_are_deterministic_and_eval_scores_them() {
    let dir = TempDir::new("train");
    let noisy = [
        "--pos-noise-mm",
        "0.2",
        "--rot-noise-deg",
        "0.05",
        "--seed",
        "9",
    ];
    let a = dataset(&dir, "a.csv", &noisy);
    let b = dataset(&dir, "b.csv", &noisy);
    assert!(
        std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
        "same seed, same dataset bytes"
    );
    let c = dataset(
        &dir,
        "c.csv",
        &[
            "--pos-noise-mm",
            "0.2",
            "--rot-noise-deg",
            "0.05",
            "--seed",
            "10",
        ],
    );
    assert!(
        std::fs::read(&a).unwrap() != std::fs::read(&c).unwrap(),
        "another seed, other bytes"
    );
    let head = std::fs::read_to_string(&a).unwrap();
    assert!(head.starts_with("# jointwatch feed v1\n# model: ur10-paper\n"));
    assert!(head.contains("# seed: 9\n") && head.contains("# pos_noise_mm: 0.2\n"));
    assert_eq!(
        head.lines().filter(|l| !l.starts_with('#')).count(),
        1 + 1400
    );

    let clean = dataset(&dir, "clean.csv", &[]);
    let m1 = dir.file("m1.json");
    let m2 = dir.file("m2.json");
    for m in [&m1, &m2] {
        let out = jw(
            &[
                "train",
                "--data",
                &clean,
                "--seed",
                "4",
                "--max-epochs",
                "40",
                "--name",
                "m",
                "-q",
                "-o",
                m,
            ],
            "",
        );
        assert!(out.status.success(), "{}", text(&out.stderr));
        assert!(text(&out.stderr).contains("psi (eq. 12)"));
    }
    let (b1, b2) = (
        std::fs::read_to_string(&m1).unwrap(),
        std::fs::read_to_string(&m2).unwrap(),
    );
    assert!(b1 == b2, "same seed, same model bytes");
    let out = jw(
        &[
            "eval", "--model", &m1, "--data", &clean, "--split", "test", "--json",
        ],
        "",
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    let e: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(e["samples"], 210);
    let psi = e["psi"].as_f64().unwrap();
    assert!(
        psi > 11.0 / 12.0,
        "a trained network beats the all-zero output: psi {psi}"
    );
    // The model's split is tied to its data file.
    let out = jw(
        &["eval", "--model", &m1, "--data", &a, "--split", "test"],
        "",
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("needs the file the model was trained on"));
}

#[test]
fn bad_feeds_are_reported_and_counted() {
    let dir = TempDir::new("badfeed");
    let clean = dataset(&dir, "clean.csv", &[]);
    let mut text_in = std::fs::read_to_string(&clean).unwrap();
    text_in = text_in.replacen("\n0.020000,", "\n0.020000x,", 1);
    let bad = dir.file("bad.csv");
    std::fs::write(&bad, &text_in).unwrap();
    let m = dir.file("m.json");
    let out = jw(
        &["train", "--data", &bad, "--max-epochs", "2", "-q", "-o", &m],
        "",
    );
    assert!(out.status.success());
    assert!(
        text(&out.stderr).contains("skipped 1 bad rows"),
        "{}",
        text(&out.stderr)
    );
    let out = jw(
        &[
            "train",
            "--data",
            &bad,
            "--strict",
            "--max-epochs",
            "2",
            "-q",
            "-o",
            &m,
        ],
        "",
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("line 19, column t_s"),
        "{}",
        text(&out.stderr)
    );
    let out = jw(
        &[
            "eval",
            "--model",
            Path::new(&dir.file("none.json")).to_str().unwrap(),
            "--data",
            &clean,
        ],
        "",
    );
    assert!(text(&out.stderr).contains("none.json"));
    // A feed whose joints are in a convention nothing can convert is refused, naming it.
    let alien = dir.file("alien.toml");
    let mut model = jointwatch_kin::RobotModel::ur10();
    model.convention = None;
    model.joints[1].offset_deg = 45.0;
    std::fs::write(&alien, model.to_toml()).unwrap();
    for (name, declared) in [
        ("bogus.csv", "bogus".to_string()),
        ("alien.csv", alien.clone()),
    ] {
        let f = dir.file(name);
        let body = std::fs::read_to_string(&clean).unwrap();
        std::fs::write(
            &f,
            body.replacen("# model: ur10-paper", &format!("# model: {declared}"), 1),
        )
        .unwrap();
        let out = jw(&["diagnose", &f], "");
        assert_eq!(out.status.code(), Some(2), "{name}");
        let e = text(&out.stderr);
        assert!(
            e.contains(&format!("declares '# model: {declared}'")),
            "{e}"
        );
    }
    let e = text(&jw(&["diagnose", &dir.file("alien.csv")], "").stderr);
    assert!(e.contains("cannot tell its joint convention"), "{e}");
    // Bytes that are not text are named by their line, once (an endless device too).
    let binary = dir.file("binary.csv");
    std::fs::write(&binary, [b'#', b' ', 0xff, 0xfe, b'\n']).unwrap();
    for f in [binary.as_str(), "/dev/urandom"] {
        let out = jw(&["diagnose", f], "");
        assert_eq!(out.status.code(), Some(2), "{f}");
        let e = text(&out.stderr);
        assert!(
            e.contains(&format!("{f}: line 1: is not UTF-8 text")),
            "{e}"
        );
        assert_eq!(e.matches("line").count(), 1, "{e}");
    }
}

/// `commission` refuses what it cannot use, with exit code 2 and a reason, and writes nothing;
/// on a real cell's recording it writes the baseline and the model, and `diagnose` uses them.
#[test]
fn commission_refuses_bad_recordings_and_learns_a_real_cell() {
    use jointwatch_feed::{FeedColumns, FeedMeta, FeedWriter};
    use jointwatch_kin::RobotModel;
    use jointwatch_rig::emulator::row_from_frame;
    use jointwatch_rig::emulator::{
        ArmSpec, CellSpec, Emulator, EmulatorConfig, FaultSpec, Program,
    };
    let dir = TempDir::new("commission");
    let out = dir.file("b.json");
    // The paper's database: every class but the first is faulty.
    let paper = dataset(&dir, "paper.csv", &[]);
    let o = jw(&["commission", &paper, "-o", &out], "");
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("labelled faulty"),
        "{}",
        text(&o.stderr)
    );
    // Its healthy first class alone is too short.
    let short = dir.file("short.csv");
    let head: Vec<String> = std::fs::read_to_string(&paper)
        .unwrap()
        .lines()
        .take(150)
        .map(str::to_string)
        .collect();
    std::fs::write(&short, head.join("\n") + "\n").unwrap();
    let o = jw(&["commission", &short, "-o", &out], "");
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("at least 1000 rows over 20 s"),
        "{}",
        text(&o.stderr)
    );
    assert!(!Path::new(&out).exists(), "nothing written");
    // A cell whose arm is 2 mm / 0.1 deg off its table, the pose stamped at its exposure and
    // the joints at theirs (6 ms apart): the two stamps leave no delay to find.
    let cell = CellSpec {
        arm: ArmSpec::DhError {
            mm: 2.0,
            deg: 0.1,
            seed: 9,
        },
        stream_delay_ms: 6.0,
        stamp_apart: true,
        ..CellSpec::default()
    };
    let write = |name: &str, seconds: f64, faults: Vec<FaultSpec>, seed: u64| {
        let model = RobotModel::ur10();
        let cfg = EmulatorConfig {
            cell: cell.clone(),
            faults,
            ..EmulatorConfig::realistic(model.clone(), 250.0, seed)
        };
        let mut e = Emulator::new(cfg, Program::random(&model, seed, 60.0)).unwrap();
        let mut meta = FeedMeta::default();
        meta.push("model", "ur10");
        let cols = FeedColumns {
            joint_times: true,
            ..FeedColumns::LABELLED
        };
        let path = dir.file(name);
        let file = std::fs::File::create(&path).unwrap();
        let mut w = FeedWriter::new(std::io::BufWriter::new(file), &meta, cols).unwrap();
        loop {
            let f = e.next_frame();
            if f.t_s >= seconds {
                break;
            }
            w.write_row(&row_from_frame(&f)).unwrap();
        }
        w.finish().unwrap();
        path
    };
    let healthy = write("healthy.csv", 120.0, vec![], 31);
    assert!(
        std::fs::read_to_string(&healthy)
            .unwrap()
            .contains(",joints_t_s,")
    );
    let model_out = dir.file("arm.toml");
    let o = jw(
        &[
            "commission",
            &healthy,
            "-o",
            &out,
            "--model-out",
            &model_out,
        ],
        "",
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    // Every direction any recording identifies: the 31 geometric ones and the delay's, and the
    // compliance of each joint the arm's own weight loads enough (the rows carry no torques:
    // the gravity model's loads).
    let identified: Vec<usize> = err
        .split("identified ")
        .nth(1)
        .and_then(|t| t.split(" parameter").next())
        .map(|t| t.split(" of the ").filter_map(|n| n.parse().ok()).collect())
        .unwrap_or_default();
    assert!(
        identified.len() == 2 && identified[0] == identified[1] && identified[0] >= 31,
        "{err}"
    );
    assert!(err.contains("gravity model"), "{err}");
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert!(b["stream_delay_ms"].as_f64().unwrap().abs() < 0.1, "{b}");
    assert!(
        std::fs::read_to_string(&model_out)
            .unwrap()
            .contains("convention = \"ur\"")
    );
    let faulty = write(
        "faulty.csv",
        12.0,
        vec![FaultSpec {
            joint: 2,
            deg: 0.1,
            at_s: 6.0,
            until_s: None,
            ramp_s: 0.0,
        }],
        32,
    );
    let o = jw(&["diagnose", &faulty, "--baseline", &out, "--json"], "");
    assert!(o.status.success(), "{}", text(&o.stderr));
    let lines = text(&o.stdout);
    let raised: Vec<serde_json::Value> = lines
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["kind"] == "raised")
        .collect();
    assert_eq!(raised.len(), 1, "{lines}");
    assert_eq!(raised[0]["joint"], 2, "{lines}");
    assert!(raised[0]["t_s"].as_f64().unwrap() > 6.0, "{lines}");
}

#[test]
fn a_controllers_calibration_file_becomes_a_model_file() {
    let dir = TempDir::new("urcal");
    let conf = crate::support::repo_path("tests/data/ur10_calibration.conf");
    let arm = dir.file("arm.toml");
    let o = jw(
        &[
            "kin",
            "import-ur-calibration",
            &conf.display().to_string(),
            "-o",
            &arm,
        ],
        "",
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let toml = std::fs::read_to_string(&arm).unwrap();
    assert!(toml.contains("convention = \"ur\""), "{toml}");
    // The same forward kinematics as the library's import.
    let q = "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n10,-80,70,-60,80,20\n";
    let fk = jw(&["kin", "fk", "--model", &arm], q);
    assert!(fk.status.success(), "{}", text(&fk.stderr));
    let cal = jointwatch_detect::calib::ur_calibration::UrCalibration::load(&conf).unwrap();
    let model = cal.apply(&jointwatch_kin::RobotModel::ur10(), "x");
    let want = model
        .fk(&[10.0, -80.0, 70.0, -60.0, 80.0, 20.0])
        .translation
        .vector;
    let row = text(&fk.stdout).lines().nth(1).unwrap().to_string();
    let x: f64 = row.split(',').next().unwrap().parse().unwrap();
    assert!((x - want.x).abs() < 1e-5, "{row} vs {want}");
    // A malformed file names its line and key.
    let bad = dir.file("bad.conf");
    std::fs::write(&bad, "[mounting]\ndelta_a = [1, 2, x, 4, 5, 6]\n").unwrap();
    let o = jw(&["kin", "import-ur-calibration", &bad, "-o", &arm], "");
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("line 2, key delta_a"),
        "{}",
        text(&o.stderr)
    );
}

/// A run that could only report nothing, or a wrong number, fails instead: a feed with no usable
/// row, one with too many bad rows, an out-of-range angle, and an endless line.
#[test]
fn unusable_feeds_fail_instead_of_reporting_nothing() {
    let dir = TempDir::new("unusable");
    let clean = dataset(&dir, "clean.csv", &[]);
    let body = std::fs::read_to_string(&clean).unwrap();
    let (comments, rows): (Vec<&str>, Vec<&str>) = body.lines().partition(|l| l.starts_with('#'));
    let write = |name: &str, rows: &[String]| {
        let f = dir.file(name);
        let mut s = comments.join("\n");
        for r in rows {
            s.push('\n');
            s.push_str(r);
        }
        s.push('\n');
        std::fs::write(&f, s).unwrap();
        f
    };
    // Column 4 (roll_deg) of data row i replaced by `v` where `pick(i)`.
    let with_roll = |pick: &dyn Fn(usize) -> bool, v: &str| -> Vec<String> {
        rows.iter()
            .enumerate()
            .map(|(i, r)| {
                if i == 0 || !pick(i) {
                    return r.to_string();
                }
                let mut f: Vec<&str> = r.split(',').collect();
                f[4] = v;
                f.join(",")
            })
            .collect()
    };
    let header_only = write("header_only.csv", &[rows[0].to_string()]);
    let all_bad = write("all_bad.csv", &with_roll(&|_| true, "x"));
    let one_huge = write("one_huge.csv", &with_roll(&|i| i == 5, "1e308"));
    let many_huge = write(
        "many_huge.csv",
        &with_roll(&|i| (5..40).contains(&i), "1e308"),
    );
    let nan = write("nan.csv", &with_roll(&|i| i % 10 == 3, "NaN"));

    for (f, says) in [
        (&header_only, "it has no usable row"),
        (&all_bad, "it has no usable row"),
        (&many_huge, "more than the 1.0% allowed"),
        (&nan, "is not a finite number"),
    ] {
        let m = dir.file("m.json");
        let train = [
            "train",
            "--data",
            f.as_str(),
            "--max-epochs",
            "1",
            "-q",
            "-o",
            &m,
        ];
        for cmd in [vec!["diagnose", f.as_str()], train.to_vec()] {
            let out = jw(&cmd, "");
            let e = text(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{cmd:?}: {e}");
            assert!(e.contains(says), "{cmd:?}: {e}");
        }
        assert!(!Path::new(&m).exists(), "a refused run writes no model");
    }
    let e = text(&jw(&["diagnose", &many_huge], "").stderr);
    assert!(
        e.contains("line 22, column roll_deg: 1e308 is out of range"),
        "{e}"
    );
    // One bad row in 1,400 is within the share: skipped, counted, and not raised as a fault.
    let out = jw(&["diagnose", &one_huge], "");
    let o = text(&out.stdout);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(o.contains("1 bad rows skipped"), "{o}");
    assert!(o.contains("raised with the right joint: 6"), "{o}");
    assert!(!o.contains("+57"), "{o}");
    // Every event under the wire's name for its kind (a drift was printed as "other").
    assert!(!o.contains(" other ") && !o.contains(" unknown "), "{o}");
    // A larger allowance lets the run go on; --strict refuses the first bad row.
    let out = jw(&["diagnose", &many_huge, "--max-bad-share", "0.05"], "");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let out = jw(&["diagnose", &one_huge, "--strict"], "");
    assert_eq!(out.status.code(), Some(2));

    // An endless line is refused at its bound, not read into memory.
    let out = jw(&["diagnose", "/dev/zero"], "");
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("/dev/zero: line 1: is longer than 64 KiB"),
        "{}",
        text(&out.stderr)
    );
}
