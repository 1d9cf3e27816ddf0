//! Creating an output file (a recording, a converted feed, a dataset) so that another local
//! user cannot redirect it: never through a symbolic link (`O_NOFOLLOW`: a link planted at the
//! path in `/tmp` would otherwise have a run as root overwrite the file it points to), never
//! into a FIFO, socket or directory (opened non-blocking, so a planted FIFO cannot hang the
//! run), and never into a regular file that another user owns (it could read what is written,
//! or have hard-linked it to another file).

use std::fs::File;
use std::io::{Error, ErrorKind, Write};
use std::os::unix::fs::{FileTypeExt, MetadataExt, OpenOptionsExt};
use std::os::unix::io::AsRawFd;
use std::path::Path;

/// Creates (or truncates) `path` for writing, refusing what the module names. The error says
/// what was found there; the caller names the path.
pub fn create(path: &Path) -> std::io::Result<File> {
    let f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o644)
        .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK | libc::O_CLOEXEC)
        .open(path)
        .map_err(|e| match e.raw_os_error() {
            Some(libc::ELOOP) => Error::new(
                ErrorKind::InvalidInput,
                "is a symbolic link: jointwatch does not write through one (another user may \
                 have planted it); remove it, or give the path it should write",
            ),
            // O_NONBLOCK on a FIFO without a reader.
            Some(libc::ENXIO) => not_regular(),
            _ => e,
        })?;
    let md = f.metadata()?;
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    let ft = md.file_type();
    if ft.is_char_device() {
        // /dev/null, a terminal: nothing to redirect.
    } else if !ft.is_file() {
        return Err(not_regular());
    } else if md.uid() != me {
        return Err(Error::new(
            ErrorKind::PermissionDenied,
            format!(
                "belongs to uid {} (this process is uid {me}): jointwatch does not write into \
                 another user's file; remove it, or write elsewhere",
                md.uid()
            ),
        ));
    } else {
        f.set_len(0)?;
    }
    // Writes block again (the flag was only for opening).
    // SAFETY: fcntl on a descriptor this function owns; F_GETFL/F_SETFL take and give flags.
    let ok = unsafe {
        let fd = f.as_raw_fd();
        let flags = libc::fcntl(fd, libc::F_GETFL);
        flags >= 0 && libc::fcntl(fd, libc::F_SETFL, flags & !libc::O_NONBLOCK) == 0
    };
    if !ok {
        return Err(Error::last_os_error());
    }
    Ok(f)
}

fn not_regular() -> Error {
    Error::new(
        ErrorKind::InvalidInput,
        "is not a regular file (a FIFO, socket or directory): remove it, or write elsewhere",
    )
}

/// Writes `bytes` to `path` as [`create`] opens it.
pub fn write(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    create(path)?.write_all(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_planted_link_or_fifo_is_refused_and_a_file_is_written() {
        let d = std::env::temp_dir().join(format!("jw_output_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let victim = d.join("victim");
        std::fs::write(&victim, b"keep").unwrap();
        let link = d.join("out.csv");
        std::os::unix::fs::symlink(&victim, &link).unwrap();
        let e = write(&link, b"x").unwrap_err();
        assert!(e.to_string().contains("symbolic link"), "{e}");
        assert_eq!(std::fs::read(&victim).unwrap(), b"keep");
        let fifo = d.join("fifo.csv");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo reads a NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = write(&fifo, b"x").unwrap_err();
        assert!(e.to_string().contains("not a regular file"), "{e}");
        // A file of this user's is written, replacing what was there.
        write(&victim, b"new").unwrap();
        assert_eq!(std::fs::read(&victim).unwrap(), b"new");
        write(&d.join("fresh.csv"), b"fresh").unwrap();
        assert_eq!(std::fs::read(d.join("fresh.csv")).unwrap(), b"fresh");
        write(Path::new("/dev/null"), b"gone").unwrap();
        std::fs::remove_dir_all(&d).unwrap();
    }
}
