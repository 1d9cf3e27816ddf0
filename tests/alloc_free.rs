//! Zero heap allocations per sample in the daemon's steady state, counted by a global
//! allocator. Its own test binary: the counting allocator must not see other tests.
//!
//! The daemon runs its real loop (event mode: epoll wake-up, drain, engine, decision; spin
//! mode: the same without wake-ups) on a thread whose allocations are counted; the producer
//! publishes from the main thread, uncounted.
//!
//! Publishing a fault event is not allocation-free: iceoryx2 0.10 allocates one small `Rc` per
//! loaned sample. Events are state changes, not per-sample work; the last run pins that cost at
//! exactly one allocation per event, so that any other allocation shows up.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use jointwatch::daemon::watchdog::Watchdog;
use jointwatch::daemon::{Daemon, DaemonConfig, RobotConfig, RunLimits, WaitMode};
use jointwatch::kin::RobotModel;
use jointwatch::rig::emulator::{Emulator, EmulatorConfig, Program};
use jointwatch::rig::producer::PosePublisher;
use jointwatch_ipc::{DomainConfig, RobotName, flags};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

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
/// the daemon then pairs every pose with joints interpolated from its history.
fn delayed_baseline(dir: &std::path::Path) -> std::path::PathBuf {
    use jointwatch::detect::baseline::{Baseline, CommissionOptions};
    use jointwatch::rig::emulator::CellSpec;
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
        .map(|_| jointwatch::rig::emulator::row_from_frame(&e.next_frame()))
        .collect();
    let b = Baseline::commission(
        &rows,
        &jointwatch::kin::ToUr::IDENTITY,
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
    let path = dir.join("delayed.json");
    b.save(&path).unwrap();
    path
}

fn run_mode(
    mode: WaitMode,
    tag: &str,
    bench_every: u64,
    model: &str,
    baseline: Option<&std::path::Path>,
) -> (u64, u64) {
    DomainConfig::remove_leftovers_of_dead(&format!("jwt_alloc_{tag}"), None);
    let domain = DomainConfig::new(&format!("jwt_alloc_{tag}_{}", std::process::id()));
    let robot = RobotName::new("alloc-r1").unwrap();
    let warmup = 1000u64;
    let measured = 5000u64;
    let cfg = DaemonConfig {
        domain: domain.domain.clone(),
        mode,
        status_interval_ms: 3_600_000,
        stale_after_ms: 3_600_000,
        robots: vec![RobotConfig {
            name: robot.to_string(),
            model: model.into(),
            baseline: baseline.map(|p| p.display().to_string()),
        }],
        ..Default::default()
    };
    let limits = RunLimits {
        exit_after_samples: Some(warmup + measured + 1),
        bench_event_every: bench_every,
        stall_after_samples: None,
    };
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    // iceoryx2 ports are not Send: the daemon is built on its own thread.
    let handle = std::thread::spawn(move || {
        let daemon = Daemon::new(cfg, limits).expect("daemon starts");
        ready_tx.send(()).unwrap();
        COUNT_HERE.with(|c| c.set(true));
        let summary = daemon.run(&mut Watchdog::disabled()).expect("daemon runs");
        COUNT_HERE.with(|c| c.set(false));
        summary
    });
    ready_rx.recv().unwrap();
    let mut out = PosePublisher::new(&domain, &robot).unwrap();
    let model = RobotModel::ur10();
    // A cell as the baseline knows it: the delayed one when there is a baseline.
    let emu_cfg = EmulatorConfig {
        cell: jointwatch::rig::emulator::CellSpec {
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
    let mut publish = |n: u64| {
        for _ in 0..n {
            let f = emu.next_frame();
            out.send(|seq, now| {
                jointwatch::rig::emulator::sample_from_frame(
                    &f,
                    id,
                    seq,
                    jointwatch::feed::wire::Stamps::of(t0, 1.0, f.t_s, f.joints_t_s, 0.0),
                    now,
                    flags::ORIENTATION_OPTICAL,
                    &jointwatch::kin::ToUr::IDENTITY,
                )
            })
            .unwrap();
            std::thread::sleep(Duration::from_micros(200));
        }
    };
    std::thread::sleep(Duration::from_millis(200));
    publish(warmup);
    std::thread::sleep(Duration::from_millis(300));
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    publish(measured);
    std::thread::sleep(Duration::from_millis(300));
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    // One more sample ends the run.
    publish(1);
    let summary = handle.join().expect("daemon thread");
    drop(out);
    domain.remove_leftovers();
    assert_eq!(summary.robots[0].counters.samples_in, warmup + measured + 1);
    assert_eq!(summary.robots[0].counters.lost, 0);
    if bench_every == 0 {
        assert_eq!(
            summary.robots[0].counters.events_out, 1,
            "{tag}: a healthy run makes only the start event: {:?}",
            summary.robots[0]
        );
    }
    if let Some(expected) = measured.checked_div(bench_every) {
        assert!(
            summary.robots[0].counters.events_out > expected,
            "the bench setting produced events"
        );
    }
    (after - before, measured)
}

/// One test function: the counter is global, so the runs must not overlap.
#[test]
fn steady_state_allocates_nothing_per_sample_and_an_event_costs_one() {
    let dir = std::env::temp_dir().join(format!("jw-alloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let delayed = delayed_baseline(&dir);
    for (mode, tag, model, baseline) in [
        (WaitMode::Spin, "spin", "builtin:residual", None),
        (WaitMode::Event, "event", "builtin:residual", None),
        (WaitMode::Spin, "paper", "builtin:paper", None),
        (
            WaitMode::Event,
            "delayed",
            "builtin:residual",
            Some(delayed.as_path()),
        ),
    ] {
        let (allocs, samples) = run_mode(mode, tag, 0, model, baseline);
        println!("{tag} ({model}): {allocs} heap allocations while processing {samples} samples");
        assert_eq!(
            allocs, 0,
            "{tag} mode, {model}: {allocs} allocations for {samples} samples"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
    let (allocs, samples) = run_mode(WaitMode::Spin, "events", 1, "builtin:residual", None);
    println!(
        "spin, an event per sample: {allocs} heap allocations for {samples} samples and events"
    );
    assert_eq!(
        allocs, samples,
        "one allocation per loaned event sample, nothing else"
    );
}
