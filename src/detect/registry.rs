//! The models a robot can be given: the networks shipped inside the binary (`builtin:residual`,
//! the default, and `builtin:paper`) and model files on disk, loaded into the engine's form.
//! The daemon, `diagnose`, the studies and the benchmarks all name models this way.

use std::path::Path;

use crate::engine::model::sha256;
use crate::engine::{InferenceModel, ModelLoadError};
use crate::model_file::ModelFile;

/// The paper's pose network shipped inside the binary (`builtin:paper`), trained by
/// `jointwatch train`; see `models/README.md` for the commands. It knows the paper's trajectory
/// only.
pub const BUILTIN_PAPER_MODEL: &str = include_str!("../../models/paper-emulated-250hz.json");

/// The residual-window network shipped inside the binary (`builtin:residual`, the default): any
/// trajectory; see `models/README.md`.
pub const BUILTIN_RESIDUAL_MODEL: &str = include_str!("../../models/residual-w50.json");

/// The model a robot gets when none is named.
pub const DEFAULT_MODEL: &str = "builtin:residual";

/// Loads a robot's model: a path, `builtin:residual` or `builtin:paper`.
pub fn load_model(spec: &str) -> Result<InferenceModel, ModelLoadError> {
    let builtin = match spec {
        "builtin:paper" => Some(BUILTIN_PAPER_MODEL),
        "builtin:residual" => Some(BUILTIN_RESIDUAL_MODEL),
        _ => None,
    };
    if let Some(text) = builtin {
        let file = ModelFile::from_json(text, spec)?;
        return InferenceModel::new(&file, sha256(text.as_bytes()), spec);
    }
    InferenceModel::load(Path::new(spec))
}
