//! Kinematics against the paper's Table II and against an independent implementation (the
//! Robotics Toolbox for Python, vectors in tests/data), plus IK/Jacobian properties.

use jointwatch_kin::{EulerPaper, Joints, RobotModel};
use nalgebra::Vector3;
use proptest::prelude::*;

use crate::support::{num, read_csv};

fn joints(row: &std::collections::HashMap<String, String>) -> Joints {
    std::array::from_fn(|i| num(row, &format!("q{}_deg", i + 1)))
}

#[test]
fn table_ii_is_reproduced_to_a_micrometre() {
    let m = RobotModel::ur10_paper();
    let rows = read_csv("tests/data/paper_table2.csv");
    assert_eq!(rows.len(), 2);
    for row in &rows {
        let pose = m.fk(&joints(row));
        let t = pose.translation.vector;
        for (k, v) in [("x_mm", t.x), ("y_mm", t.y), ("z_mm", t.z)] {
            assert!(
                (v - num(row, k)).abs() < 1e-3,
                "{}: {k} {v} vs {}",
                row["point"],
                row[k]
            );
        }
        let e = EulerPaper::from_rotation(&pose.rotation);
        for (k, v) in [
            ("roll_deg", e.roll_deg),
            ("pitch_deg", e.pitch_deg),
            ("yaw_deg", e.yaw_deg),
        ] {
            let d = jointwatch_kin::rotation::wrap_deg(v - num(row, k));
            assert!(d.abs() < 1e-3, "{}: {k} {v} vs {}", row["point"], row[k]);
        }
    }
}

fn check_against_rtb(model: &RobotModel, file: &str) {
    let rows = read_csv(file);
    assert_eq!(rows.len(), 200);
    for row in &rows {
        let q = joints(row);
        let t = model.fk(&q).to_homogeneous();
        for r in 0..3 {
            for c in 0..4 {
                let want = num(row, &format!("T{r}{c}"));
                let tol = if c == 3 { 1e-6 } else { 1e-9 };
                assert!(
                    (t[(r, c)] - want).abs() < tol,
                    "T{r}{c} at {q:?}: {} vs {want}",
                    t[(r, c)]
                );
            }
        }
        let j = model.jacobian(&q);
        for r in 0..6 {
            for c in 0..6 {
                let want = num(row, &format!("J{r}{c}"));
                assert!(
                    (j[(r, c)] - want).abs() < 1e-6,
                    "J{r}{c} at {q:?}: {} vs {want}",
                    j[(r, c)]
                );
            }
        }
        // Our IK of the reference pose must contain the reference configuration.
        let sols = model.ik(&model.fk(&q)).unwrap();
        let found = sols.as_slice().iter().any(|s| {
            s.iter()
                .zip(&q)
                .all(|(a, b)| jointwatch_kin::rotation::wrap_deg(a - b).abs() < 1e-6)
        });
        assert!(
            found,
            "IK of the RTB pose at {q:?} misses it: {:?}",
            sols.as_slice()
        );
    }
}

/// A controller's calibration file read into a model (`kin import-ur-calibration`) gives the
/// kinematics the Robotics Toolbox gives the same nominal table plus the same deltas.
#[test]
fn the_factory_calibration_import_matches_the_robotics_toolbox() {
    use jointwatch_detect::calib::ur_calibration::UrCalibration;
    let cal = UrCalibration::load(&crate::support::repo_path(
        "tests/data/ur10_calibration.conf",
    ))
    .unwrap();
    assert_eq!(cal.status, Some(2));
    let model = cal.apply(&RobotModel::ur10(), "ur10_calibration.conf");
    check_against_rtb(&model, "tests/data/rtb_ur10_factory.csv");
}

#[test]
fn ur10_agrees_with_the_robotics_toolbox() {
    check_against_rtb(&RobotModel::ur10(), "tests/data/rtb_ur10.csv");
}

#[test]
fn ur10_paper_agrees_with_the_robotics_toolbox() {
    check_against_rtb(&RobotModel::ur10_paper(), "tests/data/rtb_ur10_paper.csv");
}

fn arb_q() -> impl Strategy<Value = Joints> {
    prop::array::uniform6(-179.0f64..179.0)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn fk_of_every_ik_solution_is_the_pose(q in arb_q(), paper in any::<bool>()) {
        let m = if paper { RobotModel::ur10_paper() } else { RobotModel::ur10() };
        let pose = m.fk(&q);
        let sols = m.ik(&pose).unwrap();
        // Away from singularities a UR pose has 8 solutions; near them pairs merge.
        prop_assert!(!sols.is_empty());
        for s in sols.as_slice() {
            prop_assert!(s.iter().all(|a| *a > -180.0 && *a <= 180.0));
            let back = m.fk(s);
            let dp = (back.translation.vector - pose.translation.vector).norm();
            let dr = jointwatch_kin::rotation::rotation_log(&(back.rotation * pose.rotation.inverse())).norm();
            prop_assert!(dp < 1e-6, "position off by {} mm for {:?}", dp, s);
            prop_assert!(dr < 1e-8, "rotation off by {} rad for {:?}", dr, s);
        }
        let near = m.ik_nearest(&pose, &q).unwrap().unwrap();
        let back = m.fk(&near);
        prop_assert!((back.translation.vector - pose.translation.vector).norm() < 1e-6);
    }

    #[test]
    fn jacobian_matches_finite_differences(q in arb_q()) {
        let m = RobotModel::ur10();
        let j = m.jacobian_per_deg(&q);
        let h = 1e-4; // deg
        for c in 0..6 {
            let mut qp = q; qp[c] += h;
            let mut qm = q; qm[c] -= h;
            let (p1, p0) = (m.fk(&qp), m.fk(&qm));
            let dp: Vector3<f64> = (p1.translation.vector - p0.translation.vector) / (2.0 * h);
            let dr = jointwatch_kin::rotation::rotation_log_deg(
                &p1.rotation, &p0.rotation) / (2.0 * h);
            for r in 0..3 {
                prop_assert!((j[(r, c)] - dp[r]).abs() < 1e-5, "lin J{}{}: {} vs {}", r, c, j[(r, c)], dp[r]);
                prop_assert!((j[(r + 3, c)] - dr[r]).abs() < 1e-7, "ang J{}{}: {} vs {}", r + 3, c, j[(r + 3, c)], dr[r]);
            }
        }
    }
}

#[test]
fn embedded_table_iv_matches_the_papers_table() {
    let rows = read_csv("tests/data/paper_table4.csv");
    assert_eq!(rows.len(), 9);
    for (row, &(f, d, psi)) in rows
        .iter()
        .zip(jointwatch_offline::paper::table4::PAPER_TABLE4.iter())
    {
        assert_eq!(
            (
                num(row, "f_hz"),
                num(row, "fault_deg"),
                num(row, "psi_percent")
            ),
            (f, d, psi)
        );
    }
}
