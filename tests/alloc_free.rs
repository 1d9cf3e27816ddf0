//! Zero heap allocations per sample in the daemon's steady state, per read in the WT61CL
//! serial reader, and per packet in the live producer (beyond iceoryx2's one per published
//! sample), counted by a global allocator. Its own test binary: the counting allocator
//! must not see other tests.
//!
//! The daemon runs its real loop (event mode: epoll wake-up, drain, engine, decision; spin
//! mode: the same without wake-ups) on a thread whose allocations are counted; the producer
//! publishes from the main thread, uncounted.
//!
//! Each setting runs twice, with more samples the second time, and must allocate exactly as
//! much in both: whatever a run allocates once (start-up, the summary) cancels out, and no
//! sleep has to guess when the daemon is done (each run ends by its exact sample limit).
//!
//! Publishing a message is not allocation-free: iceoryx2 0.10 allocates one small `Rc` per
//! loaned sample. Fault events are state changes and verdicts are asked for, not per-sample
//! work; the last pair of runs pins that cost at exactly one allocation per verdict, so that any
//! other allocation shows up.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use iceoryx2::prelude::*;
use jointwatch_daemon::watchdog::Watchdog;
use jointwatch_daemon::{Daemon, DaemonConfig, RobotConfig, RunLimits, WaitMode};
use jointwatch_detect::engine::Detector;
use jointwatch_ipc::{DomainConfig, EventKind, RobotName, flags, services};
use jointwatch_kin::RobotModel;
use jointwatch_rig::emulator::{Emulator, EmulatorConfig, Program};
use jointwatch_rig::producer::PosePublisher;

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

/// The tests of this binary count one at a time (the counter is global).
static COUNTED: std::sync::Mutex<()> = std::sync::Mutex::new(());

thread_local! {
    static COUNT_HERE: Cell<bool> = const { Cell::new(false) };
}

fn note() {
    if COUNT_HERE.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// A baseline commissioned from 120 s of an emulated cell whose pose lags its joints by 6 ms:
/// the daemon then pairs every pose with joints interpolated from its history, and bends them
/// by the commissioned compliances.
fn delayed_baseline(dir: &std::path::Path) -> std::path::PathBuf {
    use jointwatch_detect::baseline::CommissionOptions;
    use jointwatch_detect::commission;
    use jointwatch_rig::emulator::CellSpec;
    let model = RobotModel::ur10();
    let cfg = EmulatorConfig {
        cell: CellSpec {
            stream_delay_ms: 6.0,
            ..CellSpec::default()
        },
        ..EmulatorConfig::realistic(model.clone(), 250.0, 8)
    };
    let mut e = Emulator::new(cfg, Program::random(&model, 8, 60.0)).unwrap();
    let rows: Vec<_> = (0..30_000)
        .map(|_| jointwatch_rig::emulator::row_from_frame(&e.next_frame()))
        .collect();
    let b = commission::commission(
        &rows,
        &jointwatch_kin::ToUr::IDENTITY,
        &model,
        CommissionOptions::default(),
        "alloc test",
        "-",
    )
    .unwrap();
    assert!(
        (b.stream_delay_ms - 6.0).abs() < 0.1,
        "{}",
        b.stream_delay_ms
    );
    // Its joints' compliances too (loaded by the gravity model: the rows carry no torques), so
    // that the daemon's step bends the joints under their load on every sample.
    assert!(b.model.compliance_deg_per_knm.is_some());
    let path = dir.join("delayed.json");
    b.save(&path).unwrap();
    path
}

/// What one daemon run did, as the allocator counted it.
struct Run {
    /// Heap allocations on the daemon's thread during `Daemon::run` (start-up, every sample,
    /// the summary at the end).
    allocs: u64,
    /// Verdicts the test received.
    verdicts: u64,
}

/// The daemon in `mode` serving one robot for exactly `samples` samples (publishing a verdict
/// every `verdict_every`-th, 0: none), the producer a 5 kHz sensor.
fn run_mode(
    mode: WaitMode,
    tag: &str,
    verdict_every: u64,
    model: &str,
    baseline: Option<&std::path::Path>,
    detector: Detector,
    samples: u64,
) -> Run {
    DomainConfig::remove_leftovers_of_dead(&format!("jwt_alloc_{tag}"), None);
    let domain = DomainConfig::new(&format!("jwt_alloc_{tag}_{}", std::process::id()));
    let robot = RobotName::new("alloc-r1").unwrap();
    let cfg = DaemonConfig {
        domain: domain.domain.clone(),
        mode,
        status_interval_ms: 3_600_000,
        stale_after_ms: 3_600_000,
        verdict_every,
        detector,
        robots: vec![RobotConfig {
            name: robot.to_string(),
            model: model.into(),
            baseline: baseline.map(|p| p.display().to_string()),
        }],
        ..Default::default()
    };
    let limits = RunLimits {
        exit_after_samples: Some(samples),
    };
    // The test's own ports, up before the daemon: its start event says that its loop runs.
    let node = domain.node::<ipc::Service>("alloc-test").unwrap();
    let faults = services::fault(&node, &robot)
        .unwrap()
        .subscriber()
        .unwrap();
    let verdicts = services::verdict(&node, &robot)
        .unwrap()
        .subscriber()
        .unwrap();
    // iceoryx2 ports are not Send: the daemon is built on its own thread.
    let handle = std::thread::spawn(move || {
        let mut daemon = Daemon::new(cfg, limits).expect("daemon starts");
        COUNT_HERE.with(|c| c.set(true));
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        let summary = daemon.run(&mut Watchdog::disabled()).expect("daemon runs");
        let allocs = ALLOCATIONS.load(Ordering::Relaxed) - before;
        COUNT_HERE.with(|c| c.set(false));
        // Its ports are closed after the count: iceoryx2's teardown allocates as it likes.
        drop(daemon);
        (summary, allocs)
    });
    while !std::iter::from_fn(|| faults.receive().ok().flatten())
        .any(|e| e.kind() == Some(EventKind::DaemonStarted))
    {
        assert!(
            !handle.is_finished(),
            "{tag}: the daemon ended before it started"
        );
        std::thread::yield_now();
    }
    let mut out = PosePublisher::new(&domain, &robot).unwrap();
    let model = RobotModel::ur10();
    // A cell as the baseline knows it: the delayed one when there is a baseline.
    let emu_cfg = EmulatorConfig {
        cell: jointwatch_rig::emulator::CellSpec {
            stream_delay_ms: if baseline.is_some() { 6.0 } else { 0.0 },
            ..Default::default()
        },
        ..EmulatorConfig::realistic(model.clone(), 250.0, 3)
    };
    let mut emu = Emulator::new(emu_cfg, Program::paper(&model)).unwrap();
    let id = robot.id();
    // Sensor times from the emulated clock (the frames are 4 ms apart in it, whatever the
    // publishing pace), as the stream delay is.
    let t0 = jointwatch_ipc::time::monotonic_ns();
    let mut received = 0u64;
    for _ in 0..samples {
        let f = emu.next_frame();
        out.send(|seq, now| {
            jointwatch_rig::emulator::sample_from_frame(
                &f,
                id,
                seq,
                jointwatch_feed::wire::Stamps::of(t0, 1.0, f.t_s, f.joints_t_s, 0.0),
                now,
                flags::ORIENTATION_OPTICAL,
                &jointwatch_kin::ToUr::IDENTITY,
            )
        })
        .unwrap();
        received += std::iter::from_fn(|| verdicts.receive().ok().flatten()).count() as u64;
        // The sensor's pace (5 kHz), which the pose buffer of 256 samples absorbs.
        std::thread::sleep(Duration::from_micros(200));
    }
    let (summary, allocs) = handle.join().expect("daemon thread");
    received += std::iter::from_fn(|| verdicts.receive().ok().flatten()).count() as u64;
    drop(out);
    domain.remove_leftovers();
    let r = &summary.robots[0];
    assert_eq!(r.counters.samples_in, samples, "{tag}");
    assert_eq!(r.counters.lost, 0, "{tag}");
    assert_eq!(
        r.counters.events_out, 1,
        "{tag}: a healthy run makes only the start event: {r:?}"
    );
    if verdict_every == 0 {
        assert_eq!(received, 0, "{tag}: no verdicts asked for");
    } else {
        assert!(received > 0, "{tag}: verdicts asked for and none came");
    }
    Run {
        allocs,
        verdicts: received,
    }
}

/// One test function: the counter is global, so the runs must not overlap. Each setting runs
/// twice, with 1,500 and with 4,500 samples: whatever the run allocates (start-up, the summary)
/// it allocates in both, so the 3,000 samples more must add nothing.
#[test]
fn steady_state_allocates_nothing_per_sample_and_a_message_costs_one() {
    let _one_at_a_time = COUNTED.lock().unwrap_or_else(|e| e.into_inner());
    let dir = std::env::temp_dir().join(format!("jw-alloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let delayed = delayed_baseline(&dir);
    let (short, long) = (1_500, 4_500);
    let net = Detector::Network;
    for (mode, tag, model, baseline, detector) in [
        (WaitMode::Spin, "spin", "builtin:residual", None, net),
        (WaitMode::Event, "event", "builtin:residual", None, net),
        (WaitMode::Spin, "paper", "builtin:paper", None, net),
        (
            WaitMode::Event,
            "delayed",
            "builtin:residual",
            Some(delayed.as_path()),
            net,
        ),
        (
            WaitMode::Spin,
            "sequential",
            "builtin:residual",
            None,
            Detector::Sequential,
        ),
        (
            WaitMode::Event,
            "network-sequential",
            "builtin:residual",
            Some(delayed.as_path()),
            Detector::NetworkSequential,
        ),
    ] {
        let a = run_mode(
            mode,
            &format!("{tag}_a"),
            0,
            model,
            baseline,
            detector,
            short,
        );
        let b = run_mode(
            mode,
            &format!("{tag}_b"),
            0,
            model,
            baseline,
            detector,
            long,
        );
        println!(
            "{tag} ({model}): {} heap allocations in a run of {short} samples, {} in one of {long}",
            a.allocs, b.allocs
        );
        assert_eq!(
            b.allocs,
            a.allocs,
            "{tag} mode, {model}: {} allocations for {} more samples",
            b.allocs as i64 - a.allocs as i64,
            long - short
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
    // A verdict on every sample: each one published costs iceoryx2's one allocation.
    let a = run_mode(
        WaitMode::Spin,
        "verdicts_a",
        1,
        "builtin:residual",
        None,
        Detector::Network,
        short,
    );
    let b = run_mode(
        WaitMode::Spin,
        "verdicts_b",
        1,
        "builtin:residual",
        None,
        Detector::Network,
        long,
    );
    println!(
        "spin, a verdict per sample: {} more heap allocations for {} more verdicts",
        b.allocs - a.allocs,
        b.verdicts - a.verdicts
    );
    assert_eq!(
        b.allocs - a.allocs,
        b.verdicts - a.verdicts,
        "one allocation per loaned verdict, nothing else"
    );
}

/// The WT61CL serial reader allocates nothing per read in steady state: frames written into a
/// pseudo-terminal, read and decoded with the counter on (the runs of the test above take the
/// same lock, so that the global counter sees one at a time).
#[test]
fn the_serial_wt61cl_reader_allocates_nothing_per_read() {
    use jointwatch_rig::sensors::wt61cl::Wt61Frame;
    use jointwatch_rig::sensors::wt61cl_port::Wt61Port;
    use std::io::Write;
    use std::os::fd::FromRawFd;
    let _one_at_a_time = COUNTED.lock().unwrap_or_else(|e| e.into_inner());
    let (mut m, mut s) = (0, 0);
    // SAFETY: openpty writes two descriptors; nothing else is passed.
    let rc = unsafe {
        libc::openpty(
            &mut m,
            &mut s,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(rc, 0);
    // SAFETY: ttyname on a descriptor just opened, copied out at once; the descriptors are ours.
    let path = unsafe { std::ffi::CStr::from_ptr(libc::ttyname(s)) }
        .to_string_lossy()
        .into_owned();
    let (mut master, _slave) =
        unsafe { (std::fs::File::from_raw_fd(m), std::fs::File::from_raw_fd(s)) };
    let mut port = Wt61Port::open(&path).unwrap();
    let frame = Wt61Frame::Angle {
        deg: [1.0, 2.0, 3.0],
        temp_c: 20.0,
    }
    .encode();
    let mut got = 0u64;
    let read_all = |port: &mut Wt61Port, n: u64, got: &mut u64| {
        let target = *got + n;
        while *got < target {
            port.poll(|_, _| *got += 1).unwrap();
        }
    };
    // Warm-up: the first reads, outside the count.
    for _ in 0..20 {
        master.write_all(&frame).unwrap();
    }
    read_all(&mut port, 20, &mut got);
    COUNT_HERE.with(|c| c.set(true));
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for _ in 0..50 {
        for _ in 0..10 {
            master.write_all(&frame).unwrap();
        }
        read_all(&mut port, 10, &mut got);
    }
    let allocs = ALLOCATIONS.load(Ordering::Relaxed) - before;
    COUNT_HERE.with(|c| c.set(false));
    println!("serial reader: {allocs} heap allocations for 500 frames");
    assert_eq!(allocs, 0, "{allocs} allocations reading 500 frames");
    assert_eq!(port.counts().frames, 520);
}

/// One `produce live` run of `seconds` against an emulated Motive (fed at 500 Hz from an
/// uncounted thread) and an emulated controller: the run's allocations and samples.
fn live_run(tag: &str, seconds: f64) -> (u64, u64) {
    use jointwatch_ipc::time::monotonic_ns;
    use jointwatch_rig::live::{Controller, LiveOptions, run_live};
    use jointwatch_rig::natnet::Version;
    use jointwatch_rig::natnet::axes::MotiveAxes;
    use jointwatch_rig::natnet::client::{BodySelector, NatNetClient, NatNetOptions};
    use jointwatch_rig::natnet::encode::FrameOut;
    use jointwatch_rig::natnet::server::{NatNetServe, NatNetServer, ticks_at};
    use jointwatch_rig::rtde::{ControllerState, RtdeClient, RtdeServer};
    use jointwatch_rig::sensors::optitrack::{OpticalNoise, OpticalTracker};
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;

    DomainConfig::remove_leftovers_of_dead(&format!("jwt_alloc_{tag}"), None);
    let domain = DomainConfig::new(&format!("jwt_alloc_{tag}_{}", std::process::id()));
    let epoch = monotonic_ns();
    let rtde = RtdeServer::spawn("127.0.0.1:0", epoch, Default::default(), || {
        Box::new(|t| ControllerState {
            q_rad: [0.1 * t, -1.5, 1.2, -1.2, 1.5, 0.2],
            robot_mode: 7,
            safety_mode: 1,
            runtime_state: 2,
            ..ControllerState::default()
        })
    })
    .unwrap();
    let mut motive = NatNetServer::bind(NatNetServe {
        command: "127.0.0.1:0".parse().unwrap(),
        multicast: None,
        version: Version { major: 4, minor: 1 },
        body: ("tool".into(), 1),
    })
    .unwrap();
    let natnet_addr = motive.local_addr().unwrap().to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let feeding = stop.clone();
    // The emulated Motive: answers requests, and a frame every 2 ms once a client is there.
    let feeder = std::thread::spawn(move || {
        let mut k = 0i32;
        let axes = MotiveAxes::default();
        let tracker = OpticalTracker::paper_rig(OpticalNoise::default());
        let flange = RobotModel::ur10().fk(&[10.0, -80.0, 70.0, -60.0, 80.0, 20.0]);
        let body = tracker.camera_from_base
            * jointwatch_rig::sensors::optitrack::to_glam(&flange)
            * tracker.flange_to_body;
        let (position, orientation_xyzw) = axes.to_motive(&body);
        while !feeding.load(Ordering::Relaxed) {
            motive.poll_commands(monotonic_ns());
            if motive.clients() > 0 {
                let t = (monotonic_ns() - epoch) as f64 * 1e-9;
                k += 1;
                motive.send(&FrameOut {
                    frame_number: k,
                    body_id: 1,
                    tracking_valid: true,
                    position,
                    orientation_xyzw,
                    markers: [[0.0; 3]; 3],
                    mean_error: 0.0001,
                    timestamp_s: t,
                    ticks: [ticks_at(t - 0.003), ticks_at(t - 0.001), ticks_at(t)],
                });
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    });
    let rtde_addr = rtde.local_addr().to_string();
    let handle = std::thread::spawn(move || {
        let mut natnet = NatNetClient::connect(&NatNetOptions {
            server: natnet_addr,
            multicast: None,
            interface: std::net::Ipv4Addr::LOCALHOST,
            body: BodySelector::Id(1),
            version: None,
            timeout: Duration::from_secs(5),
        })
        .unwrap();
        let client = RtdeClient::connect(&rtde_addr, 500.0, Duration::from_secs(5)).unwrap();
        let mut controller = Controller {
            addr: rtde_addr,
            frequency_hz: 500.0,
            client: Some(client),
            request: Default::default(),
            stall_after: None,
        };
        let mut out = PosePublisher::new(&domain, &RobotName::new("alloc-live").unwrap()).unwrap();
        let opts = LiveOptions {
            axes: MotiveAxes::default(),
            tracker: OpticalTracker::paper_rig(OpticalNoise::default()),
            duration: Some(Duration::from_secs_f64(seconds)),
            orientation: jointwatch_rig::emulator::OrientationSource::Optical,
        };
        COUNT_HERE.with(|c| c.set(true));
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        let s = run_live(&mut natnet, &mut controller, None, &opts, &mut out, None).unwrap();
        let allocs = ALLOCATIONS.load(Ordering::Relaxed) - before;
        COUNT_HERE.with(|c| c.set(false));
        assert_eq!(s.natnet.truncated + s.natnet.bad_count + s.natnet.other, 0);
        (allocs, s.samples)
    });
    let got = handle.join().unwrap();
    stop.store(true, Ordering::Relaxed);
    feeder.join().unwrap();
    got
}

/// The live producer: decoding a NatNet frame and RTDE packages, mapping the clocks, pairing
/// and building the sample allocate nothing; publishing costs iceoryx2's one allocation per
/// loaned sample, so that two runs differ by exactly their difference in samples.
#[test]
fn the_live_producer_allocates_nothing_per_packet_beyond_iceoryx2s_loan() {
    let _one_at_a_time = COUNTED.lock().unwrap_or_else(|e| e.into_inner());
    let (a1, n1) = live_run("live1", 1.0);
    let (a2, n2) = live_run("live2", 3.0);
    println!("produce live: {a1} allocations for {n1} samples, {a2} for {n2}");
    assert!(n1 > 300 && n2 > n1 + 600, "{n1} and {n2} samples");
    assert_eq!(
        a2 - a1,
        n2 - n1,
        "{a1} allocations for {n1} samples, {a2} for {n2}"
    );
}
