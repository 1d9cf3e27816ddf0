//! The one-hidden-layer sigmoid network of the paper (eqs. 3-5), in f64, with any dimensions:
//! the form trainers work on. The daemon's fixed-size twin is `nn::fixed`.
//!
//! Parameters are one flat vector, laid out as the hidden layer `H x (I + 1)` (each row: the
//! weights of one hidden unit, then its bias) followed by the output layer `O x (H + 1)`.
//! The paper writes the bias as a threshold subtracted (eq. 5); here it is added (b = -phi).

use rand::RngExt;
use rand::rngs::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The logistic sigmoid (eq. 4).
#[inline]
pub fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Network dimensions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Dims {
    /// Inputs I.
    pub inputs: usize,
    /// Hidden units H.
    pub hidden: usize,
    /// Outputs O.
    pub outputs: usize,
}

impl Dims {
    /// Number of parameters: `H (I + 1) + O (H + 1)`.
    pub fn params(&self) -> usize {
        self.hidden * (self.inputs + 1) + self.outputs * (self.hidden + 1)
    }

    /// Number of hidden-layer parameters.
    pub(crate) fn hidden_params(&self) -> usize {
        self.hidden * (self.inputs + 1)
    }
}

/// A sigmoid-sigmoid network with one hidden layer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    /// Dimensions.
    pub dims: Dims,
    /// Flat parameters, see the module doc for the layout.
    pub params: Vec<f64>,
}

impl Mlp {
    /// A network with Nguyen-Widrow initial weights for inputs scaled to [-1, 1] (MATLAB's
    /// `initnw`), small uniform output weights.
    pub fn init(dims: Dims, rng: &mut ChaCha8Rng) -> Self {
        let (i, h, o) = (dims.inputs, dims.hidden, dims.outputs);
        let beta = 0.7 * (h as f64).powf(1.0 / i as f64);
        let mut params = Vec::with_capacity(dims.params());
        for _ in 0..h {
            let row: Vec<f64> = (0..i).map(|_| rng.random_range(-1.0..1.0)).collect();
            let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
            params.extend(row.iter().map(|v| beta * v / norm));
            params.push(rng.random_range(-beta..beta));
        }
        for _ in 0..o * (h + 1) {
            params.push(rng.random_range(-0.5..0.5));
        }
        Mlp { dims, params }
    }

    /// Hidden-layer parameters, `H x (I + 1)` row-major.
    pub fn hidden_layer(&self) -> &[f64] {
        &self.params[..self.dims.hidden_params()]
    }

    /// Output-layer parameters, `O x (H + 1)` row-major.
    pub fn output_layer(&self) -> &[f64] {
        &self.params[self.dims.hidden_params()..]
    }

    /// Forward pass of one sample: fills `hidden` (H) and `out` (O).
    #[inline]
    pub fn forward_into(&self, x: &[f64], hidden: &mut [f64], out: &mut [f64]) {
        forward_with(&self.params, self.dims, x, hidden, out);
    }

    /// Forward pass of one sample, returning the outputs.
    pub fn forward(&self, x: &[f64]) -> Vec<f64> {
        let mut h = vec![0.0; self.dims.hidden];
        let mut o = vec![0.0; self.dims.outputs];
        self.forward_into(x, &mut h, &mut o);
        o
    }
}

/// Forward pass with an explicit parameter vector (trainers evaluate trial points this way).
#[inline]
pub(crate) fn forward_with(
    params: &[f64],
    d: Dims,
    x: &[f64],
    hidden: &mut [f64],
    out: &mut [f64],
) {
    let (ni, nh) = (d.inputs, d.hidden);
    let (w1, w2) = params.split_at(d.hidden_params());
    for (k, hk) in hidden.iter_mut().enumerate() {
        let row = &w1[k * (ni + 1)..(k + 1) * (ni + 1)];
        let mut a = row[ni];
        for (w, xv) in row[..ni].iter().zip(x) {
            a += w * xv;
        }
        *hk = sigmoid(a);
    }
    for (o, yo) in out.iter_mut().enumerate() {
        let row = &w2[o * (nh + 1)..(o + 1) * (nh + 1)];
        let mut z = row[nh];
        for (w, hv) in row[..nh].iter().zip(hidden.iter()) {
            z += w * hv;
        }
        *yo = sigmoid(z);
    }
}

/// Adds the gradient of `0.5 * sum (y - t)^2` for one sample to `grad` (same layout as the
/// parameters); returns the sample's sum of squared errors. Eqs. 7-8 of the paper.
pub(crate) fn backprop_into(
    params: &[f64],
    d: Dims,
    x: &[f64],
    target: &[f64],
    scratch: &mut Scratch,
    grad: &mut [f64],
) -> f64 {
    let (ni, nh) = (d.inputs, d.hidden);
    forward_with(params, d, x, &mut scratch.hidden, &mut scratch.out);
    let w2 = &params[d.hidden_params()..];
    let (g1, g2) = grad.split_at_mut(d.hidden_params());
    let mut sse = 0.0;
    scratch.delta_h.iter_mut().for_each(|v| *v = 0.0);
    for o in 0..d.outputs {
        let y = scratch.out[o];
        let e = y - target[o];
        sse += e * e;
        let delta = e * y * (1.0 - y);
        let row = &mut g2[o * (nh + 1)..(o + 1) * (nh + 1)];
        for k in 0..nh {
            row[k] += delta * scratch.hidden[k];
            scratch.delta_h[k] += delta * w2[o * (nh + 1) + k];
        }
        row[nh] += delta;
    }
    for k in 0..nh {
        let h = scratch.hidden[k];
        let dk = scratch.delta_h[k] * h * (1.0 - h);
        let row = &mut g1[k * (ni + 1)..(k + 1) * (ni + 1)];
        for i in 0..ni {
            row[i] += dk * x[i];
        }
        row[ni] += dk;
    }
    sse
}

/// Per-sample working memory for forward and backward passes.
#[derive(Debug, Clone)]
pub(crate) struct Scratch {
    /// Hidden activations.
    pub hidden: Vec<f64>,
    /// Outputs.
    pub out: Vec<f64>,
    /// Back-propagated error at the hidden layer.
    pub(crate) delta_h: Vec<f64>,
}

impl Scratch {
    /// Scratch space for a network of dimensions `d`.
    pub fn new(d: Dims) -> Self {
        Scratch {
            hidden: vec![0.0; d.hidden],
            out: vec![0.0; d.outputs],
            delta_h: vec![0.0; d.hidden],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn backprop_matches_finite_differences() {
        let d = Dims {
            inputs: 3,
            hidden: 4,
            outputs: 2,
        };
        let net = Mlp::init(d, &mut ChaCha8Rng::seed_from_u64(3));
        let x = [0.3, -0.7, 0.9];
        let t = [1.0, 0.0];
        let mut g = vec![0.0; d.params()];
        let mut s = Scratch::new(d);
        backprop_into(&net.params, d, &x, &t, &mut s, &mut g);
        let loss = |p: &[f64]| {
            let mut h = vec![0.0; 4];
            let mut o = vec![0.0; 2];
            forward_with(p, d, &x, &mut h, &mut o);
            0.5 * o.iter().zip(&t).map(|(y, t)| (y - t).powi(2)).sum::<f64>()
        };
        for p in 0..d.params() {
            let mut a = net.params.clone();
            let mut b = net.params.clone();
            a[p] += 1e-6;
            b[p] -= 1e-6;
            let fd = (loss(&a) - loss(&b)) / 2e-6;
            assert!((fd - g[p]).abs() < 1e-8, "param {p}: {fd} vs {}", g[p]);
        }
    }

    #[test]
    fn init_is_seeded() {
        let d = Dims {
            inputs: 6,
            hidden: 13,
            outputs: 6,
        };
        let a = Mlp::init(d, &mut ChaCha8Rng::seed_from_u64(9));
        let b = Mlp::init(d, &mut ChaCha8Rng::seed_from_u64(9));
        assert_eq!(a, b);
        assert_eq!(a.params.len(), 6 * 13 + 13 + 13 * 6 + 6);
    }
}
