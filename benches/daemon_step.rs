//! Criterion benches of the daemon's per-sample work: the fixed-size MLP forward pass of every
//! shipped model, and one whole engine step (check, window, features, network, decision) for
//! each shipped model (the residual one on a healthy and on a faulty arm), with the f64
//! training form of the network as the baseline measured in the same run.
//! `cargo bench --bench daemon_step`.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use jointwatch_detect::engine::{DecisionConfig, Detector, RobotEngine};
use jointwatch_detect::model_file::ModelFile;
use jointwatch_detect::registry::load_model;
use jointwatch_nn::fixed::FixedMlp;

fn mlp(c: &mut Criterion) {
    let paper =
        ModelFile::from_json(jointwatch_detect::registry::BUILTIN_PAPER_MODEL, "paper").unwrap();
    let net = FixedMlp::<6, 13, 6>::from_mlp(&paper.mlp()).unwrap();
    let x = [0.1, -0.2, 0.3, 0.4, -0.5, 0.6];
    c.bench_function("fixed mlp 6-13-6 forward (paper network)", |b| {
        b.iter(|| net.forward(black_box(&x)))
    });
    // The baseline in the same run: the f64 training form of the same network.
    let f64_net = paper.mlp();
    let (mut h, mut y) = ([0.0; 13], [0.0; 6]);
    c.bench_function("mlp 6-13-6 forward (f64 training form, baseline)", |b| {
        b.iter(|| {
            f64_net.forward_into(black_box(&x), &mut h, &mut y);
            y[0]
        })
    });
    let residual = ModelFile::from_json(
        jointwatch_detect::registry::BUILTIN_RESIDUAL_MODEL,
        "residual",
    )
    .unwrap();
    let net = FixedMlp::<7, 13, 6>::from_mlp(&residual.mlp()).unwrap();
    let x = [0.1, -0.2, 0.3, 0.4, -0.5, 0.6, 0.7];
    c.bench_function("fixed mlp 7-13-6 forward (residual network)", |b| {
        b.iter(|| net.forward(black_box(&x)))
    });
}

fn step(c: &mut Criterion) {
    let healthy = jointwatch_rig::emulator::healthy_samples(4096, 1);
    // Joint 2 reported 0.5 deg off: the residual model's GLRT fires on every window, so its
    // network runs on every step (the gate skips it on a healthy arm).
    let mut faulty = healthy.clone();
    for s in &mut faulty {
        s.joints_deg[1] -= 0.5;
    }
    for (spec, arm, input, detector) in [
        ("builtin:paper", "", &healthy, Detector::Network),
        (
            "builtin:residual",
            ", healthy arm",
            &healthy,
            Detector::Network,
        ),
        (
            "builtin:residual",
            ", joint 2 faulty",
            &faulty,
            Detector::Network,
        ),
        (
            "builtin:residual",
            ", healthy arm, sequential detector",
            &healthy,
            Detector::Sequential,
        ),
        (
            "builtin:residual",
            ", healthy arm, network on the sequential statistics (the default)",
            &healthy,
            Detector::NetworkSequential,
        ),
        (
            "builtin:residual",
            ", joint 2 faulty, network on the sequential statistics (the default)",
            &faulty,
            Detector::NetworkSequential,
        ),
    ] {
        let model = Arc::new(load_model(spec).unwrap());
        let mut engine =
            RobotEngine::with_baseline(1, model, DecisionConfig::default(), None, detector)
                .unwrap();
        // Warm the window so that every step infers (and a fault is raised).
        for s in &input[..200] {
            let _ = engine.process(s, s.sensor_time_ns, &mut |_| {});
        }
        if spec == "builtin:residual" {
            assert_eq!(
                engine.raised_joint().is_some(),
                arm.contains("faulty"),
                "{arm}"
            );
        }
        let mut k = 200usize;
        let mut seq = 200u64;
        c.bench_function(&format!("engine step ({spec}{arm})"), |b| {
            b.iter(|| {
                let mut s = input[k];
                s.seq = seq;
                s.sensor_time_ns = 1_000_000_000 + seq * 4_000_000;
                seq += 1;
                k = if k + 1 == input.len() { 200 } else { k + 1 };
                let mut events = 0u32;
                let _ = engine.process(black_box(&s), s.sensor_time_ns, &mut |_| events += 1);
                events
            })
        });
    }
}

criterion_group!(benches, mlp, step);
criterion_main!(benches);
