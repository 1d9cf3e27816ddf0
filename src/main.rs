//! The `jointwatch` command: one binary, one subcommand per job.

mod cli;

fn main() -> std::process::ExitCode {
    cli::run()
}
