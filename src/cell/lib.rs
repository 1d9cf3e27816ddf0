//! A private cell of `jointwatch` processes, as the demo, the benches and the tests start
//! them: one iceoryx2 domain of its own, removed with the cell; child processes that are
//! stopped when dropped, whose standard output is a typed JSON summary or a stream of lines;
//! readiness read off the services' port counts (a daemon's subscriber and listener, a
//! watcher's subscriber), never a sleep; and emulators that serve the rig's protocols.

mod child;
pub mod demo;
mod domain;
mod error;
pub mod ready;
mod serving;

pub use child::{CellChild, parse_summary};
pub use domain::Cell;
pub use error::CellError;
pub use serving::free_loopback;
