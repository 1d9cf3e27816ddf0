//! Which signals end a jointwatch process: only a termination request, SIGINT or SIGTERM (what
//! `systemctl stop`, Ctrl-C and `kill` send). Any other signal that reaches a waiting process
//! (SIGCONT after a stop or a debugger's attach, SIGWINCH, SIGCHLD) only cuts the wait short:
//! iceoryx2 reports that as an interrupt, and a process that took it for a request to end
//! would leave a robot unmonitored with exit code 0, which systemd's `Restart=on-failure` does
//! not restart.

use core::time::Duration;

use iceoryx2::node::{Node, NodeWaitFailure};
use iceoryx2::service::Service;

/// Sleeps `cycle` (cut short by any signal); `false` when a termination was requested, before
/// or during the sleep.
pub fn sleep_unless_terminated<S: Service>(node: &Node<S>, cycle: Duration) -> bool {
    match node.wait(cycle) {
        Ok(()) => true,
        Err(NodeWaitFailure::TerminationRequest) => false,
        // Woken by a signal: if it was SIGINT or SIGTERM, the handler has noted it and the
        // next look (no sleep) says so; any other signal goes on.
        Err(NodeWaitFailure::Interrupt) => !matches!(
            node.wait(Duration::ZERO),
            Err(NodeWaitFailure::TerminationRequest)
        ),
    }
}

/// Whether a termination (SIGINT, SIGTERM) was requested, without sleeping.
pub fn termination_requested<S: Service>(node: &Node<S>) -> bool {
    !sleep_unless_terminated(node, Duration::ZERO)
}
