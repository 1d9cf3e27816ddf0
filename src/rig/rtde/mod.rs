//! Universal Robots' Real-Time Data Exchange (RTDE, TCP port 30004, protocol version 2): the
//! wire format ([`packet`]), the client the live producer reads the controller's joints with
//! ([`client`]), and the emulated controller's server ([`server`]). Written here against UR's
//! published RTDE guide (no Rust crate implements it) and checked against `ur_rtde`.

pub mod client;
pub mod packet;
pub mod server;

pub use client::{MissingSignal, RtdeClient, RtdeCounts, RtdeError, SignalDecoder, SignalRequest};
pub use packet::ControllerState;
pub use server::{ControllerFaults, RtdeServer};
