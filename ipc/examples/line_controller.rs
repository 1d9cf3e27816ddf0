//! A minimal line-controller client: sleeps until a fault event of one robot arrives and prints
//! it, and says when the daemon falls silent (no heartbeat for three of its periods) and when
//! it is back. Depends only on `jointwatch-ipc` and iceoryx2: copy it into your controller.
//!
//! ```sh
//! cargo run -p jointwatch-ipc --example line_controller -- ROBOT [DOMAIN]
//! ```
//!
//! Without DOMAIN it joins the cell's domain as every jointwatch process does:
//! `JOINTWATCH_DOMAIN` / `JOINTWATCH_ICEORYX_ROOT`, else the installed
//! `/etc/jointwatch/ipc.env`, else the default domain.

use iceoryx2::prelude::*;
use jointwatch_ipc::heartbeat::Liveness;
use jointwatch_ipc::outputs::{Flow, Output, RobotOutputs};
use jointwatch_ipc::{DomainConfig, EventKind, RobotName, services, time::monotonic_ns};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let robot = RobotName::new(&args.next().unwrap_or_else(|| "robot1".into()))?;
    let domain = match args.next() {
        Some(d) => DomainConfig::resolve(Some(&d), None)?,
        None => DomainConfig::from_environment()?,
    };

    let node = domain.node::<ipc::Service>("line-controller")?;
    // The robot's fault events and status heartbeats, with the daemon's silence followed.
    let outputs = RobotOutputs::open(&node, &robot, false)?;
    println!(
        "waiting for fault events of robot {robot} on {} (domain {})",
        services::fault_name(&robot),
        domain.domain
    );
    // Until SIGINT or SIGTERM (any other signal that interrupts the wait is waited through).
    outputs.follow(None, |o| {
        match o {
            Output::Event(e) => {
                let kind = e.kind().map_or("unknown", EventKind::name);
                let age_us = monotonic_ns().saturating_sub(e.trigger_publish_time_ns) as f64 / 1e3;
                println!(
                    "event #{} {kind} joint {} offset {:.3} deg (sample {}, {age_us:.0} us after it was published)",
                    e.event_seq, e.joint, e.offset_deg, e.trigger_seq
                );
            }
            Output::Liveness(Liveness::Back) => println!("daemon_back: heartbeats again"),
            // Nothing diagnoses the robot now: a controller would stop the line or alarm here.
            Output::Liveness(Liveness::Silent { heard, .. }) => println!(
                "daemon_silent: {}",
                if heard {
                    "no heartbeat for three periods"
                } else {
                    "no heartbeat since start"
                }
            ),
            Output::Status(_) | Output::Verdict(_) => {}
        }
        Flow::Continue
    })?;
    Ok(())
}
