//! The Zenoh session's configuration: Zenoh's defaults (a peer that finds the others on the LAN
//! by multicast scouting), or a Zenoh JSON5 file, with the endpoints and scouting from flags on
//! top.

use std::path::PathBuf;

use super::TunnelError;

/// Where the session listens and what it connects to.
#[derive(Debug, Clone, Default)]
pub struct ZenohSettings {
    /// A Zenoh configuration file (JSON5); else Zenoh's defaults.
    pub config_file: Option<PathBuf>,
    /// Endpoints to listen on (`tcp/0.0.0.0:7447`), replacing the file's.
    pub listen: Vec<String>,
    /// Endpoints of other tunnels to connect to (`tcp/10.0.0.2:7447`), replacing the file's.
    pub connect: Vec<String>,
    /// Whether to find other tunnels by UDP multicast scouting (Zenoh's default: yes); `None`
    /// keeps the file's or Zenoh's setting.
    pub multicast_scouting: Option<bool>,
}

impl ZenohSettings {
    /// The Zenoh configuration, naming the file or flag that cannot be used.
    pub fn zenoh_config(&self) -> Result<zenoh::Config, TunnelError> {
        let mut config = match &self.config_file {
            Some(p) => zenoh::Config::from_file(p).map_err(|e| TunnelError::Zenoh {
                what: format!("config file {}", p.display()),
                why: without_location(&e.to_string()),
            })?,
            None => zenoh::Config::default(),
        };
        let insert = |config: &mut zenoh::Config, key: &str, flag: &str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(|e| TunnelError::Zenoh {
                    what: format!("{flag} {value}"),
                    why: without_location(&e.to_string()),
                })
        };
        for (flag, endpoints) in [("--listen", &self.listen), ("--connect", &self.connect)] {
            for e in endpoints {
                e.parse::<zenoh::config::EndPoint>()
                    .map_err(|why| TunnelError::Zenoh {
                        what: format!("{flag} {e}"),
                        why: without_location(&why.to_string()),
                    })?;
            }
        }
        if !self.listen.is_empty() {
            let value = json_list(&self.listen);
            insert(&mut config, "listen/endpoints", "--listen", value)?;
        }
        if !self.connect.is_empty() {
            let value = json_list(&self.connect);
            insert(&mut config, "connect/endpoints", "--connect", value)?;
        }
        if let Some(on) = self.multicast_scouting {
            let value = on.to_string();
            insert(
                &mut config,
                "scouting/multicast/enabled",
                "--multicast",
                value,
            )?;
        }
        Ok(config)
    }
}

/// Zenoh's message without the source locations it appends to each part
/// (` at /path/to/file.rs:615.`).
pub(super) fn without_location(message: &str) -> String {
    let mut out = String::with_capacity(message.len());
    let mut rest = message;
    while let Some(i) = rest.find(" at /") {
        let tail = &rest[i..];
        let Some(rs) = tail.find(".rs:") else { break };
        let digits = tail[rs + 4..]
            .bytes()
            .take_while(u8::is_ascii_digit)
            .count();
        if tail[4..rs].contains(' ') {
            // Not a path: keep the text and look further on.
            out.push_str(&rest[..i + 4]);
            rest = &rest[i + 4..];
            continue;
        }
        out.push_str(&rest[..i]);
        let mut end = rs + 4 + digits;
        if tail[end..].starts_with('.') {
            end += 1;
        }
        rest = &tail[end..];
    }
    out.push_str(rest);
    out
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).expect("a list of strings is JSON")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_replace_endpoints_and_scouting() {
        let s = ZenohSettings {
            listen: vec!["tcp/127.0.0.1:17447".into()],
            connect: vec!["tcp/127.0.0.1:17448".into()],
            multicast_scouting: Some(false),
            ..ZenohSettings::default()
        };
        let c = s.zenoh_config().unwrap();
        let listen = c.get_json("listen/endpoints").unwrap();
        assert!(listen.contains("tcp/127.0.0.1:17447"), "{listen}");
        let connect = c.get_json("connect/endpoints").unwrap();
        assert!(connect.contains("tcp/127.0.0.1:17448"), "{connect}");
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
    }

    #[test]
    fn a_bad_endpoint_names_its_flag() {
        let s = ZenohSettings {
            connect: vec!["nowhere".into()],
            ..ZenohSettings::default()
        };
        let e = s.zenoh_config().unwrap_err().to_string();
        assert!(e.contains("--connect nowhere: "), "{e}");
        assert!(
            !e.contains(".rs:"),
            "no source location in the message: {e}"
        );
    }

    #[test]
    fn source_locations_are_left_out_of_messages() {
        let m = "Can not bind tcp/1: [Address in use (os error 98) at /r/zenoh/src/tcp.rs:61.] \
                 at /r/zenoh-link/src/unicast.rs:338.";
        assert_eq!(
            without_location(m),
            "Can not bind tcp/1: [Address in use (os error 98)]"
        );
        assert_eq!(without_location("look at /etc/x"), "look at /etc/x");
    }

    #[test]
    fn a_missing_file_is_named() {
        let s = ZenohSettings {
            config_file: Some("/nonexistent/zenoh.json5".into()),
            ..ZenohSettings::default()
        };
        let e = s.zenoh_config().unwrap_err().to_string();
        assert!(e.contains("/nonexistent/zenoh.json5"), "{e}");
    }

    #[test]
    fn the_shipped_example_is_a_zenoh_configuration() {
        let s = ZenohSettings {
            config_file: Some(
                concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/etc/zenoh.json5").into(),
            ),
            ..ZenohSettings::default()
        };
        let c = s.zenoh_config().unwrap();
        assert!(
            c.get_json("listen/endpoints")
                .unwrap()
                .contains("tcp/0.0.0.0:7447")
        );
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "true");
    }
}
