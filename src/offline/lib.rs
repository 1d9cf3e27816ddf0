//! The offline side: the paper's fault database and emulated datasets, the trainers, the
//! KPCA comparison, the paper's tables, the online-detection studies, `diagnose` (the daemon's
//! pipeline over a recording) and the plots of their reports.
//!
//! Uses every layer below it (`detect`, `rig`, `feed`, `kin`, `nn`, `util`); the daemon does not
//! see it.

pub mod dataset;
pub mod diagnose;
pub mod emulated_dataset;
pub mod kin_csv;
pub mod kpca;
pub mod loaded_feed;
pub mod paper;
pub(crate) mod plot;
pub mod study;
pub mod train;
