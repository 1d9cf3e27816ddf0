//! A minimal line-controller client: sleeps until a fault event of one robot arrives and prints
//! it. Depends only on `jointwatch-ipc` and iceoryx2: copy it into your controller.
//!
//! ```sh
//! cargo run -p jointwatch-ipc --example line_controller -- ROBOT [DOMAIN]
//! ```

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use jointwatch_ipc::{DomainConfig, EventKind, RobotName, services, time::monotonic_ns};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let robot = RobotName::new(&args.next().unwrap_or_else(|| "robot1".into()))?;
    let domain = DomainConfig::new(&args.next().unwrap_or_else(|| "jointwatch".into()));

    let node = domain.node::<ipc::Service>("line-controller")?;
    let faults = services::fault(&node, &robot)?;
    let subscriber = faults.subscriber()?;
    let listener = faults.listener()?;

    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    let guard = waitset.attach_notification(&listener)?;
    println!(
        "waiting for fault events of robot {robot} on {}",
        faults.name()
    );

    let on_wakeup = |id: WaitSetAttachmentId<ipc::Service>| {
        if id.has_event_from(&guard) {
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
        CallbackProgression::Continue
    };
    // `wait_and_process` also returns when any other signal interrupts the wait (SIGCONT after
    // a stop, a debugger): only SIGINT / SIGTERM (a termination request) ends the client.
    let mut on_wakeup = on_wakeup;
    while waitset.wait_and_process(&mut on_wakeup)? != WaitSetRunResult::TerminationRequest {}
    Ok(())
}
