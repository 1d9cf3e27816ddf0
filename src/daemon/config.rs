//! The daemon's configuration file (TOML; unknown keys are errors that name the key and line)
//! and its defaults.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use jointwatch_detect::engine::DecisionConfig;

/// How the daemon waits for samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum WaitMode {
    /// Sleep (epoll on the iceoryx2 listeners) until a producer notifies (the default).
    #[default]
    Event,
    /// Busy-poll on a dedicated core: lowest latency, one core at 100%.
    Spin,
}

impl jointwatch_util::named::Named for WaitMode {
    const ALL: &'static [Self] = &[WaitMode::Event, WaitMode::Spin];

    fn name(self) -> &'static str {
        match self {
            WaitMode::Event => "event",
            WaitMode::Spin => "spin",
        }
    }
}

/// One robot the daemon serves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// Robot name: names its services (`jointwatch/<name>/...`).
    pub name: String,
    /// Model file (JSON from `jointwatch train`), or `builtin:residual` (the default: any
    /// trajectory) or `builtin:paper` (the paper's network: the paper's trajectory only).
    #[serde(default = "default_model")]
    pub model: String,
    /// The cell's commissioned baseline (`jointwatch commission`), for residual models.
    #[serde(default)]
    pub baseline: Option<String>,
}

fn default_model() -> String {
    jointwatch_detect::registry::DEFAULT_MODEL.into()
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaemonConfig {
    /// iceoryx2 domain (prefix of every shared-memory name).
    #[serde(default = "default_domain")]
    pub domain: String,
    /// iceoryx2 root path (default /tmp/iceoryx2; /run/jointwatch/iceoryx2 under systemd).
    #[serde(default)]
    pub iceoryx_root: Option<String>,
    /// How to wait for samples.
    #[serde(default)]
    pub mode: WaitMode,
    /// A robot whose producer sends nothing for this long is reported stale, ms.
    #[serde(default = "default_stale")]
    pub stale_after_ms: u64,
    /// Status heartbeat period, ms.
    #[serde(default = "default_status")]
    pub status_interval_ms: u64,
    /// Debounce and hysteresis.
    #[serde(default)]
    pub decision: DecisionConfig,
    /// Which detector decides: `network-sequential` (the default: the network on the
    /// sequential test's statistics; a pose model's network alone), `network` (on the
    /// residual window, gated by the GLRT), `glrt` or `sequential` (residual models).
    #[serde(default)]
    pub detector: jointwatch_detect::engine::Detector,
    /// Serve Prometheus metrics on this loopback `address:port` (off when absent).
    #[serde(default)]
    pub metrics_listen: Option<String>,
    /// Publish the verdict on every this-many-th inferred sample of each robot on its verdict
    /// service (`jointwatch/<robot>/verdict`: class, scores, offset), for plots and latency
    /// measurements; 0 (the default) publishes none.
    #[serde(default)]
    pub verdict_every: u64,
    /// Where each commissioned robot's tracked slow change (links' growth, registrations'
    /// creep) is kept across restarts, one file per robot (`<robot>.tracked.json`); made if
    /// missing. Absent: `$STATE_DIRECTORY` (systemd's `StateDirectory=`), else nothing kept.
    #[serde(default)]
    pub state_dir: Option<String>,
    #[serde(default, rename = "robot")]
    pub robots: Vec<RobotConfig>,
    /// The MQTT bridge (`jointwatch bridge mqtt --config FILE`), a process of its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mqtt: Option<MqttConfig>,
}

/// The `[mqtt]` section: where `jointwatch bridge mqtt` sends the robots' fault events and
/// status. The bridge reads it with the robots and domain of the same file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MqttConfig {
    /// `mqtt://HOST[:PORT]` (1883) or `mqtts://HOST[:PORT]` (TLS, 8883).
    pub broker: String,
    /// The cell's name in every topic: `jointwatch/<cell>/...`.
    pub cell: String,
    /// MQTT client id (default `jointwatch-<cell>`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub client_id: Option<String>,
    /// User name, where the broker wants one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub username: Option<String>,
    /// File whose first line is the password (keep it mode 0600).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub password_file: Option<String>,
    /// PEM file of the CA that signed the broker's certificate (else the system's roots).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ca_file: Option<String>,
    /// PEM client certificate, where the broker wants mutual TLS (with `client_key`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub client_cert: Option<String>,
    /// Its PEM private key.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub client_key: Option<String>,
    /// Events kept while the broker is away; the oldest are dropped (and counted) beyond.
    #[serde(default = "default_mqtt_buffer")]
    pub buffer: usize,
    /// A robot's status is published at most this often, ms.
    #[serde(default = "default_mqtt_status")]
    pub status_interval_ms: u64,
    /// MQTT keep-alive, s: a broker silent for about this long counts as gone.
    #[serde(default = "default_keep_alive")]
    pub keep_alive_s: u64,
}

/// The bridge's default event buffer.
pub fn default_mqtt_buffer() -> usize {
    10_000
}
/// The bridge's default status interval, ms.
pub fn default_mqtt_status() -> u64 {
    1000
}
/// The bridge's default keep-alive, s.
pub fn default_keep_alive() -> u64 {
    5
}

impl MqttConfig {
    /// Checks ranges; the broker URL itself is checked by the bridge.
    pub fn check(&self) -> Result<(), (String, String)> {
        let bad = |k: &str, why: String| Err((format!("mqtt.{k}"), why));
        if self.broker.trim().is_empty() {
            return bad("broker", "is empty".into());
        }
        if self.cell.is_empty() || self.cell.contains(['/', '+', '#', ' ']) {
            return bad(
                "cell",
                format!("'{}' cannot be an MQTT topic level", self.cell),
            );
        }
        if !(1..=10_000_000).contains(&self.buffer) {
            return bad("buffer", format!("{} must be 1..10000000", self.buffer));
        }
        if !(1000..=3_600_000).contains(&self.status_interval_ms) {
            return bad(
                "status_interval_ms",
                format!("{} must be 1000..3600000", self.status_interval_ms),
            );
        }
        if !(1..=3600).contains(&self.keep_alive_s) {
            return bad(
                "keep_alive_s",
                format!("{} must be 1..3600", self.keep_alive_s),
            );
        }
        if self.client_cert.is_some() != self.client_key.is_some() {
            return bad(
                "client_cert",
                "client_cert and client_key go together".into(),
            );
        }
        Ok(())
    }
}

fn default_domain() -> String {
    "jointwatch".into()
}
fn default_stale() -> u64 {
    250
}
fn default_status() -> u64 {
    1000
}

impl Default for DaemonConfig {
    fn default() -> Self {
        DaemonConfig {
            domain: default_domain(),
            iceoryx_root: None,
            mode: WaitMode::Event,
            stale_after_ms: default_stale(),
            status_interval_ms: default_status(),
            decision: DecisionConfig::default(),
            detector: jointwatch_detect::engine::Detector::NetworkSequential,
            metrics_listen: None,
            verdict_every: 0,
            state_dir: None,
            robots: Vec::new(),
            mqtt: None,
        }
    }
}

/// A configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Unreadable file.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not valid TOML for this configuration (the message names the key and line).
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The TOML parser's message.
        message: String,
    },
    /// Valid TOML with a value out of range.
    #[error("{path}{}: {key}: {why}", line.map(|l| format!(", line {l}")).unwrap_or_default())]
    Invalid {
        /// The file (or `command line`).
        path: String,
        /// The line of the key in the file, where it is there.
        line: Option<usize>,
        key: String,
        /// What is wrong.
        why: String,
    },
}

/// The line (1-based) where `key` is set in TOML `text`: `robot[2].name` is the `name` line of
/// the third `[[robot]]` table, `decision.raise_after` the one in `[decision]`.
pub fn line_of(text: &str, key: &str) -> Option<usize> {
    let (table, index, field) = match key.split_once('.') {
        Some((t, f)) => match t.split_once('[') {
            Some((name, rest)) => (
                Some(name),
                rest.trim_end_matches(']').parse::<usize>().ok(),
                f,
            ),
            None => (Some(t), None, f),
        },
        None => (None, None, key),
    };
    let mut current: Option<&str> = None;
    let mut seen = 0usize;
    let mut in_target = table.is_none();
    for (i, raw) in text.lines().enumerate() {
        let l = raw.trim();
        if let Some(h) = l.strip_prefix("[[").and_then(|x| x.strip_suffix("]]")) {
            current = Some(h.trim());
            if table == current {
                in_target = index.is_none_or(|k| k == seen);
                seen += 1;
            } else {
                in_target = false;
            }
            continue;
        }
        if let Some(h) = l.strip_prefix('[').and_then(|x| x.strip_suffix(']')) {
            current = Some(h.trim());
            in_target = table == current;
            continue;
        }
        let top_level = current.is_none();
        if (in_target && (table.is_some() || top_level))
            && l.split_once('=').is_some_and(|(k, _)| k.trim() == field)
        {
            return Some(i + 1);
        }
    }
    None
}

impl DaemonConfig {
    /// Reads and checks a configuration file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text =
            jointwatch_util::files::read_text_bounded(path).map_err(|source| ConfigError::Io {
                path: path.into(),
                source,
            })?;
        Self::parse(&text, path)
    }

    /// Parses and checks a configuration's TOML text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let c: DaemonConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.into(),
            message: e.to_string(),
        })?;
        c.validate(&path.display().to_string())
            .map_err(|e| match e {
                ConfigError::Invalid { path, key, why, .. } => ConfigError::Invalid {
                    line: line_of(text, &key),
                    path,
                    key,
                    why,
                },
                other => other,
            })?;
        Ok(c)
    }

    /// Checks ranges and names; `origin` names the source in errors.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let bad = |key: &str, why: String| ConfigError::Invalid {
            path: origin.into(),
            line: None,
            key: key.into(),
            why,
        };
        jointwatch_ipc::DomainConfig::new(&self.domain)
            .iceoryx_config()
            .map_err(|e| bad("domain", e.to_string()))?;
        if !(1..=3_600_000).contains(&self.stale_after_ms) {
            return Err(bad(
                "stale_after_ms",
                format!("{} must be 1..3600000", self.stale_after_ms),
            ));
        }
        if !(10..=3_600_000).contains(&self.status_interval_ms) {
            return Err(bad(
                "status_interval_ms",
                format!("{} must be 10..3600000", self.status_interval_ms),
            ));
        }
        if let Some(m) = &self.metrics_listen {
            super::metrics::parse_loopback(m).map_err(|e| bad("metrics_listen", e.to_string()))?;
        }
        if let Some(root) = &self.iceoryx_root {
            jointwatch_ipc::settings::check_root(root)
                .map_err(|e| bad("iceoryx_root", e.to_string()))?;
        }
        self.decision
            .check()
            .map_err(|(key, why)| bad(&format!("decision.{key}"), why))?;
        if let Some(m) = &self.mqtt {
            m.check().map_err(|(key, why)| bad(&key, why))?;
        }
        if self.robots.is_empty() {
            return Err(bad("robot", "at least one [[robot]] is needed".into()));
        }
        let mut seen = std::collections::HashSet::new();
        for (i, r) in self.robots.iter().enumerate() {
            jointwatch_ipc::RobotName::new(&r.name)
                .map_err(|e| bad(&format!("robot[{i}].name"), e.to_string()))?;
            if !seen.insert(&r.name) {
                return Err(bad(
                    &format!("robot[{i}].name"),
                    format!("'{}' is listed twice", r.name),
                ));
            }
        }
        Ok(())
    }

    /// The domain to join.
    pub(crate) fn domain_config(&self) -> jointwatch_ipc::DomainConfig {
        jointwatch_ipc::DomainConfig {
            domain: self.domain.clone(),
            root_path: self.iceoryx_root.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_errors_name_the_line() {
        let text = "mode = \"event\"\n[[robot]]\nname = \"r1\"\n[[robot]]\nname = \"bad name\"\n[decision]\nraise_after = 3\n";
        assert_eq!(line_of(text, "robot[1].name"), Some(5));
        assert_eq!(line_of(text, "robot[0].name"), Some(3));
        assert_eq!(line_of(text, "decision.raise_after"), Some(7));
        assert_eq!(line_of(text, "mode"), Some(1));
        let dir = std::env::temp_dir().join(format!("jw-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c.toml");
        std::fs::write(&p, text).unwrap();
        let e = DaemonConfig::load(&p).unwrap_err().to_string();
        assert!(e.contains("line 5: robot[1].name"), "{e}");
        std::fs::write(&p, text.replace("bad name", "r2").replace("= 3", "= 0")).unwrap();
        let e = DaemonConfig::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("line 7: decision.raise_after: 0 must be 1..=100000"),
            "{e}"
        );
        // Values that can never work: a count of 4e9, a root that is relative or a file.
        std::fs::write(
            &p,
            text.replace("bad name", "r2")
                .replace("= 3", "= 4000000000"),
        )
        .unwrap();
        let e = DaemonConfig::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("decision.raise_after: 4000000000 must be"),
            "{e}"
        );
        for (root, why) in [
            ("relative/root".to_string(), "must be an absolute path"),
            (p.display().to_string(), "exists and is not a directory"),
        ] {
            let t = format!(
                "iceoryx_root = \"{root}\"\n{}",
                text.replace("bad name", "r2")
            );
            std::fs::write(&p, t).unwrap();
            let e = DaemonConfig::load(&p).unwrap_err().to_string();
            assert!(e.contains("line 1: iceoryx_root") && e.contains(why), "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn parses_defaults_and_rejects_unknown_keys_by_line() {
        let c: DaemonConfig = toml::from_str("[[robot]]\nname = \"r1\"\n").unwrap();
        c.validate("x").unwrap();
        assert_eq!(c.mode, WaitMode::Event);
        assert_eq!(c.robots[0].model, "builtin:residual");
        use jointwatch_detect::engine::Detector;
        assert_eq!(c.detector, Detector::NetworkSequential);
        for (text, d) in [
            ("network-sequential", Detector::NetworkSequential),
            ("network", Detector::Network),
            ("sequential", Detector::Sequential),
            ("glrt", Detector::Glrt),
        ] {
            let c: DaemonConfig = toml::from_str(&format!("detector = \"{text}\"\n")).unwrap();
            assert_eq!(c.detector, d, "{text}");
        }
        let e = toml::from_str::<DaemonConfig>("mode = \"event\"\nstale_ms = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("stale_ms") && e.contains("line 2"), "{e}");
        let c: DaemonConfig =
            toml::from_str("stale_after_ms = 0\n[[robot]]\nname = \"r1\"\n").unwrap();
        assert!(
            c.validate("f.toml")
                .unwrap_err()
                .to_string()
                .contains("f.toml: stale_after_ms")
        );
        let c: DaemonConfig = toml::from_str("[[robot]]\nname = \"a b\"\n").unwrap();
        assert!(
            c.validate("f")
                .unwrap_err()
                .to_string()
                .contains("robot[0].name")
        );
    }
}
