//! `jointwatch bridge mqtt`: the robots' fault events and status to the plant's MQTT broker.
//! Settings come from the `[mqtt]` section of the daemon's configuration (with its robots and
//! domain), and flags override them.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use jointwatch_bridge::broker::{BrokerSettings, BrokerUrl};
use jointwatch_bridge::run::{BridgeConfig, run as run_bridge};
use jointwatch_daemon::config::{default_keep_alive, default_mqtt_buffer, default_mqtt_status};
use jointwatch_daemon::{DaemonConfig, MqttConfig};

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

fn read_password(path: &std::path::Path) -> Result<String> {
    let text = jointwatch_util::files::read_text_bounded(path)
        .with_context(|| format!("password file {}", path.display()))?;
    Ok(text.lines().next().unwrap_or("").to_string())
}

/// The effective bridge settings: the file's `[mqtt]`, then flags.
fn bridge_config(a: &MqttArgs) -> Result<BridgeConfig> {
    let file = match &a.config {
        Some(p) => Some(DaemonConfig::load(p)?),
        None => None,
    };
    let section = file.as_ref().and_then(|f| f.mqtt.clone());
    let Some(broker) = a
        .broker
        .clone()
        .or(section.as_ref().map(|s| s.broker.clone()))
    else {
        bail!("no broker: give --broker mqtt://HOST[:PORT] or an [mqtt] section in --config");
    };
    let Some(cell) = a.cell.clone().or(section.as_ref().map(|s| s.cell.clone())) else {
        bail!("no cell name: give --cell NAME or `cell` in the [mqtt] section");
    };
    let mut m = section.unwrap_or(MqttConfig {
        broker: broker.clone(),
        cell: cell.clone(),
        client_id: None,
        username: None,
        password_file: None,
        ca_file: None,
        client_cert: None,
        client_key: None,
        buffer: default_mqtt_buffer(),
        status_interval_ms: default_mqtt_status(),
        keep_alive_s: default_keep_alive(),
    });
    m.broker = broker;
    m.cell = cell;
    let path = |p: &PathBuf| p.display().to_string();
    macro_rules! take {
        ($field:ident, $value:expr) => {
            if let Some(v) = $value {
                m.$field = v;
            }
        };
    }
    take!(buffer, a.buffer);
    take!(status_interval_ms, a.status_interval_ms);
    take!(keep_alive_s, a.keep_alive_s);
    if a.client_id.is_some() {
        m.client_id = a.client_id.clone();
    }
    if a.username.is_some() {
        m.username = a.username.clone();
    }
    if let Some(p) = &a.password_file {
        m.password_file = Some(path(p));
    }
    if let Some(p) = &a.ca_file {
        m.ca_file = Some(path(p));
    }
    if let (Some(c), Some(k)) = (&a.client_cert, &a.client_key) {
        m.client_cert = Some(path(c));
        m.client_key = Some(path(k));
    }
    m.check()
        .map_err(|(key, why)| anyhow::anyhow!("{key}: {why}"))?;
    let url = BrokerUrl::parse(&m.broker)?;
    let password = match (&a.password, &m.password_file) {
        (Some(p), _) => Some(p.clone()),
        (None, Some(f)) => Some(read_password(std::path::Path::new(f))?),
        (None, None) => None,
    };
    if password.is_some() && m.username.is_none() {
        bail!("a password needs a user name: give --username (or `username` in [mqtt])");
    }
    let (robots, domain) =
        super::robots_and_domain(a.config.as_deref(), file.as_ref(), &a.robots, &a.ipc)?;
    Ok(BridgeConfig {
        broker: BrokerSettings {
            client_id: m
                .client_id
                .clone()
                .unwrap_or(format!("jointwatch-{}", m.cell)),
            url,
            username: m.username.clone(),
            password,
            ca_file: m.ca_file.as_ref().map(PathBuf::from),
            client_cert: m
                .client_cert
                .as_ref()
                .zip(m.client_key.as_ref())
                .map(|(c, k)| (PathBuf::from(c), PathBuf::from(k))),
            keep_alive: Duration::from_secs(m.keep_alive_s),
        },
        cell: m.cell,
        robots,
        buffer: m.buffer,
        status_every: Duration::from_millis(m.status_interval_ms),
        domain,
    })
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
