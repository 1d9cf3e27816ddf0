//! `jointwatch bench`: cross-process latency and throughput benchmarks (see benches/README.md).

use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use jointwatch_bench::{latency, mqtt, record, relay, soak, throughput};
use jointwatch_daemon::WaitMode;
use jointwatch_ipc::RobotName;
use jointwatch_util::named::Named;

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// End-to-end latency, producer to daemon to subscriber, beside a raw two-hop iceoryx2
    /// baseline measured in the same run.
    Latency(LatencyArgs),
    /// Samples per second one daemon thread sustains with K robots publishing flat out (no
    /// sequence gaps), and its CPU share at 10 robots x 250 Hz.
    Throughput(ThroughputArgs),
    /// A long run: one daemon, K producer processes at R Hz each stopped and restarted on a
    /// schedule; the daemon's memory, file descriptors and processing p99 once a minute, and
    /// every sample accounted for at the end.
    Soak(SoakArgs),
    /// The live inputs at rate: an emulator serving NatNet (1 kHz) and RTDE (500 Hz), `produce
    /// live` and a daemon; every count, the added latency, whether the targets hold.
    Live(super::bench_live::LiveBenchArgs),
    /// Fault events to the plant's broker: decision to an MQTT subscriber through `bridge mqtt`
    /// at K robots x R Hz, beside the same events on iceoryx2, and the daemon's processing with
    /// and without the bridge.
    Mqtt(MqttBenchArgs),
    /// The MCAP recorder at rate: `jointwatch record` against K producers at R Hz; every
    /// sample recorded, and the recorder's CPU share.
    Record(RecordBenchArgs),
    /// The baseline's relay process (started by `bench latency` and `bench throughput`).
    #[command(hide = true)]
    Relay(RelayArgs),
}

#[derive(Debug, Args)]
pub struct RecordBenchArgs {
    /// Robots, each with its own producer process.
    #[arg(long, default_value_t = 10)]
    robots: usize,
    /// Publish rate of each producer, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// How long the producers run, s.
    #[arg(long, default_value_t = 20.0)]
    seconds: f64,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct MqttBenchArgs {
    /// Robots, each with its own producer process.
    #[arg(long, default_value_t = 10)]
    robots: usize,
    /// Publish rate of each producer, Hz.
    #[arg(long, default_value_t = 250.0)]
    rate: f64,
    /// Length of each of the two phases, s.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// A broker to use (mqtt://HOST[:PORT]); default: a mosquitto started on a free loopback
    /// port.
    #[arg(long)]
    broker: Option<String>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct SoakArgs {
    /// Robots, each with its own producer process.
    #[arg(long, default_value_t = 10)]
    robots: usize,
    /// Publish rate of each producer, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Length of the run, minutes.
    #[arg(long, default_value_t = 30.0)]
    minutes: f64,
    /// Stop and restart one producer (round robin) this often, s; 0 for never.
    #[arg(long, default_value_t = 20.0)]
    restart_every_s: f64,
    /// The daemon's model.
    #[arg(long, default_value = jointwatch_detect::registry::DEFAULT_MODEL)]
    model: String,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct LatencyArgs {
    /// How daemon, baseline relay and subscriber wait: event (sleep, woken by notifications) or
    /// spin (busy-poll).
    #[arg(long, value_parser = super::named::<WaitMode>(), default_value = "event")]
    mode: WaitMode,
    /// Samples through each of daemon and baseline (over all rounds).
    #[arg(long, default_value_t = 20_000)]
    samples: u64,
    /// Publish rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Every k-th sample makes the daemon publish its verdict (the message timed).
    #[arg(long, default_value_t = 1)]
    every: u64,
    /// Rounds: baseline and daemon alternate, so that drift on a shared machine hits both.
    #[arg(long, default_value_t = 4)]
    rounds: u32,
    /// The daemon's model.
    #[arg(long, default_value = jointwatch_detect::registry::DEFAULT_MODEL)]
    model: String,
    /// Do not pin the processes (by default the bench process runs on CPU 0 and the daemon or
    /// relay on CPU 1).
    #[arg(long)]
    no_pin: bool,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct ThroughputArgs {
    /// Robots publishing at once.
    #[arg(long, default_value_t = 4)]
    robots: usize,
    /// Samples per robot in the saturated run.
    #[arg(long, default_value_t = 500_000)]
    samples: u64,
    /// How the daemon and the baseline wait in the saturated runs (the nominal run always
    /// sleeps: event).
    #[arg(long, value_parser = super::named::<WaitMode>(), default_value = "event")]
    mode: WaitMode,
    /// Saturated rounds, each the raw iceoryx2 baseline then the daemon; the report gives the
    /// median.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..))]
    rounds: u32,
    /// Length of the nominal-load run (10 robots at 250 Hz), s; 0 skips it.
    #[arg(long, default_value_t = 10.0)]
    nominal_seconds: f64,
    /// The daemon's model.
    #[arg(long, default_value = jointwatch_detect::registry::DEFAULT_MODEL)]
    model: String,
    /// Report joint 2 this many degrees off the angle that made each pose, so that the
    /// daemon holds a raised fault and runs its network on every sample (the worst case; 0, the
    /// default, is a healthy arm, where a gated residual model decides most samples without it).
    #[arg(long, default_value_t = 0.0)]
    fault_deg: f64,
    /// Do not pin the processes (by default the publisher runs on CPU 0 and the daemon on
    /// CPU 1).
    #[arg(long)]
    no_pin: bool,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct RelayArgs {
    /// A robot to relay (repeat for more).
    #[arg(long, required = true)]
    robot: Vec<String>,
    #[arg(long, value_parser = super::named::<WaitMode>(), default_value = "event")]
    mode: WaitMode,
    #[arg(long, default_value_t = 1)]
    every: u64,
    #[arg(long)]
    exit_after_samples: u64,
    #[command(flatten)]
    ipc: super::IpcArgs,
}

pub fn run(c: BenchCommand) -> Result<ExitCode> {
    let exe = std::env::current_exe().context("cannot find the jointwatch executable")?;
    match c {
        BenchCommand::Live(a) => super::bench_live::run(a),
        BenchCommand::Latency(a) => latency_bench(&exe, a),
        BenchCommand::Throughput(a) => throughput_bench(&exe, a),
        BenchCommand::Soak(a) => soak_bench(&exe, a),
        BenchCommand::Mqtt(a) => mqtt_bench(&exe, a),
        BenchCommand::Record(a) => record_bench(&exe, a),
        BenchCommand::Relay(a) => relay_bench(a),
    }
}

fn latency_bench(exe: &std::path::Path, a: LatencyArgs) -> Result<ExitCode> {
    jointwatch_detect::registry::load_model(&a.model)
        .with_context(|| format!("model {}", a.model))?;
    let cfg = latency::LatencyConfig {
        mode: a.mode,
        samples: a.samples,
        rate_hz: a.rate,
        every: a.every.max(1),
        model: a.model.clone(),
        rounds: a.rounds,
        warmup: 500,
        pin: !a.no_pin,
    };
    eprintln!(
        "bench latency: {} samples at {} Hz through daemon ({}) and raw relay, {} mode, {} rounds",
        a.samples,
        a.rate,
        a.model,
        a.mode.name(),
        a.rounds
    );
    let samples = jointwatch_rig::emulator::healthy_samples(4096, 0);
    let r = latency::run(exe, &cfg, &samples, |l| eprintln!("  {l}"))?;
    report(a.json, &r)?;
    Ok(ExitCode::SUCCESS)
}

fn throughput_bench(exe: &std::path::Path, a: ThroughputArgs) -> Result<ExitCode> {
    jointwatch_detect::registry::load_model(&a.model)
        .with_context(|| format!("model {}", a.model))?;
    let cfg = throughput::ThroughputConfig {
        robots: a.robots.max(1),
        samples_per_robot: a.samples,
        model: a.model.clone(),
        mode: a.mode,
        nominal_seconds: a.nominal_seconds,
        pin: !a.no_pin,
        rounds: a.rounds,
        fault_deg: a.fault_deg,
    };
    eprintln!(
        "bench throughput: {} rounds of {} robots x {} samples ({}) through the raw relay, then the daemon ({}), in {} mode; then 10 robots at 250 Hz for {} s",
        a.rounds,
        cfg.robots,
        a.samples,
        jointwatch_bench::text::arm_state(a.fault_deg),
        a.model,
        a.mode.name(),
        a.nominal_seconds
    );
    let mut samples = jointwatch_rig::emulator::healthy_samples(4096, 0);
    for s in &mut samples {
        s.joints_deg[1] -= a.fault_deg;
    }
    let r = throughput::run(exe, &cfg, &samples, |l| eprintln!("  {l}"))?;
    report(a.json, &r)?;
    Ok(ExitCode::SUCCESS)
}

fn soak_bench(exe: &std::path::Path, a: SoakArgs) -> Result<ExitCode> {
    super::check_rate(a.rate)?;
    if !(1..=64).contains(&a.robots) {
        anyhow::bail!("--robots must be 1..=64");
    }
    jointwatch_detect::registry::load_model(&a.model)
        .with_context(|| format!("model {}", a.model))?;
    let cfg = soak::SoakConfig {
        robots: a.robots,
        rate_hz: a.rate,
        minutes: a.minutes,
        restart_every_s: a.restart_every_s,
        model: a.model.clone(),
    };
    eprintln!(
        "bench soak: {} robots at {} Hz for {} min, a producer restarted every {} s",
        a.robots, a.rate, a.minutes, a.restart_every_s
    );
    let r = soak::run(exe, &cfg, |l| eprintln!("  {l}"))?;
    report(a.json, &r)?;
    if r.unaccounted != 0 {
        anyhow::bail!("{} samples counted nowhere", r.unaccounted);
    }
    Ok(ExitCode::SUCCESS)
}

fn mqtt_bench(exe: &std::path::Path, a: MqttBenchArgs) -> Result<ExitCode> {
    super::check_rate(a.rate)?;
    if !(1..=64).contains(&a.robots) {
        anyhow::bail!("--robots must be 1..=64");
    }
    if !(4.0..=3600.0).contains(&a.seconds) {
        anyhow::bail!("--seconds must be 4..=3600");
    }
    let cfg = mqtt::MqttBenchConfig {
        robots: a.robots,
        rate_hz: a.rate,
        seconds: a.seconds,
        broker: a.broker.clone(),
    };
    eprintln!(
        "bench mqtt: {} robots at {} Hz, two phases of {} s (without, then with the bridge)",
        a.robots, a.rate, a.seconds
    );
    let r = mqtt::run(exe, &cfg, |l| eprintln!("  {l}"))?;
    report(a.json, &r)?;
    if !r.target_met {
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

fn record_bench(exe: &std::path::Path, a: RecordBenchArgs) -> Result<ExitCode> {
    super::check_rate(a.rate)?;
    if !(1..=64).contains(&a.robots) {
        anyhow::bail!("--robots must be 1..=64");
    }
    if !(1.0..=3600.0).contains(&a.seconds) {
        anyhow::bail!("--seconds must be 1..=3600");
    }
    let cfg = record::RecordBenchConfig {
        robots: a.robots,
        rate_hz: a.rate,
        seconds: a.seconds,
    };
    let r = record::run(exe, &cfg, |l| eprintln!("  {l}"))?;
    report(a.json, &r)?;
    if !r.target_met {
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

fn relay_bench(a: RelayArgs) -> Result<ExitCode> {
    let robots = a
        .robot
        .iter()
        .map(|r| RobotName::new(r))
        .collect::<Result<Vec<_>, _>>()?;
    let s = relay::run(
        &a.ipc.domain()?,
        &robots,
        a.mode,
        a.every,
        a.exit_after_samples,
    )?;
    println!("{}", serde_json::to_string(&s)?);
    Ok(ExitCode::SUCCESS)
}

/// The report as JSON on stdout, or as text.
fn report<T: serde::Serialize + std::fmt::Display>(json: bool, r: &T) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(r)?);
    } else {
        print!("{r}");
    }
    Ok(())
}
