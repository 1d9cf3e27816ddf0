//! Table IV re-run: the nine (f, fault size) cells of the paper, each generated, trained
//! (seeded) and scored on its 15% test split, with a second-order trainer and with the paper's
//! plain gradient descent, psi beside top-1 and the all-zero baseline.

use jointwatch_util::named::Named;
use serde::Serialize;

use crate::dataset::DatasetSpec;
use crate::train::{FitConfig, Fitted, fit_pose_model};
use jointwatch_detect::model_file::sha256_hex;
use jointwatch_detect::score::{Evaluation, Scorer};
use jointwatch_nn::{TrainOptions, TrainerKind};

/// The paper's Table IV: (f in Hz, fault in deg, psi in %).
pub const PAPER_TABLE4: [(f64, f64, f64); 9] = [
    (50.0, 1.0, 92.33),
    (50.0, 0.5, 88.30),
    (50.0, 0.1, 86.06),
    (250.0, 1.0, 99.34),
    (250.0, 0.5, 99.17),
    (250.0, 0.1, 96.52),
    (1250.0, 1.0, 99.78),
    (1250.0, 0.5, 99.46),
    (1250.0, 0.1, 96.83),
];

/// How to run the table.
#[derive(Debug, Clone)]
pub struct Table4Options {
    /// Trainers to run every cell with.
    pub trainers: Vec<TrainerKind>,
    /// Seed of the weights and the split (the data are noise-free).
    pub seed: u64,
    /// Worker threads (cells run in parallel; each training is single-threaded).
    pub threads: usize,
    /// Epoch limit of the second-order trainers (MATLAB's default is 1000).
    pub lm_max_epochs: usize,
    /// A cap on epochs x training rows for the second-order trainers, so that the 1250 Hz
    /// cells (24,500 training rows) fit the time budget; the effective limit of each cell is
    /// reported.
    pub lm_row_epoch_budget: usize,
    /// Epoch limit of plain gradient descent.
    pub gd_max_epochs: usize,
    /// Validation failures that stop training.
    pub max_fail: usize,
    /// Only the cells at these frequencies (all when empty).
    pub only_freqs: Vec<f64>,
    /// Initialisations tried per cell while the validation MSE stays above 1e-4.
    pub restarts: usize,
}

impl Default for Table4Options {
    fn default() -> Self {
        Table4Options {
            trainers: vec![TrainerKind::Lm, TrainerKind::Gd],
            seed: 1,
            threads: 2,
            lm_max_epochs: 1000,
            lm_row_epoch_budget: 10_000_000,
            gd_max_epochs: 400,
            max_fail: 6,
            only_freqs: Vec::new(),
            restarts: 2,
        }
    }
}

/// One trained cell.
#[derive(Debug, Clone, Serialize)]
pub struct Table4Cell {
    /// Sampling frequency, Hz.
    pub freq_hz: f64,
    /// Rows in the database, 7 x T x f.
    pub(crate) samples_total: usize,
    /// Offset size, deg.
    pub fault_deg: f64,
    /// Trainer name.
    pub trainer: String,
    /// psi on the test split, %.
    pub psi: f64,
    /// Top-1 accuracy over seven classes on the test split, %.
    pub top1: f64,
    /// The paper's psi for this cell, %.
    pub paper_psi: f64,
    /// psi of a network that outputs all zeros, on the same test rows, %.
    pub zero_baseline_psi: f64,
    /// Share of healthy test rows decided faulty, %.
    pub(crate) false_alarm_percent: f64,
    /// Wall time of training, every initialisation included, s.
    pub train_seconds: f64,
    /// Epoch limit of this cell.
    pub(crate) epoch_limit: usize,
    /// Epochs run (kept initialisation).
    pub epochs: usize,
    /// Epoch of the kept (best-validation) weights.
    pub best_epoch: usize,
    /// Why training stopped.
    pub stop: jointwatch_nn::StopReason,
    /// Test rows.
    pub(crate) test_samples: usize,
    /// Full test-split scores.
    pub test: Evaluation,
    /// Seed of the split, and of the weights of the first initialisation.
    pub seed: u64,
    /// Initialisations tried: (seed, validation MSE).
    pub initialisations: Vec<(u64, f64)>,
}

/// A cell's outputs on its test rows, by true class, in time order (for Fig. 6).
#[derive(Debug, Clone, Default)]
pub struct TestOutputs {
    /// `by_class[c]` = outputs of the test rows of class c.
    pub(crate) by_class: Vec<Vec<[f64; 6]>>,
}

/// Result of a whole run.
#[derive(Debug, Clone)]
pub struct Table4Run {
    /// Cells in table order, trainers in option order.
    pub cells: Vec<(Table4Cell, TestOutputs)>,
    /// Wall time of the run, s.
    pub seconds: f64,
}

fn outputs_of(f: &Fitted, rows: &[jointwatch_feed::FeedRow]) -> TestOutputs {
    let net = f.model.mlp();
    let mut idx = f.split.test.clone();
    idx.sort_unstable();
    let mut by_class = vec![Vec::new(); 7];
    for i in idx {
        let y = f.model.predict(&net, &rows[i]);
        by_class[rows[i].label.unwrap_or(0) as usize].push(std::array::from_fn(|k| y[k]));
    }
    TestOutputs { by_class }
}

/// Generates the paper's database for one cell and trains the paper's network on it, as
/// Table IV does (the other studies reuse it).
pub(crate) fn fit_cell(
    freq: f64,
    fault: f64,
    trainer: TrainerKind,
    o: &Table4Options,
) -> (Fitted, Vec<jointwatch_feed::FeedRow>) {
    let spec = DatasetSpec::paper(freq, fault, o.seed);
    let bytes = spec.to_feed_bytes().expect("the paper's spec is valid");
    let rows = spec.generate().expect("the paper's spec is valid");
    let mut options = TrainOptions::new(trainer);
    let train_rows = (rows.len() as f64 * 0.7).round() as usize;
    options.max_epochs = match trainer {
        TrainerKind::Gd => o.gd_max_epochs,
        _ => o
            .lm_max_epochs
            .min(o.lm_row_epoch_budget / train_rows.max(1))
            .max(1),
    };
    options.max_fail = o.max_fail;
    let cfg = FitConfig {
        name: format!("paper-{freq}hz-{fault}deg-{}", trainer.name()),
        hidden: 13,
        options,
        seed: o.seed,
        split_seed: o.seed,
        restarts: o.restarts,
        good_enough_val_mse: 1e-4,
    };
    let source = format!(
        "jointwatch dataset --freq {freq} --fault-deg {fault} --seed {}",
        o.seed
    );
    let fitted = fit_pose_model(
        &rows,
        &source,
        &sha256_hex(&bytes),
        &spec.model,
        &cfg,
        &mut |_| {},
    )
    .expect("generated rows are labelled");
    (fitted, rows)
}

fn run_cell(
    freq: f64,
    fault: f64,
    paper_psi: f64,
    trainer: TrainerKind,
    o: &Table4Options,
) -> (Table4Cell, TestOutputs) {
    let (fitted, rows) = fit_cell(freq, fault, trainer, o);
    let test = fitted.model.metrics["test"].clone();
    let mut zero = Scorer::default();
    for &i in &fitted.split.test {
        zero.add(&[0.0; 6], rows[i].label.unwrap_or(0));
    }
    let o2 = &fitted.outcome;
    let cell = Table4Cell {
        freq_hz: freq,
        samples_total: rows.len(),
        fault_deg: fault,
        trainer: trainer.name().into(),
        psi: 100.0 * test.psi,
        top1: 100.0 * test.top1,
        paper_psi,
        zero_baseline_psi: 100.0 * zero.finish().psi,
        false_alarm_percent: 100.0 * test.false_alarm_rate.unwrap_or(0.0),
        train_seconds: fitted.seconds,
        epoch_limit: fitted.model.training.options.max_epochs,
        epochs: o2.epochs,
        best_epoch: o2.best_epoch,
        stop: o2.stop,
        test_samples: test.samples,
        test,
        seed: o.seed,
        initialisations: fitted.model.training.initialisations.clone(),
    };
    (cell, outputs_of(&fitted, &rows))
}

/// Runs the table; `progress` hears about each finished cell.
pub fn run(o: &Table4Options, progress: &(dyn Fn(&Table4Cell) + Sync)) -> Table4Run {
    let started = std::time::Instant::now();
    let mut jobs = Vec::new();
    for (ci, &(f, d, p)) in PAPER_TABLE4.iter().enumerate() {
        if !o.only_freqs.is_empty() && !o.only_freqs.contains(&f) {
            continue;
        }
        for (ti, &t) in o.trainers.iter().enumerate() {
            jobs.push((ci, ti, f, d, p, t));
        }
    }
    // Largest first, so that two workers finish together.
    let mut order: Vec<usize> = (0..jobs.len()).collect();
    order.sort_by(|&a, &b| {
        let cost = |j: &(usize, usize, f64, f64, f64, TrainerKind)| {
            j.2 * if j.5 == TrainerKind::Gd { 0.2 } else { 1.0 }
        };
        cost(&jobs[b]).total_cmp(&cost(&jobs[a]))
    });
    let done = jointwatch_util::parallel::run_indexed(o.threads, jobs.len(), |k| {
        let (_, _, f, d, p, t) = jobs[order[k]];
        let r = run_cell(f, d, p, t, o);
        progress(&r.0);
        (order[k], r)
    });
    let mut results = vec![None; jobs.len()];
    for (j, r) in done {
        results[j] = Some(r);
    }
    let cells = results.into_iter().flatten().collect();
    Table4Run {
        cells,
        seconds: started.elapsed().as_secs_f64(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_small_cell_beats_the_all_zero_network() {
        let o = Table4Options {
            lm_max_epochs: 60,
            restarts: 1,
            ..Default::default()
        };
        let (cell, outs) = run_cell(50.0, 1.0, 92.33, TrainerKind::Lm, &o);
        assert_eq!(cell.samples_total, 1400);
        assert!((cell.zero_baseline_psi - 100.0 * 11.0 / 12.0).abs() < 1e-9);
        assert!(cell.psi > cell.zero_baseline_psi, "{}", cell.psi);
        assert_eq!(
            outs.by_class.iter().map(Vec::len).sum::<usize>(),
            cell.test_samples
        );
    }
}
