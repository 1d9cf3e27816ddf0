//! `jointwatch bridge zenoh`: the robots' iceoryx2 services to and from other hosts over Zenoh
//! (iceoryx2's link tunnel). Built with the `zenoh` cargo feature; without it the command says
//! how to get it.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::Args;

#[derive(Debug, Args)]
pub struct ZenohArgs {
    /// The daemon's configuration: its robots and domain.
    #[arg(long)]
    config: Option<PathBuf>,
    /// A robot whose `jointwatch/<robot>/*` services to carry (repeat for more); default: the
    /// configuration's robots.
    #[arg(long = "robot")]
    robots: Vec<String>,
    /// A Zenoh configuration file (JSON5); default: Zenoh's defaults (a peer that finds the
    /// other tunnels on the LAN by multicast scouting).
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// A Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeat for more).
    #[arg(long)]
    listen: Vec<String>,
    /// Another tunnel's endpoint to connect to, e.g. tcp/10.0.0.2:7447 (repeat for more).
    #[arg(long)]
    connect: Vec<String>,
    /// Do not look for other tunnels by UDP multicast scouting (give --connect or --listen).
    #[arg(long)]
    no_multicast: bool,
    /// One JSON object per line on stdout: the start, peers and bridged services as they
    /// change, and a summary at the stop.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    ipc: super::IpcArgs,
}

#[cfg(not(feature = "zenoh"))]
pub fn run(_: ZenohArgs) -> Result<ExitCode> {
    anyhow::bail!(
        "this jointwatch is built without the Zenoh link: build it with \
         `cargo build --release --features zenoh` (see deploy/README.md)"
    )
}

#[cfg(feature = "zenoh")]
pub fn run(a: ZenohArgs) -> Result<ExitCode> {
    use jointwatch_daemon::layered::{Layered, Overrides};
    use jointwatch_tunnel::run::{TunnelConfig, TunnelEvent, run as run_tunnel};
    use jointwatch_tunnel::session::ZenohSettings;
    use serde_json::json;

    let layered = Layered::load(
        a.config.as_deref(),
        &Overrides {
            domain: a.ipc.domain.clone(),
            iceoryx_root: a.ipc.iceoryx_root.clone(),
            robots: a.robots.clone(),
            ..Default::default()
        },
    )?;
    let robots = layered.robot_names("carry")?;
    let domain = layered.domain;
    let cfg = TunnelConfig {
        domain,
        robots,
        zenoh: ZenohSettings {
            config_file: a.zenoh_config.clone(),
            listen: a.listen.clone(),
            connect: a.connect.clone(),
            multicast_scouting: a.no_multicast.then_some(false),
        },
    };
    let json_out = a.json;
    let summary = run_tunnel(&cfg, |event| {
        let line = match event {
            TunnelEvent::Started { zenoh_id, patterns } => {
                if let Err(e) = sd_notify::notify(&[sd_notify::NotifyState::Ready]) {
                    tracing::debug!("sd_notify READY: {e}");
                }
                json!({"type": "started", "zenoh_id": zenoh_id, "services": patterns})
            }
            TunnelEvent::Peer {
                zenoh_id,
                connected,
            } => json!({"type": "peer", "zenoh_id": zenoh_id, "connected": connected}),
            TunnelEvent::Bridged {
                service,
                pattern,
                bridged,
            } => json!({"type": "bridged", "service": service, "pattern": pattern,
                        "bridged": bridged}),
        };
        if json_out {
            println!("{line}");
        }
    })?;
    if json_out {
        let mut line = serde_json::to_value(&summary)?;
        line["type"] = json!("summary");
        println!("{line}");
    }
    tracing::info!(
        "tunnel stopped: {} discovery cycles, {} propagations, {} failed discoveries, {} failed propagations, at most {} services bridged",
        summary.discovery_cycles,
        summary.propagations,
        summary.discovery_failures,
        summary.propagation_failures,
        summary.most_bridged
    );
    Ok(ExitCode::SUCCESS)
}
