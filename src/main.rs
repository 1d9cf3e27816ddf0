//! The `jointwatch` command: one binary, one subcommand per job.

mod cli;

fn main() -> std::process::ExitCode {
    // Like other Unix tools: a closed pipe (`jointwatch diagnose f.csv | head`) ends the
    // process quietly instead of a panic on the next print.
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    cli::run()
}
