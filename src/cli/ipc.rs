//! `jointwatch ipc prepare`: makes the domain's shared-memory management segment the cell's own
//! before its processes start (run as root by the units' `ExecStartPre=+`).

use std::ffi::CString;
use std::os::unix::process::CommandExt;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

#[derive(Debug, Subcommand)]
pub enum IpcCommand {
    /// Make the domain's management segment (/dev/shm/<domain>_..._node.<version>.global_mgmt)
    /// the cell's own: removed if another local user created it first (which stops every
    /// process of the cell from starting), created by the service user, mode 0600. Run as root
    /// (or as the service user, which can only create and protect it) before the cell starts.
    Prepare(PrepareArgs),
}

#[derive(Debug, Args)]
pub struct PrepareArgs {
    #[command(flatten)]
    ipc: super::IpcArgs,
    /// The user the cell's processes run as.
    #[arg(long, default_value = "jointwatch")]
    user: String,
}

pub fn run(c: IpcCommand) -> Result<ExitCode> {
    let IpcCommand::Prepare(a) = c;
    let (uid, gid) = user_ids(&a.user)?;
    let domain = a.ipc.domain()?;
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    if me == uid {
        let path = jointwatch_ipc::management::make_private(&domain)?;
        println!(
            "domain {}: {} belongs to {} (uid {uid}), mode 0600",
            domain.domain,
            path.display(),
            a.user
        );
        return Ok(ExitCode::SUCCESS);
    }
    if me != 0 {
        bail!(
            "ipc prepare: run as root or as {} (this is uid {me})",
            a.user
        );
    }
    if let Some(r) = jointwatch_ipc::management::remove_foreign(&domain, uid)? {
        tracing::warn!("removed a management segment the cell did not make: {r}");
    }
    // The segment (and the root's node directories) must be the service user's: the rest is
    // done as that user.
    let status = std::process::Command::new(std::env::current_exe()?)
        .args([
            "ipc",
            "prepare",
            "--user",
            &a.user,
            "--domain",
            &domain.domain,
        ])
        .args(
            domain
                .root_path
                .as_deref()
                .map(|r| ["--iceoryx-root", r])
                .into_iter()
                .flatten(),
        )
        .uid(uid)
        .gid(gid)
        .status()
        .context("running ipc prepare as the service user")?;
    if !status.success() {
        bail!("ipc prepare as {} failed ({status})", a.user);
    }
    Ok(ExitCode::SUCCESS)
}

/// The uid and primary gid of a user name.
fn user_ids(name: &str) -> Result<(u32, u32)> {
    let c = CString::new(name).context("a user name has no NUL byte")?;
    // SAFETY: getpwnam reads a NUL-terminated name and returns a pointer into static storage
    // (or null), read at once before any other call could overwrite it.
    let pw = unsafe { libc::getpwnam(c.as_ptr()) };
    if pw.is_null() {
        bail!("--user {name}: no such user");
    }
    // SAFETY: pw is non-null and points to a valid passwd record.
    let (uid, gid) = unsafe { ((*pw).pw_uid, (*pw).pw_gid) };
    Ok((uid, gid))
}
