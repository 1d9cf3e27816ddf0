//! The `jointwatch` command: one binary, one subcommand per job.

// The flags' doc comments are their `--help` text, written for a terminal: `HOST[:PORT]` and
// `<robot>` there are usage, not links or HTML, so rustdoc is not to read them as such.
#![allow(
    rustdoc::broken_intra_doc_links,
    rustdoc::invalid_html_tags,
    rustdoc::bare_urls
)]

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
