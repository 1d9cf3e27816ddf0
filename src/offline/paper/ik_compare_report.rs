//! The section 4.2 report: IK deviation tables and bars (Figs. 8, 9), network outputs under
//! measurement error (Figs. 11, 12), and the paper's claim checked against our figures.

use std::fmt::Write as _;
use std::path::Path;

use super::ik_compare::{IkCase, IkCompare};
use crate::plot::{self, Panel};

/// Writes `report.md` and the figures into `dir`.
pub fn write(dir: &Path, r: &IkCompare, command: &str) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let groups: Vec<String> = (1..=6).map(|j| format!("joint {j} faulty")).collect();
    for c in &r.cases {
        let series: Vec<(String, Vec<f64>)> = (0..6)
            .map(|k| {
                (
                    format!("joint {} deviation", k + 1),
                    (0..6).map(|j| c.mean_deviation_deg[j][k]).collect(),
                )
            })
            .collect();
        let max = c
            .mean_deviation_deg
            .iter()
            .flatten()
            .fold(0.6f64, |m, v| m.max(v.abs()))
            * 1.1;
        plot::grouped_bars(
            &dir.join(format!("ik_deviation_{}.svg", c.name)),
            &format!(
                "IK mean deviation from commanded angles, {} (as Figs. 8, 9)",
                c.description
            ),
            &groups,
            &series,
            (-max, max),
            "deg",
        )?;
        let panels: Vec<Panel> = [(1, &c.outputs_j1_j5[0]), (5, &c.outputs_j1_j5[1])]
            .into_iter()
            .map(|(j, outs)| Panel {
                title: format!("joint {j} offset 0.5 deg, {}", c.name),
                series: (0..6)
                    .map(|o| {
                        (
                            format!("output {}", o + 1),
                            outs.iter()
                                .enumerate()
                                .map(|(k, y)| (k as f64, y[o]))
                                .collect(),
                        )
                    })
                    .collect(),
            })
            .collect();
        plot::line_panels(
            &dir.join(format!("network_outputs_{}.svg", c.name)),
            &format!("Network outputs with {} (as Figs. 11, 12)", c.description),
            2,
            &panels,
            (-0.05, 1.05),
            "sample (time order)",
            "output",
        )?;
    }
    std::fs::write(dir.join("report.md"), markdown(r, command))?;
    Ok(())
}

fn case<'a>(r: &'a IkCompare, name: &str) -> Option<&'a IkCase> {
    r.cases.iter().find(|c| c.name == name)
}

// Long (135 lines): the report's Markdown sections in the order they appear (summary table,
// per-case deviation tables, the paper's claims checked); each a few lines of text
fn markdown(r: &IkCompare, command: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Section 4.2: inverse kinematics against the network, with measurement error\n"
    );
    let _ = writeln!(
        s,
        "Command: `{command}`  \nWall time: {:.0} s; machine: {}.\n",
        r.seconds,
        crate::paper::machine_description()
    );
    let _ = writeln!(
        s,
        "{} Hz, {} deg offsets, {} samples per class. The IK method uses every 10th sample (100 per class), the analytic IK \
         branch nearest the commanded configuration, and names the joint with the largest mean deviation. The network is the \
         paper's 6-13-6, trained (LM, as Table IV) on the clean database and tested on all {} rows of each case.\n",
        r.freq_hz,
        r.fault_deg,
        r.samples_per_class,
        7 * r.samples_per_class
    );
    let _ = writeln!(
        s,
        "| case | IK names the right joint | IK per-sample top-1 | IK deviation when healthy (max abs, deg) | network psi | network top-1 | network false alarms |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|");
    for c in &r.cases {
        let h = c
            .healthy_mean_deviation_deg
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        let _ = writeln!(
            s,
            "| {} | {} of 6 | {:.1}% | {:.3} | {:.2}% | {:.2}% | {:.1}% |",
            c.description,
            c.ik_correct_joints,
            100.0 * c.ik_sample_top1,
            h,
            100.0 * c.network.psi,
            100.0 * c.network.top1,
            100.0 * c.network.false_alarm_rate.unwrap_or(0.0)
        );
    }
    for c in &r.cases {
        let _ = writeln!(s, "\n### IK mean deviation (deg), {}\n", c.description);
        let _ = writeln!(
            s,
            "| faulty joint | dq1 | dq2 | dq3 | dq4 | dq5 | dq6 | IK names |"
        );
        let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|");
        for j in 0..6 {
            let d = &c.mean_deviation_deg[j];
            let _ = writeln!(
                s,
                "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {} |",
                j + 1,
                d[0],
                d[1],
                d[2],
                d[3],
                d[4],
                d[5],
                c.ik_decision[j]
            );
        }
        let _ = writeln!(
            s,
            "\nNetwork on this case:\n\n```\n{}```",
            c.network.to_text()
        );
    }
    let _ = writeln!(
        s,
        "\nFigures: `ik_deviation_<case>.svg` (as Figs. 8, 9), `network_outputs_<case>.svg` (as Figs. 11, 12).\n"
    );
    let _ = writeln!(s, "## The paper's claims, checked\n");
    let _ = writeln!(
        s,
        "- Fig. 10: a 0.5 deg joint 5 offset moves the gamma angle by {:.2} deg on average here (the paper: 1.95 deg).",
        r.joint5_gamma_deviation_deg
    );
    if let (Some(none), Some(gamma), Some(random)) =
        (case(r, "none"), case(r, "gamma"), case(r, "random"))
    {
        let _ = writeln!(
            s,
            "- Without measurement error the IK method names the right joint for {} of 6 faults (the paper: it works).",
            none.ik_correct_joints
        );
        let ik_breaks = gamma.ik_correct_joints < 6;
        let _ = writeln!(
            s,
            "- With the constant gamma error the IK method names {} of 6 correctly: {}.",
            gamma.ik_correct_joints,
            if ik_breaks {
                "it breaks, as the paper says"
            } else {
                "it does not break, unlike what the paper says"
            }
        );
        let holds = |c: &IkCase| c.network.top1 >= none.network.top1 - 0.05;
        let _ = writeln!(
            s,
            "- The network's top-1 goes from {:.1}% (no error) to {:.1}% (gamma error) and {:.1}% (random error); its psi from {:.2}% \
             to {:.2}% and {:.2}%. Taking 'does not break' as top-1 within 5 points of the error-free case, the paper's claim that \
             the network is robust to the gamma error {} and to the random error {}.",
            100.0 * none.network.top1,
            100.0 * gamma.network.top1,
            100.0 * random.network.top1,
            100.0 * none.network.psi,
            100.0 * gamma.network.psi,
            100.0 * random.network.psi,
            if holds(gamma) {
                "holds"
            } else {
                "does not hold"
            },
            if holds(random) {
                "holds"
            } else {
                "does not hold"
            }
        );
        let _ = writeln!(
            s,
            "- Why: a constant pose error is indistinguishable from a change of the pose the network learned. A 0.5 deg error on one \
             attitude angle is as large as the 0.5 deg joint offsets themselves; whether a classifier trained on error-free poses \
             maps it to the right class depends on where that shift lands relative to its decision boundaries, not on robustness \
             it was trained for. Neither method can separate a sensor bias from a joint fault without a model of the sensor: \
             that is what commissioning a healthy baseline is for."
        );
    }
    s
}
