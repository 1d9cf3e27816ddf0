//! Criterion benches of the offline core: FK, IK, Jacobian, and the f64 MLP forward pass of the
//! paper's 6-13-6 network. `cargo bench --bench kinematics`.

use criterion::{Criterion, criterion_group, criterion_main};
use jointwatch_kin::RobotModel;
use jointwatch_nn::{Dims, Mlp};
use rand::SeedableRng;
use std::hint::black_box;

fn kinematics(c: &mut Criterion) {
    let m = RobotModel::ur10();
    let q = [20.0, -70.0, 80.0, -30.0, 50.0, 60.0];
    let pose = m.fk(&q);
    c.bench_function("fk ur10", |b| b.iter(|| m.fk(black_box(&q))));
    let chain = jointwatch_kin::Chain::new(&m);
    c.bench_function("fk ur10 (precomputed chain, the daemon's)", |b| {
        b.iter(|| chain.frames(black_box(&q)).tool)
    });
    // The chain's trigonometry against libm's on the same six angles.
    c.bench_function("sin_cos x6 (libm, radians)", |b| {
        b.iter(|| {
            let q = black_box(&q);
            let sc: [(f64, f64); 6] = std::array::from_fn(|i| q[i].to_radians().sin_cos());
            sc
        })
    });
    c.bench_function("sin_cos x6 (kin::trig, degrees; the chain's)", |b| {
        b.iter(|| {
            let q = black_box(&q);
            jointwatch_kin::trig::sin_cos_deg_n(q)
        })
    });
    c.bench_function("jacobian ur10", |b| b.iter(|| m.jacobian(black_box(&q))));
    c.bench_function("ik ur10 (all 8)", |b| {
        b.iter(|| m.ik(black_box(&pose)).unwrap())
    });
    c.bench_function("ik ur10 nearest", |b| {
        b.iter(|| m.ik_nearest(black_box(&pose), &q).unwrap())
    });
}

fn mlp(c: &mut Criterion) {
    let d = Dims {
        inputs: 6,
        hidden: 13,
        outputs: 6,
    };
    let net = Mlp::init(d, &mut rand::rngs::ChaCha8Rng::seed_from_u64(1));
    let x = [0.1, -0.2, 0.3, 0.4, -0.5, 0.6];
    let mut h = [0.0; 13];
    let mut y = [0.0; 6];
    c.bench_function("mlp 6-13-6 forward (f64, training form)", |b| {
        b.iter(|| {
            net.forward_into(black_box(&x), &mut h, &mut y);
            y[0]
        })
    });
}

criterion_group!(benches, kinematics, mlp);
criterion_main!(benches);
