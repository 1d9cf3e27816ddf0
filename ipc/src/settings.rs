//! Where a process finds its cell's iceoryx2 domain and root path, the same way for every
//! jointwatch process and for a line controller linking this crate: an explicit value (a flag,
//! or the `JOINTWATCH_DOMAIN` / `JOINTWATCH_ICEORYX_ROOT` environment variables), else the
//! cell's installed settings (`/etc/jointwatch/ipc.env`, the file the systemd units read;
//! `JOINTWATCH_IPC_ENV` names another), else the defaults (domain `jointwatch`, iceoryx2's root
//! `/tmp/iceoryx2`). A consumer started by hand on a cell PC so joins the domain the units use,
//! instead of the default one where it would see nothing.

use crate::domain::DomainConfig;
use crate::error::IpcError;

/// The installed settings file.
pub const SETTINGS_FILE: &str = "/etc/jointwatch/ipc.env";
/// Names another settings file.
pub const SETTINGS_ENV: &str = "JOINTWATCH_IPC_ENV";
/// The domain, in the environment or the settings file.
pub const DOMAIN_VAR: &str = "JOINTWATCH_DOMAIN";
/// The iceoryx2 root path, in the environment or the settings file.
pub const ROOT_VAR: &str = "JOINTWATCH_ICEORYX_ROOT";

/// The values a settings file gives (`KEY=VALUE` lines, as systemd's `EnvironmentFile=`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Settings {
    /// `JOINTWATCH_DOMAIN`.
    pub domain: Option<String>,
    /// `JOINTWATCH_ICEORYX_ROOT`.
    pub root: Option<String>,
}

impl Settings {
    /// Parses a settings file's text; `name` names it in errors. Comments (`#`, `;`) and blank
    /// lines are skipped, a value may be quoted, other keys are ignored.
    pub fn parse(text: &str, name: &str) -> Result<Self, IpcError> {
        let mut s = Settings::default();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') || line.starts_with(';') {
                continue;
            }
            let Some((k, v)) = line.split_once('=') else {
                return Err(IpcError::Settings {
                    source_name: name.into(),
                    message: format!("line {}: '{line}' is not KEY=VALUE", i + 1),
                });
            };
            let v = v.trim();
            let v = v
                .strip_prefix('"')
                .and_then(|v| v.strip_suffix('"'))
                .unwrap_or(v)
                .to_string();
            match k.trim() {
                DOMAIN_VAR => s.domain = Some(v),
                ROOT_VAR => s.root = Some(v),
                _ => {}
            }
        }
        Ok(s)
    }

    /// The installed settings: the file `JOINTWATCH_IPC_ENV` names (which must exist), else
    /// [`SETTINGS_FILE`] when it exists, else none.
    pub fn installed() -> Result<Self, IpcError> {
        let (path, required) = match std::env::var_os(SETTINGS_ENV) {
            Some(p) => (std::path::PathBuf::from(p), true),
            None => (std::path::PathBuf::from(SETTINGS_FILE), false),
        };
        match std::fs::read_to_string(&path) {
            Ok(text) => Self::parse(&text, &path.display().to_string()),
            Err(e) if !required && e.kind() == std::io::ErrorKind::NotFound => Ok(Self::default()),
            Err(e) => Err(IpcError::Settings {
                source_name: path.display().to_string(),
                message: format!("cannot be read: {e}"),
            }),
        }
    }
}

impl DomainConfig {
    /// The cell's domain: `domain` and `root` when given (flags, or the environment variables
    /// a command line reads), else the installed settings, else the defaults. The root path
    /// must be absolute and, if it exists, a directory.
    pub fn resolve(domain: Option<&str>, root: Option<&str>) -> Result<Self, IpcError> {
        let installed = if domain.is_some() && root.is_some() {
            Settings::default()
        } else {
            Settings::installed()?
        };
        let c = DomainConfig {
            domain: domain
                .map(str::to_string)
                .or(installed.domain)
                .unwrap_or_else(|| DomainConfig::default().domain),
            root_path: root.map(str::to_string).or(installed.root),
        };
        if let Some(r) = &c.root_path {
            check_root(r)?;
        }
        c.iceoryx_config()?;
        Ok(c)
    }

    /// The cell's domain as a client finds it without flags: the environment variables, else
    /// the installed settings, else the defaults.
    pub fn from_environment() -> Result<Self, IpcError> {
        let var = |k| std::env::var(k).ok().filter(|v| !v.is_empty());
        Self::resolve(var(DOMAIN_VAR).as_deref(), var(ROOT_VAR).as_deref())
    }
}

/// An iceoryx2 root path that can work: absolute, and a directory if it exists.
pub fn check_root(root: &str) -> Result<(), IpcError> {
    let bad = |why: &str| IpcError::InvalidName {
        what: "iceoryx2 root path",
        value: root.to_string(),
        why: why.to_string(),
    };
    let p = std::path::Path::new(root);
    if !p.is_absolute() {
        return Err(bad("must be an absolute path"));
    }
    if p.exists() && !p.is_dir() {
        return Err(bad("exists and is not a directory"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_files_parse_like_environment_files() {
        let s = Settings::parse(
            "# the cell\nJOINTWATCH_DOMAIN=cell7\n\nJOINTWATCH_ICEORYX_ROOT=\"/run/jw/iox\"\nOTHER=1\n",
            "ipc.env",
        )
        .unwrap();
        assert_eq!(s.domain.as_deref(), Some("cell7"));
        assert_eq!(s.root.as_deref(), Some("/run/jw/iox"));
        let e = Settings::parse("JOINTWATCH_DOMAIN cell7\n", "ipc.env")
            .unwrap_err()
            .to_string();
        assert!(e.contains("ipc.env") && e.contains("line 1"), "{e}");
    }

    #[test]
    fn explicit_values_win_and_roots_are_checked() {
        let c = DomainConfig::resolve(Some("d1"), Some("/tmp/jw-root-test")).unwrap();
        assert_eq!(
            (c.domain.as_str(), c.root_path.as_deref()),
            ("d1", Some("/tmp/jw-root-test"))
        );
        let e = DomainConfig::resolve(Some("d1"), Some("relative/root"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("absolute"), "{e}");
        let e = DomainConfig::resolve(Some("d1"), Some("/etc/hostname"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a directory"), "{e}");
    }
}
