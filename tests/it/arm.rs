//! A loaded, warming arm end to end: the emulated arm yields under gravity, carries a
//! pick-and-place payload and grows as it warms, and its controller reports torques,
//! temperatures and payload; `produce emulate --record` and `dataset` write them in the feed's
//! signal columns, `produce live` reads them over RTDE (a signal the controller lacks named
//! once and left out, or stood in for by the currents), and `sensor rtde` shows them; the
//! daemon's engine tracks the growth and the registrations' creep instead of raising them.

use std::process::Stdio;

use jointwatch_feed::{Feed, FeedReader, FeedRow, SignalColumns};
use jointwatch_kin::gravity::gravity_torques;
use jointwatch_kin::{LinkMasses, RobotModel};

use crate::cli::{TempDir, jw};
use crate::live::{free_tcp, free_udp, serving_emulator};
use crate::pipeline::Cell;

const SOFT: &[&str] = &[
    "--joint-stiffness",
    "0,2.5e5,2.5e5,5e4,5e4,5e4",
    "--payload-cycle",
    "0/5@0,0,60",
    "--warmup",
    "12,20",
];

fn read_all(path: &str) -> Feed {
    Feed::from_reader(
        FeedReader::open(std::path::Path::new(path)).unwrap(),
        jointwatch_feed::BadRows::Strict,
    )
    .unwrap()
}

fn ok(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The mean distance (mm) between the recorded positions and FK of `q(row)`.
fn mean_miss(m: &RobotModel, rows: &[FeedRow], q: impl Fn(&FeedRow) -> [f64; 6]) -> f64 {
    rows.iter()
        .map(|r| {
            let p = m.fk(&q(r)).translation.vector;
            (nalgebra::Vector3::new(r.pose[0], r.pose[1], r.pose[2]) - p).norm()
        })
        .sum::<f64>()
        / rows.len() as f64
}

#[test]
fn the_emulated_arm_bends_under_the_load_its_controller_reports() {
    let dir = TempDir::new("arm_emulate");
    let feed = dir.file("soft.csv");
    let mut args = vec![
        "produce",
        "emulate",
        "--robot",
        "arm1",
        "--max-rate",
        "--duration",
        "30",
        "--seed",
        "4",
        "--optical-noise-mm",
        "0.05,0.05",
        "--record",
        &feed,
    ];
    args.extend_from_slice(SOFT);
    let cell = Cell::new("arm_emulate");
    ok(&cell.cmd(&args).stderr(Stdio::piped()).output().unwrap());
    let f = read_all(&feed);
    assert_eq!(f.signals, SignalColumns::ALL);
    assert!(
        f.meta.get("cell").unwrap().contains("joint stiffness"),
        "{:?}",
        f.meta
    );
    let m = RobotModel::ur10();
    let links = LinkMasses::ur10();
    // The payload alternates at move boundaries, as the program says.
    let masses: Vec<f64> = f
        .rows
        .iter()
        .map(|r| r.signals.payload.unwrap().mass_kg)
        .collect();
    let changes = masses.windows(2).filter(|w| w[0] != w[1]).count();
    assert!(changes >= 4, "{changes} payload changes in 30 s");
    assert!(masses.iter().all(|&k| k == 0.0 || k == 5.0));
    // The drives hold against gravity: the reported torques are minus the gravity torques of
    // the reported joints (within the torque noise, friction while moving, and the growth).
    let mut worst = 0.0f64;
    for r in f.rows.iter().step_by(25) {
        let p = r.signals.payload.unwrap();
        let g = gravity_torques(&m.frames(&r.q.unwrap()), &links, &p);
        let t = r.signals.torques_nm.unwrap();
        for j in 1..3 {
            worst = worst.max((t[j] + g[j]).abs());
        }
    }
    assert!(
        worst < 8.0,
        "reported torques {worst} Nm off minus gravity's"
    );
    // The pose shows the joints yielding by torque over stiffness: the rigid model misses it
    // by more than the compliant one does.
    let stiffness = [0.0, 2.5e5, 2.5e5, 5e4, 5e4, 5e4];
    let early: Vec<FeedRow> = f.rows[..500].to_vec();
    let rigid = mean_miss(&m, &early, |r| r.q.unwrap());
    let compliant = mean_miss(&m, &early, |r| {
        let q = r.q.unwrap();
        let g = gravity_torques(&m.frames(&q), &links, &r.signals.payload.unwrap());
        std::array::from_fn(|j| {
            if stiffness[j] == 0.0 {
                q[j]
            } else {
                q[j] + (g[j] / stiffness[j]).to_degrees()
            }
        })
    });
    assert!(
        rigid > 0.1 && compliant < 0.6 * rigid,
        "rigid {rigid} mm, compliant {compliant} mm"
    );
    // It warms: the joints' temperatures rise, and 30 s into a 20 s time constant the links
    // have most of their 12 K.
    let first = f.rows[0].signals.temperatures_c.unwrap();
    let last = f.rows.last().unwrap().signals.temperatures_c.unwrap();
    for j in 0..6 {
        assert!((24.5..25.5).contains(&first[j]), "{first:?}");
        assert!(
            last[j] - first[j] > 0.5 * 0.77 * 12.0,
            "{first:?} -> {last:?}"
        );
    }
}

#[test]
fn a_rigid_arm_records_no_signal_columns_unless_asked_and_dataset_writes_them() {
    let dir = TempDir::new("arm_dataset");
    let (plain, asked, data) = (
        dir.file("plain.csv"),
        dir.file("asked.csv"),
        dir.file("db.csv"),
    );
    let cell = Cell::new("arm_dataset");
    let run = |out: &str, extra: &[&str]| {
        let mut a = vec![
            "produce",
            "emulate",
            "--robot",
            "arm2",
            "--max-rate",
            "--duration",
            "2",
            "--record",
            out,
        ];
        a.extend_from_slice(extra);
        ok(&cell.cmd(&a).stderr(Stdio::piped()).output().unwrap());
    };
    run(&plain, &[]);
    run(&asked, &["--controller-signals"]);
    assert_eq!(read_all(&plain).signals, SignalColumns::NONE);
    let a = read_all(&asked);
    assert_eq!(a.signals, SignalColumns::ALL);
    assert!(
        a.rows
            .iter()
            .all(|r| r.signals.payload.unwrap().mass_kg == 0.0)
    );
    let mut args = vec![
        "dataset",
        "--program",
        "random",
        "--freq",
        "120",
        "--fault-deg",
        "0.5",
        "--duration",
        "2",
        "--output",
        &data,
    ];
    args.extend_from_slice(SOFT);
    ok(&jw(&args, ""));
    let d = read_all(&data);
    assert_eq!(d.signals, SignalColumns::ALL);
    assert!(
        d.rows
            .iter()
            .all(|r| r.signals.torques_nm.is_some() && r.label.is_some())
    );
    // Nonsense is refused naming the flag.
    for (flag, value) in [
        ("--payload-cycle", "0/heavy"),
        ("--joint-stiffness", "0,1,2"),
    ] {
        let bad = cell
            .cmd(&[
                "produce",
                "emulate",
                "--robot",
                "arm2",
                "--duration",
                "1",
                flag,
                value,
            ])
            .stderr(Stdio::piped())
            .output()
            .unwrap();
        assert_eq!(bad.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&bad.stderr).contains(flag));
    }
}

#[test]
fn produce_live_records_the_controllers_signals_and_names_what_it_lacks() {
    let cell = Cell::new("arm_live");
    let dir = TempDir::new("arm_live");
    let (natnet, rtde) = (
        format!("127.0.0.1:{}", free_udp()),
        format!("127.0.0.1:{}", free_tcp()),
    );
    let mut args = vec![
        "--robot",
        "arm3",
        "--duration",
        "60",
        "--serve-natnet",
        &natnet,
        "--serve-rtde",
        &rtde,
        "--controller-lacks",
        "actual_current_as_torque,payload_cog",
    ];
    args.extend_from_slice(SOFT);
    let _emulator = serving_emulator(&cell, &args, 2);
    let live = |feed: &str, extra: &[&str]| {
        let mut a = vec![
            "produce",
            "live",
            "--robot",
            "arm3",
            "--natnet",
            &natnet,
            "--rigid-body",
            "tool",
            "--rtde",
            &rtde,
            "--duration",
            "2",
            "--record",
            feed,
        ];
        a.extend_from_slice(extra);
        let out = cell.cmd(&a).stderr(Stdio::piped()).output().unwrap();
        ok(&out);
        (
            read_all(feed),
            String::from_utf8_lossy(&out.stderr).to_string(),
        )
    };
    // Without torque constants: the controller's lack is named once, its torques left out.
    let (f, log) = live(&dir.file("a.csv"), &[]);
    for lacking in ["actual_current_as_torque", "payload_cog"] {
        assert_eq!(
            log.matches(&format!("NOT_FOUND for {lacking}")).count(),
            1,
            "{log}"
        );
    }
    assert_eq!(
        f.signals,
        SignalColumns {
            torques: false,
            temperatures: true,
            payload: true
        }
    );
    assert!(f.rows.iter().all(|r| {
        let t = r.signals.temperatures_c.unwrap();
        t.iter().all(|c| (20.0..45.0).contains(c)) && r.signals.payload.is_some()
    }));
    // With them: the currents times the constants (the emulated controller's own).
    let k: Vec<String> = jointwatch_rig::served::EMULATED_TORQUE_CONSTANTS
        .iter()
        .map(f64::to_string)
        .collect();
    let (f, _) = live(&dir.file("b.csv"), &["--torque-constants", &k.join(",")]);
    assert!(f.signals.torques);
    let m = RobotModel::ur10();
    for r in f.rows.iter().step_by(50) {
        let g = gravity_torques(
            &m.frames(&r.q.unwrap()),
            &LinkMasses::ur10(),
            &r.signals.payload.unwrap(),
        );
        let t = r.signals.torques_nm.unwrap();
        assert!(
            (t[1] + g[1]).abs() < 10.0,
            "shoulder {} Nm against gravity's {}",
            t[1],
            g[1]
        );
    }
    // sensor rtde shows them too, and says what the controller lacks.
    let out = cell
        .cmd(&[
            "sensor",
            "rtde",
            "--controller",
            &rtde,
            "--count",
            "20",
            "--json",
        ])
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    ok(&out);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("NOT_FOUND for actual_current_as_torque")
    );
    let first: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().next().unwrap()).unwrap();
    assert!(
        first["joint_temperatures"]
            .as_array()
            .is_some_and(|t| t.len() == 6),
        "{first}"
    );
    assert!(first.get("torques_nm").is_none(), "{first}");
}

/// `produce emulate` of a random program at full speed into `out`, with `extra` flags.
fn emulate_random(cell: &Cell, robot: &str, out: &str, seed: &str, seconds: &str, extra: &[&str]) {
    let mut a = vec![
        "produce",
        "emulate",
        "--robot",
        robot,
        "--max-rate",
        "--program",
        "random",
        "--seed",
        seed,
        "--duration",
        seconds,
        "--record",
        out,
    ];
    a.extend_from_slice(extra);
    ok(&cell.cmd(&a).stderr(Stdio::piped()).output().unwrap());
}

fn summary(out: &std::process::Output) -> serde_json::Value {
    ok(out);
    let last = String::from_utf8_lossy(&out.stdout)
        .lines()
        .last()
        .unwrap()
        .to_string();
    serde_json::from_str(&last).unwrap()
}

/// `commission` on 120 s of a soft arm's pick-and-place fits its joints' compliances from the
/// controller's torques, leaves the residual at the noise a rigid cell's commissioning
/// leaves, and with that baseline a new run of the same cell raises nothing while healthy
/// (where the rigid baseline raises false faults by the dozen) and still raises a 0.1 deg
/// offset on its joint.
#[test]
fn commissioning_a_loaded_soft_arm_fits_its_compliance_and_quiets_it() {
    let dir = TempDir::new("arm_commission");
    let cell = Cell::new("arm_commission");
    let emulate = |out: &str, seed: &str, seconds: &str, extra: &[&str]| {
        emulate_random(&cell, "arm4", out, seed, seconds, extra)
    };
    let (rec, run, nominal) = (
        dir.file("comm.csv"),
        dir.file("run.csv"),
        dir.file("nominal.csv"),
    );
    emulate(&rec, "101", "120", &SOFT[..4]);
    let mut faulty = SOFT[..4].to_vec();
    faulty.extend(["--fault", "joint=2,deg=0.1,at=60,until=80"]);
    emulate(&run, "202", "120", &faulty);
    // The same program and noise on a rigid arm: what commissioning leaves there is the noise.
    emulate(&nominal, "101", "120", &["--controller-signals"]);
    let commission = |input: &str, out: &str, extra: &[&str]| {
        let mut a = vec!["commission", input, "-o", out, "--json"];
        a.extend_from_slice(extra);
        let o = jw(&a, "");
        (summary(&o), String::from_utf8_lossy(&o.stderr).to_string())
    };
    let (elastic_json, rigid_json) = (dir.file("elastic.json"), dir.file("rigid.json"));
    let (elastic, log) = commission(&rec, &elastic_json, &[]);
    let (rigid, _) = commission(&rec, &rigid_json, &["--rigid"]);
    let (nom, _) = commission(&nominal, &dir.file("nom.json"), &["--rigid"]);
    assert_eq!(elastic["calibration"]["compliance_load"], "torques");
    assert_eq!(rigid["calibration"]["compliance_load"], "rigid");
    let c = elastic["model"]["compliance_deg_per_knm"]
        .as_array()
        .unwrap();
    let want = jointwatch_kin::gravity::compliance_deg_per_knm(2.5e5);
    for j in [1, 2] {
        let got = c[j].as_f64().unwrap();
        assert!(
            (got / want - 1.0).abs() < 0.15,
            "joint {}: {got} vs {want}",
            j + 1
        );
    }
    assert!(log.contains("joint6: not excited"), "{log}");
    assert!(log.contains("joint2.compliance_deg_per_knm"), "{log}");
    let rms = |b: &serde_json::Value, a: usize| b["rms_after"][a].as_f64().unwrap();
    for a in 0..6 {
        assert!(
            rms(&elastic, a) < 1.1 * rms(&nom, a),
            "axis {a}: {elastic} vs {nom}"
        );
    }
    // The new run with each baseline.
    let diagnose = |feed: &str, b: &str| {
        summary(&jw(&["diagnose", feed, "--baseline", b, "--json"], ""))["scores"].clone()
    };
    let (with, without) = (diagnose(&run, &elastic_json), diagnose(&run, &rigid_json));
    assert_eq!(with["false_raises"], 0, "{with}");
    assert!(without["false_raises"].as_u64().unwrap() >= 10, "{without}");
    let episode = &with["episodes"][0];
    assert_eq!(
        (episode["joint"].as_u64(), episode["wrong_raises"].as_u64()),
        (Some(2), Some(0)),
        "{with}"
    );
    assert!(
        episode["latency_s"].as_f64().is_some_and(|l| l < 1.0),
        "{with}"
    );
    // The same recordings without the torques: the gravity model with the controller's
    // payload loads the joints, in commissioning and in the daemon alike.
    let strip = |from: &str, to: &str| {
        let f = read_all(from);
        let cols = jointwatch_feed::FeedColumns {
            joints: true,
            joint_times: false,
            labels: true,
            signals: SignalColumns {
                torques: false,
                ..SignalColumns::ALL
            },
        };
        std::fs::write(to, jointwatch_feed::feed_bytes(&f.meta, cols, &f.rows)).unwrap();
    };
    let (rec_nt, run_nt, nt_json) = (
        dir.file("comm_nt.csv"),
        dir.file("run_nt.csv"),
        dir.file("nt.json"),
    );
    strip(&rec, &rec_nt);
    strip(&run, &run_nt);
    let (gravity, _) = commission(&rec_nt, &nt_json, &[]);
    assert_eq!(gravity["calibration"]["compliance_load"], "gravity model");
    let c = gravity["model"]["compliance_deg_per_knm"]
        .as_array()
        .unwrap();
    for j in [1, 2] {
        let got = c[j].as_f64().unwrap();
        assert!(
            (got / want - 1.0).abs() < 0.15,
            "gravity model, joint {}: {got} vs {want}",
            j + 1
        );
    }
    let scores = diagnose(&run_nt, &nt_json);
    assert_eq!(scores["false_raises"], 0, "{scores}");
    assert_eq!(scores["episodes"][0]["joint"].as_u64(), Some(2), "{scores}");
}

/// `commission` on `rec`, then `diagnose` of `run` with that baseline: its JSON lines and
/// its summary's scores.
fn commission_and_diagnose(
    rec: &str,
    run: &str,
    baseline: &str,
) -> (Vec<serde_json::Value>, serde_json::Value) {
    ok(&jw(&["commission", rec, "-o", baseline], ""));
    let out = jw(&["diagnose", run, "--baseline", baseline, "--json"], "");
    let lines = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (lines, summary(&out)["scores"].clone())
}

/// The times of the diagnosis's events of `kind` within `span` (s).
fn events_in(lines: &[serde_json::Value], kind: &str, span: std::ops::Range<f64>) -> Vec<f64> {
    lines
        .iter()
        .filter(|l| l["kind"] == kind)
        .filter_map(|l| l["t_s"].as_f64())
        .filter(|t| span.contains(t))
        .collect()
}

/// The soft, loaded arm warming by 12 K from a cold commissioning (its time constant cut to
/// 5 min so that a test sees it whole): the daemon's engine tracks the links' growth instead of
/// raising it, and a 0.1 deg step on joint 3 late in the warm-up is raised on joint 3 and held
/// for the two minutes it lasts (the growth estimate never takes it in).
#[test]
fn a_warming_arm_is_tracked_not_raised_and_a_long_step_is_held() {
    let dir = TempDir::new("arm_warm");
    let cell = Cell::new("arm_warm");
    let (rec, run, baseline) = (
        dir.file("comm.csv"),
        dir.file("run.csv"),
        dir.file("b.json"),
    );
    let emulate = |out: &str, seed: &str, seconds: &str, extra: &[&str]| {
        let mut a = SOFT[..4].to_vec();
        a.extend_from_slice(&["--warmup", "12,300"]);
        a.extend_from_slice(extra);
        emulate_random(&cell, "arm5", out, seed, seconds, &a)
    };
    emulate(&rec, "101", "120", &[]);
    emulate(
        &run,
        "202",
        "1200",
        &["--fault", "joint=3,deg=0.1,at=900,until=1020"],
    );
    let (lines, s) = commission_and_diagnose(&rec, &run, &baseline);
    // 20 minutes, 12 K of growth (0.3 mm and more at the tool): at most a couple of false events.
    assert!(s["false_raises"].as_u64().unwrap() <= 3, "{s}");
    let e = &s["episodes"][0];
    assert_eq!(
        (e["joint"].as_u64(), e["wrong_raises"].as_u64()),
        (Some(3), Some(0)),
        "{s}"
    );
    // Raised once in the episode and held to its end.
    let in_episode = |k: &str| events_in(&lines, k, 900.0..1021.0);
    assert_eq!(in_episode("raised").len(), 1, "{lines:?}");
    let cleared = in_episode("cleared");
    assert!(
        cleared.iter().all(|&t| t >= 1020.0),
        "cleared at {cleared:?} before the repair"
    );
}

/// The camera's registration and the marker body's on the flange creeping (toward 0.35 mm
/// and 0.016 deg, and 0.25 mm and 0.013 deg, with a 1 h time constant: about 0.4 mm an hour
/// at the tool at first) after a commissioning without creep: the engine tracks the creep
/// instead of raising it, and a 0.1 deg step on joint 2 late in the half-hour run is raised on
/// joint 2, once, while it lasts. Restarted 25 min in from the state it saved, it stays quiet
/// and raises the step; restarted from the commissioned registrations, it does not.
#[test]
fn a_creeping_registration_is_tracked_not_raised_and_a_step_is_raised() {
    let dir = TempDir::new("arm_creep");
    let cell = Cell::new("arm_creep");
    let (rec, run, baseline) = (
        dir.file("comm.csv"),
        dir.file("run.csv"),
        dir.file("b.json"),
    );
    let base = ["--camera-error", "1,-2,1.5,0.05,-0.05,0.1"];
    emulate_random(&cell, "arm6", &rec, "103", "120", &base);
    let mut creeping = base.to_vec();
    creeping.extend_from_slice(&[
        "--camera-creep",
        "0.25,-0.2,0.15,0.012,-0.01,0",
        "--tool-creep",
        "-0.15,0.15,0.12,0.01,0.008,0",
        "--creep-time-constant-s",
        "3600",
        "--fault",
        "joint=2,deg=0.1,at=1680,until=1740",
    ]);
    emulate_random(&cell, "arm6", &run, "204", "1800", &creeping);
    let (lines, s) = commission_and_diagnose(&rec, &run, &baseline);
    // Half an hour of creep, a few tenths of a millimetre at the tool by its end: at most one
    // false event.
    assert!(s["false_raises"].as_u64().unwrap() <= 1, "{s}");
    let e = &s["episodes"][0];
    assert_eq!(
        (e["joint"].as_u64(), e["wrong_raises"].as_u64()),
        (Some(2), Some(0)),
        "{s}"
    );
    assert_eq!(
        events_in(&lines, "raised", 1680.0..1741.0).len(),
        1,
        "{lines:?}"
    );

    // Restarted 25 min in, the detector goes on from the creep it tracked, saved in a file
    // (`--tracked-state`, as the daemon's state directory keeps it): started again from the
    // commissioned registrations, it raises them for minutes.
    let (first, rest, state) = (
        dir.file("first.csv"),
        dir.file("rest.csv"),
        dir.file("tracked.json"),
    );
    split_feed(&run, 1500.0, &first, &rest);
    let scores = |feed: &str, extra: &[&str]| {
        let mut a = vec!["diagnose", feed, "--baseline", &baseline, "--json"];
        a.extend_from_slice(extra);
        summary(&jw(&a, ""))["scores"].clone()
    };
    let fresh = scores(&rest, &[]);
    assert!(fresh["false_raises"].as_u64().unwrap() >= 5, "{fresh}");
    let tracked = ["--tracked-state", state.as_str()];
    assert!(scores(&first, &tracked)["false_raises"].as_u64().unwrap() <= 1);
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&state).unwrap()).unwrap();
    assert!(
        saved["state"]["nuisance"]["base"][0].as_f64().unwrap() > 0.05,
        "the camera's creep along x (0.25 mm in full) is in the saved state: {saved}"
    );
    let resumed = scores(&rest, &tracked);
    assert!(resumed["false_raises"].as_u64().unwrap() <= 1, "{resumed}");
    let e = &resumed["episodes"][0];
    assert_eq!(
        (e["joint"].as_u64(), e["wrong_raises"].as_u64()),
        (Some(2), Some(0)),
        "{resumed}"
    );
}

/// Writes the rows of feed `path` before `at_s` to `before` and the others to `after`, each
/// with the feed's header.
fn split_feed(path: &str, at_s: f64, before: &str, after: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.by_ref().take_while(|l| l.starts_with('#')).collect();
    let columns = text.lines().nth(header.len()).unwrap();
    let (mut a, mut b) = (String::new(), String::new());
    for out in [&mut a, &mut b] {
        for h in header.iter().chain([&columns]) {
            out.push_str(h);
            out.push('\n');
        }
    }
    for l in lines {
        let t: f64 = l.split(',').next().unwrap().parse().unwrap();
        let out = if t < at_s { &mut a } else { &mut b };
        out.push_str(l);
        out.push('\n');
    }
    std::fs::write(before, a).unwrap();
    std::fs::write(after, b).unwrap();
}

/// `study shift` as a user runs it, on a short shift: the softer cell with the errors
/// commissioning handles beside the rigid reference, each commissioned cold on its production
/// program. Every episode is raised on the right joint first, the step held through the
/// warm-up stays raised on its joint (the growth is followed beside it), and the report, its
/// figures and its JSON are written. A shift too short for its episodes, or an unknown cell,
/// is a usage error that names the fix.
#[test]
fn the_shift_study_runs_a_short_shift_and_holds_a_step_through_the_warm_up() {
    let dir = TempDir::new("arm_shift");
    let (out, json) = (dir.file("report"), dir.file("shift.json"));
    let args = [
        "study",
        "shift",
        "--hours",
        "0.1",
        "--episodes",
        "6",
        "--cells",
        "rigid,softer-combined",
        "--seed",
        "31",
        "--out",
        &out,
        "--json",
        &json,
    ];
    ok(&jw(&args, ""));
    let report = std::fs::read_to_string(format!("{out}/report.md")).unwrap();
    assert!(report.contains("## Targets") && report.contains("## Commissioning"));
    for svg in ["shift_1.svg", "shift_growth.svg"] {
        assert!(
            std::path::Path::new(&format!("{out}/{svg}")).exists(),
            "{svg}"
        );
    }
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = r["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for row in rows {
        let label = &row["label"];
        assert_eq!(row["network"]["runs"], 6, "{label}");
        assert_eq!(row["network"]["right"], 1.0, "{label}: {}", row["network"]);
        assert_eq!(row["glrt"]["right"], 1.0, "{label}: {}", row["glrt"]);
    }
    let held = r["targets"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| {
            let t = t["target"].as_str().unwrap();
            t.starts_with("softer-combined:") && t.contains("held")
        })
        .expect("the held step's target");
    assert_eq!(held["met"], true, "{held}");

    let bad = jw(
        &["study", "shift", "--hours", "0.1", "--episodes", "48"],
        "",
    );
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--episodes"));
    let bad = jw(&["study", "shift", "--cells", "rigid,wobbly"], "");
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("'wobbly'"));
}

/// The daemon keeps each commissioned robot's tracked slow change in its state directory: a
/// daemon that ends saves it (the camera's creep it followed), the next one goes on from it
/// (its summary after a handful of samples holds the saved state, bit for bit), and one on
/// another commissioning starts from that arm instead.
#[test]
fn the_daemon_keeps_the_tracked_state_across_restarts() {
    let dir = TempDir::new("arm_keep");
    let cell = Cell::new("arm_keep");
    let (rec, other, run) = (
        dir.file("comm.csv"),
        dir.file("other.csv"),
        dir.file("run.csv"),
    );
    let (baseline, other_baseline, states) =
        (dir.file("b.json"), dir.file("b2.json"), dir.file("state"));
    emulate_random(&cell, "k", &rec, "105", "120", &[]);
    emulate_random(&cell, "k", &other, "106", "120", &[]);
    ok(&jw(&["commission", &rec, "-o", &baseline], ""));
    ok(&jw(&["commission", &other, "-o", &other_baseline], ""));
    // A camera that creeps by 1 mm along x within a minute and a half (no temperatures move:
    // the saved fit has no slope, so nothing but the saved state moves the resumed chain).
    let creep = [
        "--camera-creep",
        "1,0,0,0,0,0",
        "--creep-time-constant-s",
        "20",
    ];
    emulate_random(&cell, "k", &run, "207", "100", &creep);
    let daemon = |b: &str, extra: &[&str]| {
        let mut a = vec!["--baseline", b, "--state-dir", states.as_str()];
        a.extend_from_slice(extra);
        cell.daemon("k1", &a)
    };
    let replay = |speed: &str| {
        cell.spawn(
            "replay",
            &["produce", "replay", &run, "--robot", "k1", "--speed", speed],
        )
    };
    let first = daemon(&baseline, &[]);
    let mut r = replay("10");
    assert!(
        r.wait_timeout(std::time::Duration::from_secs(120))
            .is_some_and(|s| s.success())
    );
    let ended = crate::pipeline::finish(first);
    let tracked = ended.robots[0]
        .tracked
        .expect("a commissioned robot tracks its arm");
    assert!(tracked.base[0] > 0.3, "{ended:?}");
    let tracked = serde_json::to_value(tracked).unwrap();
    let file = format!("{states}/k1.tracked.json");
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    assert_eq!(saved["state"]["nuisance"], tracked, "{saved}");
    assert_eq!(saved["robot"], "k1");

    // The next daemon, a few samples in: the saved state, not the commissioned arm.
    let few = ["--exit-after-samples", "20"];
    let next = daemon(&baseline, &few);
    let _r = replay("1");
    let mut next = next;
    assert!(
        next.wait_timeout(std::time::Duration::from_secs(60))
            .is_some()
    );
    let s = crate::pipeline::summary_of(next);
    assert_eq!(
        serde_json::to_value(s.robots[0].tracked).unwrap(),
        tracked,
        "{s:?}"
    );
    drop(_r);

    // Another commissioning: its own arm, the file replaced at the end.
    let other_daemon = daemon(&other_baseline, &few);
    let _r = replay("1");
    let mut other_daemon = other_daemon;
    assert!(
        other_daemon
            .wait_timeout(std::time::Duration::from_secs(60))
            .is_some()
    );
    let s = crate::pipeline::summary_of(other_daemon);
    assert_eq!(s.robots[0].tracked.map(|t| t.base[0]), Some(0.0), "{s:?}");
    let replaced: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    assert_ne!(
        replaced["commissioned_from_sha256"],
        saved["commissioned_from_sha256"]
    );
}
