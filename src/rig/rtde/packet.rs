//! UR's RTDE wire format, protocol version 2, as the Real-Time Data Exchange guide gives it:
//! every packet is a big-endian `u16` size (header included), a `u8` type, and a payload. This
//! module owns the packet types, the output recipe jointwatch asks for (the six outputs it
//! needs, and the controller's signals where the controller has them), the framing of a TCP
//! byte stream into packets (never trusting a size field), and the encoding of each packet
//! either side sends. Decoding a data package reads a fixed layout from a borrowed slice: no
//! allocation.

/// The controller's RTDE port.
pub const PORT: u16 = 30004;
/// The protocol version jointwatch speaks.
pub(crate) const PROTOCOL_VERSION: u16 = 2;
/// Size and type.
pub(crate) const HEADER_LEN: usize = 3;
/// The largest packet accepted. The controller's own are far smaller (a setup reply for a
/// long recipe is a few hundred bytes); a size field above it means a corrupt stream.
pub(crate) const MAX_PACKET: usize = 4096;
/// The highest output frequency an e-Series controller offers, Hz (CB3: 125).
pub(crate) const MAX_FREQUENCY_HZ: f64 = 500.0;

/// The packet types used here (the type byte is an ASCII letter).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// `V`: request protocol version (`u16`); reply `u8` accepted.
    RequestProtocolVersion = b'V',
    /// `v`: get the controller's version; reply four `u32` (major, minor, bugfix, build).
    GetUrControlVersion = b'v',
    /// `M`: a text message (either direction).
    TextMessage = b'M',
    /// `U`: a data package: recipe id, then the recipe's values.
    DataPackage = b'U',
    /// `O`: set up outputs: `f64` frequency and comma-separated names; reply recipe id and
    /// comma-separated types.
    SetupOutputs = b'O',
    /// `I`: set up inputs (not used by jointwatch; an emulated controller refuses it).
    SetupInputs = b'I',
    /// `S`: start streaming; reply `u8` accepted.
    Start = b'S',
    /// `P`: pause streaming; reply `u8` accepted.
    Pause = b'P',
}

impl Kind {
    /// The kind of a type byte.
    pub fn of(byte: u8) -> Option<Kind> {
        Some(match byte {
            b'V' => Kind::RequestProtocolVersion,
            b'v' => Kind::GetUrControlVersion,
            b'M' => Kind::TextMessage,
            b'U' => Kind::DataPackage,
            b'O' => Kind::SetupOutputs,
            b'I' => Kind::SetupInputs,
            b'S' => Kind::Start,
            b'P' => Kind::Pause,
            _ => return None,
        })
    }
}

/// The output recipe jointwatch asks for, in this order.
pub(crate) const RECIPE: [&str; 6] = [
    "timestamp",
    "actual_q",
    "actual_qd",
    "robot_mode",
    "safety_mode",
    "runtime_state",
];
/// The types the controller gives those outputs.
pub(crate) const RECIPE_TYPES: [&str; 6] =
    ["DOUBLE", "VECTOR6D", "VECTOR6D", "INT32", "INT32", "UINT32"];
/// A data package of `RECIPE`: recipe id, 1 + 6 + 6 doubles, three 32-bit integers.
pub const RECIPE_PAYLOAD_LEN: usize = 1 + 8 * 13 + 4 * 3;

/// The controller's signals jointwatch asks for after [`RECIPE`], each only where the
/// controller has it (a name it does not know comes back `NOT_FOUND`): name, type, doubles.
pub(crate) const SIGNAL_OUTPUTS: [(&str, &str, usize); 5] = [
    ("actual_current_as_torque", "VECTOR6D", 6),
    ("actual_current", "VECTOR6D", 6),
    ("joint_temperatures", "VECTOR6D", 6),
    ("payload", "DOUBLE", 1),
    ("payload_cog", "VECTOR3D", 3),
];

/// Which of `SIGNAL_OUTPUTS` a recipe holds (after the six of `RECIPE`, in that order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Recipe {
    /// Per entry of `SIGNAL_OUTPUTS`.
    pub signals: [bool; SIGNAL_OUTPUTS.len()],
}

impl Recipe {
    /// [`RECIPE`] alone.
    pub(crate) const BASE: Recipe = Recipe {
        signals: [false; SIGNAL_OUTPUTS.len()],
    };
    /// Every signal but the raw currents (the torques stand for them).
    pub(crate) const WITH_SIGNALS: Recipe = Recipe {
        signals: [true, false, true, true, true],
    };

    /// The output names, comma-separated, as the set-up request sends them.
    pub fn names(&self) -> String {
        let mut names: Vec<&str> = RECIPE.to_vec();
        names.extend(self.present().map(|i| SIGNAL_OUTPUTS[i].0));
        names.join(",")
    }

    /// The indices into `SIGNAL_OUTPUTS` it holds, in order.
    pub fn present(&self) -> impl Iterator<Item = usize> + '_ {
        (0..SIGNAL_OUTPUTS.len()).filter(|&i| self.signals[i])
    }

    /// The length of its data package's payload.
    pub(crate) fn payload_len(&self) -> usize {
        RECIPE_PAYLOAD_LEN
            + self
                .present()
                .map(|i| 8 * SIGNAL_OUTPUTS[i].2)
                .sum::<usize>()
    }
}

/// Index of each signal in `SIGNAL_OUTPUTS`.
pub mod signal {
    /// `actual_current_as_torque`.
    pub(crate) const TORQUE: usize = 0;
    /// `actual_current`.
    pub(crate) const CURRENT: usize = 1;
    /// `joint_temperatures`.
    pub(crate) const TEMPERATURES: usize = 2;
    /// `payload`.
    pub(crate) const PAYLOAD: usize = 3;
    /// `payload_cog`.
    pub(crate) const PAYLOAD_COG: usize = 4;
}

/// `robot_mode` of an arm that is powered, released and running.
pub(crate) const ROBOT_MODE_RUNNING: i32 = 7;
/// `safety_mode` NORMAL.
pub(crate) const SAFETY_MODE_NORMAL: i32 = 1;
/// `safety_mode` REDUCED (still moving as commanded).
pub(crate) const SAFETY_MODE_REDUCED: i32 = 2;
/// `safety_mode` PROTECTIVE_STOP.
pub(crate) const SAFETY_MODE_PROTECTIVE_STOP: i32 = 3;
/// `runtime_state` PLAYING.
pub(crate) const RUNTIME_PLAYING: u32 = 2;

/// One data package of `RECIPE`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControllerState {
    /// Seconds since the controller started.
    pub timestamp_s: f64,
    /// Joint positions, rad.
    pub q_rad: [f64; 6],
    /// Joint velocities, rad/s.
    pub qd_rad_s: [f64; 6],
    /// `robot_mode` (7 running).
    pub robot_mode: i32,
    /// `safety_mode` (1 normal, 2 reduced; 3 protective stop and up: stopped).
    pub safety_mode: i32,
    /// `runtime_state` (2 playing).
    pub runtime_state: u32,
    /// `actual_current_as_torque`, Nm (where the recipe has it).
    pub torques_nm: [f64; 6],
    /// `actual_current`, A (where the recipe has it).
    pub currents_a: [f64; 6],
    /// `joint_temperatures`, deg C (where the recipe has it).
    pub temperatures_c: [f64; 6],
    /// `payload`, kg (where the recipe has it).
    pub payload_kg: f64,
    /// `payload_cog`, m in the flange frame (where the recipe has it).
    pub payload_cog_m: [f64; 3],
}

impl ControllerState {
    /// Whether the arm moves as it reports: running, in normal or reduced safety mode.
    pub(crate) fn is_running(&self) -> bool {
        self.robot_mode == ROBOT_MODE_RUNNING
            && matches!(self.safety_mode, SAFETY_MODE_NORMAL | SAFETY_MODE_REDUCED)
    }

    /// Decodes the payload of a data package of `RECIPE` (recipe id first); `None` when its
    /// length is not the recipe's.
    pub fn decode(payload: &[u8]) -> Option<(u8, ControllerState)> {
        Self::decode_recipe(payload, &Recipe::BASE)
    }

    /// Decodes the payload of a data package of `recipe`; `None` when its length is not the
    /// recipe's. The signals the recipe lacks are left zero.
    pub(crate) fn decode_recipe(payload: &[u8], recipe: &Recipe) -> Option<(u8, ControllerState)> {
        if payload.len() != recipe.payload_len() {
            return None;
        }
        let mut r = Reader { b: payload, at: 0 };
        let id = r.u8();
        let timestamp_s = r.f64();
        let q_rad = std::array::from_fn(|_| r.f64());
        let qd_rad_s = std::array::from_fn(|_| r.f64());
        let mut s = ControllerState {
            timestamp_s,
            q_rad,
            qd_rad_s,
            robot_mode: r.u32() as i32,
            safety_mode: r.u32() as i32,
            runtime_state: r.u32(),
            ..ControllerState::default()
        };
        for i in recipe.present() {
            match i {
                signal::TORQUE => s.torques_nm = std::array::from_fn(|_| r.f64()),
                signal::CURRENT => s.currents_a = std::array::from_fn(|_| r.f64()),
                signal::TEMPERATURES => s.temperatures_c = std::array::from_fn(|_| r.f64()),
                signal::PAYLOAD => s.payload_kg = r.f64(),
                _ => s.payload_cog_m = std::array::from_fn(|_| r.f64()),
            }
        }
        Some((id, s))
    }

    /// Appends the values of `RECIPE` (after the recipe id) to `w`.
    pub fn encode(&self, w: &mut Writer) {
        self.encode_recipe(&Recipe::BASE, w);
    }

    /// Appends the values of `recipe` (after the recipe id) to `w`.
    pub(crate) fn encode_recipe(&self, recipe: &Recipe, w: &mut Writer) {
        w.f64(self.timestamp_s);
        for v in self.q_rad.iter().chain(&self.qd_rad_s) {
            w.f64(*v);
        }
        w.u32(self.robot_mode as u32);
        w.u32(self.safety_mode as u32);
        w.u32(self.runtime_state);
        for i in recipe.present() {
            let values: &[f64] = match i {
                signal::TORQUE => &self.torques_nm,
                signal::CURRENT => &self.currents_a,
                signal::TEMPERATURES => &self.temperatures_c,
                signal::PAYLOAD => std::slice::from_ref(&self.payload_kg),
                _ => &self.payload_cog_m,
            };
            for v in values {
                w.f64(*v);
            }
        }
    }
}

/// What the start of a byte stream holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Framed<'a> {
    /// Not a whole packet yet.
    Partial,
    /// A whole packet of `len` bytes: its type byte and payload.
    Packet {
        /// The type byte.
        kind: u8,
        payload: &'a [u8],
        /// Bytes to consume.
        len: usize,
    },
    /// A size field below the header's or above `MAX_PACKET`: the stream cannot be
    /// re-synchronised (RTDE has no frame marker).
    Corrupt(u16),
}

/// Frames the start of `buf`.
pub fn frame(buf: &[u8]) -> Framed<'_> {
    if buf.len() < HEADER_LEN {
        return Framed::Partial;
    }
    let size = u16::from_be_bytes([buf[0], buf[1]]);
    let len = size as usize;
    if !(HEADER_LEN..=MAX_PACKET).contains(&len) {
        return Framed::Corrupt(size);
    }
    if buf.len() < len {
        return Framed::Partial;
    }
    Framed::Packet {
        kind: buf[2],
        payload: &buf[HEADER_LEN..len],
        len,
    }
}

/// A text message: its text, source and warning level (0 exception, 1 error, 2 warning,
/// 3 info), from a version-2 payload; `None` when the lengths do not fit.
pub fn decode_text(payload: &[u8]) -> Option<(&str, &str, u8)> {
    let n = *payload.first()? as usize;
    let msg = payload.get(1..1 + n)?;
    let m = *payload.get(1 + n)? as usize;
    let src = payload.get(2 + n..2 + n + m)?;
    let level = *payload.get(2 + n + m)?;
    Some((
        std::str::from_utf8(msg).unwrap_or("(not UTF-8)"),
        std::str::from_utf8(src).unwrap_or("(not UTF-8)"),
        level,
    ))
}

/// Big-endian reads from a slice whose length the caller checked.
struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0; N];
        a.copy_from_slice(&self.b[self.at..self.at + N]);
        self.at += N;
        a
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u32(&mut self) -> u32 {
        u32::from_be_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_be_bytes(self.take())
    }
}

/// Builds one packet in a reusable buffer: [`Writer::start`], the payload, [`Writer::finish`].
#[derive(Debug, Default)]
pub struct Writer {
    buf: Vec<u8>,
}

impl Writer {
    /// Starts a packet of `kind` (the buffer's capacity is kept from packet to packet).
    pub fn start(&mut self, kind: Kind) -> &mut Self {
        self.buf.clear();
        self.buf.extend_from_slice(&[0, 0, kind as u8]);
        self
    }
    /// Appends a byte.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }
    /// Appends a `u16`.
    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.buf.extend_from_slice(&v.to_be_bytes());
        self
    }
    /// Appends a `u32`.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.buf.extend_from_slice(&v.to_be_bytes());
        self
    }
    /// Appends an `f64`.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.buf.extend_from_slice(&v.to_be_bytes());
        self
    }
    /// Appends raw bytes.
    pub fn bytes(&mut self, v: &[u8]) -> &mut Self {
        self.buf.extend_from_slice(v);
        self
    }
    /// Appends a version-2 text message body.
    pub fn text(&mut self, msg: &str, source: &str, level: u8) -> &mut Self {
        let (m, s) = (
            &msg.as_bytes()[..msg.len().min(255)],
            &source.as_bytes()[..source.len().min(255)],
        );
        self.u8(m.len() as u8)
            .bytes(m)
            .u8(s.len() as u8)
            .bytes(s)
            .u8(level)
    }
    /// Writes the size and hands out the packet.
    pub fn finish(&mut self) -> &[u8] {
        let n = self.buf.len() as u16;
        self.buf[..2].copy_from_slice(&n.to_be_bytes());
        &self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn state() -> ControllerState {
        ControllerState {
            timestamp_s: 1234.002,
            q_rad: [0.1, -1.2, 1.3, -0.4, 1.5, 0.6],
            qd_rad_s: [0.01, 0.02, -0.03, 0.0, 0.5, -0.6],
            robot_mode: 7,
            safety_mode: 1,
            runtime_state: 2,
            ..ControllerState::default()
        }
    }

    #[test]
    fn a_recipe_with_signals_round_trips_in_the_order_it_names() {
        let s = ControllerState {
            torques_nm: [0.5, -110.25, -40.0, 3.5, 0.25, -0.125],
            temperatures_c: [31.5, 33.0, 32.25, 29.0, 29.5, 28.75],
            payload_kg: 5.0,
            payload_cog_m: [0.0, 0.01, 0.06],
            ..state()
        };
        let r = Recipe::WITH_SIGNALS;
        assert_eq!(
            r.names(),
            "timestamp,actual_q,actual_qd,robot_mode,safety_mode,runtime_state,actual_current_as_torque,joint_temperatures,payload,payload_cog"
        );
        let mut w = Writer::default();
        w.start(Kind::DataPackage).u8(2);
        s.encode_recipe(&r, &mut w);
        let bytes = w.finish().to_vec();
        assert_eq!(bytes.len(), HEADER_LEN + RECIPE_PAYLOAD_LEN + 8 * 16);
        // The torques follow the base recipe's three integers.
        let at = HEADER_LEN + RECIPE_PAYLOAD_LEN;
        assert_eq!(&bytes[at..at + 8], &0.5f64.to_be_bytes());
        let Framed::Packet { payload, .. } = frame(&bytes) else {
            panic!("not framed")
        };
        assert_eq!(ControllerState::decode_recipe(payload, &r), Some((2, s)));
        // Another recipe's length does not decode.
        assert_eq!(ControllerState::decode(payload), None);
    }

    #[test]
    fn a_data_package_round_trips_with_the_guides_layout() {
        let mut w = Writer::default();
        w.start(Kind::DataPackage).u8(1);
        state().encode(&mut w);
        let bytes = w.finish().to_vec();
        assert_eq!(bytes.len(), HEADER_LEN + RECIPE_PAYLOAD_LEN);
        // Size first, big-endian, header included; then the type letter and the recipe id.
        assert_eq!(&bytes[..4], &[0, 120, b'U', 1]);
        assert_eq!(&bytes[4..12], &1234.002f64.to_be_bytes());
        let Framed::Packet { kind, payload, len } = frame(&bytes) else {
            panic!("not framed")
        };
        assert_eq!((kind, len), (b'U', bytes.len()));
        assert_eq!(ControllerState::decode(payload), Some((1, state())));
        assert!(state().is_running());
    }

    #[test]
    fn framing_waits_for_a_whole_packet_and_refuses_impossible_sizes() {
        let mut w = Writer::default();
        let p = w.start(Kind::Start).finish().to_vec();
        assert_eq!(p, vec![0, 3, b'S']);
        assert_eq!(frame(&p[..2]), Framed::Partial);
        assert_eq!(frame(&[0, 2, b'S']), Framed::Corrupt(2));
        assert_eq!(frame(&[0x20, 0, b'U']), Framed::Corrupt(0x2000));
        assert_eq!(frame(&[0, 9, b'U', 0]), Framed::Partial);
    }

    #[test]
    fn text_messages_decode_and_short_ones_are_refused() {
        let mut w = Writer::default();
        w.start(Kind::TextMessage)
            .text("protective stop", "safety", 1);
        let p = w.finish().to_vec();
        let Framed::Packet { payload, .. } = frame(&p) else {
            panic!()
        };
        assert_eq!(decode_text(payload), Some(("protective stop", "safety", 1)));
        assert_eq!(decode_text(&payload[..payload.len() - 1]), None);
        assert_eq!(decode_text(&[]), None);
    }

    proptest! {
        /// Any bytes: framing and decoding never panic, a framed packet lies within the bytes,
        /// and only a payload of exactly the recipe's length decodes.
        #[test]
        fn random_and_mutated_streams_never_panic(
            bytes in proptest::collection::vec(any::<u8>(), 0..600),
            flips in proptest::collection::vec((0usize..124, any::<u8>()), 0..6),
        ) {
            let mut at = 0;
            while let Framed::Packet { payload, len, .. } = frame(&bytes[at..]) {
                prop_assert!(at + len <= bytes.len());
                if ControllerState::decode(payload).is_some() {
                    prop_assert_eq!(payload.len(), RECIPE_PAYLOAD_LEN);
                }
                let _ = decode_text(payload);
                at += len;
            }
            let mut w = Writer::default();
            w.start(Kind::DataPackage).u8(1);
            state().encode(&mut w);
            let mut good = w.finish().to_vec();
            for (i, v) in flips {
                let n = good.len();
                good[i % n] = v;
            }
            if let Framed::Packet { payload, .. } = frame(&good) {
                let _ = ControllerState::decode(payload);
            }
        }
    }
}
