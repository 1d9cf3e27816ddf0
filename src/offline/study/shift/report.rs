//! The shift study's report: one row per cell, the targets checked per cell, the
//! episodes by offset size, commissioning, and the growth the daemon tracked against the true
//! one.

use std::fmt::Write as _;

use super::{SIZES, ShiftResult, ShiftSettings};
use crate::study::HealthyResult;
use crate::study::report::{Figure, StudyResult, StudyRow, TargetCheck, per_8h};

/// Builds the report of a run (the cell named `rigid`, if run, is the latency reference).
pub fn build(cells: &[ShiftResult], s: &ShiftSettings, model: &str) -> StudyResult {
    let rigid = cells.iter().find(|c| c.cell.name == "rigid");
    let reference = rigid.map(|r| (r.stats(true, None), r.stats(false, None)));
    let mut targets = Vec::new();
    for c in cells {
        targets.extend(cell_targets(
            c,
            reference.map(|r| (r.0.median_latency_s, r.1.median_latency_s)),
        ));
    }
    let rows = cells
        .iter()
        .enumerate()
        .map(|(i, c)| StudyRow {
            label: c.cell.name.into(),
            x: i as f64,
            network: c.stats(true, None),
            glrt: c.stats(false, None),
            sequential: None,
            healthy: Some(HealthyResult {
                hours: c.healthy_hours,
                samples: c.samples,
                network_false: c.network.false_events,
                glrt_false: c.glrt.false_events,
                ungated_false: None,
                sequential_false: None,
                sequential_suspects: None,
                network_sequential_false: None,
            }),
            runs: c.episodes.clone(),
        })
        .collect();
    StudyResult {
        kind: "shift".into(),
        description: description(s, model),
        x_name: "cell (index in the list below)".into(),
        rows,
        targets,
        sections: vec![
            cells_section(cells),
            by_size(cells),
            false_events(cells),
            commissioning(cells, s),
        ],
        figures: vec![growth_figure(cells)],
        seconds: 0.0,
    }
}

fn description(s: &ShiftSettings, model: &str) -> String {
    format!(
        "Each cell runs one production program (a cycle of {} random point-to-point moves, peak {} deg/s, a seed no training set or test uses; the same program, episodes and noise in every cell) from a cold start, continuously, for {} h at 250 Hz. It was commissioned first on the program's first {} s, cold, from its own recording (the arm's DH deltas, registration, stream delay, each joint's compliance from the torques its controller reports, and the noise). {} fault episodes come one in each {:.0}-minute slot at a random time: an offset of {:?} deg (sizes and joints in turn, signs alternating, order shuffled) that stays {} s and is then removed, as by a repair. Both detectors (the network, {model}, not retrained, on the sequential test's statistics as the daemon runs it by default; the GLRT reference) see the same samples through the daemon's engine, which tracks the links' growth while healthy. An episode counts as right when the first event raised after its onset names its joint within 1 s; every event raised outside an episode is a false event (those in the {} s after a repair counted apart too).",
        super::CYCLE_MOVES,
        super::CYCLE_SPEED_DEG_S,
        s.hours,
        s.commission_s,
        s.episodes,
        s.hours * 60.0 / s.episodes.max(1) as f64,
        SIZES,
        super::EPISODE_S,
        super::AFTER_REPAIR_S,
    )
}

// Long (104 lines): the cell's target checks in order, written as data (false events, right
// joint, latency against rigid, held step, residual RMS, commissioning time)
fn cell_targets(c: &ShiftResult, rigid_median: Option<(f64, f64)>) -> Vec<TargetCheck> {
    let name = c.cell.name;
    let (n, g) = (c.stats(true, None), c.stats(false, None));
    let h = c.healthy_hours;
    let mut t = vec![TargetCheck {
        target: format!("{name}: at most 1 false event per 8 h ({h:.2} h of healthy running)"),
        network: format!(
            "{:.2} ({} events, {} after a repair)",
            per_8h(c.network.false_events, h),
            c.network.false_events,
            c.network.after_repair
        ),
        glrt: format!(
            "{:.2} ({} events, {} after a repair)",
            per_8h(c.glrt.false_events, h),
            c.glrt.false_events,
            c.glrt.after_repair
        ),
        met: per_8h(c.network.false_events, h) <= 1.0,
    }];
    // A shift without episodes (`--episodes 0`) is healthy running only.
    let episodes = n.runs > 0;
    t.extend(episodes.then(|| TargetCheck {
        target: format!(
            "{name}: the right joint raised first within 1 s in >= 99% of {} episodes",
            n.runs
        ),
        network: format!("{:.2}%", 100.0 * n.right),
        glrt: format!("{:.2}%", 100.0 * g.right),
        met: n.right >= 0.99,
    }));
    if let Some((rn, rg)) = rigid_median.filter(|_| name != "rigid" && episodes) {
        // A pose that reaches the daemon late shows the onset late to every detector: the
        // ratio is taken from when the onset could first be seen.
        let lag_s = 1e-3 * c.cell.cell.stream_delay_ms;
        let lag = if lag_s > 0.0 {
            format!(" less the pose stream's {:.0} ms lag", 1e3 * lag_s)
        } else {
            String::new()
        };
        let ratio = |m: f64, r: f64| (m - lag_s) / r;
        t.push(TargetCheck {
            target: format!("{name}: median latency{lag} within 1.2x of the rigid cell's"),
            network: format!(
                "{:.0} ms, {:.2}x",
                1e3 * n.median_latency_s,
                ratio(n.median_latency_s, rn)
            ),
            glrt: format!(
                "{:.0} ms, {:.2}x",
                1e3 * g.median_latency_s,
                ratio(g.median_latency_s, rg)
            ),
            met: ratio(n.median_latency_s, rn) <= 1.2,
        });
    }
    if let Some(h) = &c.held {
        let show = |d: &super::Held| match (d.first, d.on_joint_s) {
            (Some((t0, j0)), Some(t)) => format!(
                "first joint {j0} after {:.0} ms, joint {} after {:.0} ms; then {} clears, {} other raises; last estimate {}",
                1e3 * t0,
                h.joint,
                1e3 * t,
                d.clears,
                d.other_raises,
                d.last_estimate_deg
                    .map_or("-".into(), |e| format!("{e:.3} deg"))
            ),
            (Some((t0, j0)), None) => {
                format!("joint {j0} after {:.0} ms, never its own", 1e3 * t0)
            }
            (None, _) => "never raised".into(),
        };
        t.push(TargetCheck {
            target: format!(
                "{name}: a {} deg step on joint {} from {:.0} s after a cold start, held {:.0} min, raised on its joint and held",
                h.deg,
                h.joint,
                h.onset_s,
                h.held_s / 60.0
            ),
            network: show(&h.network),
            glrt: show(&h.glrt),
            met: h.network.held(),
        });
    }
    let noise = noise_mm(c);
    let rms = norm3(&c.commissioned.rms_after);
    t.push(TargetCheck {
        target: format!(
            "{name}: residual RMS after commissioning within 10% of the sensor noise ({noise:.3} mm)"
        ),
        network: format!("{rms:.3} mm ({:.2}x)", rms / noise),
        glrt: "(the same baseline)".into(),
        met: rms <= 1.1 * noise,
    });
    t.push(TargetCheck {
        target: format!("{name}: commissioning in under 10 s"),
        network: format!("{:.2} s", c.commissioned.seconds),
        glrt: "(the same baseline)".into(),
        met: c.commissioned.seconds < 10.0,
    });
    t
}

/// The 3-D RMS of the optical noise, mm.
fn noise_mm(c: &ShiftResult) -> f64 {
    let o = &c.cell.optical;
    (o.along_mm * o.along_mm + 2.0 * o.across_mm * o.across_mm).sqrt()
}

fn norm3(v: &[f64; 6]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn ms(v: f64) -> String {
    if v.is_finite() {
        format!("{:.0}", 1e3 * v)
    } else {
        "-".into()
    }
}

fn cells_section(cells: &[ShiftResult]) -> String {
    let mut s = String::from("## Cells\n");
    for (i, c) in cells.iter().enumerate() {
        let o = &c.cell.optical;
        let _ = write!(
            s,
            "\n{i}. `{}`: {} (optical noise {} mm along / {} mm across the line of sight, {} deg). Shift emulated in {:.0} s.",
            c.cell.name, c.cell.description, o.along_mm, o.across_mm, o.rot_deg, c.seconds
        );
    }
    s
}

fn by_size(cells: &[ShiftResult]) -> String {
    let mut s = String::from(
        "## Episodes by offset size\n\nRight first within 1 s (share of episodes), median and largest latency (ms), wrong-joint raises in an episode.\n\n| cell | offset (deg) | episodes | network right | median | max | wrong | GLRT right | median | max | wrong |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    );
    for c in cells {
        for deg in SIZES {
            let (n, g) = (c.stats(true, Some(deg)), c.stats(false, Some(deg)));
            let wrong = |network: bool| {
                c.episodes
                    .iter()
                    .filter(|e| (e.deg.abs() - deg).abs() < 1e-9)
                    .map(|e| {
                        if network {
                            e.network.wrong_raises
                        } else {
                            e.glrt.wrong_raises
                        }
                    })
                    .sum::<u32>()
            };
            let _ = write!(
                s,
                "\n| {} | {deg} | {} | {:.1}% | {} | {} | {} | {:.1}% | {} | {} | {} |",
                c.cell.name,
                n.runs,
                100.0 * n.right,
                ms(n.median_latency_s),
                ms(n.max_latency_s),
                wrong(true),
                100.0 * g.right,
                ms(g.median_latency_s),
                ms(g.max_latency_s),
                wrong(false)
            );
        }
    }
    s
}

fn false_events(cells: &[ShiftResult]) -> String {
    let mut s = format!(
        "## False events\n\nEach event raised outside an episode: hours:minutes:seconds into the shift and the joint (the first {} per detector).\n",
        super::FALSE_EVENTS_KEPT
    );
    let clock = |t: f64| {
        let t = t.max(0.0) as u64;
        format!("{}:{:02}:{:02}", t / 3600, t / 60 % 60, t % 60)
    };
    for c in cells {
        for (name, d) in [("network", &c.network), ("GLRT", &c.glrt)] {
            if d.false_events == 0 {
                continue;
            }
            let at: Vec<String> = d
                .false_at
                .iter()
                .map(|(t, j)| format!("{} joint {j}", clock(*t)))
                .collect();
            let _ = write!(s, "\n- {} ({name}): {}.", c.cell.name, at.join(", "));
        }
    }
    if cells
        .iter()
        .all(|c| c.network.false_events + c.glrt.false_events == 0)
    {
        s.push_str("\nNone.");
    }
    s
}

fn commissioning(cells: &[ShiftResult], s: &ShiftSettings) -> String {
    let mut out = format!(
        "## Commissioning\n\nEach cell on the first {} s of its program, cold. Compliance in deg/kNm, joints 2-6 (fitted / true; `-`: not excited by the recording).\n\n| cell | fit time | residual RMS after (mm, 3-D) | sensor noise (mm, 3-D) | loads from | compliance fitted / true |\n|---|---:|---:|---:|---|---|",
        s.commission_s
    );
    for c in cells {
        let k = &c.commissioned;
        let compliance: Vec<String> = (1..6)
            .map(|j| {
                let truth = k.true_compliance_deg_per_knm[j];
                match k.compliance_deg_per_knm {
                    _ if k.unexcited.contains(&(j + 1)) => format!("- / {truth:.3}"),
                    Some(v) => format!("{:.3} / {truth:.3}", v[j]),
                    None => format!("rigid / {truth:.3}"),
                }
            })
            .collect();
        let _ = write!(
            out,
            "\n| {} | {:.2} s | {:.3} | {:.3} | {} | {} |",
            c.cell.name,
            k.seconds,
            norm3(&k.rms_after),
            noise_mm(c),
            k.compliance_load,
            compliance.join(", ")
        );
    }
    out
}

fn growth_figure(cells: &[ShiftResult]) -> Figure {
    let panels = cells
        .iter()
        .filter(|c| c.cell.cell.mechanics.warmup.rise_k > 0.0)
        .map(|c| {
            let pick = |k: usize| -> Vec<(f64, f64)> {
                c.growth_ppm
                    .iter()
                    .map(|p| (p.0, if k == 0 { p.1 } else { p.2 }))
                    .collect()
            };
            (
                c.cell.name.to_string(),
                vec![
                    ("true growth".to_string(), pick(0)),
                    ("tracked by the daemon".to_string(), pick(1)),
                ],
            )
        })
        .collect();
    Figure {
        file: "shift_growth.svg".into(),
        title: "the links' growth as the arm warms".into(),
        x_label: "minutes into the shift".into(),
        y_label: "ppm".into(),
        panels,
    }
}
