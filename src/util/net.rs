//! Network addresses as users give them: `host` or `host:port`, a protocol's default port
//! when none is given.

use std::net::{SocketAddr, ToSocketAddrs};

/// `host[:port]` resolved, `default_port` when no port is given; the first address for which
/// `keep` holds (IPv4 only, say), `None` when there is none or the name does not resolve.
pub fn resolve_with_default_port(
    addr: &str,
    default_port: u16,
    keep: impl Fn(&SocketAddr) -> bool,
) -> Option<SocketAddr> {
    let with_port = if addr
        .rsplit_once(':')
        .is_some_and(|(_, p)| p.parse::<u16>().is_ok())
    {
        addr.to_string()
    } else {
        format!("{addr}:{default_port}")
    };
    with_port.to_socket_addrs().ok()?.find(keep)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_port_is_the_default_one() {
        let any = |_: &SocketAddr| true;
        assert_eq!(
            resolve_with_default_port("127.0.0.1", 1510, any),
            Some("127.0.0.1:1510".parse().unwrap())
        );
        assert_eq!(
            resolve_with_default_port("127.0.0.1:40000", 1510, any),
            Some("127.0.0.1:40000".parse().unwrap())
        );
        assert_eq!(
            resolve_with_default_port("no such host.invalid", 1510, any),
            None
        );
    }
}
