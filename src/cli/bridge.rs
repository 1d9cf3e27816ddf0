//! `jointwatch bridge mqtt`: the robots' fault events and status to the plant's MQTT broker.
//! Settings come from the `[mqtt]` section of the daemon's configuration (with its robots and
//! domain), and flags override them.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Args, Subcommand};
use jointwatch_bridge::run::{BridgeConfig, run as run_bridge};
use jointwatch_daemon::layered::{Layered, MqttOverrides, Overrides};

#[derive(Debug, Subcommand)]
pub enum BridgeCommand {
    /// Publish every robot's fault events (QoS 1, in order) and status (retained, at most once
    /// a second) to an MQTT broker, riding out broker outages with a bounded buffer. Topics and
    /// payloads: docs/mqtt.md.
    Mqtt(MqttArgs),
    /// Carry the robots' iceoryx2 services (pose samples, fault events, status, verdicts) to
    /// and from the jointwatch tunnels on other hosts, over Zenoh: iceoryx2's link tunnel. Needs
    /// a build with `--features zenoh`; see deploy/README.md.
    Zenoh(super::bridge_zenoh::ZenohArgs),
}

#[derive(Debug, Args)]
pub struct MqttArgs {
    /// The daemon's configuration: its `[mqtt]` section, robots and domain.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The broker: mqtt://HOST[:PORT] (1883) or mqtts://HOST[:PORT] (TLS, 8883).
    #[arg(long)]
    broker: Option<String>,
    /// The cell's name, the second level of every topic (jointwatch/<cell>/...).
    #[arg(long)]
    cell: Option<String>,
    /// A robot to bridge (repeat for more); default: the configuration's robots.
    #[arg(long = "robot")]
    robots: Vec<String>,
    /// MQTT user name.
    #[arg(long)]
    username: Option<String>,
    /// File whose first line is the password.
    #[arg(long)]
    password_file: Option<PathBuf>,
    /// The password itself (prefer --password-file: a command line is visible to every user).
    #[arg(long, env = "JOINTWATCH_MQTT_PASSWORD", hide_env_values = true)]
    password: Option<String>,
    /// PEM file of the CA that signed the broker's certificate (mqtts://; else the system's).
    #[arg(long)]
    ca_file: Option<PathBuf>,
    /// PEM client certificate for mutual TLS (with --client-key).
    #[arg(long, requires = "client_key")]
    client_cert: Option<PathBuf>,
    /// Its PEM private key.
    #[arg(long, requires = "client_cert")]
    client_key: Option<PathBuf>,
    /// MQTT client id (default jointwatch-<cell>).
    #[arg(long)]
    client_id: Option<String>,
    /// Events kept while the broker is away; beyond, the oldest are dropped and counted
    /// (default 10000).
    #[arg(long)]
    buffer: Option<usize>,
    /// A robot's status is published at most this often, ms (default 1000).
    #[arg(long)]
    status_interval_ms: Option<u64>,
    /// MQTT keep-alive, s (default 5).
    #[arg(long)]
    keep_alive_s: Option<u64>,
    /// Print the summary at the stop as JSON on stdout.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    ipc: super::IpcArgs,
}

pub fn run(c: BridgeCommand) -> Result<ExitCode> {
    match c {
        BridgeCommand::Mqtt(a) => mqtt(a),
        BridgeCommand::Zenoh(a) => super::bridge_zenoh::run(a),
    }
}

impl MqttArgs {
    fn overrides(&self) -> Overrides {
        Overrides {
            domain: self.ipc.domain.clone(),
            iceoryx_root: self.ipc.iceoryx_root.clone(),
            robots: self.robots.clone(),
            mqtt: MqttOverrides {
                broker: self.broker.clone(),
                cell: self.cell.clone(),
                client_id: self.client_id.clone(),
                username: self.username.clone(),
                password_file: self.password_file.clone(),
                ca_file: self.ca_file.clone(),
                client_cert: self.client_cert.clone().zip(self.client_key.clone()),
                buffer: self.buffer,
                status_interval_ms: self.status_interval_ms,
                keep_alive_s: self.keep_alive_s,
            },
            ..Default::default()
        }
    }
}

/// The effective bridge settings: the file's `[mqtt]`, robots and domain, then flags.
fn bridge_config(a: &MqttArgs) -> Result<BridgeConfig> {
    let o = a.overrides();
    let layered = Layered::load(a.config.as_deref(), &o)?;
    let m = layered.mqtt(&o.mqtt)?;
    let robots = layered.robot_names("bridge")?;
    Ok(BridgeConfig::from_section(
        &m,
        a.password.clone(),
        robots,
        layered.domain,
    )?)
}

fn mqtt(a: MqttArgs) -> Result<ExitCode> {
    let cfg = bridge_config(&a)?;
    let summary = run_bridge(&cfg, || {
        if let Err(e) = sd_notify::notify(&[sd_notify::NotifyState::Ready]) {
            tracing::debug!("sd_notify READY: {e}");
        }
    })?;
    if a.json {
        println!("{}", serde_json::to_string(&summary)?);
    }
    tracing::info!(
        "bridge stopped: {} events received, {} delivered, {} dropped (buffer full), {} resent, {} missed before the bridge, {} unsent at the stop",
        summary.received,
        summary.delivered,
        summary.dropped,
        summary.resent,
        summary.missed,
        summary.unsent_at_stop
    );
    Ok(ExitCode::SUCCESS)
}
