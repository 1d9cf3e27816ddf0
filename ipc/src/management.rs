//! The domain's management segment: the one file iceoryx2 keeps per domain in `/dev/shm`
//! (`<domain>_<hash>_node.<version>.global_mgmt`, a node counter) that every node opens when it
//! is created. iceoryx2 creates it readable and writable by everyone; a local user who creates
//! that name first, or truncates it, stops every process of the cell from starting. This module
//! finds it, says what is wrong with it, and prepares it for a deployment: owned by the service
//! user, mode 0600.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::PathBuf;

use crate::domain::{DomainConfig, IpcError};

/// Where POSIX shared memory lives.
const SHM_DIR: &str = "/dev/shm";
/// The segment's size when iceoryx2 0.10 made it (header and counter).
const SEGMENT_BYTES: u64 = 16;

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
    let me = crate::ownership::euid();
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

fn settings_error(domain: &DomainConfig, what: &str, e: std::io::Error) -> IpcError {
    IpcError::Settings {
        source_name: format!("management segment of domain '{}'", domain.domain),
        message: format!("{what}: {e}"),
    }
}

/// Removes the domain's management segment if it is not the cell's: owned by a user other than
/// `uid` and root, or not the size iceoryx2 makes it. Returns what was removed and why. Run as
/// root before the cell's processes start (no process may be using a segment that is removed).
pub fn remove_foreign(domain: &DomainConfig, uid: u32) -> Result<Option<String>, IpcError> {
    let Some(path) = segment_path(&domain.domain) else {
        return Ok(None);
    };
    let md = std::fs::metadata(&path).map_err(|e| settings_error(domain, "cannot read it", e))?;
    let why = if md.uid() != uid && md.uid() != 0 {
        format!("owned by uid {}", md.uid())
    } else if md.len() != SEGMENT_BYTES {
        format!("{} bytes long", md.len())
    } else if md.uid() == 0 && uid != 0 {
        // Made by a process run as root: the cell's user could not open it once private.
        "owned by root".to_string()
    } else {
        return Ok(None);
    };
    std::fs::remove_file(&path).map_err(|e| settings_error(domain, "cannot remove it", e))?;
    Ok(Some(format!("{} ({why})", path.display())))
}

/// Creates the domain's management segment if missing (by creating a node) and makes it
/// private to this process's user: mode 0600. Run as the cell's user.
pub fn make_private(domain: &DomainConfig) -> Result<PathBuf, IpcError> {
    // Creating a node creates the segment, which outlives the node.
    drop(domain.node::<iceoryx2::service::ipc::Service>("jointwatch-prepare")?);
    let path = segment_path(&domain.domain).ok_or_else(|| IpcError::Settings {
        source_name: format!("domain '{}'", domain.domain),
        message: format!("iceoryx2 made no management segment in {SHM_DIR}"),
    })?;
    // (Creating the node made it owner-only already; a segment made before is made so here.)
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))
        .map_err(|e| settings_error(domain, "cannot make it private", e))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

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
