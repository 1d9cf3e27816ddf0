//! The sources of pose samples: the emulated cell ([`emulator`]), the sensors of the paper's
//! rig and their protocols ([`sensors`]), and the producer that publishes a source's samples
//! to the daemon over shared memory ([`producer`]).
//!
//! Uses `kin`, `feed` and `util`; the detection layer does not see it.

pub mod emulator;
pub mod live;
pub mod natnet;
pub mod producer;
pub mod rtde;
pub mod sensors;
pub mod served;
pub mod serving;
pub mod source;
mod summary_text;
