//! `jointwatch paper ...`: the paper's studies.

use std::process::ExitCode;

use anyhow::Result;
use clap::Subcommand;

#[derive(Debug, Subcommand)]
pub enum PaperCommand {}

pub fn run(c: PaperCommand) -> Result<ExitCode> {
    match c {}
}
