//! The feed CSV reader on arbitrary bytes: every row decodes or is a counted bad row.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(mut r) = jointwatch_feed::FeedReader::new(std::io::Cursor::new(data), "fuzz.csv")
    else {
        return;
    };
    let _ = r.to_ur();
    while let Some(row) = r.next_row() {
        match row {
            Ok(row) => assert!(row.t_s.is_finite()),
            Err(jointwatch_util::table::TableError::Row(_)) => {}
            Err(_) => break,
        }
    }
    let _ = r.check_usable(0.01);
});
