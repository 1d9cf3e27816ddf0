//! Reading a user's settings, model, baseline or calibration file without letting it take all
//! memory: such files are kilobytes; one larger than `MAX_FILE` (or endless, as `/dev/zero`)
//! is refused with an error that names it. Feeds are streamed line by line instead
//! ([`crate::table`]).

use std::io::Read;
use std::path::Path;

/// The largest settings, model, baseline or calibration file read, bytes.
pub(crate) const MAX_FILE: u64 = 16 * 1024 * 1024;

/// The bytes of `path`, at most `MAX_FILE` of them.
pub fn read_bounded(path: &Path) -> std::io::Result<Vec<u8>> {
    let f = std::fs::File::open(path)?;
    let mut out = Vec::new();
    f.take(MAX_FILE + 1).read_to_end(&mut out)?;
    if out.len() as u64 > MAX_FILE {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("larger than {} MiB: not a jointwatch file", MAX_FILE >> 20),
        ));
    }
    Ok(out)
}

/// The text of `path` (UTF-8), at most `MAX_FILE` bytes.
pub fn read_text_bounded(path: &Path) -> std::io::Result<String> {
    String::from_utf8(read_bounded(path)?)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_endless_file_is_refused() {
        let e = read_bounded(Path::new("/dev/zero")).unwrap_err();
        assert!(e.to_string().contains("larger than 16 MiB"), "{e}");
    }
}
