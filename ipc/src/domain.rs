//! Which iceoryx2 domain a process joins (the config every node of a cell must share), robot
//! names.

use iceoryx2::config::Config;
use iceoryx2::prelude::*;

use crate::error::IpcError;

fn check_name(what: &'static str, value: &str, max: usize) -> Result<(), IpcError> {
    let bad = |why: &str| IpcError::InvalidName {
        what,
        value: value.to_string(),
        why: why.to_string(),
    };
    if value.is_empty() || value.len() > max {
        return Err(bad(&format!("must be 1 to {max} characters")));
    }
    if !value
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
    {
        return Err(bad("may hold only letters, digits, '-' and '_'"));
    }
    Ok(())
}

/// A robot's name: 1 to 32 of `[A-Za-z0-9_-]`. It names the robot's services.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RobotName(String);

impl RobotName {
    /// Validates a robot name.
    pub fn new(name: &str) -> Result<Self, IpcError> {
        check_name("robot name", name, 32)?;
        Ok(RobotName(name.to_string()))
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The numeric id carried in every payload: FNV-1a (32 bit) of the name, so that producer,
    /// daemon and controllers agree without sharing a table.
    pub fn id(&self) -> u32 {
        let mut h: u32 = 0x811c_9dc5;
        for b in self.0.bytes() {
            h ^= u32::from(b);
            h = h.wrapping_mul(0x0100_0193);
        }
        h
    }
}

impl core::fmt::Display for RobotName {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

/// iceoryx2's root directory when none is given.
pub const DEFAULT_ROOT: &str = "/tmp/iceoryx2";

/// The iceoryx2 domain of a cell: a prefix for every shared-memory name, and the directory of
/// iceoryx2's other files. Every producer, daemon and controller of a cell uses the same one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DomainConfig {
    /// Domain name (`jointwatch` by default); becomes the prefix `<domain>_`.
    pub domain: String,
    /// iceoryx2 root path (default `/tmp/iceoryx2/`; under systemd `/run/jointwatch/iceoryx2/`).
    pub root_path: Option<String>,
}

impl Default for DomainConfig {
    fn default() -> Self {
        DomainConfig {
            domain: "jointwatch".into(),
            root_path: None,
        }
    }
}

impl DomainConfig {
    /// A domain with the default root path.
    pub fn new(domain: &str) -> Self {
        DomainConfig {
            domain: domain.into(),
            root_path: None,
        }
    }

    /// The iceoryx2 configuration, built in code (no config-file lookup, so that a process
    /// under systemd cannot land in another domain by accident).
    pub fn iceoryx_config(&self) -> Result<Config, IpcError> {
        check_name("domain", &self.domain, 48)?;
        let mut config = Config::default();
        let prefix = format!("{}_", self.domain);
        config.global.prefix =
            FileName::new(prefix.as_bytes()).map_err(|e| IpcError::InvalidName {
                what: "domain",
                value: self.domain.clone(),
                why: format!("{e:?}"),
            })?;
        if let Some(root) = &self.root_path {
            let mut root = root.clone();
            if !root.ends_with('/') {
                root.push('/');
            }
            let path = Path::new(root.as_bytes()).map_err(|e| IpcError::InvalidName {
                what: "iceoryx2 root path",
                value: root.clone(),
                why: format!("{e:?}"),
            })?;
            config.global.set_root_path(&path);
        }
        Ok(config)
    }

    /// The iceoryx2 root directory: the one given, else iceoryx2's default.
    pub fn root(&self) -> &str {
        self.root_path.as_deref().unwrap_or(DEFAULT_ROOT)
    }

    /// Removes the files a domain leaves behind once every process of it has ended (iceoryx2
    /// keeps a small management segment per domain in /dev/shm). Never call it while any node
    /// of the domain lives. Returns how many files were removed.
    pub fn remove_leftovers(&self) -> usize {
        let prefix = format!("{}_", self.domain);
        let root = self.root().to_string();
        let mut removed = 0;
        let mut dirs = vec![std::path::PathBuf::from("/dev/shm")];
        dirs.push(std::path::PathBuf::from(&root));
        dirs.push(std::path::Path::new(&root).join("services"));
        dirs.push(std::path::Path::new(&root).join("nodes"));
        for dir in dirs {
            let Ok(entries) = std::fs::read_dir(&dir) else {
                continue;
            };
            for e in entries.flatten() {
                if e.file_name().to_string_lossy().starts_with(&prefix) {
                    let p = e.path();
                    let ok = if p.is_dir() {
                        std::fs::remove_dir_all(&p)
                    } else {
                        std::fs::remove_file(&p)
                    };
                    removed += usize::from(ok.is_ok());
                }
            }
        }
        removed
    }

    /// For domains named `<base>_<pid>` (tests, demos): removes the leftovers of every such
    /// domain whose process no longer runs, e.g. after a crash. Returns the files removed.
    pub fn remove_leftovers_of_dead(base: &str, root_path: Option<&str>) -> usize {
        let start = format!("{base}_");
        let mut domains = std::collections::BTreeSet::new();
        let root = root_path.unwrap_or(DEFAULT_ROOT);
        for dir in [
            "/dev/shm".to_string(),
            root.to_string(),
            format!("{root}/services"),
        ] {
            let Ok(entries) = std::fs::read_dir(&dir) else {
                continue;
            };
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                let Some(rest) = name.strip_prefix(&start) else {
                    continue;
                };
                let pid: String = rest.chars().take_while(char::is_ascii_digit).collect();
                if !pid.is_empty()
                    && rest[pid.len()..].starts_with('_')
                    && !std::path::Path::new(&format!("/proc/{pid}")).exists()
                {
                    domains.insert(format!("{start}{pid}"));
                }
            }
        }
        domains
            .iter()
            .map(|d| {
                DomainConfig {
                    domain: d.clone(),
                    root_path: root_path.map(str::to_string),
                }
                .remove_leftovers()
            })
            .sum()
    }

    /// A node in this domain, named `name` (visible in `iox2 node list`). From here on SIGINT
    /// and SIGTERM are requests the process sees (see [`crate::signal`]): iceoryx2 installs its
    /// handlers at the first look, so the node looks once at once. Without that, a request
    /// that came before the process first looked (a daemon stopped just after it started)
    /// would kill it outright, without its summary and with a signal for an exit status.
    pub fn node<S: iceoryx2::service::Service>(&self, name: &str) -> Result<Node<S>, IpcError> {
        let config = self.iceoryx_config()?;
        let node_name = NodeName::new(name).map_err(|e| IpcError::iceoryx("name node", name, e))?;
        crate::ownership::check_segment(&self.domain)?;
        crate::ownership::check_root(std::path::Path::new(self.root()))?;
        let node = NodeBuilder::new()
            .config(&config)
            .name(&node_name)
            .create::<S>()
            .map_err(|e| match crate::ownership::explain(&self.domain) {
                Some(why) => IpcError::Management {
                    domain: self.domain.clone(),
                    why,
                },
                None => IpcError::iceoryx("create node", name, e),
            })?;
        crate::ownership::make_segment_private(&self.domain)?;
        // Nothing can be pending: before this look a request would have ended the process.
        let _ = node.wait(core::time::Duration::ZERO);
        Ok(node)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_checked_and_ids_are_stable() {
        assert!(RobotName::new("cell7-ur10_a").is_ok());
        let e = RobotName::new("a/b").unwrap_err().to_string();
        assert!(e.contains("robot name 'a/b'"), "{e}");
        assert!(RobotName::new("").is_err());
        assert_eq!(
            RobotName::new("r1").unwrap().id(),
            RobotName::new("r1").unwrap().id()
        );
        assert_ne!(
            RobotName::new("r1").unwrap().id(),
            RobotName::new("r2").unwrap().id()
        );
        let c = DomainConfig {
            domain: "jwtest".into(),
            root_path: Some("/tmp/jw-root".into()),
        }
        .iceoryx_config()
        .unwrap();
        assert_eq!(c.global.prefix.as_str(), "jwtest_");
        assert!(DomainConfig::new("bad domain").iceoryx_config().is_err());
    }
}
