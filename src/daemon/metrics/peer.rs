//! Who is on the other end of a metrics connection. On loopback every client is 127.0.0.1, so
//! the address says nothing: the peer is the local user that owns the client's socket, read
//! from the kernel's socket table (`/proc/net/tcp`, `/proc/net/tcp6`). Where that is not
//! found (another network namespace, a table that is hidden), the peer is its address.

use std::net::{IpAddr, SocketAddr};

/// What connections are counted by, for the per-peer limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Peer {
    /// The local user owning the client's socket.
    User(u32),
    /// The client's address, where its user is not known.
    Address(IpAddr),
}

impl std::fmt::Display for Peer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Peer::User(uid) => write!(f, "uid {uid}"),
            Peer::Address(a) => write!(f, "{a}"),
        }
    }
}

/// The peer of a connection from `client` to `server` (as this side sees both).
pub fn of(client: SocketAddr, server: SocketAddr) -> Peer {
    let table = if client.is_ipv4() {
        "/proc/net/tcp"
    } else {
        "/proc/net/tcp6"
    };
    std::fs::read_to_string(table)
        .ok()
        .and_then(|t| owner_in_table(&t, client, server))
        .map_or(Peer::Address(client.ip()), Peer::User)
}

/// The uid of the socket whose local end is `client` and remote end `server`, from a
/// `/proc/net/tcp`-format table: `sl local_address rem_address st tx:rx tr:when retrnsmt uid ...`.
fn owner_in_table(table: &str, client: SocketAddr, server: SocketAddr) -> Option<u32> {
    let (local, remote) = (endpoint_hex(client), endpoint_hex(server));
    table.lines().skip(1).find_map(|line| {
        let f: Vec<&str> = line.split_whitespace().collect();
        (f.len() > 7 && f[1].eq_ignore_ascii_case(&local) && f[2].eq_ignore_ascii_case(&remote))
            .then(|| f[7].parse().ok())
            .flatten()
    })
}

/// An endpoint as the kernel's table writes it: the address as 32-bit words in host order, each
/// as 8 hex digits, then `:` and the port as 4.
fn endpoint_hex(a: SocketAddr) -> String {
    let words: Vec<u32> = match a.ip() {
        IpAddr::V4(v4) => vec![u32::from_ne_bytes(v4.octets())],
        IpAddr::V6(v6) => v6
            .octets()
            .chunks(4)
            .map(|c| u32::from_ne_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
    };
    let mut s: String = words.iter().map(|w| format!("{w:08X}")).collect();
    s.push_str(&format!(":{:04X}", a.port()));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_line_is_matched_by_both_ends() {
        // As Linux on x86_64 writes them (little-endian words).
        let table = "  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode\n\
   0: 0100007F:1F90 0100007F:D431 01 00000000:00000000 00:00000000 00000000     0        0 1 1\n\
   1: 0100007F:D431 0100007F:1F90 01 00000000:00000000 00:00000000 00000000  4242        0 2 1\n";
        let (client, server): (SocketAddr, SocketAddr) = (
            "127.0.0.1:54321".parse().unwrap(),
            "127.0.0.1:8080".parse().unwrap(),
        );
        if cfg!(target_endian = "little") {
            assert_eq!(owner_in_table(table, client, server), Some(4242));
            assert_eq!(owner_in_table(table, server, client), Some(0));
        }
        let other: SocketAddr = "127.0.0.1:54322".parse().unwrap();
        assert_eq!(owner_in_table(table, other, server), None);
    }

    #[test]
    fn a_live_connection_is_owned_by_this_process_user() {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let c = std::net::TcpStream::connect(l.local_addr().unwrap()).unwrap();
        let (_s, client) = l.accept().unwrap();
        assert_eq!(client, c.local_addr().unwrap());
        // SAFETY: geteuid has no preconditions.
        let me = unsafe { libc::geteuid() };
        assert_eq!(of(client, l.local_addr().unwrap()), Peer::User(me));
        let l6 = match std::net::TcpListener::bind("[::1]:0") {
            Ok(l) => l,
            Err(_) => return, // no IPv6 loopback here
        };
        let c6 = std::net::TcpStream::connect(l6.local_addr().unwrap()).unwrap();
        let (_s6, client6) = l6.accept().unwrap();
        assert_eq!(client6, c6.local_addr().unwrap());
        assert_eq!(of(client6, l6.local_addr().unwrap()), Peer::User(me));
    }
}
