//! `jointwatch config check FILE`: validates a daemon configuration (unknown keys, ranges, every
//! robot's model and baseline) and prints the effective configuration, defaults filled in.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Subcommand;
use jointwatch_daemon::DaemonConfig;

#[derive(Debug, Subcommand)]
pub enum ConfigCommand {
    /// Check a daemon configuration file and print the effective configuration.
    Check {
        /// The TOML file (e.g. /etc/jointwatch/jointwatch.toml).
        file: PathBuf,
    },
    /// Print the default configuration (a starting point for /etc/jointwatch/jointwatch.toml).
    Default,
}

pub fn run(c: ConfigCommand) -> Result<ExitCode> {
    match c {
        ConfigCommand::Check { file } => {
            let cfg = DaemonConfig::load(&file)?;
            for r in &cfg.robots {
                jointwatch_detect::registry::load_model(&r.model).with_context(|| {
                    format!("{}: robot {}: model {}", file.display(), r.name, r.model)
                })?;
                if let Some(b) = &r.baseline {
                    jointwatch_detect::baseline::Baseline::load(std::path::Path::new(b))
                        .with_context(|| format!("{}: robot {}", file.display(), r.name))?;
                }
            }
            if let Some(m) = &cfg.mqtt {
                jointwatch_bridge::broker::BrokerUrl::parse(&m.broker)
                    .with_context(|| format!("{}: mqtt.broker", file.display()))?;
            }
            println!("# {}: valid; effective configuration:", file.display());
            print!("{}", toml::to_string_pretty(&cfg)?);
            Ok(ExitCode::SUCCESS)
        }
        ConfigCommand::Default => {
            let mut cfg = DaemonConfig::default();
            cfg.robots.push(jointwatch_daemon::RobotConfig {
                name: "robot1".into(),
                model: jointwatch_detect::registry::DEFAULT_MODEL.into(),
                baseline: None,
            });
            print!("{}", toml::to_string_pretty(&cfg)?);
            Ok(ExitCode::SUCCESS)
        }
    }
}
