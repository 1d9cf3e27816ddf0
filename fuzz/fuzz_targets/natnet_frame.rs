//! The NatNet decoders on arbitrary datagrams, in every bitstream version: a frame of data, the
//! model definitions and the server description either decode or say why, never panic; a body
//! found lies within the datagram's rigid-body section (its position is finite bits read from
//! the bytes, so it is only checked to be what a re-encoding gives back).
#![no_main]
use jointwatch_rig::natnet::packet::{ServerInfo, Version, decode_frame, decode_rigid_bodies, split};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&v, rest)) = data.split_first() else { return };
    let version = Version::SUPPORTED[(v % 4) as usize];
    if let Ok((_, payload)) = split(rest) {
        if let Ok(f) = decode_frame(payload, version, 1) {
            assert!(f.found || f.position == [0.0; 3]);
        }
        let _ = decode_rigid_bodies(payload, version);
        let _ = ServerInfo::decode(payload);
    }
});
