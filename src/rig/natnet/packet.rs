//! OptiTrack NatNet's wire format, bitstreams 3.0, 3.1, 4.0 and 4.1 (little-endian, one
//! message per UDP datagram: `u16` message id, `u16` payload size, payload). This module owns
//! the message ids, the server description, the model definitions (to find a rigid body's
//! id by its name) and the frame of data, from which it reads one rigid body and the frame's
//! time stamps while stepping over every other section by its layout.
//!
//! The emulated Motive's side, the encoders, is [`super::encode`].
//!
//! The frame decoder reads a borrowed datagram into a [`BodyFrame`]: no allocation. Every
//! read is bounds-checked; a negative or impossible count, a section that runs past the
//! datagram or a suffix too short for the version is a [`FrameError`], never a panic and never
//! a frame. The layouts follow OptiTrack's own client (NatNetClient.py of SDK 4.1) and agree
//! with the `natnet` crate; where the two differ (whether a 4.0 suffix carries the precision
//! time stamp), the decoder accepts both, told apart by the bytes left.

/// Motive's command port.
pub(crate) const COMMAND_PORT: u16 = 1510;
/// Motive's data port (multicast).
pub(crate) const DATA_PORT: u16 = 1511;
/// The largest datagram (a UDP payload).
pub(crate) const MAX_DATAGRAM: usize = 65_507;

/// Message ids.
pub mod msg {
    /// Client hello; the server answers [`SERVERINFO`].
    pub(crate) const CONNECT: u16 = 0;
    /// The server's description.
    pub(crate) const SERVERINFO: u16 = 1;
    /// A text command.
    pub(crate) const REQUEST: u16 = 2;
    /// The reply to a text command.
    pub(crate) const RESPONSE: u16 = 3;
    /// Asks for the model definitions.
    pub(crate) const REQUEST_MODELDEF: u16 = 4;
    /// The model definitions.
    pub(crate) const MODELDEF: u16 = 5;
    /// A frame of data.
    pub(crate) const FRAMEOFDATA: u16 = 7;
    /// A text message from the server.
    pub(crate) const MESSAGESTRING: u16 = 8;
    /// Client goodbye.
    pub const DISCONNECT: u16 = 9;
    /// Keeps a unicast client's subscription alive.
    pub(crate) const KEEPALIVE: u16 = 10;
    /// The server did not understand a request.
    pub(crate) const UNRECOGNIZED_REQUEST: u16 = 100;
}

/// The frame param bit saying the model definitions changed (ask for them again).
pub(crate) const PARAM_MODELS_CHANGED: u16 = 0x02;

/// A bitstream version.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Version {
    pub major: u8,
    pub minor: u8,
}

impl Version {
    /// The versions decoded here.
    pub const SUPPORTED: [Version; 4] = [
        Version { major: 3, minor: 0 },
        Version { major: 3, minor: 1 },
        Version { major: 4, minor: 0 },
        Version { major: 4, minor: 1 },
    ];

    /// Whether this version is decoded here.
    pub(crate) fn is_supported(self) -> bool {
        Self::SUPPORTED.contains(&self)
    }

    /// NatNet 4.1 puts a byte size after every section count.
    pub(crate) fn sized(self) -> bool {
        self >= Version { major: 4, minor: 1 }
    }
}

impl std::fmt::Display for Version {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{}", self.major, self.minor)
    }
}

impl std::str::FromStr for Version {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let v = s
            .split_once('.')
            .and_then(|(a, b)| {
                Some(Version {
                    major: a.parse().ok()?,
                    minor: b.parse().ok()?,
                })
            })
            .ok_or_else(|| format!("'{s}' is not a NatNet version like 4.1"))?;
        if !v.is_supported() {
            return Err(format!("NatNet {v} is not supported (3.0, 3.1, 4.0, 4.1)"));
        }
        Ok(v)
    }
}

/// Why a datagram gave no frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Shorter than its layout.
    #[error("truncated")]
    Truncated,
    /// A count below zero or beyond what the datagram could hold.
    #[error("impossible count")]
    BadCount,
    /// Not a message this client reads (or a header shorter than 4 bytes).
    #[error("not a NatNet message")]
    NotNatNet,
}

impl FrameError {
    /// All kinds, in counter order.
    pub const ALL: [FrameError; 3] = [
        FrameError::Truncated,
        FrameError::BadCount,
        FrameError::NotNatNet,
    ];

    /// Its name, as counters give it.
    pub fn name(self) -> &'static str {
        match self {
            FrameError::Truncated => "truncated",
            FrameError::BadCount => "bad_count",
            FrameError::NotNatNet => "not_natnet",
        }
    }
}

/// Splits a datagram into its message id and payload. The header's size field is not trusted
/// (it wraps for payloads past 64 KiB): the datagram's own length is.
pub fn split(datagram: &[u8]) -> Result<(u16, &[u8]), FrameError> {
    if datagram.len() < 4 {
        return Err(FrameError::NotNatNet);
    }
    Ok((
        u16::from_le_bytes([datagram[0], datagram[1]]),
        &datagram[4..],
    ))
}

/// One rigid body of a frame of data, with the frame's number and time stamps.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyFrame {
    /// Motive's frame number.
    pub frame_number: i32,
    /// Whether the frame holds the rigid body at all.
    pub found: bool,
    /// Its tracking-valid flag.
    pub tracking_valid: bool,
    /// Position in Motive's frame and units (metres by default).
    pub position: [f32; 3],
    /// Orientation quaternion (x, y, z, w) in Motive's frame.
    pub orientation_xyzw: [f32; 4],
    /// Mean marker error, Motive's units.
    pub mean_error: f32,
    /// Seconds since Motive started streaming.
    pub timestamp_s: f64,
    /// Camera mid-exposure, high-resolution clock ticks.
    pub mid_exposure_ticks: u64,
    /// Camera data received by Motive, ticks.
    pub(crate) data_received_ticks: u64,
    /// Motive sent the frame, ticks.
    pub transmit_ticks: u64,
    /// Frame params (bit 0 recording, bit 1 models changed).
    pub params: u16,
}

/// Bounds-checked little-endian reads.
struct Cursor<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], FrameError> {
        let end = self.at.checked_add(n).ok_or(FrameError::Truncated)?;
        let s = self.b.get(self.at..end).ok_or(FrameError::Truncated)?;
        self.at = end;
        Ok(s)
    }
    fn skip(&mut self, n: usize) -> Result<(), FrameError> {
        self.take(n).map(|_| ())
    }
    fn left(&self) -> usize {
        self.b.len() - self.at
    }
    fn u16(&mut self) -> Result<u16, FrameError> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().unwrap()))
    }
    fn i32(&mut self) -> Result<i32, FrameError> {
        Ok(i32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn u64(&mut self) -> Result<u64, FrameError> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn f32(&mut self) -> Result<f32, FrameError> {
        Ok(f32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn f64(&mut self) -> Result<f64, FrameError> {
        Ok(f64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    /// A count of entries of at least `min_entry` bytes each: not negative, not more than the
    /// bytes left could hold.
    fn count(&mut self, min_entry: usize) -> Result<usize, FrameError> {
        let n = self.i32()?;
        if n < 0 || (n as usize).saturating_mul(min_entry.max(1)) > self.left() {
            return Err(FrameError::BadCount);
        }
        Ok(n as usize)
    }
    /// A NUL-terminated string.
    fn cstr(&mut self) -> Result<&'a [u8], FrameError> {
        let rest = &self.b[self.at..];
        let n = rest
            .iter()
            .position(|&c| c == 0)
            .ok_or(FrameError::Truncated)?;
        self.at += n + 1;
        Ok(&rest[..n])
    }
    /// A section's count and, in 4.1, its byte size: `Some(bytes)` when the size lets the
    /// section be skipped whole.
    fn section(
        &mut self,
        v: Version,
        min_entry: usize,
    ) -> Result<(usize, Option<usize>), FrameError> {
        let n = self.count(min_entry)?;
        if v.sized() {
            let size = self.i32()?;
            if size < 0 || size as usize > self.left() {
                return Err(FrameError::BadCount);
            }
            return Ok((n, Some(size as usize)));
        }
        Ok((n, None))
    }
}

/// Bytes of one rigid body in a frame (3.0 and later): id, position, quaternion, error, params.
const RIGID_BODY_LEN: usize = 4 + 12 + 16 + 4 + 2;
/// Bytes of one labeled marker (3.0 and later): id, position, size, params, residual.
const LABELED_MARKER_LEN: usize = 4 + 12 + 4 + 2 + 4;

/// Reads a frame-of-data payload of bitstream `v`, picking out rigid body `body_id`.
// Long (98 lines): one cursor walks the frame's sections in wire order (marker sets, bodies,
// skeletons, assets, markers, plates, devices, suffix); each section a few lines
pub fn decode_frame(payload: &[u8], v: Version, body_id: i32) -> Result<BodyFrame, FrameError> {
    let mut c = Cursor { b: payload, at: 0 };
    let mut f = BodyFrame {
        frame_number: c.i32()?,
        ..BodyFrame::default()
    };
    // Marker sets: name, count, positions.
    match c.section(v, 5)? {
        (_, Some(size)) => c.skip(size)?,
        (n, None) => {
            for _ in 0..n {
                c.cstr()?;
                let m = c.count(12)?;
                c.skip(12 * m)?;
            }
        }
    }
    // Unlabeled ("other") markers.
    match c.section(v, 12)? {
        (_, Some(size)) => c.skip(size)?,
        (n, None) => c.skip(12 * n)?,
    }
    // Rigid bodies: the one asked for.
    let (n, size) = c.section(v, RIGID_BODY_LEN)?;
    let start = c.at;
    for _ in 0..n {
        let id = c.i32()?;
        let position = [c.f32()?, c.f32()?, c.f32()?];
        let orientation_xyzw = [c.f32()?, c.f32()?, c.f32()?, c.f32()?];
        let mean_error = c.f32()?;
        let params = c.u16()?;
        if id == body_id && !f.found {
            f.found = true;
            f.tracking_valid = params & 1 != 0;
            f.position = position;
            f.orientation_xyzw = orientation_xyzw;
            f.mean_error = mean_error;
        }
    }
    if let Some(size) = size {
        // 4.1: the size is authoritative (a server may append per-body fields).
        if c.at - start > size {
            return Err(FrameError::BadCount);
        }
        c.at = start + size;
    }
    // Skeletons: id, bodies.
    match c.section(v, 8)? {
        (_, Some(size)) => c.skip(size)?,
        (n, None) => {
            for _ in 0..n {
                c.i32()?;
                let b = c.count(RIGID_BODY_LEN)?;
                c.skip(RIGID_BODY_LEN * b)?;
            }
        }
    }
    // Assets (4.1 only, always sized).
    if v.sized() {
        let (_, size) = c.section(v, 12)?;
        c.skip(size.unwrap_or(0))?;
    }
    match c.section(v, LABELED_MARKER_LEN)? {
        (_, Some(size)) => c.skip(size)?,
        (n, None) => c.skip(LABELED_MARKER_LEN * n)?,
    }
    // Force plates, then devices: id, channels of frames of floats.
    for _ in 0..2 {
        match c.section(v, 8)? {
            (_, Some(size)) => c.skip(size)?,
            (n, None) => {
                for _ in 0..n {
                    c.i32()?;
                    let channels = c.count(4)?;
                    for _ in 0..channels {
                        let frames = c.count(4)?;
                        c.skip(4 * frames)?;
                    }
                }
            }
        }
    }
    // Suffix: timecode, sub-frame, time stamp, the three high-resolution stamps.
    c.skip(8)?;
    f.timestamp_s = c.f64()?;
    f.mid_exposure_ticks = c.u64()?;
    f.data_received_ticks = c.u64()?;
    f.transmit_ticks = c.u64()?;
    // 4.1 carries a precision time stamp (two u32) before the params; OptiTrack's client
    // reads it in 4.0 as well, the `natnet` crate does not: ten bytes or more left (params and
    // the end-of-data word would be six) say it is there.
    let precision = v.sized() || (v.major == 4 && c.left() >= 10);
    if precision {
        c.skip(8)?;
    }
    f.params = c.u16()?;
    Ok(f)
}

/// The server's description (the reply to a connect).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServerInfo {
    /// The application (`Motive`).
    pub application: String,
    /// Its version.
    pub application_version: [u8; 4],
    /// The bitstream version it streams.
    pub version: Version,
    /// Ticks per second of the high-resolution time stamps.
    pub clock_hz: u64,
    pub data_port: u16,
    /// Whether it streams multicast.
    pub multicast: bool,
    pub(crate) multicast_group: [u8; 4],
}

impl ServerInfo {
    /// Reads a SERVERINFO payload.
    pub fn decode(p: &[u8]) -> Result<ServerInfo, FrameError> {
        let mut c = Cursor { b: p, at: 0 };
        let name = c.take(256)?;
        let name = &name[..name.iter().position(|&b| b == 0).unwrap_or(256)];
        let app_v: [u8; 4] = c.take(4)?.try_into().unwrap();
        let nn: [u8; 4] = c.take(4)?.try_into().unwrap();
        let clock_hz = c.u64()?;
        let data_port = c.u16()?;
        let multicast = c.take(1)?[0] != 0;
        let multicast_group = c.take(4)?.try_into().unwrap();
        Ok(ServerInfo {
            application: String::from_utf8_lossy(name).into_owned(),
            application_version: app_v,
            version: Version {
                major: nn[0],
                minor: nn[1],
            },
            clock_hz,
            data_port,
            multicast,
            multicast_group,
        })
    }

    /// Its SERVERINFO payload.
    pub fn encode(&self) -> Vec<u8> {
        let mut p = vec![0u8; 256];
        let n = self.application.len().min(255);
        p[..n].copy_from_slice(&self.application.as_bytes()[..n]);
        p.extend_from_slice(&self.application_version);
        p.extend_from_slice(&[self.version.major, self.version.minor, 0, 0]);
        p.extend_from_slice(&self.clock_hz.to_le_bytes());
        p.extend_from_slice(&self.data_port.to_le_bytes());
        p.push(self.multicast as u8);
        p.extend_from_slice(&self.multicast_group);
        p
    }
}

/// The rigid bodies a MODELDEF describes, `(name, id)`; reading stops (with what it has) at a
/// dataset type whose layout is not read here before 4.1 (force plates, devices, assets),
/// which Motive lists after the rigid bodies.
pub fn decode_rigid_bodies(p: &[u8], v: Version) -> Result<Vec<(String, i32)>, FrameError> {
    let mut c = Cursor { b: p, at: 0 };
    let n = c.count(4)?;
    let mut out = Vec::new();
    for _ in 0..n {
        let kind = c.i32()?;
        let end = if v.sized() {
            let size = c.i32()?;
            if size < 0 || size as usize > c.left() {
                return Err(FrameError::BadCount);
            }
            Some(c.at + size as usize)
        } else {
            None
        };
        match kind {
            0 => {
                c.cstr()?;
                let m = c.count(1)?;
                for _ in 0..m {
                    c.cstr()?;
                }
            }
            1 => out.push(rigid_body_description(&mut c, v)?),
            2 => {
                c.cstr()?;
                c.i32()?;
                let b = c.count(4)?;
                for _ in 0..b {
                    rigid_body_description(&mut c, v)?;
                }
            }
            5 => {
                c.cstr()?;
                c.skip(12 + 16)?;
            }
            _ if end.is_none() => break,
            _ => {}
        }
        if let Some(end) = end {
            c.at = end;
        }
    }
    Ok(out)
}

fn rigid_body_description(c: &mut Cursor<'_>, v: Version) -> Result<(String, i32), FrameError> {
    let name = String::from_utf8_lossy(c.cstr()?).into_owned();
    let id = c.i32()?;
    c.skip(4 + 12)?; // parent id, offset
    let m = c.count(16)?;
    c.skip(16 * m)?; // marker offsets, active labels
    if v.major >= 4 {
        for _ in 0..m {
            c.cstr()?;
        }
    }
    Ok((name, id))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_server_description_round_trips() {
        let s = ServerInfo {
            application: "Motive".into(),
            application_version: [3, 1, 0, 0],
            version: Version { major: 4, minor: 1 },
            clock_hz: 10_000_000,
            data_port: 1511,
            multicast: true,
            multicast_group: [239, 255, 42, 99],
        };
        assert_eq!(s.encode().len(), 279);
        assert_eq!(ServerInfo::decode(&s.encode()).unwrap(), s);
        assert_eq!(
            ServerInfo::decode(&s.encode()[..270]),
            Err(FrameError::Truncated)
        );
    }
}

/// Checked against an implementation this project did not write: the `natnet` crate's
/// synthetic server builds its datagrams with its own encoder.
#[cfg(test)]
mod against_the_natnet_crate {
    use super::*;
    use natnet::{PlannedBody, SyntheticServer};

    #[test]
    fn our_decoder_reads_the_natnet_crates_synthetic_frames_in_every_version() {
        let versions = [
            (
                natnet::Version::new(3, 0, 0, 0),
                Version { major: 3, minor: 0 },
            ),
            (
                natnet::Version::new(3, 1, 0, 0),
                Version { major: 3, minor: 1 },
            ),
            (
                natnet::Version::new(4, 0, 0, 0),
                Version { major: 4, minor: 0 },
            ),
            (natnet::Version::V4_1, Version { major: 4, minor: 1 }),
        ];
        for (theirs, ours) in versions {
            let server = SyntheticServer::new(theirs, 10_000_000).with_clock_offset_secs(0.03);
            let bodies = [
                PlannedBody::tracked(1, [0.412, 1.25, -0.3], [0.1, -0.2, 0.3, 0.927_362]),
                PlannedBody::dropout(2),
            ];
            for k in 0..50 {
                let t = 2.0 + k as f64 / 240.0;
                let d = server
                    .datagram(100 + k, t, &bodies)
                    .expect("the crate encodes");
                let (id, p) = split(&d).unwrap();
                assert_eq!(id, msg::FRAMEOFDATA);
                let f = decode_frame(p, ours, 1).unwrap_or_else(|e| panic!("{ours}: {e}"));
                assert!(f.found && f.tracking_valid, "{ours}");
                assert_eq!(f.frame_number, 100 + k);
                assert_eq!(f.position, bodies[0].position);
                assert_eq!(f.orientation_xyzw, bodies[0].orientation);
                assert_eq!(f.mid_exposure_ticks, (t * 1e7).round() as u64);
                assert!((f.timestamp_s - (t + 0.03)).abs() < 1e-12);
                // The dropout is there, untracked: a flag, never a pose.
                let g = decode_frame(p, ours, 2).unwrap();
                assert!(g.found && !g.tracking_valid);
            }
        }
    }
}
