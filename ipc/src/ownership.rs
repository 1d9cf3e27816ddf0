//! Whether the places a domain lives in are this user's to trust: the iceoryx2 root (with its
//! `services` and `nodes` directories, and the directory it sits in) and the domain's
//! management segment. A root that another local user owns or may write lets that user delete
//! or forge the cell's service files; a segment another user owns lets that user keep the cell
//! out. A process refuses either before it creates its node, naming the path, its owner and
//! mode, and the remedy.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use crate::error::IpcError;

/// Where POSIX shared memory lives.
pub(crate) const SHM_DIR: &str = "/dev/shm";
/// The segment's size when iceoryx2 0.10 made it (header and counter).
pub(crate) const SEGMENT_BYTES: u64 = 16;

/// The management segment of `domain`, if it exists.
pub fn segment_path(domain: &str) -> Option<PathBuf> {
    let entries = std::fs::read_dir(SHM_DIR).ok()?;
    entries.flatten().map(|e| e.path()).find(|p| {
        p.file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| is_segment_of(domain, n))
    })
}

/// `<domain>_<40 hex digits>_node.<anything>.global_mgmt`: the exact domain, not one that only
/// starts with its name.
fn is_segment_of(domain: &str, name: &str) -> bool {
    let Some(rest) = name.strip_prefix(domain).and_then(|r| r.strip_prefix('_')) else {
        return false;
    };
    let (hash, tail) = rest.split_at(rest.len().min(40));
    hash.len() == 40
        && hash.bytes().all(|b| b.is_ascii_hexdigit())
        && tail.starts_with("_node.")
        && tail.ends_with(".global_mgmt")
}

/// What to do about a segment that keeps the cell out.
pub(crate) fn remedy(path: &std::path::Path) -> String {
    format!(
        "remove it as root (`rm {p}`) and start again; an installed cell prepares it with \
         `jointwatch ipc prepare --user jointwatch`, which the units run",
        p = path.display()
    )
}

/// What keeps this process from using the domain's management segment, if anything: owned by
/// another user without access for this one, or not a segment iceoryx2 made (empty, truncated).
pub fn explain(domain: &str) -> Option<String> {
    let path = segment_path(domain)?;
    let md = std::fs::metadata(&path).ok()?;
    let mode = md.permissions().mode() & 0o777;
    let me = euid();
    let fix = remedy(&path);
    if let Err(e) = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(&path)
    {
        return Some(format!(
            "the domain's management segment {} belongs to uid {} (mode {mode:04o}) and this \
             process (uid {me}) cannot open it ({e}): another local user created it before the \
             cell did; {fix}",
            path.display(),
            md.uid()
        ));
    }
    if md.len() != SEGMENT_BYTES {
        return Some(format!(
            "the domain's management segment {} holds {} bytes, not the {SEGMENT_BYTES} iceoryx2 \
             writes: it was created or truncated by something else (owner uid {}); {fix}",
            path.display(),
            md.len(),
            md.uid()
        ));
    }
    None
}

/// Mode bits that let the group or others write.
const GROUP_OR_OTHER_WRITE: u32 = 0o022;
/// The sticky bit: in a directory others may write, only an entry's owner may remove it.
const STICKY: u32 = 0o1000;

/// This process's effective uid.
pub(crate) fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

fn untrusted(path: &Path, why: String) -> IpcError {
    IpcError::UntrustedRoot {
        path: path.display().to_string(),
        why,
    }
}

fn describe(md: &std::fs::Metadata) -> String {
    format!("owner uid {}, mode {:04o}", md.uid(), md.mode() & 0o7777)
}

/// Refuses an iceoryx2 root that this user cannot trust: the root or its `services` or `nodes`
/// directory owned by another user than this one and root, writable by the group or others,
/// or not a directory; or the directory it sits in (its nearest existing ancestor, when it is
/// not there yet) owned by another user, or writable by others without the sticky bit, so that
/// the root could be replaced. What is not there yet iceoryx2 creates, owner-only.
pub fn check_root(root: &Path) -> Result<(), IpcError> {
    let me = euid();
    let remedy = "give the cell a root of its own (`--iceoryx-root`, or the \
                  JOINTWATCH_ICEORYX_ROOT that /etc/jointwatch/ipc.env sets for an installed \
                  cell), or remove this one as root and start again";
    for dir in [
        root.to_path_buf(),
        root.join("services"),
        root.join("nodes"),
    ] {
        let link = match std::fs::symlink_metadata(&dir) {
            Ok(md) => md,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(untrusted(&dir, format!("cannot be read ({e})"))),
        };
        let md = std::fs::metadata(&dir).unwrap_or_else(|_| link.clone());
        for m in [&link, &md] {
            if m.uid() != me && m.uid() != 0 {
                return Err(untrusted(
                    &dir,
                    format!(
                        "belongs to another user ({}; this process is uid {me}): that user \
                         could delete or forge the cell's service files; {remedy}",
                        describe(m)
                    ),
                ));
            }
        }
        if !md.is_dir() {
            return Err(untrusted(
                &dir,
                format!("is not a directory ({}); {remedy}", describe(&md)),
            ));
        }
        if md.mode() & GROUP_OR_OTHER_WRITE != 0 {
            return Err(untrusted(
                &dir,
                format!(
                    "may be written by other users ({}): they could delete or forge the cell's \
                     service files; `chmod 0750 {}` (iceoryx2 makes it so), or {remedy}",
                    describe(&md),
                    dir.display()
                ),
            ));
        }
    }
    let Some(parent) = root.ancestors().skip(1).find(|a| a.exists()) else {
        return Ok(());
    };
    let md = std::fs::metadata(parent)
        .map_err(|e| untrusted(parent, format!("cannot be read ({e})")))?;
    let replaceable = md.mode() & GROUP_OR_OTHER_WRITE != 0 && md.mode() & STICKY == 0;
    if (md.uid() != me && md.uid() != 0) || replaceable {
        return Err(untrusted(
            parent,
            format!(
                "holds the iceoryx2 root {} and another user could replace it there ({}); \
                 {remedy}",
                root.display(),
                describe(&md)
            ),
        ));
    }
    Ok(())
}

/// Refuses a management segment another user owns (whatever its mode: root could open it, and
/// anyone may have written it), before this process joins the domain.
pub fn check_segment(domain: &str) -> Result<(), IpcError> {
    let Some(path) = segment_path(domain) else {
        return Ok(());
    };
    let Ok(md) = std::fs::symlink_metadata(&path) else {
        return Ok(());
    };
    let me = euid();
    if md.uid() == me {
        return Ok(());
    }
    Err(IpcError::Management {
        domain: domain.to_string(),
        why: format!(
            "the domain's management segment {} belongs to uid {} (mode {:04o}), not to this \
             process (uid {me}): another local user created it before the cell did; {}",
            path.display(),
            md.uid(),
            md.mode() & 0o7777,
            remedy(&path)
        ),
    })
}

/// Makes the domain's management segment owner-only if this process owns it (iceoryx2 makes it
/// readable and writable by everyone).
pub fn make_segment_private(domain: &str) -> Result<(), IpcError> {
    let Some(path) = segment_path(domain) else {
        return Ok(());
    };
    let Ok(md) = std::fs::symlink_metadata(&path) else {
        return Ok(());
    };
    if md.uid() != euid() || md.mode() & 0o077 == 0 || !md.is_file() {
        return Ok(());
    }
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).map_err(|e| {
        IpcError::Management {
            domain: domain.to_string(),
            why: format!("cannot make {} owner-only: {e}", path.display()),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("jw_own_{name}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o750)).unwrap();
        d
    }

    #[test]
    fn a_root_others_may_write_is_refused_and_a_private_one_taken() {
        let d = scratch("root");
        let root = d.join("iceoryx2");
        // Not there yet: iceoryx2 makes it.
        check_root(&root).unwrap();
        std::fs::create_dir(&root).unwrap();
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o750)).unwrap();
        check_root(&root).unwrap();
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = check_root(&root).unwrap_err().to_string();
        assert!(e.contains(&root.display().to_string()), "{e}");
        assert!(
            e.contains("mode 0777") && e.contains("written by other users"),
            "{e}"
        );
        // Its services directory too.
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o750)).unwrap();
        let services = root.join("services");
        std::fs::create_dir(&services).unwrap();
        std::fs::set_permissions(&services, std::fs::Permissions::from_mode(0o772)).unwrap();
        let e = check_root(&root).unwrap_err().to_string();
        assert!(e.contains("services") && e.contains("mode 0772"), "{e}");
        std::fs::set_permissions(&services, std::fs::Permissions::from_mode(0o750)).unwrap();
        // A parent others may write, without the sticky bit, could have the root replaced.
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = check_root(&root).unwrap_err().to_string();
        assert!(e.contains("could replace it"), "{e}");
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o1777)).unwrap();
        check_root(&root).unwrap();
        // A file where the root should be.
        let file = d.join("file");
        std::fs::write(&file, b"x").unwrap();
        let e = check_root(&file).unwrap_err().to_string();
        assert!(e.contains("not a directory"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn segment_names_match_their_domain_only() {
        let h = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";
        assert!(is_segment_of(
            "cell",
            &format!("cell_{h}_node.0_10_0.global_mgmt")
        ));
        assert!(!is_segment_of(
            "cel",
            &format!("cell_{h}_node.0_10_0.global_mgmt")
        ));
        assert!(!is_segment_of(
            "cell",
            &format!("cell_x_{h}_node.0_10_0.global_mgmt")
        ));
        assert!(!is_segment_of(
            "cell",
            &format!("cell_{h}_node.0_10_0.other")
        ));
        assert!(!is_segment_of("cell", "cell_short"));
    }
}
