//! The bottom layer: small tools every other layer may use and that know nothing of robots.
//! Bounded file reads with named errors, the line-numbered CSV table reader, the offline work
//! pool, the CPU feature check, child processes killed on drop, addresses with default ports,
//! the fixed-capacity ring of the data path, numbers as a command line writes them, and
//! enumerations named alike everywhere.

pub mod child;
pub mod cpu;
pub mod files;
pub mod named;
pub mod net;
pub mod numbers;
pub mod output;
pub mod parallel;
pub mod ring;
pub mod table;
