//! `jointwatch eval`: scores a model on a labelled feed.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use jointwatch_detect::model_file::ModelFile;
use jointwatch_nn::Split;
use jointwatch_offline::train::evaluate;

use super::load_feed;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Part {
    All,
    Train,
    Val,
    Test,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Model JSON from `jointwatch train`.
    #[arg(long)]
    model: PathBuf,
    /// Labelled feed CSV.
    #[arg(long)]
    data: PathBuf,
    /// Which rows: all, or one part of the model's own split (the data must be the file it was
    /// trained on; its SHA-256 is checked).
    #[arg(long, value_enum, default_value_t = Part::All)]
    split: Part,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    rows: super::RowArgs,
}

pub fn run(a: EvalArgs) -> Result<ExitCode> {
    let model = ModelFile::load(&a.model)?;
    let loaded = load_feed(&a.data, &a.rows)?;
    let rows = &loaded.feed.rows;
    if !loaded.feed.has_labels {
        bail!(
            "{} has no 'label' column: eval needs ground truth",
            a.data.display()
        );
    }
    let idx: Vec<usize> = match a.split {
        Part::All => (0..rows.len()).collect(),
        part => {
            let t = &model.training;
            if loaded.sha256 != t.data_sha256 || rows.len() != t.data_rows {
                bail!(
                    "--split {part:?} needs the file the model was trained on ({}, sha256 {}); {} has sha256 {}",
                    t.data_source,
                    t.data_sha256,
                    a.data.display(),
                    loaded.sha256
                );
            }
            let s = Split::random(rows.len(), t.split_seed);
            match part {
                Part::Train => s.train,
                Part::Val => s.val,
                _ => s.test,
            }
        }
    };
    let e = evaluate(&model, idx.iter().map(|&i| &rows[i]));
    if a.json {
        println!("{}", serde_json::to_string_pretty(&e)?);
    } else {
        println!(
            "model {} on {} ({:?} rows)",
            model.name,
            a.data.display(),
            a.split
        );
        print!("{}", e.to_text());
    }
    Ok(ExitCode::SUCCESS)
}
