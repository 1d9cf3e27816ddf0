//! A model file made ready for the hot path: features, scaling and a fixed-size network chosen
//! by the file's dimensions at load time (a file of unsupported dimensions is refused then).

use std::path::Path;

use crate::class::{Class, JointId};
use crate::features::FeatureSpec;
use crate::model_file::{ModelFile, ModelFileError};
use jointwatch_feed::FeedRow;
use jointwatch_nn::Dims;
use jointwatch_nn::fixed::FixedMlp;

use super::residual_state::{ResidualSetupError, ResidualState};
use super::sample::Measurement;

/// Most features any supported network takes.
pub(crate) const MAX_FEATURES: usize = 64;

/// The network dimensions the daemon is built for.
pub const SUPPORTED: &str =
    "6-13-6 on pose features (the paper's network) and 7-13-6 on residual-window features";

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
    /// The paper's pose network.
    Pose(FixedMlp<6, 13, 6>),
    /// The residual-window network.
    Residual(FixedMlp<7, 13, 6>),
}

/// One inference: the features, the reference decision, and the network's outputs once they
/// are asked for ([`InferenceModel::outputs`]). The network runs only when something needs
/// it: with the gated detector a window the GLRT calls healthy is decided without it, and its
/// outputs are then computed only if an event reports them (the same bits either way).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inference {
    /// The network's scaled input (the pose network uses the first six).
    pub input: [f64; 7],
    /// The six outputs (joint 1..6 fault scores), once the network has run.
    pub outputs: Option<[f64; 6]>,
    /// Estimated offset (deg) of each joint where the model gives one, else NaN.
    pub offsets_deg: [f64; 6],
    /// The reference GLRT's decision, `None` for models without one.
    pub reference: Option<Class>,
    /// This sample's own projections (residual models; zero otherwise).
    pub sample: crate::residual::Projection,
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
        let bytes =
            jointwatch_util::files::read_bounded(path).map_err(|source| ModelFileError::Io {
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
        let mlp = file.mlp();
        let net = match (
            &file.features,
            file.dims.inputs,
            file.dims.hidden,
            file.dims.outputs,
        ) {
            (FeatureSpec::PoseEuler { .. }, 6, 13, 6) => {
                Network::Pose(FixedMlp::from_mlp(&mlp).map_err(|_| unsupported())?)
            }
            (FeatureSpec::ResidualWindow { .. }, 7, 13, 6) => {
                Network::Residual(FixedMlp::from_mlp(&mlp).map_err(|_| unsupported())?)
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

    /// Per-robot state the features need (the residual window), built against a baseline.
    pub(crate) fn new_state(
        &self,
        baseline: Option<&crate::baseline::Baseline>,
    ) -> Result<Option<ResidualState>, ResidualSetupError> {
        match &self.features {
            FeatureSpec::ResidualWindow {
                window,
                kin_model,
                noise,
                ..
            } => Ok(Some(ResidualState::new(
                kin_model, *window, noise, baseline,
            )?)),
            FeatureSpec::PoseEuler { .. } => Ok(None),
        }
    }

    /// Runs the model on the newest measurement (after `state`, for residual models, has
    /// taken it in); `None` until the residual window is full.
    #[inline]
    pub(crate) fn infer(
        &self,
        m: &Measurement,
        state: Option<&mut ResidualState>,
    ) -> Option<Inference> {
        match (&self.net, &self.features, state) {
            (Network::Residual(_), FeatureSpec::ResidualWindow { threshold, .. }, Some(st)) => {
                let (sample, window) = st.push(m)?;
                let scores = window?.scores();
                let mut x = residual_features_of_z(&scores.z, *threshold);
                for i in 0..7 {
                    x[i] = x[i] * self.gain[i] + self.offset[i];
                }
                let (best, t) = crate::residual::best_of(&scores.z);
                let reference = match JointId::from_index(best) {
                    Some(j) if t > *threshold => Class::Joint(j),
                    _ => Class::Healthy,
                };
                Some(Inference {
                    input: x,
                    outputs: None,
                    offsets_deg: scores.offsets,
                    reference: Some(reference),
                    sample,
                })
            }
            (Network::Pose(_), spec, _) => {
                let row = FeedRow {
                    t_s: 0.0,
                    pose: m.pose6(),
                    q: m.joints,
                    joints_t_s: None,
                    label: None,
                    fault_deg: None,
                    signals: jointwatch_feed::ControllerSignals::NONE,
                };
                let mut x = [0.0; 7];
                spec.compute(&row, &mut x[..6]);
                for i in 0..6 {
                    x[i] = x[i] * self.gain[i] + self.offset[i];
                }
                Some(Inference {
                    input: x,
                    outputs: None,
                    offsets_deg: [f64::NAN; 6],
                    reference: None,
                    sample: crate::residual::Projection::default(),
                })
            }
            _ => None,
        }
    }

    /// The network on the sequential test's statistics (residual models): the features of
    /// [`residual_features_of_z`] from the GLRT scores `z_j = s_j / sqrt(i_j)` of the samples
    /// since the onset the test found (`run`, their projections summed), in units of the
    /// sequential threshold (`h` nats: `z^2 / 2 > h` is evidence past it), scaled as the
    /// network was trained. Its scaled input and its six outputs; `None` for pose models.
    #[inline]
    pub(crate) fn on_sequential_run(
        &self,
        run: &crate::residual::Projection,
        h: f64,
    ) -> Option<([f64; 7], [f64; 6])> {
        let Network::Residual(net) = &self.net else {
            return None;
        };
        let mut x = residual_features_of_z(&run.z(), 2.0 * h);
        for i in 0..7 {
            x[i] = x[i] * self.gain[i] + self.offset[i];
        }
        Some((x, net.forward(&x)))
    }

    /// The network's outputs for an inference, run now unless they already were.
    #[inline]
    pub fn outputs(&self, inf: &mut Inference) -> [f64; 6] {
        if let Some(y) = inf.outputs {
            return y;
        }
        let y = match &self.net {
            Network::Residual(net) => net.forward(&inf.input),
            Network::Pose(net) => net.forward(&std::array::from_fn(|i| inf.input[i])),
        };
        inf.outputs = Some(y);
        y
    }
}

/// How sharply [`residual_features`] separates a joint from the strongest one: a joint whose
/// score is 5% below the strongest gets `exp(-1)`. A whole number, so that the features are
/// a ratio to a power (see there).
pub(crate) const SHARPNESS: i32 = 20;

/// The residual-window features of a window's summed projection. With `a_j = ln(1 + |z_j| /
/// sqrt(threshold))` (the GLRT score of joint j, log-compressed so that large faults do not
/// saturate) and `m = max_j a_j`: six `exp(SHARPNESS (a_j - m))` (1 for the strongest joint,
/// near 0 for joints well below it, in between for close contenders: joints 2, 3 and 4 turn
/// about parallel axes and differ only in their lever arms) and `m` (above ln 2 exactly when
/// the GLRT would detect). Which joint, and whether at all, are then each a simple boundary for
/// the network. Training uses this same function.
///
/// It computes them without six logarithms and six exponentials: with `u_j = |z_j| /
/// sqrt(threshold)`, `exp(SHARPNESS (a_j - m)) = ((1 + u_j) / (1 + u_max))^SHARPNESS`, and `m`
/// is one `ln_1p(u_max)`.
#[inline]
pub fn residual_features(sum: &crate::residual::Projection, threshold: f64) -> [f64; 7] {
    residual_features_of_z(&sum.z(), threshold)
}

/// [`residual_features`] from the window's z-scores (the daemon has them already).
#[inline]
pub fn residual_features_of_z(z: &[f64; 6], threshold: f64) -> [f64; 7] {
    const { assert!(SHARPNESS == 20, "pow_sharpness multiplies out x^20") };
    let k = 1.0 / threshold.sqrt();
    let u: [f64; 6] = std::array::from_fn(|j| z[j].abs() * k);
    let u_max = u.iter().copied().fold(0.0, f64::max);
    let inv = 1.0 / (1.0 + u_max);
    let mut x = [0.0; 7];
    for j in 0..6 {
        x[j] = pow_sharpness((1.0 + u[j]) * inv);
    }
    x[6] = u_max.ln_1p();
    x
}

/// `r^SHARPNESS` (`r^20 = r^16 r^4`) by squaring.
#[inline(always)]
fn pow_sharpness(r: f64) -> f64 {
    let r2 = r * r;
    let r4 = r2 * r2;
    let r16 = (r4 * r4) * (r4 * r4);
    r16 * r4
}

/// SHA-256 of some bytes.
pub fn sha256(bytes: &[u8]) -> [u8; 32] {
    use sha2::Digest;
    let d = sha2::Sha256::digest(bytes);
    let mut out = [0u8; 32];
    out.copy_from_slice(&d);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::residual::Projection;
    use rand::{RngExt, SeedableRng};

    /// The definition: logarithms, then exponentials.
    fn by_definition(sum: &Projection, threshold: f64) -> [f64; 7] {
        let z = sum.z();
        let a: [f64; 6] = std::array::from_fn(|j| (z[j].abs() / threshold.sqrt()).ln_1p());
        let m = a.iter().copied().fold(0.0, f64::max);
        let mut x = [0.0; 7];
        for j in 0..6 {
            x[j] = (f64::from(SHARPNESS) * (a[j] - m)).exp();
        }
        x[6] = m;
        x
    }

    #[test]
    fn residual_features_agree_with_their_definition() {
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(5);
        for n in 0..20_000 {
            let mut p = Projection::default();
            for j in 0..6 {
                // From nothing to a strong fault, both signs; now and then an empty column.
                p.s[j] = rng.random_range(-1.0..1.0) * 10f64.powf(rng.random_range(-3.0..4.0));
                p.i[j] = if n % 97 == j {
                    0.0
                } else {
                    rng.random_range(0.1..1e4)
                };
            }
            let threshold = rng.random_range(5.0..40.0);
            let (got, want) = (
                residual_features(&p, threshold),
                by_definition(&p, threshold),
            );
            for f in 0..7 {
                assert!(
                    (got[f] - want[f]).abs() <= 1e-12 * want[f].abs().max(1e-300),
                    "feature {f}: {got:?} vs {want:?}"
                );
            }
        }
    }
}
