//! `jointwatch bench live`: the live inputs at rate (`jointwatch_bench::live`). Exit 2 when
//! the targets do not hold.

use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Args;
use jointwatch_bench::live::{self, LiveBenchConfig};

#[derive(Debug, Args)]
pub struct LiveBenchArgs {
    /// The camera's frame rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Length of the run, s.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(a: LiveBenchArgs) -> Result<ExitCode> {
    super::check_rate(a.rate)?;
    if !(a.seconds.is_finite() && a.seconds >= 2.0) {
        bail!("--seconds must be at least 2");
    }
    let exe = std::env::current_exe().context("cannot find the jointwatch executable")?;
    eprintln!(
        "bench live: NatNet at {} Hz and RTDE at 500 Hz for {} s ...",
        a.rate, a.seconds
    );
    let cfg = LiveBenchConfig {
        rate_hz: a.rate,
        seconds: a.seconds,
    };
    let r = live::run(&exe, &cfg)?;
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        print!("{r}");
    }
    Ok(if r.targets_met {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(2)
    })
}
