//! Where the broker is and how to log in: the `mqtt://` / `mqtts://` URL, credentials, TLS
//! roots and client certificates, turned into rumqttc's options (clean session, the bridge's
//! last will). TLS is rustls with the ring provider; the roots are the `--ca-file` given, or
//! the system's.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use rumqttc::{LastWill, MqttOptions, QoS, TlsConfiguration, Transport};

use super::BridgeError;

/// A broker address: `mqtt://HOST[:PORT]` (plain, 1883) or `mqtts://HOST[:PORT]` (TLS, 8883).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BrokerUrl {
    /// Host name or address (IPv6 without its brackets).
    pub host: String,
    /// TCP port.
    pub port: u16,
    /// Whether the link is TLS.
    pub(crate) tls: bool,
}

impl fmt::Display for BrokerUrl {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let scheme = if self.tls { "mqtts" } else { "mqtt" };
        if self.host.contains(':') {
            write!(f, "{scheme}://[{}]:{}", self.host, self.port)
        } else {
            write!(f, "{scheme}://{}:{}", self.host, self.port)
        }
    }
}

impl BrokerUrl {
    /// Parses a broker URL.
    pub fn parse(url: &str) -> Result<Self, BridgeError> {
        let bad = |why: &str| BridgeError::BadUrl {
            url: url.into(),
            why: why.into(),
        };
        let (scheme, rest) = url
            .split_once("://")
            .ok_or_else(|| bad("expected mqtt://HOST[:PORT] or mqtts://HOST[:PORT]"))?;
        let tls = match scheme.to_ascii_lowercase().as_str() {
            "mqtt" | "tcp" => false,
            "mqtts" | "ssl" => true,
            other => {
                return Err(bad(&format!(
                    "unknown scheme '{other}' (mqtt:// or mqtts://)"
                )));
            }
        };
        let rest = rest.strip_suffix('/').unwrap_or(rest);
        if rest.contains('@') {
            return Err(bad(
                "credentials do not go in the URL: use --username and --password-file",
            ));
        }
        if rest.contains('/') || rest.contains('?') {
            return Err(bad("a broker URL has no path or query"));
        }
        let default_port = if tls { 8883 } else { 1883 };
        let (host, port) = if let Some(v6) = rest.strip_prefix('[') {
            let (h, after) = v6.split_once(']').ok_or_else(|| bad("unclosed '['"))?;
            let port = match after.strip_prefix(':') {
                Some(p) => Some(p),
                None if after.is_empty() => None,
                None => return Err(bad("expected ':PORT' after ']'")),
            };
            (h.to_string(), port)
        } else {
            match rest.rsplit_once(':') {
                Some((h, p)) => (h.to_string(), Some(p)),
                None => (rest.to_string(), None),
            }
        };
        if host.is_empty() {
            return Err(bad("no host"));
        }
        let port = match port {
            Some(p) => p
                .parse::<u16>()
                .ok()
                .filter(|&p| p > 0)
                .ok_or_else(|| bad(&format!("port '{p}' is not 1..65535")))?,
            None => default_port,
        };
        Ok(BrokerUrl { host, port, tls })
    }
}

/// Everything needed to connect.
#[derive(Debug, Clone)]
pub struct BrokerSettings {
    /// The broker.
    pub url: BrokerUrl,
    /// MQTT client id (unique per broker: a second client with the same id takes over).
    pub client_id: String,
    /// User name, where the broker wants one.
    pub username: Option<String>,
    pub password: Option<String>,
    /// PEM file of the CA(s) that signed the broker's certificate (else the system's roots).
    pub ca_file: Option<PathBuf>,
    /// PEM client certificate and key, where the broker wants mutual TLS.
    pub client_cert: Option<(PathBuf, PathBuf)>,
    /// Keep-alive: a broker silent for about this long counts as gone.
    pub keep_alive: Duration,
}

fn read_pem(path: &Path, broker: &BrokerUrl) -> Result<Vec<u8>, BridgeError> {
    jointwatch_util::files::read_bounded(path).map_err(|e| BridgeError::Tls {
        broker: broker.to_string(),
        why: format!("cannot read {}: {e}", path.display()),
    })
}

impl BrokerSettings {
    /// rumqttc's options: clean session, keep-alive, credentials, TLS, and a retained last will
    /// `offline` on `will_topic`.
    pub(crate) fn mqtt_options(&self, will_topic: &str) -> Result<MqttOptions, BridgeError> {
        let mut o = MqttOptions::new(&self.client_id, &self.url.host, self.url.port);
        o.set_clean_session(true);
        o.set_keep_alive(self.keep_alive.max(Duration::from_secs(1)));
        o.set_last_will(LastWill::new(
            will_topic,
            super::schema::OFFLINE,
            QoS::AtLeastOnce,
            true,
        ));
        if let Some(u) = &self.username {
            o.set_credentials(u, self.password.clone().unwrap_or_default());
        }
        if self.url.tls {
            o.set_transport(Transport::Tls(TlsConfiguration::Rustls(Arc::new(
                self.tls_config()?,
            ))));
        } else if self.ca_file.is_some() || self.client_cert.is_some() {
            return Err(BridgeError::Tls {
                broker: self.url.to_string(),
                why: "a CA file or client certificate needs an mqtts:// URL".into(),
            });
        }
        Ok(o)
    }

    fn tls_config(&self) -> Result<rustls::ClientConfig, BridgeError> {
        use rustls::pki_types::pem::PemObject;
        use rustls::pki_types::{CertificateDer, PrivateKeyDer};
        let broker = self.url.to_string();
        let tls = |why: String| BridgeError::Tls {
            broker: broker.clone(),
            why,
        };
        let mut roots = rustls::RootCertStore::empty();
        match &self.ca_file {
            Some(p) => {
                let pem = read_pem(p, &self.url)?;
                for c in CertificateDer::pem_slice_iter(&pem) {
                    let c = c.map_err(|e| tls(format!("{}: {e}", p.display())))?;
                    roots
                        .add(c)
                        .map_err(|e| tls(format!("{}: {e}", p.display())))?;
                }
                if roots.is_empty() {
                    return Err(tls(format!("{} holds no PEM certificate", p.display())));
                }
            }
            None => {
                let found = rustls_native_certs::load_native_certs();
                roots.add_parsable_certificates(found.certs);
                if roots.is_empty() {
                    return Err(tls(
                        "no system CA certificates found: give the broker's CA with --ca-file"
                            .into(),
                    ));
                }
            }
        }
        // ring, not aws-lc-rs: aws-lc is a large C build for the cell PC. rustls 0.23.48
        // deprecates ring's provider for lacking post-quantum key exchange, which a plant
        // broker's link does not ask for today.
        #[allow(deprecated)]
        let provider = Arc::new(rustls::crypto::ring::default_provider());
        let builder = rustls::ClientConfig::builder_with_provider(provider)
            .with_safe_default_protocol_versions()
            .map_err(|e| tls(e.to_string()))?
            .with_root_certificates(roots);
        match &self.client_cert {
            None => Ok(builder.with_no_client_auth()),
            Some((cert, key)) => {
                let cert_pem = read_pem(cert, &self.url)?;
                let chain = CertificateDer::pem_slice_iter(&cert_pem)
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(|e| tls(format!("{}: {e}", cert.display())))?;
                if chain.is_empty() {
                    return Err(tls(format!("{} holds no PEM certificate", cert.display())));
                }
                let key_pem = read_pem(key, &self.url)?;
                let key_der = PrivateKeyDer::from_pem_slice(&key_pem)
                    .map_err(|e| tls(format!("{}: {e}", key.display())))?;
                builder
                    .with_client_auth_cert(chain, key_der)
                    .map_err(|e| tls(e.to_string()))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_parse_with_default_ports_and_refuse_what_they_cannot_mean() {
        let u = BrokerUrl::parse("mqtt://broker.plant").unwrap();
        assert_eq!(
            (u.host.as_str(), u.port, u.tls),
            ("broker.plant", 1883, false)
        );
        let u = BrokerUrl::parse("mqtts://10.0.0.5:8884/").unwrap();
        assert_eq!((u.host.as_str(), u.port, u.tls), ("10.0.0.5", 8884, true));
        assert_eq!(u.to_string(), "mqtts://10.0.0.5:8884");
        let u = BrokerUrl::parse("mqtt://[::1]:1999").unwrap();
        assert_eq!((u.host.as_str(), u.port), ("::1", 1999));
        assert_eq!(u.to_string(), "mqtt://[::1]:1999");
        for (bad, why) in [
            ("broker:1883", "expected mqtt://"),
            ("http://b", "unknown scheme 'http'"),
            ("mqtt://u:p@b", "credentials do not go in the URL"),
            ("mqtt://b:0", "port '0'"),
            ("mqtt://b:x", "port 'x'"),
            ("mqtt://:1883", "no host"),
            ("mqtt://b/topic", "no path"),
        ] {
            let e = BrokerUrl::parse(bad).unwrap_err().to_string();
            assert!(e.contains(bad) && e.contains(why), "{bad}: {e}");
        }
    }

    #[test]
    fn tls_settings_name_the_broker_and_the_file() {
        let s = BrokerSettings {
            url: BrokerUrl::parse("mqtts://b").unwrap(),
            client_id: "x".into(),
            username: None,
            password: None,
            ca_file: Some("/nonexistent/ca.pem".into()),
            client_cert: None,
            keep_alive: Duration::from_secs(5),
        };
        let e = s.mqtt_options("t").unwrap_err().to_string();
        assert!(
            e.contains("mqtts://b:8883") && e.contains("/nonexistent/ca.pem"),
            "{e}"
        );
        let plain = BrokerSettings {
            url: BrokerUrl::parse("mqtt://b").unwrap(),
            ..s
        };
        let e = plain.mqtt_options("t").unwrap_err().to_string();
        assert!(e.contains("needs an mqtts:// URL"), "{e}");
    }
}
