//! RTDE framing and decoding on an arbitrary byte stream: packets framed one after another lie
//! within the bytes, a data package decodes only at the recipe's exact length and re-encodes to
//! its own bytes, text messages decode or are refused, and nothing panics.
#![no_main]
use jointwatch_rig::rtde::packet::{ControllerState, Framed, Kind, RECIPE_PAYLOAD_LEN, Writer, decode_text, frame};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut at = 0;
    while let Framed::Packet { payload, len, .. } = frame(&data[at..]) {
        assert!(at + len <= data.len());
        if let Some((id, s)) = ControllerState::decode(payload) {
            assert_eq!(payload.len(), RECIPE_PAYLOAD_LEN);
            let mut w = Writer::default();
            w.start(Kind::DataPackage).u8(id);
            s.encode(&mut w);
            assert_eq!(&w.finish()[3..], payload);
        }
        let _ = decode_text(payload);
        at += len;
    }
});
