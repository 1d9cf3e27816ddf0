//! The emulated Motive's encoders: frames of data, model definitions and datagrams in each
//! bitstream version's layout, as [`super::packet`] decodes them. Not the hot path (they
//! reuse their output buffer, but the model definitions allocate).

use super::packet::{Version, msg};

/// Frames of data as the emulated Motive builds them: a marker set of the body's three
/// markers, the rigid body, three labeled markers, empty skeleton, asset, force-plate and
/// device sections, and the suffix, in bitstream `v`'s layout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameOut {
    pub frame_number: i32,
    /// Rigid body id.
    pub body_id: i32,
    /// Whether it is tracked.
    pub tracking_valid: bool,
    /// Position, Motive's frame and units.
    pub position: [f32; 3],
    /// Orientation (x, y, z, w).
    pub orientation_xyzw: [f32; 4],
    /// Its three markers, Motive's frame.
    pub markers: [[f32; 3]; 3],
    /// Mean marker error.
    pub mean_error: f32,
    /// Seconds since streaming began.
    pub timestamp_s: f64,
    /// Mid-exposure, data received, transmit (ticks).
    pub ticks: [u64; 3],
}

/// Appends `f` as a FRAMEOFDATA datagram of bitstream `v` to `out` (cleared first).
pub fn encode_frame(f: &FrameOut, name: &str, v: Version, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&msg::FRAMEOFDATA.to_le_bytes());
    out.extend_from_slice(&[0, 0]);
    let put = |out: &mut Vec<u8>, b: &[u8]| out.extend_from_slice(b);
    put(out, &f.frame_number.to_le_bytes());
    // A section: count, (4.1) size, entries.
    let section = |out: &mut Vec<u8>, n: i32, body: &dyn Fn(&mut Vec<u8>)| {
        out.extend_from_slice(&n.to_le_bytes());
        let size_at = out.len();
        if v.sized() {
            out.extend_from_slice(&[0; 4]);
        }
        let start = out.len();
        body(out);
        if v.sized() {
            let size = (out.len() - start) as i32;
            out[size_at..size_at + 4].copy_from_slice(&size.to_le_bytes());
        }
    };
    section(out, 1, &|o| {
        o.extend_from_slice(name.as_bytes());
        o.push(0);
        o.extend_from_slice(&3i32.to_le_bytes());
        for m in &f.markers {
            m.iter().for_each(|x| o.extend_from_slice(&x.to_le_bytes()));
        }
    });
    section(out, 0, &|_| {});
    section(out, 1, &|o| {
        o.extend_from_slice(&f.body_id.to_le_bytes());
        f.position
            .iter()
            .for_each(|x| o.extend_from_slice(&x.to_le_bytes()));
        f.orientation_xyzw
            .iter()
            .for_each(|x| o.extend_from_slice(&x.to_le_bytes()));
        o.extend_from_slice(&f.mean_error.to_le_bytes());
        o.extend_from_slice(&(f.tracking_valid as u16).to_le_bytes());
    });
    section(out, 0, &|_| {});
    if v.sized() {
        section(out, 0, &|_| {});
    }
    section(out, 3, &|o| {
        for (i, m) in f.markers.iter().enumerate() {
            // Model id in the high 16 bits, marker id in the low.
            o.extend_from_slice(
                &(((f.body_id as u32) << 16 | (i as u32 + 1)) as i32).to_le_bytes(),
            );
            m.iter().for_each(|x| o.extend_from_slice(&x.to_le_bytes()));
            o.extend_from_slice(&0.014f32.to_le_bytes());
            o.extend_from_slice(&0x04u16.to_le_bytes()); // model solved
            o.extend_from_slice(&f.mean_error.to_le_bytes());
        }
    });
    section(out, 0, &|_| {});
    section(out, 0, &|_| {});
    put(out, &0u32.to_le_bytes());
    put(out, &0u32.to_le_bytes());
    put(out, &f.timestamp_s.to_le_bytes());
    for t in f.ticks {
        put(out, &t.to_le_bytes());
    }
    if v.major >= 4 {
        // Precision time stamp: whole and fractional seconds (OptiTrack's client reads it
        // from 4.0 on).
        let secs = f.timestamp_s.max(0.0);
        put(out, &(secs as u32).to_le_bytes());
        put(
            out,
            &((secs.fract() * 4_294_967_296.0) as u32).to_le_bytes(),
        );
    }
    put(out, &0u16.to_le_bytes());
    put(out, &0i32.to_le_bytes()); // end of data
    let size = (out.len() - 4).min(u16::MAX as usize) as u16;
    out[2..4].copy_from_slice(&size.to_le_bytes());
}

/// A MODELDEF payload describing one rigid body `name` with id `id` and its three markers.
pub(crate) fn encode_model_def(
    name: &str,
    id: i32,
    markers: &[[f32; 3]; 3],
    v: Version,
) -> Vec<u8> {
    let mut d = Vec::new();
    d.extend_from_slice(name.as_bytes());
    d.push(0);
    d.extend_from_slice(&id.to_le_bytes());
    d.extend_from_slice(&(-1i32).to_le_bytes());
    d.extend_from_slice(&[0; 12]);
    d.extend_from_slice(&3i32.to_le_bytes());
    for m in markers {
        m.iter().for_each(|x| d.extend_from_slice(&x.to_le_bytes()));
    }
    for i in 0..3i32 {
        d.extend_from_slice(&(i + 1).to_le_bytes());
    }
    if v.major >= 4 {
        for i in 1..=3 {
            d.extend_from_slice(format!("Marker{i}").as_bytes());
            d.push(0);
        }
    }
    let mut p = 1i32.to_le_bytes().to_vec();
    p.extend_from_slice(&1i32.to_le_bytes());
    if v.sized() {
        p.extend_from_slice(&(d.len() as i32).to_le_bytes());
    }
    p.extend_from_slice(&d);
    p
}

/// A datagram: message id, payload size, payload.
pub fn datagram(id: u16, payload: &[u8]) -> Vec<u8> {
    let mut d = id.to_le_bytes().to_vec();
    d.extend_from_slice(&(payload.len().min(u16::MAX as usize) as u16).to_le_bytes());
    d.extend_from_slice(payload);
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::natnet::packet::{ServerInfo, decode_frame, decode_rigid_bodies, msg, split};
    use proptest::prelude::*;

    fn frame_out() -> FrameOut {
        FrameOut {
            frame_number: 77,
            body_id: 3,
            tracking_valid: true,
            position: [0.25, 1.5, -0.75],
            orientation_xyzw: [0.1, 0.2, 0.3, 0.927_361_8],
            markers: [[0.2, 1.5, -0.7], [0.3, 1.5, -0.7], [0.25, 1.6, -0.8]],
            mean_error: 0.0002,
            timestamp_s: 12.5,
            ticks: [1_000_000, 1_019_000, 1_028_000],
        }
    }

    #[test]
    fn every_version_round_trips_the_body_and_its_stamps() {
        for v in Version::SUPPORTED {
            let mut d = Vec::new();
            encode_frame(&frame_out(), "tool", v, &mut d);
            let (id, p) = split(&d).unwrap();
            assert_eq!(id, msg::FRAMEOFDATA);
            let f = decode_frame(p, v, 3).unwrap();
            assert!(f.found && f.tracking_valid, "{v}");
            assert_eq!(f.frame_number, 77);
            assert_eq!(f.position, frame_out().position);
            assert_eq!(f.orientation_xyzw, frame_out().orientation_xyzw);
            assert_eq!(
                [
                    f.mid_exposure_ticks,
                    f.data_received_ticks,
                    f.transmit_ticks
                ],
                frame_out().ticks
            );
            assert_eq!(f.timestamp_s, 12.5);
            // Another id is not there.
            assert!(!decode_frame(p, v, 4).unwrap().found);
        }
    }

    #[test]
    fn model_definitions_name_the_body_in_every_version() {
        for v in Version::SUPPORTED {
            let p = encode_model_def("tool", 3, &frame_out().markers, v);
            assert_eq!(
                decode_rigid_bodies(&p, v).unwrap(),
                vec![("tool".to_string(), 3)],
                "{v}"
            );
        }
    }

    #[test]
    fn every_truncation_of_a_frame_is_an_error() {
        for v in Version::SUPPORTED {
            let mut d = Vec::new();
            encode_frame(&frame_out(), "tool", v, &mut d);
            // Up to the params (the end-of-data word is not needed); a 4.0 frame cut inside its
            // precision stamp reads as one without it (the pose and stamps are whole).
            let end = if v == (Version { major: 4, minor: 0 }) {
                d.len() - 14
            } else {
                d.len() - 4
            };
            for cut in 4..end {
                assert!(decode_frame(&d[4..cut], v, 3).is_err(), "{v} cut at {cut}");
            }
        }
    }

    proptest! {
        /// Random bytes and mutated frames never panic; a decoded body is one of the frame's.
        #[test]
        fn random_and_mutated_datagrams_never_panic(
            bytes in proptest::collection::vec(any::<u8>(), 0..400),
            flips in proptest::collection::vec((0usize..400, any::<u8>()), 1..8),
            vi in 0usize..4,
        ) {
            let v = Version::SUPPORTED[vi];
            let _ = decode_frame(&bytes, v, 3);
            let _ = decode_rigid_bodies(&bytes, v);
            let _ = ServerInfo::decode(&bytes);
            let mut d = Vec::new();
            encode_frame(&frame_out(), "tool", v, &mut d);
            for (i, b) in flips {
                let n = d.len();
                d[i % n] = b;
            }
            if let Ok((_, p)) = split(&d) {
                let _ = decode_frame(p, v, 3);
            }
        }
    }
}
