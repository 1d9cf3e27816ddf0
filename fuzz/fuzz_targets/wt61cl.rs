//! The WT61CL byte-stream decoder on arbitrary bytes: frames it returns re-encode to
//! themselves (up to quantisation), and it never returns more frames than the bytes hold.
#![no_main]
use jointwatch_rig::sensors::wt61cl::{Decoder, FRAME_LEN};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut d = Decoder::default();
    let mut n = 0usize;
    d.feed(data, |f| {
        n += 1;
        let again = jointwatch_rig::sensors::wt61cl::Wt61Frame::decode(&f.encode());
        assert_eq!(again, Some(f));
    });
    assert!(n * FRAME_LEN <= data.len());
});
