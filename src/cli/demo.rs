//! `jointwatch demo`: the whole pipeline on its embedded defaults (`jointwatch_cell::demo`):
//! ends by itself in about 20 s, exit 1 when the offset was not raised on the right joint and
//! cleared.

use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use jointwatch_cell::demo::{self, DemoOptions};

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Keep running (a fault on each joint in turn, every 20 s) until Ctrl-C.
    #[arg(long)]
    forever: bool,
    /// Joint that gets the offset.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(1..=6))]
    joint: u8,
    /// Size of the offset, deg.
    #[arg(long, default_value_t = 0.5)]
    deg: f64,
    /// Camera rate, Hz.
    #[arg(long, default_value_t = 250.0)]
    rate: f64,
    /// Motion program: random (point-to-point moves) or paper (the paper's trajectory).
    #[arg(long, default_value = "random")]
    program: String,
    /// The daemon's model: builtin:residual (any trajectory) or builtin:paper (the paper's
    /// network, paper trajectory only), or a model file.
    #[arg(long, default_value = jointwatch_detect::registry::DEFAULT_MODEL)]
    model: String,
    /// Run the chain a real cell runs: the emulator serves NatNet and RTDE on loopback (an
    /// emulated Motive and UR controller) and `produce live` reads them and publishes.
    #[arg(long, conflicts_with = "forever")]
    live: bool,
}

pub fn run(a: DemoArgs) -> Result<ExitCode> {
    let exe = std::env::current_exe().context("cannot find the jointwatch executable")?;
    let opts = DemoOptions {
        forever: a.forever,
        joint: a.joint,
        deg: a.deg,
        rate: a.rate,
        program: a.program,
        model: a.model,
        live: a.live,
    };
    let o = demo::run(&exe, &opts, &mut std::io::stdout())?;
    if opts.forever || (o.raised_right && o.cleared) {
        println!("demo finished: the offset was raised on the right joint and cleared.");
        return Ok(ExitCode::SUCCESS);
    }
    let what = if o.raised_right {
        "not cleared"
    } else {
        "not raised on the right joint"
    };
    println!("demo finished, but the offset was {what}");
    Ok(ExitCode::from(1))
}
