//! The daemon's network: the same sigmoid MLP with its dimensions as const generics and its
//! weights in arrays, so that a forward pass touches no heap. A model file of other dimensions
//! is refused when it is loaded, not at the first sample.

use super::mlp::{Dims, Mlp, sigmoid};

/// Dimensions of a model file do not match the network it is loaded into.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("model is {got_i}-{got_h}-{got_o}, this network is {want_i}-{want_h}-{want_o}")]
pub struct DimensionMismatch {
    /// The file's inputs.
    pub got_i: usize,
    /// The file's hidden units.
    pub got_h: usize,
    /// The file's outputs.
    pub got_o: usize,
    /// The network's inputs.
    pub want_i: usize,
    /// The network's hidden units.
    pub want_h: usize,
    /// The network's outputs.
    pub want_o: usize,
}

/// A fixed-size `I-H-O` sigmoid network.
#[derive(Debug, Clone, PartialEq)]
pub struct FixedMlp<const I: usize, const H: usize, const O: usize> {
    w1: [[f64; I]; H],
    b1: [f64; H],
    w2: [[f64; H]; O],
    b2: [f64; O],
}

impl<const I: usize, const H: usize, const O: usize> FixedMlp<I, H, O> {
    /// The dimensions this type holds.
    pub const DIMS: Dims = Dims {
        inputs: I,
        hidden: H,
        outputs: O,
    };

    /// Copies a trained network, refusing other dimensions.
    pub fn from_mlp(m: &Mlp) -> Result<Self, DimensionMismatch> {
        let d = m.dims;
        if d != Self::DIMS {
            return Err(DimensionMismatch {
                got_i: d.inputs,
                got_h: d.hidden,
                got_o: d.outputs,
                want_i: I,
                want_h: H,
                want_o: O,
            });
        }
        let (l1, l2) = (m.hidden_layer(), m.output_layer());
        Ok(FixedMlp {
            w1: std::array::from_fn(|k| std::array::from_fn(|i| l1[k * (I + 1) + i])),
            b1: std::array::from_fn(|k| l1[k * (I + 1) + I]),
            w2: std::array::from_fn(|o| std::array::from_fn(|k| l2[o * (H + 1) + k])),
            b2: std::array::from_fn(|o| l2[o * (H + 1) + H]),
        })
    }

    /// Forward pass.
    #[inline]
    pub fn forward(&self, x: &[f64; I]) -> [f64; O] {
        let mut h = [0.0; H];
        for k in 0..H {
            let mut a = self.b1[k];
            for i in 0..I {
                a += self.w1[k][i] * x[i];
            }
            h[k] = sigmoid(a);
        }
        let mut y = [0.0; O];
        for o in 0..O {
            let mut z = self.b2[o];
            for k in 0..H {
                z += self.w2[o][k] * h[k];
            }
            y[o] = sigmoid(z);
        }
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn same_outputs_as_the_training_form_and_dimensions_are_checked() {
        let m = Mlp::init(
            Dims {
                inputs: 6,
                hidden: 13,
                outputs: 6,
            },
            &mut rand::rngs::ChaCha8Rng::seed_from_u64(2),
        );
        let f = FixedMlp::<6, 13, 6>::from_mlp(&m).unwrap();
        let x = [0.3, -0.1, 0.8, -0.5, 0.2, 0.9];
        let a = f.forward(&x);
        let b = m.forward(&x);
        for o in 0..6 {
            assert_eq!(a[o].to_bits(), b[o].to_bits(), "output {o}");
        }
        let e = FixedMlp::<6, 12, 6>::from_mlp(&m).unwrap_err();
        assert_eq!(e.to_string(), "model is 6-13-6, this network is 6-12-6");
    }
}
