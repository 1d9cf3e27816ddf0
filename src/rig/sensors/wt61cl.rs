//! The WitMotion WT61CL serial protocol: 11-byte frames `0x55, type, four little-endian int16,
//! checksum` (checksum = low byte of the sum of the first ten bytes). Type 0x51 acceleration
//! (raw / 32768 * 16 g), 0x52 angular rate (raw / 32768 * 2000 deg/s), 0x53 angles roll, pitch,
//! yaw (raw / 32768 * 180 deg); the fourth value is the temperature (raw / 100 deg C).
//!
//! The decoder is a byte-stream parser: it resynchronises on the 0x55 header after noise or a
//! bad checksum and counts both, as a serial reader must.

/// Header byte of every frame.
pub(crate) const HEADER: u8 = 0x55;
/// Bytes per frame.
pub const FRAME_LEN: usize = 11;

/// A decoded frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wt61Frame {
    /// Acceleration in g, sensor axes.
    Accel {
        /// x, y, z in g.
        g: [f64; 3],
        /// Temperature, deg C.
        temp_c: f64,
    },
    /// Angular rate in deg/s, sensor axes.
    Gyro {
        /// x, y, z in deg/s.
        dps: [f64; 3],
        /// Temperature, deg C.
        temp_c: f64,
    },
    /// Attitude in deg: roll (x), pitch (y), yaw (z), `R = Rz(yaw) Ry(pitch) Rx(roll)`.
    Angle {
        /// roll, pitch, yaw in deg.
        deg: [f64; 3],
        /// Temperature, deg C.
        temp_c: f64,
    },
}

fn to_raw(v: f64, full_scale: f64) -> i16 {
    (v / full_scale * 32768.0).round().clamp(-32768.0, 32767.0) as i16
}

fn from_raw(r: i16, full_scale: f64) -> f64 {
    f64::from(r) / 32768.0 * full_scale
}

impl Wt61Frame {
    fn parts(&self) -> (u8, [f64; 3], f64, f64) {
        match *self {
            Wt61Frame::Accel { g, temp_c } => (0x51, g, 16.0, temp_c),
            Wt61Frame::Gyro { dps, temp_c } => (0x52, dps, 2000.0, temp_c),
            Wt61Frame::Angle { deg, temp_c } => (0x53, deg, 180.0, temp_c),
        }
    }

    /// The 11 bytes on the wire (values quantised as the sensor does).
    pub fn encode(&self) -> [u8; FRAME_LEN] {
        let (kind, v, fs, temp) = self.parts();
        let raw = [
            to_raw(v[0], fs),
            to_raw(v[1], fs),
            to_raw(v[2], fs),
            (temp * 100.0).round().clamp(-32768.0, 32767.0) as i16,
        ];
        let mut f = [0u8; FRAME_LEN];
        f[0] = HEADER;
        f[1] = kind;
        for (i, r) in raw.iter().enumerate() {
            f[2 + 2 * i..4 + 2 * i].copy_from_slice(&r.to_le_bytes());
        }
        f[10] = checksum(&f[..10]);
        f
    }

    /// Decodes one complete frame; `None` for a bad header, type or checksum.
    pub fn decode(f: &[u8; FRAME_LEN]) -> Option<Self> {
        if f[0] != HEADER || checksum(&f[..10]) != f[10] {
            return None;
        }
        let raw = |i: usize| i16::from_le_bytes([f[2 + 2 * i], f[3 + 2 * i]]);
        let temp_c = f64::from(raw(3)) / 100.0;
        let v = |fs| {
            [
                from_raw(raw(0), fs),
                from_raw(raw(1), fs),
                from_raw(raw(2), fs),
            ]
        };
        Some(match f[1] {
            0x51 => Wt61Frame::Accel { g: v(16.0), temp_c },
            0x52 => Wt61Frame::Gyro {
                dps: v(2000.0),
                temp_c,
            },
            0x53 => Wt61Frame::Angle {
                deg: v(180.0),
                temp_c,
            },
            _ => return None,
        })
    }
}

/// Low byte of the sum of the bytes.
pub fn checksum(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0u8, |a, &b| a.wrapping_add(b))
}

/// Byte-stream decoder with resynchronisation.
#[derive(Debug, Clone, Default)]
pub struct Decoder {
    buf: [u8; FRAME_LEN],
    len: usize,
    /// Frames dropped for a bad checksum or type.
    pub bad_frames: u64,
    /// Bytes skipped while looking for a header.
    pub skipped_bytes: u64,
}

impl Decoder {
    /// Feeds one byte; returns a frame when one completes.
    pub fn push(&mut self, byte: u8) -> Option<Wt61Frame> {
        if self.len == 0 && byte != HEADER {
            self.skipped_bytes += 1;
            return None;
        }
        self.buf[self.len] = byte;
        self.len += 1;
        if self.len < FRAME_LEN {
            return None;
        }
        self.len = 0;
        match Wt61Frame::decode(&self.buf) {
            Some(f) => Some(f),
            None => {
                self.bad_frames += 1;
                // Resynchronise on a header inside the rejected bytes.
                if let Some(p) = self.buf[1..].iter().position(|&b| b == HEADER) {
                    // Copied out (no allocation): pushing refills `buf`.
                    let mut rest = [0u8; FRAME_LEN];
                    let n = FRAME_LEN - 1 - p;
                    rest[..n].copy_from_slice(&self.buf[1 + p..]);
                    self.skipped_bytes += 1 + p as u64;
                    let mut out = None;
                    for &b in &rest[..n] {
                        if let Some(f) = self.push(b) {
                            out = Some(f);
                        }
                    }
                    return out;
                }
                self.skipped_bytes += FRAME_LEN as u64;
                None
            }
        }
    }

    /// Feeds a slice; calls `on_frame` for each complete frame.
    pub fn feed(&mut self, bytes: &[u8], mut on_frame: impl FnMut(Wt61Frame)) {
        for &b in bytes {
            if let Some(f) = self.push(b) {
                on_frame(f);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_known_frame_encodes_to_the_documented_bytes() {
        // roll 90 deg -> raw 16384 = 0x4000; temperature 25.00 C -> 2500 = 0x09C4.
        let f = Wt61Frame::Angle {
            deg: [90.0, -90.0, 0.0],
            temp_c: 25.0,
        };
        let b = f.encode();
        assert_eq!(
            &b[..10],
            &[0x55, 0x53, 0x00, 0x40, 0x00, 0xC0, 0x00, 0x00, 0xC4, 0x09]
        );
        assert_eq!(b[10], checksum(&b[..10]));
        assert_eq!(Wt61Frame::decode(&b), Some(f));
    }

    #[test]
    fn round_trips_within_one_count_and_survives_noise() {
        let frames = [
            Wt61Frame::Accel {
                g: [0.01, -0.5, 0.98],
                temp_c: 31.5,
            },
            Wt61Frame::Gyro {
                dps: [12.3, -0.4, 250.0],
                temp_c: 31.5,
            },
            Wt61Frame::Angle {
                deg: [-179.9, 45.0, 123.456],
                temp_c: 31.5,
            },
        ];
        let mut stream = vec![0x00, 0x55, 0x13];
        let mut bad = frames[1].encode();
        bad[10] ^= 0xFF;
        stream.extend_from_slice(&bad);
        for f in &frames {
            stream.extend_from_slice(&f.encode());
        }
        let mut d = Decoder::default();
        let mut got = Vec::new();
        d.feed(&stream, |f| got.push(f));
        assert_eq!(got.len(), 3, "{got:?}");
        assert!(d.bad_frames >= 1 && d.skipped_bytes >= 1);
        if let (Wt61Frame::Angle { deg, .. }, Wt61Frame::Angle { deg: want, .. }) =
            (got[2], frames[2])
        {
            for i in 0..3 {
                assert!((deg[i] - want[i]).abs() <= 180.0 / 32768.0, "{deg:?}");
            }
        } else {
            panic!("third frame is the angle frame: {got:?}");
        }
    }
}
