//! The live inputs end to end: the emulator serving its rig's own protocols (NatNet, RTDE),
//! `produce live` reading them into the daemon, a scheduled offset raised on its joint; and
//! the errors a user meets when a source is not there.

use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::Value;

use crate::pipeline::{Cell, finish, json_lines, kinds};
use jointwatch_util::child::ChildGuard;

fn port_of(addr: String) -> u16 {
    addr.rsplit(':').next().unwrap().parse().unwrap()
}

pub(crate) fn free_udp() -> u16 {
    port_of(jointwatch_cell::free_loopback(true).unwrap())
}

pub(crate) fn free_tcp() -> u16 {
    port_of(jointwatch_cell::free_loopback(false).unwrap())
}

/// Starts `produce emulate ARGS` and waits until it says it serves `n` protocols.
pub(crate) fn serving_emulator(cell: &Cell, args: &[&str], n: usize) -> ChildGuard {
    let mut full = vec!["produce", "emulate"];
    full.extend_from_slice(args);
    let (em, rest) = cell.inner().spawn_serving(&full, n).unwrap();
    drop(rest);
    em.into_guard()
}

/// Ports for a Motive and a controller, and the emulator serving both for `robot` for
/// `seconds` with `extra` arguments.
pub(crate) fn serving_rig(
    cell: &Cell,
    robot: &str,
    seconds: &str,
    extra: &[&str],
) -> (String, String, ChildGuard) {
    let (natnet, rtde) = (
        format!("127.0.0.1:{}", free_udp()),
        format!("127.0.0.1:{}", free_tcp()),
    );
    let mut args = vec![
        "--robot",
        robot,
        "--duration",
        seconds,
        "--serve-natnet",
        &natnet,
        "--serve-rtde",
        &rtde,
    ];
    args.extend_from_slice(extra);
    let emulator = serving_emulator(cell, &args, 2);
    (natnet, rtde, emulator)
}

/// Runs `produce live` for `robot` from the emulated Motive at `natnet` (its `body`) and the
/// controller at `rtde` for `seconds`, with `extra` arguments, and returns its JSON summary.
pub(crate) fn produce_live(
    cell: &Cell,
    (robot, body): (&str, &str),
    (natnet, rtde): (&str, &str),
    seconds: &str,
    extra: &[&str],
) -> Value {
    let mut args = vec![
        "produce",
        "live",
        "--robot",
        robot,
        "--natnet",
        natnet,
        "--rigid-body",
        body,
        "--rtde",
        rtde,
        "--duration",
        seconds,
        "--json",
    ];
    args.extend_from_slice(extra);
    let mut live = cell.spawn("live", &args);
    let status = live
        .wait_timeout(Duration::from_secs(60))
        .expect("produce live ends");
    assert!(status.success(), "{status:?}");
    let s: Value =
        serde_json::from_slice(&live.into_child().wait_with_output().unwrap().stdout).unwrap();
    assert_eq!(
        s["schema"],
        jointwatch_rig::live::LIVE_SUMMARY_SCHEMA,
        "{s}"
    );
    s
}

#[test]
fn an_offset_served_over_natnet_and_rtde_is_raised_on_its_joint_by_produce_live() {
    let cell = Cell::new("live_chain");
    let daemon = cell.daemon("r1", &[]);
    let (mut watch, rx) = cell.watch(&["--robot", "r1", "--json", "--no-status"]);
    // Mid-move on the paper program (its move ends are the wrist singularity).
    let (natnet, rtde, _emulator) = serving_rig(
        &cell,
        "r1",
        "9",
        &[
            "--fault",
            "joint=2,deg=0.5,at=5.25,until=6.25",
            "--natnet-version",
            "3.1",
        ],
    );
    let s = produce_live(&cell, ("r1", "tool"), (&natnet, &rtde), "8", &[]);
    let events = json_lines(&rx, Duration::from_millis(500));
    watch.stop(Duration::from_secs(1));
    assert_eq!(kinds(&events, "raised"), vec![2], "{events:?}");
    assert_eq!(kinds(&events, "cleared"), vec![2], "{events:?}");
    // 8 s of a 250 Hz camera, nothing bad on the wire, the clocks' drifts found.
    let samples = s["samples"].as_u64().unwrap();
    assert!(samples > 1800, "{s}");
    for k in [
        "truncated",
        "bad_count",
        "out_of_order",
        "other",
        "untracked",
    ] {
        assert_eq!(s["natnet"][k], 0, "{k}: {s}");
    }
    assert!(s["rtde"]["data"].as_u64().unwrap() > 3500, "{s}");
    assert!(
        (s["rtde_drift_ppm"].as_f64().unwrap() + 40.0).abs() < 10.0,
        "{s}"
    );
    assert!(
        (s["natnet_drift_ppm"].as_f64().unwrap() - 25.0).abs() < 10.0,
        "{s}"
    );
    assert_eq!(s["delivery"], "confirmed");
    let d = finish(daemon);
    assert_eq!(d.robots[0].counters.lost, 0);
}

#[test]
fn produce_live_names_the_source_it_cannot_use_and_exits_2() {
    let cell = Cell::new("live_errors");
    let run = |args: &[&str]| {
        let mut full = vec![
            "produce",
            "live",
            "--robot",
            "r2",
            "--connect-timeout",
            "0.5",
        ];
        full.extend_from_slice(args);
        let out = cell.cmd(&full).stderr(Stdio::piped()).output().unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    // No Motive there.
    let nobody = format!("127.0.0.1:{}", free_udp());
    let (code, err) = run(&[
        "--natnet",
        &nobody,
        "--rigid-body",
        "1",
        "--rtde",
        "127.0.0.1:1",
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains(&format!("NatNet server {nobody}")), "{err}");
    // Motive there, but not the body; then the body, but no controller.
    let natnet = format!("127.0.0.1:{}", free_udp());
    let _emulator = serving_emulator(
        &cell,
        &[
            "--robot",
            "r2",
            "--serve-natnet",
            &natnet,
            "--duration",
            "60",
        ],
        1,
    );
    let (code, err) = run(&[
        "--natnet",
        &natnet,
        "--rigid-body",
        "wrist",
        "--rtde",
        "127.0.0.1:1",
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("rigid body 'wrist' is not in the stream") && err.contains("'tool' (1)"),
        "{err}"
    );
    let rtde = format!("127.0.0.1:{}", free_tcp());
    let (code, err) = run(&["--natnet", &natnet, "--rigid-body", "1", "--rtde", &rtde]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains(&format!("RTDE controller {rtde}")), "{err}");
}

#[test]
fn lost_tracking_a_protective_stop_and_a_restarted_controller_go_stale_never_faulty() {
    let cell = Cell::new("live_flags");
    let daemon = cell.daemon("r3", &[]);
    let (mut watch, rx) = cell.watch(&["--robot", "r3", "--json", "--no-status"]);
    let (natnet, rtde, _emulator) = serving_rig(
        &cell,
        "r3",
        "12",
        &[
            "--occlude",
            "at=2,until=3.5",
            "--protective-stop",
            "at=4.5,until=6",
            "--controller-restart-at",
            "7",
        ],
    );
    let s = produce_live(&cell, ("r3", "1"), (&natnet, &rtde), "10", &[]);
    let events = json_lines(&rx, Duration::from_millis(500));
    watch.stop(Duration::from_secs(1));
    // 1.5 s untracked and 1.5 s stopped at 250 Hz; the restart: a reconnection and poses
    // without joints while the controller was away.
    let n = |k: &str| s[k].as_u64().unwrap();
    assert!((330..=420).contains(&n("untracked")), "{s}");
    assert!((330..=420).contains(&n("not_running")), "{s}");
    assert!(n("joints_stale") >= 200, "{s}");
    assert!(n("rtde_reconnects") >= 1, "{s}");
    // Each of the three reaches the daemon as stale and back, none as a fault.
    assert!(kinds(&events, "raised").is_empty(), "{events:?}");
    let stale = events
        .iter()
        .filter(|e| e["kind"] == "sensor_stale")
        .count();
    let back = events.iter().filter(|e| e["kind"] == "sensor_back").count();
    assert!(stale >= 3 && back >= 3, "{events:?}");
    let d = finish(daemon);
    let r = &d.robots[0];
    assert_eq!(r.counters.lost, 0, "{d:?}");
    assert!(
        r.rejected_by["not_measurable"] >= n("untracked") + n("not_running"),
        "{d:?}"
    );
}

#[test]
fn a_controller_that_stalls_with_its_connection_open_is_reconnected_and_sensor_rtde_says_so() {
    let cell = Cell::new("live_stall");
    let daemon = cell.daemon("r7", &[]);
    let (mut watch, rx) = cell.watch(&["--robot", "r7", "--json", "--no-status"]);
    // The controller sends nothing from 3 s to 5 s, its sockets left open.
    let (natnet, rtde, _emulator) =
        serving_rig(&cell, "r7", "14", &["--controller-stall", "at=3,until=5"]);
    let s = produce_live(&cell, ("r7", "1"), (&natnet, &rtde), "8", &[]);
    let events = json_lines(&rx, Duration::from_millis(500));
    watch.stop(Duration::from_secs(1));
    let n = |k: &str| s[k].as_u64().unwrap();
    // The stall is seen, closed and the connection made again; the poses in it went without
    // joints, and those after it have them again (before, every sample from the stall on was
    // without joints).
    assert!(n("rtde_stalls") >= 1, "{s}");
    assert!(n("rtde_reconnects") >= 1, "{s}");
    assert!(n("joints_stale") >= 200, "{s}");
    assert!(n("joints_stale") < n("samples") / 2, "{s}");
    assert!(kinds(&events, "raised").is_empty(), "{events:?}");
    assert!(
        events.iter().any(|e| e["kind"] == "sensor_back"),
        "{events:?}"
    );
    finish(daemon);
    // sensor rtde on a stream that never sends reports the stall and exits 2.
    let cell2 = Cell::new("live_stall_sensor");
    let rtde2 = format!("127.0.0.1:{}", free_tcp());
    let _emulator2 = serving_emulator(
        &cell2,
        &[
            "--robot",
            "r8",
            "--duration",
            "60",
            "--serve-rtde",
            &rtde2,
            "--controller-stall",
            "at=0,until=60",
        ],
        1,
    );
    let out = cell2
        .cmd(&[
            "sensor",
            "rtde",
            "--controller",
            &rtde2,
            "--seconds",
            "30",
            "--stall-ms",
            "300",
        ])
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains(&format!("RTDE controller {rtde2}")), "{err}");
    assert!(err.contains("stalled"), "{err}");
}

#[test]
fn the_wt61cl_on_its_serial_line_orients_the_live_samples_when_asked() {
    let cell = Cell::new("live_imu");
    let dir = std::env::temp_dir().join(format!("jw_live_imu_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tty = dir.join("ttyWT61CL");
    let tty = tty.to_str().unwrap();
    let (natnet, rtde) = (
        format!("127.0.0.1:{}", free_udp()),
        format!("127.0.0.1:{}", free_tcp()),
    );
    let _emulator = serving_emulator(
        &cell,
        &[
            "--robot",
            "r4",
            "--duration",
            "30",
            "--serve-natnet",
            &natnet,
            "--serve-rtde",
            &rtde,
            "--serve-wt61cl",
            tty,
        ],
        3,
    );
    let base = [
        "produce",
        "live",
        "--robot",
        "r4",
        "--natnet",
        &natnet,
        "--rigid-body",
        "1",
        "--rtde",
        &rtde,
    ];
    // The WT61CL's orientation needs the WT61CL.
    let mut no_imu = base.to_vec();
    no_imu.extend(["--orientation", "imu"]);
    let out = cell.cmd(&no_imu).stderr(Stdio::piped()).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--imu DEV"));
    let mut args = no_imu.clone();
    args.extend(["--imu", tty, "--duration", "3", "--json"]);
    let out = cell.cmd(&args).output().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(out.status.success());
    let s: Value = serde_json::from_slice(&out.stdout).unwrap();
    let n = |k: &str| s[k].as_u64().unwrap();
    // 3 s of a 100 Hz sensor, three frame kinds each; every tracked sample after its first
    // attitude oriented by it.
    assert!(n("imu_frames") >= 600, "{s}");
    assert_eq!(n("imu_bad_frames"), 0, "{s}");
    assert!(
        n("imu_oriented") + n("imu_stale") == n("samples") && n("imu_stale") <= 10,
        "{s}"
    );
}

/// Two NatNet 4.1 frames of body 1 as files: one numbered i32::MAX, one far off.
fn spoofed_frames(dir: &crate::cli::TempDir) -> Vec<String> {
    use jointwatch_rig::natnet::encode::{FrameOut, encode_frame};
    let v = jointwatch_rig::natnet::Version { major: 4, minor: 1 };
    [i32::MAX, 7]
        .iter()
        .enumerate()
        .map(|(i, &k)| {
            let mut buf = Vec::new();
            let f = FrameOut {
                frame_number: k,
                body_id: 1,
                tracking_valid: true,
                position: [9.0, 9.0, 9.0],
                orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
                markers: [[9.0; 3]; 3],
                mean_error: 0.0,
                timestamp_s: 1.0,
                ticks: [1, 2, 3],
            };
            encode_frame(&f, "tool", v, &mut buf);
            let path = dir.file(&format!("spoof{i}.bin"));
            std::fs::write(&path, &buf).unwrap();
            path
        })
        .collect()
}

/// Sends the datagrams in `files` to 127.0.0.1:`port` every 5 ms, as uid 4242 where this
/// process is root (bash's /dev/udp, one datagram per file), else as this user.
fn spoofer(files: &[String], port: &str) -> ChildGuard {
    let sends: String = files
        .iter()
        .map(|f| format!("cat {f} > /dev/udp/127.0.0.1/{port} 2>/dev/null; "))
        .collect();
    let script = format!("while :; do {sends}sleep 0.005; done");
    // SAFETY: geteuid has no preconditions.
    let root =
        unsafe { libc::geteuid() } == 0 && Command::new("setpriv").arg("--help").output().is_ok();
    let mut c = if root {
        for f in files {
            std::os::unix::fs::chown(f, Some(4242), None).unwrap();
        }
        let mut c = Command::new("setpriv");
        c.args([
            "--reuid",
            "4242",
            "--regid",
            "4242",
            "--clear-groups",
            "bash",
            "-c",
        ]);
        c
    } else {
        let mut c = Command::new("bash");
        c.arg("-c");
        c
    };
    c.arg(&script).stdout(Stdio::null()).stderr(Stdio::null());
    ChildGuard::spawn("spoofer", &mut c).unwrap()
}

#[test]
fn produce_live_takes_the_frames_from_a_multicast_group() {
    let cell = Cell::new("live_multicast");
    let group = format!("239.255.42.99:{}", free_udp());
    let (natnet, rtde, _emulator) = serving_rig(&cell, "r5", "30", &["--natnet-multicast", &group]);
    // Meanwhile another local user (uid 4242 where this runs as root) sends frames to the
    // data port on this host's address, not to the group: a frame numbered i32::MAX (taken,
    // it would put every real frame out of order) and a pose far off. They come from the
    // server's host, so only the group they were not sent to tells them apart.
    let dir = crate::cli::TempDir::new("live_multicast_spoof");
    let data_port = group.rsplit(':').next().unwrap();
    let spoof = spoofed_frames(&dir);
    let _spoofer = spoofer(&spoof, data_port);
    let s = produce_live(
        &cell,
        ("r5", "tool"),
        (&natnet, &rtde),
        "2",
        &["--multicast", &group, "--interface", "127.0.0.1"],
    );
    // 2 s at 250 Hz, each frame once (a Motive set to multicast sends to the group only),
    // none of the spoofer's.
    assert!(s["natnet"]["frames"].as_u64().unwrap() >= 450, "{s}");
    assert_eq!(s["natnet"]["out_of_order"], 0, "{s}");
    assert_eq!(s["natnet"]["restarts"], 0, "{s}");
    // Every frame published, or counted: a pose whose joints are late past the pairing
    // window's bound (a starved machine) is dropped and counted as a waiting overflow.
    assert_eq!(
        s["samples"].as_u64().unwrap() + s["waiting_overflow"].as_u64().unwrap(),
        s["natnet"]["frames"].as_u64().unwrap(),
        "{s}"
    );
}

/// Motive restarts under a connected client (here on multicast, where its frames are back at
/// once): the client follows the new frame numbers, and the daemon is told of the break as a
/// stale period, sensor_stale then sensor_back, never a fault.
#[test]
fn a_motive_restart_is_followed_and_reaches_the_daemon_as_stale_and_back() {
    let cell = Cell::new("live_natnet_restart");
    let daemon = cell.daemon("r9", &[]);
    let (mut watch, rx) = cell.watch(&["--robot", "r9", "--json", "--no-status"]);
    let group = format!("239.255.42.98:{}", free_udp());
    let (natnet, rtde, _emulator) = serving_rig(
        &cell,
        "r9",
        "30",
        &["--natnet-multicast", &group, "--natnet-restart-at", "3"],
    );
    let s = produce_live(
        &cell,
        ("r9", "tool"),
        (&natnet, &rtde),
        "5",
        &["--multicast", &group, "--interface", "127.0.0.1"],
    );
    let events = json_lines(&rx, Duration::from_millis(500));
    watch.stop(Duration::from_secs(1));
    // The restart, and only the frames of the run that shows it out of order.
    assert_eq!(s["natnet"]["restarts"], 1, "{s}");
    assert!(s["natnet"]["out_of_order"].as_u64().unwrap() < 10, "{s}");
    assert!(s["natnet"]["frames"].as_u64().unwrap() >= 1000, "{s}");
    assert!(kinds(&events, "raised").is_empty(), "{events:?}");
    let seen: Vec<&str> = events
        .iter()
        .filter_map(|e| e["kind"].as_str())
        .filter(|k| k.starts_with("sensor_"))
        .collect();
    // (Then stale once more, when produce live has ended.)
    assert_eq!(seen[..2], ["sensor_stale", "sensor_back"], "{events:?}");
    let d = finish(daemon);
    assert_eq!(d.robots[0].counters.lost, 0, "{d:?}");
}

#[test]
fn demo_live_runs_the_whole_chain_and_raises_the_offset_on_its_joint() {
    let out = Command::new(env!("CARGO_BIN_EXE_jointwatch"))
        .args(["demo", "--live"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("produce live reads them"), "{text}");
    assert!(text.contains("FAULT RAISED on joint 3"), "{text}");
    assert!(
        text.contains("the offset was raised on the right joint and cleared"),
        "{text}"
    );
}

#[test]
fn produce_live_records_a_feed_of_its_measurable_samples() {
    let cell = Cell::new("live_record");
    let (natnet, rtde, _emulator) =
        serving_rig(&cell, "r6", "30", &["--occlude", "at=0.5,until=1"]);
    let feed = std::env::temp_dir().join(format!("jw_live_record_{}.csv", std::process::id()));
    let s = produce_live(
        &cell,
        ("r6", "tool"),
        (&natnet, &rtde),
        "2",
        &["--record", feed.to_str().unwrap()],
    );
    let mut reader = jointwatch_feed::FeedReader::open(&feed).unwrap();
    let mut rows = Vec::new();
    while let Some(r) = reader.next_row() {
        rows.push(r.unwrap());
    }
    let _ = std::fs::remove_file(&feed);
    // Every measurable sample, with its joints, in time order; none of the flagged ones.
    let n = |k: &str| s[k].as_u64().unwrap();
    assert_eq!(
        rows.len() as u64,
        n("samples") - n("untracked") - n("joints_stale") - n("not_running"),
        "{s}"
    );
    assert!(n("untracked") > 100, "{s}");
    assert!(rows.iter().all(|r| r.q.is_some()));
    assert!(rows.windows(2).all(|w| w[1].t_s > w[0].t_s));
    assert_eq!(
        reader.meta().get("generator"),
        Some("jointwatch produce live")
    );
}
