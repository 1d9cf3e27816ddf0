//! Readiness read off a robot's services: how many subscribers and listeners their ports have
//! now, polled until they reach what a step needs (a daemon that hears a producer from its first
//! sample, a watcher that sees the first event).

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use jointwatch_ipc::services::{self, Channel};
use jointwatch_ipc::{DomainConfig, FaultEvent, PoseSample, RobotName};

use crate::CellError;

/// The node that reads the port counts.
const NODE: &str = "jointwatch-cell-readiness";

/// How often the counts are read while waiting.
const POLL: Duration = Duration::from_millis(5);

type Pose = Channel<ipc::Service, PoseSample>;
type Fault = Channel<ipc::Service, FaultEvent>;

fn robot_name(robot: &str) -> Result<RobotName, CellError> {
    RobotName::new(robot).map_err(|e| CellError::child("readiness", e))
}

/// Reads `robot`'s pose and fault services until `ready` holds of them, or `timeout` passes.
pub fn wait_for_ports(
    domain: &DomainConfig,
    robot: &str,
    what: &str,
    timeout: Duration,
    ready: impl Fn(&Pose, &Fault) -> bool,
) -> Result<(), CellError> {
    let name = robot_name(robot)?;
    let node = domain.node::<ipc::Service>(NODE)?;
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if let (Ok(pose), Ok(fault)) = (services::pose(&node, &name), services::fault(&node, &name))
            && ready(&pose, &fault)
        {
            return Ok(());
        }
        std::thread::sleep(POLL);
    }
    Err(CellError::NotReady {
        what: what.into(),
        robot: robot.into(),
        seconds: timeout.as_secs(),
    })
}

/// Waits until the daemon serves `robot`: its pose service has a subscriber and a listener,
/// so that a producer started now is heard from its first sample.
pub fn daemon_serves(
    domain: &DomainConfig,
    robot: &str,
    timeout: Duration,
) -> Result<(), CellError> {
    wait_for_ports(
        domain,
        robot,
        "the daemon's pose subscriber",
        timeout,
        |pose, _| {
            pose.data.dynamic_config().number_of_subscribers() >= 1
                && pose.wakeup.dynamic_config().number_of_listeners() >= 1
        },
    )
}

/// Processes subscribed to `robot`'s fault events now (0 while nobody has opened them).
pub fn fault_subscribers(domain: &DomainConfig, robot: &str) -> Result<usize, CellError> {
    let node = domain.node::<ipc::Service>(NODE)?;
    Ok(services::fault(&node, &robot_name(robot)?)
        .map(|f| f.data.dynamic_config().number_of_subscribers())
        .unwrap_or(0))
}

/// Waits until `robot`'s fault events have more than `before` subscribers: a consumer that
/// starts now (events keep no history) sees the first.
pub fn fault_subscribed(
    domain: &DomainConfig,
    robot: &str,
    before: usize,
    timeout: Duration,
) -> Result<(), CellError> {
    wait_for_ports(
        domain,
        robot,
        "a new fault subscriber",
        timeout,
        |_, fault| fault.data.dynamic_config().number_of_subscribers() > before,
    )
}

/// Waits until `robot`'s verdicts have `n` subscribers.
pub fn verdict_subscribers(
    domain: &DomainConfig,
    robot: &str,
    n: usize,
    timeout: Duration,
) -> Result<(), CellError> {
    let node = domain.node::<ipc::Service>(NODE)?;
    let channel = services::verdict(&node, &robot_name(robot)?)?;
    let end = Instant::now() + timeout;
    while channel.data.dynamic_config().number_of_subscribers() < n {
        if Instant::now() >= end {
            return Err(CellError::NotReady {
                what: format!("{n} verdict subscribers"),
                robot: robot.into(),
                seconds: timeout.as_secs(),
            });
        }
        std::thread::sleep(POLL);
    }
    Ok(())
}
