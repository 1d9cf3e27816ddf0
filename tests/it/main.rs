//! The one integration-test binary: each module covers one capability, end to end.

mod arm;
mod bench;
mod cli;
mod decoders;
mod deploy;
mod faults;
mod history;
mod kin_reference;
mod layering;
mod live;
mod mqtt;
mod pipeline;
mod record;
mod residual;
mod shipped_model;
mod support;
mod third_party;
mod tunnel;
