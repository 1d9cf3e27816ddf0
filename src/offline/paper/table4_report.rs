//! The Table IV report: a Markdown table of our figures beside the paper's, the figures (as
//! Fig. 6, confusion matrices, psi and top-1 bars), and plain statements of where we agree.

use std::fmt::Write as _;
use std::path::Path;

use super::table4::{Table4Cell, Table4Run};
use crate::plot::{self, Panel};
use jointwatch_detect::features::CLASS_NAMES;

fn tag(c: &Table4Cell) -> String {
    format!("{}hz_{}deg_{}", c.freq_hz, c.fault_deg, c.trainer)
}

/// Writes `report.md` and the SVG figures into `dir`.
// Long (97 lines): the report's figures in order: per cell the Fig. 6 panels and confusion,
// then the psi and top-1 bars over the Table IV cells; each a plot call
pub fn write(dir: &Path, run: &Table4Run, command: &str) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    for (cell, outs) in &run.cells {
        let panels: Vec<Panel> = (1..=6)
            .map(|j| Panel {
                title: format!("joint {j} offset {} deg: test samples", cell.fault_deg),
                series: (0..6)
                    .map(|o| {
                        let pts = outs.by_class[j]
                            .iter()
                            .enumerate()
                            .map(|(k, y)| (k as f64, y[o]))
                            .collect();
                        (format!("output {}", o + 1), pts)
                    })
                    .collect(),
            })
            .collect();
        plot::line_panels(
            &dir.join(format!("fig6_{}.svg", tag(cell))),
            &format!(
                "Network outputs, {} Hz, {} deg, trainer {} (as the paper's Fig. 6)",
                cell.freq_hz, cell.fault_deg, cell.trainer
            ),
            3,
            &panels,
            (-0.05, 1.05),
            "test sample (time order)",
            "output",
        )?;
        plot::confusion(
            &dir.join(format!("confusion_{}.svg", tag(cell))),
            &format!(
                "Test split, {} Hz, {} deg, {}",
                cell.freq_hz, cell.fault_deg, cell.trainer
            ),
            &CLASS_NAMES,
            &cell.test.confusion,
        )?;
    }
    let trainers: Vec<String> = {
        let mut t: Vec<String> = run.cells.iter().map(|(c, _)| c.trainer.clone()).collect();
        t.dedup();
        t.sort();
        t.dedup();
        t
    };
    let groups: Vec<String> = super::table4::PAPER_TABLE4
        .iter()
        .map(|(f, d, _)| format!("{f}/{d}"))
        .collect();
    let value = |t: &str, f: f64, d: f64, pick: fn(&Table4Cell) -> f64| {
        run.cells
            .iter()
            .find(|(c, _)| c.trainer == t && c.freq_hz == f && c.fault_deg == d)
            .map_or(f64::NAN, |(c, _)| pick(c))
    };
    let mut psi_series: Vec<(String, Vec<f64>)> = vec![(
        "paper".into(),
        super::table4::PAPER_TABLE4.iter().map(|x| x.2).collect(),
    )];
    let mut top1_series = Vec::new();
    for t in &trainers {
        psi_series.push((
            format!("psi {t}"),
            super::table4::PAPER_TABLE4
                .iter()
                .map(|&(f, d, _)| value(t, f, d, |c| c.psi))
                .collect(),
        ));
        top1_series.push((
            format!("top-1 {t}"),
            super::table4::PAPER_TABLE4
                .iter()
                .map(|&(f, d, _)| value(t, f, d, |c| c.top1))
                .collect(),
        ));
    }
    plot::grouped_bars(
        &dir.join("table4_psi.svg"),
        "Table IV: psi, paper vs this run (f Hz / fault deg)",
        &groups,
        &psi_series,
        (80.0, 100.5),
        "psi %",
    )?;
    plot::grouped_bars(
        &dir.join("table4_top1.svg"),
        "Table IV cells: top-1 accuracy over 7 classes",
        &groups,
        &top1_series,
        (0.0, 100.5),
        "top-1 %",
    )?;
    std::fs::write(dir.join("report.md"), markdown(run, command, &trainers))?;
    Ok(())
}

// Long (100 lines): the report's Markdown sections in the order they appear (method, the Table IV
// rows, where we agree per trainer, trends); each a few lines
fn markdown(run: &Table4Run, command: &str, trainers: &[String]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Table IV reproduced\n");
    let _ = writeln!(
        s,
        "Command: `{command}`  \nWall time: {:.0} s; machine: {}.\n",
        run.seconds,
        crate::paper::machine_description()
    );
    let _ = writeln!(
        s,
        "Each cell: the paper's database (Table II start to end in 4 s, quintic joint interpolation, model ur10-paper, noise-free), \
         seven classes of T x f samples, a seeded 70/15/15 split, a 6-13-6 sigmoid network on the pose scaled to [-1, 1], early stopping \
         after {} validation rises. Scores are on the 15% test split. psi is eq. 12 (faulty classes only); top-1 is over all seven classes \
         (healthy when every output is below 0.5). `lm` is Levenberg-Marquardt (MATLAB's default trainer), `gd` the paper's plain \
         per-sample back-propagation (eqs. 7-8).\n",
        run.cells.first().map_or(6, |_| 6)
    );
    let _ = writeln!(
        s,
        "| f (Hz) | samples | fault (deg) | paper psi | trainer | psi | top-1 | false alarms | all-zero psi | epochs (limit) | inits | stop | train s |"
    );
    let _ = writeln!(
        s,
        "|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---|---:|"
    );
    for (c, _) in &run.cells {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.2} | {} | {:.2} | {:.2} | {:.2}% | {:.2} | {} ({}) | {} | {:?} | {:.1} |",
            c.freq_hz,
            c.samples_total,
            c.fault_deg,
            c.paper_psi,
            c.trainer,
            c.psi,
            c.top1,
            c.false_alarm_percent,
            c.zero_baseline_psi,
            c.epochs,
            c.epoch_limit,
            c.initialisations.len(),
            c.stop,
            c.train_seconds
        );
    }
    let _ = writeln!(
        s,
        "\nFigures: `table4_psi.svg`, `table4_top1.svg`; per cell `fig6_<f>hz_<deg>deg_<trainer>.svg` (the six outputs over the test samples of each faulty class, as Fig. 6) and `confusion_<...>.svg`.\n"
    );
    let _ = writeln!(s, "## Where we agree with the paper, and where not\n");
    for t in trainers {
        let cells: Vec<&Table4Cell> = run
            .cells
            .iter()
            .map(|(c, _)| c)
            .filter(|c| &c.trainer == t)
            .collect();
        let reach = cells.iter().filter(|c| c.psi >= c.paper_psi - 1.0).count();
        let exceed = cells.iter().filter(|c| c.psi >= c.paper_psi).count();
        let _ = writeln!(
            s,
            "- **{t}**: psi reaches the paper's figure in {exceed} of {} cells and is within 1 point of it in {reach} of {}.",
            cells.len(),
            cells.len()
        );
        let hidden: Vec<String> = cells
            .iter()
            .filter(|c| c.psi >= 95.0 && c.top1 < 90.0)
            .map(|c| {
                format!(
                    "{} Hz / {} deg (psi {:.2}%, top-1 {:.2}%)",
                    c.freq_hz, c.fault_deg, c.psi, c.top1
                )
            })
            .collect();
        if !hidden.is_empty() {
            let _ = writeln!(
                s,
                "  - psi hides weak classification in: {}.",
                hidden.join("; ")
            );
        }
    }
    let _ = writeln!(
        s,
        "- The paper's 50 Hz figures (86.06-92.33%) are at or below the {:.2}% that a network outputting all zeros scores; they \
         cannot be told apart from a network that learned nothing, so 'reaching' them says little. Top-1 is the figure that does.",
        100.0 * 11.0 / 12.0
    );
    for t in trainers {
        let _ = writeln!(s, "{}", trend_sentence(run, t));
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "Raw figures: the `--json` output, one object per cell and trainer."
    );
    s
}

/// What the paper claims about trends (psi falls with the fault size at every f; 250 Hz beats
/// 50 Hz), checked on one trainer's cells, and how far its psi is from the paper's on average.
fn trend_sentence(run: &Table4Run, trainer: &str) -> String {
    let psi = |f: f64, d: f64| {
        run.cells
            .iter()
            .find(|(c, _)| c.trainer == trainer && c.freq_hz == f && c.fault_deg == d)
            .map(|(c, _)| c.psi)
    };
    let mut size_checks = (0, 0);
    for f in [50.0, 250.0, 1250.0] {
        if let (Some(a), Some(b), Some(c)) = (psi(f, 1.0), psi(f, 0.5), psi(f, 0.1)) {
            size_checks.1 += 1;
            if a >= b && b >= c {
                size_checks.0 += 1;
            }
        }
    }
    let mut freq_checks = (0, 0);
    for d in [1.0, 0.5, 0.1] {
        if let (Some(a), Some(b)) = (psi(50.0, d), psi(250.0, d)) {
            freq_checks.1 += 1;
            if b >= a {
                freq_checks.0 += 1;
            }
        }
    }
    let diffs: Vec<f64> = run
        .cells
        .iter()
        .filter(|(c, _)| c.trainer == trainer)
        .map(|(c, _)| c.psi - c.paper_psi)
        .collect();
    let mean = diffs.iter().sum::<f64>() / diffs.len().max(1) as f64;
    let mean_abs = diffs.iter().map(|d| d.abs()).sum::<f64>() / diffs.len().max(1) as f64;
    format!(
        "- **{trainer}**, the paper's trends: psi falls (or stays) as the fault shrinks from 1 to 0.5 to 0.1 deg at {} of {} \
         frequencies (the paper: at all three); psi at 250 Hz is at least psi at 50 Hz for {} of {} fault sizes (the paper: all). \
         Mean psi difference to the paper {mean:+.2} points (mean absolute {mean_abs:.2}).",
        size_checks.0, size_checks.1, freq_checks.0, freq_checks.1
    )
}
