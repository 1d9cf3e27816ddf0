//! The domain's management segment: the one file iceoryx2 keeps per domain in `/dev/shm`
//! (`<domain>_<hash>_node.<version>.global_mgmt`, a node counter) that every node opens when it
//! is created. iceoryx2 creates it readable and writable by everyone; a local user who creates
//! that name first, or truncates it, stops every process of the cell from starting. This module
//! prepares it for a deployment: owned by the service user, mode 0600 (finding it and saying
//! what is wrong with it is [`crate::ownership`]'s).

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::PathBuf;

use crate::domain::DomainConfig;
use crate::error::IpcError;
use crate::ownership::{SEGMENT_BYTES, SHM_DIR, segment_path};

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
