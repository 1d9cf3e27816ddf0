//! OptiTrack NatNet (Motive's streaming protocol): the wire format ([`packet`]), the client
//! the live producer reads a rigid body with ([`client`]), the emulated side's encoders
//! ([`encode`]), the axes and units of Motive's
//! frame against the cell's ([`axes`]), and the emulated Motive's server ([`server`]).

pub mod axes;
pub mod client;
pub mod encode;
pub mod packet;
pub mod server;

pub use packet::{BodyFrame, FrameError, ServerInfo, Version};
