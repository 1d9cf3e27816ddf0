//! The configuration a command runs with, merged in one place for every section: the file's
//! keys, the command line's flags over them, then what the machine says (`STATE_DIRECTORY`
//! from systemd, the cell's installed domain and root). The daemon, the bridges, `record`
//! and `config check` all take their settings from here.

use std::path::{Path, PathBuf};

use jointwatch_ipc::{DomainConfig, RobotName};

use crate::config::{
    ConfigError, DaemonConfig, MqttConfig, RobotConfig, WaitMode, default_keep_alive,
    default_mqtt_buffer, default_mqtt_status,
};

/// What the command line sets; `None` (or an empty list) keeps the file's value.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    pub domain: Option<String>,
    pub iceoryx_root: Option<String>,
    /// `NAME` or `NAME=MODEL`; replace the file's robots.
    pub robots: Vec<String>,
    /// The baseline of the robots given here.
    pub baseline: Option<String>,
    pub mode: Option<WaitMode>,
    pub detector: Option<jointwatch_detect::engine::Detector>,
    pub stale_after_ms: Option<u64>,
    pub status_interval_ms: Option<u64>,
    pub raise_after: Option<u32>,
    pub clear_after: Option<u32>,
    pub switch_after: Option<u32>,
    pub false_alarm_per_8h: Option<f64>,
    pub drift_warn_deg: Option<f64>,
    pub metrics_listen: Option<String>,
    pub state_dir: Option<String>,
    pub verdict_every: Option<u64>,
    pub mqtt: MqttOverrides,
}

/// What the command line sets of the `[mqtt]` section.
#[derive(Debug, Clone, Default)]
pub struct MqttOverrides {
    pub broker: Option<String>,
    pub cell: Option<String>,
    pub client_id: Option<String>,
    pub username: Option<String>,
    pub password_file: Option<PathBuf>,
    pub ca_file: Option<PathBuf>,
    /// The client certificate and its key, together.
    pub client_cert: Option<(PathBuf, PathBuf)>,
    pub buffer: Option<usize>,
    pub status_interval_ms: Option<u64>,
    pub keep_alive_s: Option<u64>,
}

/// A configuration with the command line over it, and the domain every process of the cell
/// finds.
#[derive(Debug, Clone)]
pub struct Layered {
    pub config: DaemonConfig,
    pub domain: DomainConfig,
}

fn usage(key: &str, why: &str) -> ConfigError {
    ConfigError::Invalid {
        path: "command line".into(),
        line: None,
        key: key.into(),
        why: why.into(),
    }
}

impl Layered {
    /// The file (when given) with `o` over it. The domain and root as every process finds
    /// them: the flags (or their environment variables), then the file's own keys, then the
    /// cell's installed settings.
    pub fn load(file: Option<&Path>, o: &Overrides) -> Result<Self, ConfigError> {
        let (mut c, file_domain) = match file {
            Some(p) => {
                let c = DaemonConfig::load(p)?;
                let named = names_domain(p).then(|| c.domain.clone());
                (c, named)
            }
            None => (DaemonConfig::default(), None),
        };
        o.apply(&mut c);
        let domain = o.domain.clone().or(file_domain);
        let root = o.iceoryx_root.clone().or(c.iceoryx_root.clone());
        let domain = DomainConfig::resolve(domain.as_deref(), root.as_deref())
            .map_err(|e| usage("domain", &e.to_string()))?;
        c.domain = domain.domain.clone();
        c.iceoryx_root = domain.root_path.clone();
        Ok(Layered { config: c, domain })
    }

    /// The daemon's configuration: at least one robot, every key in range. `state_directory`
    /// is systemd's `STATE_DIRECTORY` (a list separated by colons: the first is taken), used
    /// when neither flag nor file names a state directory.
    pub fn daemon(mut self, state_directory: Option<&str>) -> Result<DaemonConfig, ConfigError> {
        let from_systemd = state_directory
            .and_then(|v| v.split(':').next())
            .filter(|d| !d.is_empty())
            .map(str::to_owned);
        self.config.state_dir = self.config.state_dir.take().or(from_systemd);
        if self.config.robots.is_empty() {
            return Err(usage(
                "robot",
                "no robot to serve: give --robot NAME or a --config file with [[robot]] entries",
            ));
        }
        self.config.validate("command line")?;
        Ok(self.config)
    }

    /// The robots to follow (`what` says for what, in the error when there is none).
    pub fn robot_names(&self, what: &str) -> Result<Vec<RobotName>, ConfigError> {
        if self.config.robots.is_empty() {
            return Err(usage(
                "robot",
                &format!(
                    "no robot to {what}: give --robot NAME or a --config file with [[robot]] entries"
                ),
            ));
        }
        self.config
            .robots
            .iter()
            .enumerate()
            .map(|(i, r)| {
                RobotName::new(&r.name)
                    .map_err(|e| usage(&format!("robot[{i}]"), &format!("'{}': {e}", r.name)))
            })
            .collect()
    }

    /// The `[mqtt]` section with the flags over it, checked; a broker and a cell name must
    /// come from one or the other.
    pub fn mqtt(&self, o: &MqttOverrides) -> Result<MqttConfig, ConfigError> {
        let section = self.config.mqtt.clone();
        let broker = o
            .broker
            .clone()
            .or(section.as_ref().map(|s| s.broker.clone()));
        let Some(broker) = broker else {
            return Err(usage(
                "mqtt.broker",
                "no broker: give --broker mqtt://HOST[:PORT] or an [mqtt] section in --config",
            ));
        };
        let Some(cell) = o.cell.clone().or(section.as_ref().map(|s| s.cell.clone())) else {
            return Err(usage(
                "mqtt.cell",
                "no cell name: give --cell NAME or `cell` in the [mqtt] section",
            ));
        };
        let mut m = section.unwrap_or(MqttConfig {
            broker: String::new(),
            cell: String::new(),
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
        o.apply(&mut m);
        m.check().map_err(|(key, why)| usage(&key, &why))?;
        Ok(m)
    }
}

/// `value` over `slot` where the command line gave one.
fn over<T: Clone>(slot: &mut T, value: &Option<T>) {
    if let Some(v) = value {
        *slot = v.clone();
    }
}

impl Overrides {
    fn apply(&self, c: &mut DaemonConfig) {
        if !self.robots.is_empty() {
            c.robots = self.robots.iter().map(|r| self.robot(r)).collect();
        }
        over(&mut c.mode, &self.mode);
        over(&mut c.detector, &self.detector);
        if self.metrics_listen.is_some() {
            c.metrics_listen = self.metrics_listen.clone();
        }
        over(&mut c.stale_after_ms, &self.stale_after_ms);
        over(&mut c.status_interval_ms, &self.status_interval_ms);
        over(&mut c.decision.raise_after, &self.raise_after);
        over(&mut c.decision.clear_after, &self.clear_after);
        over(&mut c.decision.switch_after, &self.switch_after);
        over(&mut c.decision.false_alarm_per_8h, &self.false_alarm_per_8h);
        over(&mut c.decision.drift_warn_deg, &self.drift_warn_deg);
        over(&mut c.verdict_every, &self.verdict_every);
        if self.state_dir.is_some() {
            c.state_dir = self.state_dir.clone();
        }
    }

    fn robot(&self, spec: &str) -> RobotConfig {
        let (name, model) = spec
            .split_once('=')
            .unwrap_or((spec, jointwatch_detect::registry::DEFAULT_MODEL));
        RobotConfig {
            name: name.into(),
            model: model.into(),
            baseline: self.baseline.clone(),
        }
    }
}

impl MqttOverrides {
    fn apply(&self, m: &mut MqttConfig) {
        let path = |p: &PathBuf| p.display().to_string();
        over(&mut m.buffer, &self.buffer);
        over(&mut m.status_interval_ms, &self.status_interval_ms);
        over(&mut m.keep_alive_s, &self.keep_alive_s);
        if self.client_id.is_some() {
            m.client_id = self.client_id.clone();
        }
        if self.username.is_some() {
            m.username = self.username.clone();
        }
        if let Some(p) = &self.password_file {
            m.password_file = Some(path(p));
        }
        if let Some(p) = &self.ca_file {
            m.ca_file = Some(path(p));
        }
        if let Some((c, k)) = &self.client_cert {
            m.client_cert = Some(path(c));
            m.client_key = Some(path(k));
        }
    }
}

/// Whether the file sets `domain` itself (else the cell's installed settings decide).
fn names_domain(p: &Path) -> bool {
    jointwatch_util::files::read_text_bounded(p)
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
        .is_some_and(|t| t.contains_key("domain"))
}
