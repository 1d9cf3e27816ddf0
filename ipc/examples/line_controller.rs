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

use core::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use jointwatch_ipc::heartbeat::{HeartbeatMonitor, Liveness};
use jointwatch_ipc::{DomainConfig, EventKind, RobotName, services, time::monotonic_ns};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let robot = RobotName::new(&args.next().unwrap_or_else(|| "robot1".into()))?;
    let domain = match args.next() {
        Some(d) => DomainConfig::resolve(Some(&d), None)?,
        None => DomainConfig::from_environment()?,
    };

    let node = domain.node::<ipc::Service>("line-controller")?;
    let faults = services::fault(&node, &robot)?;
    let (subscriber, listener) = (faults.subscriber()?, faults.listener()?);
    let status = services::status(&node, &robot)?;
    let (heartbeat_sub, heartbeat_listener) = (status.subscriber()?, status.listener()?);

    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    let fault_guard = waitset.attach_notification(&listener)?;
    let status_guard = waitset.attach_notification(&heartbeat_listener)?;
    let tick = waitset.attach_interval(Duration::from_millis(100))?;
    let mut heartbeats = HeartbeatMonitor::new(monotonic_ns());
    println!(
        "waiting for fault events of robot {robot} on {} (domain {})",
        faults.name(),
        domain.domain
    );

    let mut on_wakeup = |id: WaitSetAttachmentId<ipc::Service>| {
        // Each tick looks at both queues too: a wake-up iceoryx2 never connected (it gives up
        // silently when its one attempt fails) then costs a tick, not an event.
        let ticked = id.has_event_from(&tick);
        if id.has_event_from(&fault_guard) || ticked {
            // Consume the wake-up, then drain every queued event: otherwise the WaitSet wakes
            // at once again.
            let _ = listener.try_wait(|_| {});
            while let Ok(Some(sample)) = subscriber.receive() {
                let e = *sample;
                let kind = e.kind().map_or("unknown", EventKind::name);
                let age_us = monotonic_ns().saturating_sub(e.trigger_publish_time_ns) as f64 / 1e3;
                println!(
                    "event #{} {kind} joint {} offset {:.3} deg (sample {}, {age_us:.0} us after it was published)",
                    e.event_seq, e.joint, e.offset_deg, e.trigger_seq
                );
            }
        }
        if id.has_event_from(&status_guard) || ticked {
            let _ = heartbeat_listener.try_wait(|_| {});
            while let Ok(Some(s)) = heartbeat_sub.receive() {
                if heartbeats.heartbeat(&s, monotonic_ns()) == Some(Liveness::Back) {
                    println!("daemon_back: heartbeats again");
                }
            }
        }
        if ticked && let Some(Liveness::Silent { heard, .. }) = heartbeats.check(monotonic_ns()) {
            // Nothing diagnoses the robot now: a controller would stop the line or alarm here.
            println!(
                "daemon_silent: {}",
                if heard {
                    "no heartbeat for three periods"
                } else {
                    "no heartbeat since start"
                }
            );
        }
        CallbackProgression::Continue
    };
    // `wait_and_process` also returns when any other signal interrupts the wait (SIGCONT after
    // a stop, a debugger): only SIGINT / SIGTERM (a termination request) ends the client.
    while waitset.wait_and_process(&mut on_wakeup)? != WaitSetRunResult::TerminationRequest {}
    Ok(())
}
