//! A model file made ready for the hot path: features, scaling and a fixed-size network chosen
//! by the file's dimensions at load time (a file of unsupported dimensions is refused then).

use std::path::Path;

use crate::features::FeatureSpec;
use crate::feed::FeedRow;
use crate::model_file::{ModelFile, ModelFileError};
use crate::nn::Dims;
use crate::nn::fixed::FixedMlp;

use super::window::PoseWindow;

/// Most features any supported network takes.
pub const MAX_FEATURES: usize = 64;

/// The network dimensions the daemon is built for.
pub const SUPPORTED: &str = "6-13-6 (the paper's pose network)";

/// Why a model cannot serve the daemon.
#[derive(Debug, thiserror::Error)]
pub enum ModelLoadError {
    /// The file could not be read or is invalid.
    #[error(transparent)]
    File(#[from] ModelFileError),
    /// Valid, but of dimensions the daemon has no fixed-size network for.
    #[error("model {path} is {}-{}-{}; the daemon runs {SUPPORTED}", dims.inputs, dims.hidden, dims.outputs)]
    Unsupported {
        /// The file.
        path: String,
        /// Its dimensions.
        dims: Dims,
    },
}

enum Network {
    Paper(FixedMlp<6, 13, 6>),
}

/// One inference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inference {
    /// The six outputs (joint 1..6 fault scores).
    pub outputs: [f64; 6],
    /// Estimated offset (deg) where the model gives one, else NaN.
    pub offset_deg: f64,
}

/// A loaded model.
pub struct InferenceModel {
    /// Model name from the file.
    pub name: String,
    /// SHA-256 of the file's bytes.
    pub sha256: [u8; 32],
    features: FeatureSpec,
    gain: [f64; MAX_FEATURES],
    offset: [f64; MAX_FEATURES],
    net: Network,
}

impl InferenceModel {
    /// Reads a model file.
    pub fn load(path: &Path) -> Result<Self, ModelLoadError> {
        let p = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| ModelFileError::Io {
            path: p.clone(),
            source,
        })?;
        let text = String::from_utf8_lossy(&bytes);
        let file = ModelFile::from_json(&text, &p)?;
        Self::new(&file, sha256(&bytes), &p)
    }

    /// Prepares a parsed model; `origin` names it in errors.
    pub fn new(file: &ModelFile, sha256: [u8; 32], origin: &str) -> Result<Self, ModelLoadError> {
        let unsupported = || ModelLoadError::Unsupported {
            path: origin.into(),
            dims: file.dims,
        };
        let net = match (file.dims.inputs, file.dims.hidden, file.dims.outputs) {
            (6, 13, 6) => {
                Network::Paper(FixedMlp::from_mlp(&file.mlp()).map_err(|_| unsupported())?)
            }
            _ => return Err(unsupported()),
        };
        let (g, o) = file.input_scaling.gain_offset();
        let mut gain = [0.0; MAX_FEATURES];
        let mut offset = [0.0; MAX_FEATURES];
        gain[..g.len()].copy_from_slice(&g);
        offset[..o.len()].copy_from_slice(&o);
        Ok(InferenceModel {
            name: file.name.clone(),
            sha256,
            features: file.features.clone(),
            gain,
            offset,
            net,
        })
    }

    /// The feature definition.
    pub fn features(&self) -> &FeatureSpec {
        &self.features
    }

    /// Runs the model on the window; `None` until the window holds what the features need.
    #[inline]
    pub fn infer<const N: usize>(&self, w: &PoseWindow<N>) -> Option<Inference> {
        let m = w.latest()?;
        let row = FeedRow {
            t_s: 0.0,
            pose: m.pose6,
            q: m.joints,
            label: None,
            fault_deg: None,
        };
        match &self.net {
            Network::Paper(net) => {
                let mut x = [0.0; 6];
                self.features.compute(&row, &mut x);
                for i in 0..6 {
                    x[i] = x[i] * self.gain[i] + self.offset[i];
                }
                Some(Inference {
                    outputs: net.forward(&x),
                    offset_deg: f64::NAN,
                })
            }
        }
    }
}

/// SHA-256 of some bytes.
pub fn sha256(bytes: &[u8]) -> [u8; 32] {
    use sha2::Digest;
    let d = sha2::Sha256::digest(bytes);
    let mut out = [0u8; 32];
    out.copy_from_slice(&d);
    out
}
