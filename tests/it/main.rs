//! The one integration-test binary: each module covers one capability, end to end.

mod kin_reference;
mod support;
