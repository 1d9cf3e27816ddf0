//! Criterion benches of the parts of one residual-model engine step, to show where the
//! step's time goes: the sample check, the chain's frames, the residual, the projections, the
//! residual state's push (frames, projections, ring; and with the nuisance tracked), the scores and features of a window, and
//! the whole step (on a healthy arm, where the gate decides without the network) in the same
//! run; and the whole step on a commissioned cell (an arm 2 mm off its table, a camera 6 ms
//! late: the calibrated chain with its tilts, every pose paired with interpolated joints).
//! `cargo bench --bench engine_parts`.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use jointwatch_detect::engine::model::residual_features_of_z;
use jointwatch_detect::engine::sample::check;
use jointwatch_detect::engine::{DecisionConfig, ResidualState, RobotEngine, nuisance};
use jointwatch_detect::registry::load_model;
use jointwatch_detect::residual::projector::Projector;
use jointwatch_detect::residual::{NoiseModel, Projection, best_of, residual};
use jointwatch_kin::RobotModel;
use jointwatch_kin::fk::{Chain, ChainFrames};

const N: usize = 4096;

/// Not inlined, so that the bench keeps every frame, as the daemon does.
#[inline(never)]
fn frames_of(chain: &Chain, q: &[f64; 6]) -> ChainFrames {
    chain.frames(q)
}

fn parts(c: &mut Criterion) {
    let input = jointwatch_rig::emulator::healthy_samples(N, 1);
    let ms: Vec<_> = input.iter().map(|s| check(s, 1, None).unwrap()).collect();
    let mut k = 0usize;
    let mut next = || {
        k = (k + 1) % N;
        k
    };
    c.bench_function("sample check", |b| {
        b.iter(|| check(black_box(&input[next()]), 1, None).is_ok())
    });
    let chain = Chain::new(&RobotModel::ur10());
    let q: Vec<[f64; 6]> = ms.iter().map(|m| m.joints.unwrap()).collect();
    c.bench_function("chain frames", |b| {
        b.iter(|| frames_of(&chain, black_box(&q[next()])).tool.translation.x)
    });
    let frames: Vec<_> = q.iter().map(|q| chain.frames(q)).collect();
    c.bench_function("pose residual", |b| {
        b.iter(|| {
            let i = next();
            residual(&ms[i].position, &ms[i].rotation, black_box(&frames[i].tool))[3]
        })
    });
    let noise = NoiseModel::isotropic(0.2, 0.05);
    let projector = Projector::new(&noise.information().unwrap()).unwrap();
    c.bench_function("projections (residual included)", |b| {
        b.iter(|| {
            let i = next();
            projector
                .project(black_box(&frames[i]), &ms[i].position, &ms[i].rotation)
                .s[0]
        })
    });
    let mut state = ResidualState::new("ur10", 50, &noise, None).unwrap();
    c.bench_function("residual state push (frames, projections, ring)", |b| {
        b.iter(|| state.push(black_box(&ms[next()])).is_some())
    });
    // The same with the slow change that is not a fault tracked, as a commissioned cell
    // has it: the sample's eleven nuisance directions taken in while healthy, the chain
    // moved every 64 samples.
    let mut tracked = ResidualState::new("ur10", 50, &noise, None).unwrap();
    tracked.track_nuisance(nuisance::WINDOWS);
    c.bench_function("residual state push, nuisance tracked", |b| {
        b.iter(|| {
            let pushed = tracked.push(black_box(&ms[next()])).is_some();
            tracked.settle_nuisance(nuisance::NuisanceGate::Healthy);
            pushed
        })
    });
    let sums: Vec<Projection> = (0..N)
        .map(|i| {
            let mut p = Projection::default();
            for j in 0..6 {
                p.s[j] = ((i * 7 + j) % 13) as f64 - 6.0;
                p.i[j] = 1.0 + j as f64;
            }
            p
        })
        .collect();
    c.bench_function("window scores and features", |b| {
        b.iter(|| {
            let sc = black_box(&sums[next()]).scores();
            let x = residual_features_of_z(&sc.z, 16.0);
            x[0] + best_of(&sc.z).1 + sc.offsets[0]
        })
    });
    let model = Arc::new(load_model("builtin:residual").unwrap());
    let mut engine = RobotEngine::new(1, model, DecisionConfig::default());
    engine_steps(
        c,
        "whole engine step (builtin:residual, healthy arm)",
        &mut engine,
        &input,
    );
}

/// Times `engine`'s step on `input` (its first 200 samples warm it up), samples renumbered
/// and re-stamped as a stream going on.
fn engine_steps(
    c: &mut Criterion,
    name: &str,
    engine: &mut RobotEngine,
    input: &[jointwatch_ipc::PoseSample],
) {
    for s in &input[..200] {
        let _ = engine.process(s, s.sensor_time_ns, &mut |_| {});
    }
    let (mut i, mut seq) = (200usize, 200u64);
    c.bench_function(name, |b| {
        b.iter(|| {
            let mut s = input[i];
            s.seq = seq;
            s.sensor_time_ns = 1_000_000_000 + seq * 4_000_000;
            seq += 1;
            i = if i + 1 == input.len() { 200 } else { i + 1 };
            let mut events = 0u32;
            let _ = engine.process(black_box(&s), s.sensor_time_ns, &mut |_| events += 1);
            events
        })
    });
}

/// The whole step on a commissioned cell whose pose lags its joints by 6 ms: commissioned
/// rigid (the chain alone), with its compliances loaded by the gravity model (no torques in
/// the samples: one more chain and the gravity torques per sample), and a soft, loaded arm
/// whose samples carry the controller's torques.
fn commissioned(c: &mut Criterion) {
    use jointwatch_detect::baseline::CommissionOptions;
    use jointwatch_kin::Payload;
    use jointwatch_rig::emulator::{ArmSpec, CellSpec, MechanicsSpec};
    let geometric = CellSpec {
        arm: ArmSpec::DhError {
            mm: 2.0,
            deg: 0.1,
            seed: 1,
        },
        stream_delay_ms: 6.0,
        ..CellSpec::default()
    };
    let rigid = CommissionOptions {
        compliance: false,
        ..CommissionOptions::default()
    };
    commissioned_step(
        c,
        "whole engine step (commissioned cell: calibrated chain, 6 ms delay)",
        geometric.clone(),
        rigid,
    );
    commissioned_step(
        c,
        "whole engine step (commissioned cell, compliance loaded by the gravity model)",
        geometric.clone(),
        CommissionOptions::default(),
    );
    let soft = CellSpec {
        mechanics: MechanicsSpec {
            stiffness_nm_per_rad: [0.0, 2.5e5, 2.5e5, 5e4, 5e4, 5e4],
            payload_cycle: vec![
                Payload::NONE,
                Payload {
                    mass_kg: 5.0,
                    cog_mm: [0.0, 0.0, 60.0],
                },
            ],
            ..MechanicsSpec::default()
        },
        ..geometric
    };
    commissioned_step(
        c,
        "whole engine step (commissioned soft arm, compliance loaded by the samples' torques)",
        soft,
        CommissionOptions::default(),
    );
}

fn commissioned_step(
    c: &mut Criterion,
    name: &str,
    cell: jointwatch_rig::emulator::CellSpec,
    opts: jointwatch_detect::baseline::CommissionOptions,
) {
    use jointwatch_feed::wire::Stamps;
    use jointwatch_kin::ToUr;
    use jointwatch_rig::emulator::{Emulator, EmulatorConfig, Program};
    use jointwatch_rig::emulator::{row_from_frame, sample_from_frame};
    let model = RobotModel::ur10();
    let cfg = EmulatorConfig {
        cell,
        ..EmulatorConfig::realistic(model.clone(), 250.0, 2)
    };
    let mut e = Emulator::new(cfg, Program::random(&model, 2, 60.0)).unwrap();
    let frames: Vec<_> = (0..30_000 + N).map(|_| e.next_frame()).collect();
    let rows: Vec<_> = frames[..30_000].iter().map(row_from_frame).collect();
    let b = jointwatch_detect::commission::commission(
        &rows,
        &ToUr::IDENTITY,
        &model,
        opts,
        "bench",
        "-",
    )
    .unwrap();
    let input: Vec<_> = frames[30_000..]
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let t = 1_000_000_000 + k as u64 * 4_000_000;
            sample_from_frame(f, 1, k as u64, Stamps::same(t), t, 0, &ToUr::IDENTITY)
        })
        .collect();
    use jointwatch_detect::engine::Detector;
    let net = Arc::new(load_model("builtin:residual").unwrap());
    // The daemon's default (the network on the sequential statistics) beside the window
    // network, the default before it.
    for (detector, which) in [
        (Detector::NetworkSequential, ""),
        (Detector::Network, ", window network"),
    ] {
        let engine = || {
            RobotEngine::with_baseline(
                1,
                net.clone(),
                DecisionConfig::default(),
                Some(&b),
                detector,
            )
            .unwrap()
        };
        // The cell stays healthy on its samples, checked once through them. (Not after the
        // timing: criterion wraps the input as often as the machine's speed allows, and each
        // wrap jumps the arm back, which no stream does; after millions of them the window
        // network once raised joint 2.)
        let mut check = engine();
        for s in &input {
            let _ = check.process(s, s.sensor_time_ns, &mut |_| {});
        }
        assert_eq!(
            check.raised_joint(),
            None,
            "{name}{which}: the commissioned cell stays healthy"
        );
        engine_steps(c, &format!("{name}{which}"), &mut engine(), &input);
    }
}

criterion_group!(benches, parts, commissioned);
criterion_main!(benches);
