//! The trained-model file: JSON with a format version, dimensions, weights, input scaling,
//! feature and class definitions, the kinematic model, how it was trained (trainer, seeds, a
//! hash of the training data) and its metrics. Weights round-trip bit for bit.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::features::{CLASS_NAMES, FeatureSpec};
use crate::score::Evaluation;
use jointwatch_feed::FeedRow;
use jointwatch_nn::train::{TrainOptions, TrainOutcome};
use jointwatch_nn::{Dims, MinMax, Mlp};

/// The `format` field of every model file.
pub(crate) const FORMAT: &str = "jointwatch-model";
/// The format version this build reads and writes.
pub(crate) const VERSION: u32 = 1;

/// Weights by layer; every row ends with the unit's bias.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Weights {
    /// H rows of I weights and a bias.
    pub hidden: Vec<Vec<f64>>,
    /// O rows of H weights and a bias.
    pub output: Vec<Vec<f64>>,
}

/// How the model was trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Training {
    /// Trainer settings.
    pub options: TrainOptions,
    /// Seed of the kept initial weights (and of the per-sample order for `gd`).
    pub seed: u64,
    /// Every initialisation tried: (seed, best validation MSE); the lowest was kept.
    pub initialisations: Vec<(u64, f64)>,
    /// Seed of the 70/15/15 split.
    pub split_seed: u64,
    /// Where the training data came from.
    pub data_source: String,
    /// SHA-256 of the training data file's bytes.
    pub data_sha256: String,
    /// Rows of the training data file.
    pub data_rows: usize,
    /// Epochs and stop reason (no wall time: the same seed gives the same file).
    pub outcome: TrainOutcomeRecord,
}

/// The serialisable part of a [`TrainOutcome`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainOutcomeRecord {
    /// Epoch of the kept weights.
    pub best_epoch: usize,
    /// Epochs run.
    pub epochs: usize,
    /// Why training stopped.
    pub stop: jointwatch_nn::StopReason,
    /// Training MSE of the kept weights.
    pub train_mse: f64,
    /// Validation MSE of the kept weights.
    pub val_mse: f64,
}

impl From<&TrainOutcome> for TrainOutcomeRecord {
    fn from(o: &TrainOutcome) -> Self {
        TrainOutcomeRecord {
            best_epoch: o.best_epoch,
            epochs: o.epochs,
            stop: o.stop,
            train_mse: o.train_mse,
            val_mse: o.val_mse,
        }
    }
}

/// A trained model as stored on disk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// Always `FORMAT`.
    pub format: String,
    /// Format version, `VERSION`.
    pub version: u32,
    /// A name for logs and status messages.
    pub name: String,
    /// Network dimensions.
    pub dims: Dims,
    pub weights: Weights,
    /// Input scaling fitted on the training rows.
    pub input_scaling: MinMax,
    /// What the inputs are.
    pub features: FeatureSpec,
    /// Class names in label order; outputs are classes 1.. (class 0 is "all outputs low").
    pub classes: Vec<String>,
    /// Kinematic model the features assume.
    pub kin_model: String,
    /// How it was trained.
    pub training: Training,
    /// Metrics by data part (`train`, `val`, `test`).
    pub metrics: BTreeMap<String, Evaluation>,
}

/// Why a model file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    /// Reading or writing failed.
    #[error("model file {path}: {source}")]
    Io {
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Not valid JSON for a model.
    #[error("model file {path}: {message}")]
    Parse {
        path: String,
        /// Parser message with line and column.
        message: String,
    },
    /// Valid JSON that contradicts itself or this build.
    #[error("model file {path}: {message}")]
    Invalid {
        path: String,
        /// What is wrong.
        message: String,
    },
}

/// Lower-case hex SHA-256 of some bytes.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Lower-case hex SHA-256 of a file's bytes, read in pieces (any size, constant memory).
pub fn sha256_file_hex(path: &std::path::Path) -> std::io::Result<String> {
    use sha2::Digest;
    use std::io::Read;
    let mut f = std::fs::File::open(path)?;
    let mut h = sha2::Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

impl ModelFile {
    /// Packs a trained network with everything needed to use it.
    pub fn new(
        name: &str,
        net: &Mlp,
        scaling: MinMax,
        features: FeatureSpec,
        kin_model: &str,
        training: Training,
    ) -> Self {
        let d = net.dims;
        let rows = |flat: &[f64], width: usize| flat.chunks(width).map(<[f64]>::to_vec).collect();
        ModelFile {
            format: FORMAT.into(),
            version: VERSION,
            name: name.into(),
            dims: d,
            weights: Weights {
                hidden: rows(net.hidden_layer(), d.inputs + 1),
                output: rows(net.output_layer(), d.hidden + 1),
            },
            input_scaling: scaling,
            features,
            classes: CLASS_NAMES.iter().map(|s| s.to_string()).collect(),
            kin_model: kin_model.into(),
            training,
            metrics: BTreeMap::new(),
        }
    }

    /// The network in trainer form.
    pub fn mlp(&self) -> Mlp {
        let params = self
            .weights
            .hidden
            .iter()
            .chain(&self.weights.output)
            .flatten()
            .copied()
            .collect();
        Mlp {
            dims: self.dims,
            params,
        }
    }

    /// Checks that the parts agree with each other and with this build.
    // Long (87 lines): the file's checks in order, each a few lines with its own message: format,
    // version, weight shapes, features, classes, finite values, scaling, kinematics
    pub fn validate(&self, path: &str) -> Result<(), ModelFileError> {
        let bad = |message: String| {
            Err(ModelFileError::Invalid {
                path: path.into(),
                message,
            })
        };
        if self.format != FORMAT {
            return bad(format!("format is '{}', expected '{FORMAT}'", self.format));
        }
        if self.version != VERSION {
            return bad(format!(
                "format version {} is not supported (this build reads {VERSION})",
                self.version
            ));
        }
        let d = self.dims;
        if self.weights.hidden.len() != d.hidden
            || self.weights.hidden.iter().any(|r| r.len() != d.inputs + 1)
        {
            return bad(format!(
                "weights.hidden must be {} rows of {} numbers (dims {}-{}-{})",
                d.hidden,
                d.inputs + 1,
                d.inputs,
                d.hidden,
                d.outputs
            ));
        }
        if self.weights.output.len() != d.outputs
            || self.weights.output.iter().any(|r| r.len() != d.hidden + 1)
        {
            return bad(format!(
                "weights.output must be {} rows of {} numbers",
                d.outputs,
                d.hidden + 1
            ));
        }
        if self.features.dim() != d.inputs
            || self.input_scaling.min.len() != d.inputs
            || self.input_scaling.max.len() != d.inputs
        {
            return bad(format!(
                "features ({}) and input_scaling must both have {} inputs",
                self.features.dim(),
                d.inputs
            ));
        }
        if self.classes.len() != d.outputs + 1 {
            return bad(format!(
                "{} classes need {} outputs, dims say {}",
                self.classes.len(),
                self.classes.len() - 1,
                d.outputs
            ));
        }
        let all = self
            .weights
            .hidden
            .iter()
            .chain(&self.weights.output)
            .flatten()
            .chain(&self.input_scaling.min)
            .chain(&self.input_scaling.max);
        if all.into_iter().any(|v| !v.is_finite()) {
            return bad("weights and scaling must be finite numbers".into());
        }
        if let Some(i) = self.input_scaling.degenerate_input() {
            return bad(format!(
                "input_scaling of input {i} has min {} and max {}: min must be below max (the input would be ignored)",
                self.input_scaling.min[i], self.input_scaling.max[i]
            ));
        }
        self.features
            .validate()
            .map_err(|message| ModelFileError::Invalid {
                path: path.into(),
                message,
            })?;
        jointwatch_kin::RobotModel::resolve(&self.kin_model).map_err(|e| {
            ModelFileError::Invalid {
                path: path.into(),
                message: e.to_string(),
            }
        })?;
        Ok(())
    }

    /// Reads and validates a model file.
    pub fn load(path: &Path) -> Result<Self, ModelFileError> {
        let p = path.display().to_string();
        let text = jointwatch_util::files::read_text_bounded(path).map_err(|source| {
            ModelFileError::Io {
                path: p.clone(),
                source,
            }
        })?;
        Self::from_json(&text, &p)
    }

    /// Parses and validates model JSON; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &str) -> Result<Self, ModelFileError> {
        let m: ModelFile = serde_json::from_str(text).map_err(|e| ModelFileError::Parse {
            path: origin.into(),
            message: e.to_string(),
        })?;
        m.validate(origin)?;
        Ok(m)
    }

    /// The model as pretty JSON.
    pub(crate) fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a model always serialises")
    }

    /// Writes the model file.
    pub fn save(&self, path: &Path) -> Result<(), ModelFileError> {
        std::fs::write(path, self.to_json() + "\n").map_err(|source| ModelFileError::Io {
            path: path.display().to_string(),
            source,
        })
    }

    /// Scaled features of one row (the network's input).
    pub fn inputs(&self, row: &FeedRow, out: &mut [f64]) {
        self.features.compute(row, out);
        self.input_scaling.apply(out);
    }

    /// The network's outputs for one row.
    pub fn predict(&self, net: &Mlp, row: &FeedRow) -> Vec<f64> {
        let mut x = vec![0.0; self.dims.inputs];
        self.inputs(row, &mut x);
        net.forward(&x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trained model: the paper network shipped in the binary.
    fn small_model() -> ModelFile {
        ModelFile::from_json(crate::registry::BUILTIN_PAPER_MODEL, "builtin:paper").unwrap()
    }

    #[test]
    fn weights_round_trip_bit_for_bit() {
        let m = small_model();
        let json = m.to_json();
        let back = ModelFile::from_json(&json, "mem").unwrap();
        let bits = |m: &ModelFile| {
            m.mlp()
                .params
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&m), bits(&back));
        assert_eq!(back.to_json(), json);
    }

    #[test]
    fn inconsistent_files_are_refused_with_the_reason() {
        let m = small_model();
        let mut wrong = m.clone();
        wrong.dims.hidden = 4;
        let e = ModelFile::from_json(&wrong.to_json(), "x.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.json") && e.contains("weights.hidden"), "{e}");
        let mut v = m.clone();
        v.version = 99;
        assert!(
            ModelFile::from_json(&v.to_json(), "x")
                .unwrap_err()
                .to_string()
                .contains("version 99")
        );
        let e = ModelFile::from_json("{\"format\": 1}", "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 1"), "{e}");
    }
}
