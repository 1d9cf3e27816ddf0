//! The daemon's network: the same sigmoid MLP with its dimensions as const generics and its
//! weights in arrays, so that a forward pass touches no heap. A model file of other dimensions
//! is refused when it is loaded, not at the first sample.
//!
//! For speed it computes in f32 with the layers laid out transposed and padded to whole SIMD
//! lanes (16 hidden, 8 outputs), so that the compiler vectorises both layers, and evaluates the
//! sigmoid as `0.5 + 0.5 tanh(x / 2)` with a rational tanh accurate to a few f32 ulps (the
//! approximation Eigen uses) instead of calling `exp`; the halvings are folded into the weights.
//! On x86-64 with AVX2 + FMA a copy compiled for those runs (picked at run time). Its outputs
//! agree with the f64 training form to about 1e-6; `diagnose` and the daemon both run this one,
//! so on one machine they agree exactly.

use super::mlp::{Dims, Mlp};

/// Hidden units the padded layout holds.
pub(crate) const MAX_HIDDEN: usize = 16;
/// Outputs the padded layout holds.
pub(crate) const MAX_OUTPUTS: usize = 8;

/// Dimensions of a model file do not match the network it is loaded into.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("model is {got_i}-{got_h}-{got_o}, this network is {want_i}-{want_h}-{want_o}")]
pub struct DimensionMismatch {
    /// The file's inputs.
    pub(crate) got_i: usize,
    /// The file's hidden units.
    pub(crate) got_h: usize,
    /// The file's outputs.
    pub(crate) got_o: usize,
    /// The network's inputs.
    pub(crate) want_i: usize,
    /// The network's hidden units.
    pub(crate) want_h: usize,
    /// The network's outputs.
    pub(crate) want_o: usize,
}

/// A fixed-size `I-H-O` sigmoid network (I <= 8, 4 <= H <= 16, O <= 8).
#[derive(Debug, Clone, PartialEq)]
pub struct FixedMlp<const I: usize, const H: usize, const O: usize> {
    /// Hidden weights / 2, input-major: `w1t[i][k]` is input i's weight into hidden unit k.
    w1t: [[f32; MAX_HIDDEN]; I],
    b1: [f32; MAX_HIDDEN],
    /// Output weights / 4, hidden-major: `w2t[k][o]`; `b2` absorbs the hidden units' 0.5.
    w2t: [[f32; MAX_OUTPUTS]; MAX_HIDDEN],
    b2: [f32; MAX_OUTPUTS],
    /// The CPU has AVX2 and FMA (detected when the network is built).
    avx2_fma: bool,
}

/// `a * b + c`, fused into one rounding where the CPU path has FMA.
#[inline(always)]
fn madd<const FUSED: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FUSED { a.mul_add(b, c) } else { a * b + c }
}

/// `tanh` for f32 by a 13/6 rational function, clamped where tanh is 1 in f32. The
/// polynomials are evaluated by Estrin's scheme: a shorter dependency chain than Horner's.
#[inline(always)]
fn tanh_f32<const FUSED: bool>(x: f32) -> f32 {
    const A: [f32; 7] = [
        4.893_524_6e-3,
        6.372_619_3e-4,
        1.485_722_4e-5,
        5.122_297e-8,
        -8.604_672e-11,
        2.000_188e-13,
        -2.760_768_5e-16,
    ];
    const B: [f32; 4] = [4.893_525e-3, 2.268_434_6e-3, 1.185_347e-4, 1.198_258_4e-6];
    let m = madd::<FUSED>;
    let x = x.clamp(-7.905_311, 7.905_311);
    let x2 = x * x;
    let x4 = x2 * x2;
    let x8 = x4 * x4;
    let p = m(
        m(A[6], x4, m(A[5], x2, A[4])),
        x8,
        m(m(A[3], x2, A[2]), x4, m(A[1], x2, A[0])),
    );
    let q = m(m(B[3], x2, B[2]), x4, m(B[1], x2, B[0]));
    // `x / q` first: q is ready before p, so the division overlaps p's last steps.
    (x / q) * p
}

impl<const I: usize, const H: usize, const O: usize> FixedMlp<I, H, O> {
    /// The dimensions this type holds.
    pub(crate) const DIMS: Dims = Dims {
        inputs: I,
        hidden: H,
        outputs: O,
    };

    /// Copies a trained network, refusing other dimensions.
    pub fn from_mlp(m: &Mlp) -> Result<Self, DimensionMismatch> {
        const {
            assert!(
                H <= MAX_HIDDEN && O <= MAX_OUTPUTS,
                "padded layout holds H <= 16, O <= 8"
            )
        };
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
        // sigmoid(a) = 0.5 + 0.5 tanh(a / 2). The halvings are folded into the weights (in f64,
        // before rounding to f32), so the hidden layer stores t = tanh(a / 2) and the output
        // layer's argument is z / 2 = (b2 + sum w2 (0.5 + 0.5 t)) / 2.
        let (l1, l2) = (m.hidden_layer(), m.output_layer());
        let mut w1t = [[0.0f32; MAX_HIDDEN]; I];
        let mut b1 = [0.0f32; MAX_HIDDEN];
        for k in 0..H {
            for i in 0..I {
                w1t[i][k] = (0.5 * l1[k * (I + 1) + i]) as f32;
            }
            b1[k] = (0.5 * l1[k * (I + 1) + I]) as f32;
        }
        let mut w2t = [[0.0f32; MAX_OUTPUTS]; MAX_HIDDEN];
        let mut b2 = [0.0f32; MAX_OUTPUTS];
        for o in 0..O {
            let row = &l2[o * (H + 1)..(o + 1) * (H + 1)];
            for k in 0..H {
                w2t[k][o] = (0.25 * row[k]) as f32;
            }
            b2[o] = (0.5 * (row[H] + 0.5 * row[..H].iter().sum::<f64>())) as f32;
        }
        Ok(FixedMlp {
            w1t,
            b1,
            w2t,
            b2,
            avx2_fma: jointwatch_util::cpu::has_avx2_fma(),
        })
    }

    /// Forward pass. On x86-64 CPUs with AVX2 and FMA (detected when the network is built) it
    /// runs a copy compiled for them, 8 lanes wide with fused multiply-adds; elsewhere the
    /// baseline SSE2 copy. Both are the same arithmetic up to rounding (about 1e-7), and one
    /// machine always takes the same path, so the daemon and `diagnose` agree exactly.
    #[inline]
    pub fn forward(&self, x: &[f64; I]) -> [f64; O] {
        #[cfg(target_arch = "x86_64")]
        if self.avx2_fma {
            // SAFETY: `avx2_fma` is private and only ever set from `cpu::has_avx2_fma()`, so the
            // CPU has the features `forward_fma` is compiled for.
            return unsafe { self.forward_fma(x) };
        }
        self.forward_with::<false>(x)
    }

    /// The forward pass compiled for AVX2 + FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn forward_fma(&self, x: &[f64; I]) -> [f64; O] {
        self.forward_with::<true>(x)
    }

    /// The forward pass proper, arranged for a short dependency chain: the hidden sums as a
    /// tree of input pairs, the output sums in four accumulators that each start with a product.
    #[inline(always)]
    fn forward_with<const FUSED: bool>(&self, x: &[f64; I]) -> [f64; O] {
        const {
            assert!(
                I >= 1 && I <= 8 && H >= 4,
                "the sums below take 1..=8 inputs, H >= 4"
            )
        };
        let m = madd::<FUSED>;
        let xs: [f32; I] = std::array::from_fn(|i| x[i] as f32);
        // Pairs (0, 1), (2, 3), ...: `w_{i+1} x_{i+1} + w_i x_i`; the last pair (or single)
        // also takes the bias. Then the pairs summed as a tree.
        let pairs = I.div_ceil(2);
        let mut part = [[0.0f32; MAX_HIDDEN]; 4];
        for (p, acc) in part.iter_mut().enumerate().take(pairs) {
            let i = 2 * p;
            for k in 0..MAX_HIDDEN {
                let first = if p + 1 == pairs {
                    m(self.w1t[i][k], xs[i], self.b1[k])
                } else {
                    self.w1t[i][k] * xs[i]
                };
                acc[k] = if i + 1 < I {
                    m(self.w1t[i + 1][k], xs[i + 1], first)
                } else {
                    first
                };
            }
        }
        let mut a = [0.0f32; MAX_HIDDEN];
        for k in 0..MAX_HIDDEN {
            a[k] = match pairs {
                1 => part[0][k],
                2 => part[0][k] + part[1][k],
                3 => (part[0][k] + part[1][k]) + part[2][k],
                _ => (part[0][k] + part[1][k]) + (part[2][k] + part[3][k]),
            };
        }
        let mut h = [0.0f32; MAX_HIDDEN];
        for k in 0..MAX_HIDDEN {
            h[k] = tanh_f32::<FUSED>(a[k]);
        }
        // Hidden unit k goes to accumulator k % 4; the padding units are left out.
        let mut z = [[0.0f32; MAX_OUTPUTS]; 4];
        for (l, zl) in z.iter_mut().enumerate() {
            for o in 0..MAX_OUTPUTS {
                zl[o] = self.w2t[l][o] * h[l];
            }
        }
        for k in 4..H {
            for o in 0..MAX_OUTPUTS {
                z[k % 4][o] = m(self.w2t[k][o], h[k], z[k % 4][o]);
            }
        }
        // All eight lanes through the sigmoid (one vector), then the O real ones out.
        let mut out = [0.0f32; MAX_OUTPUTS];
        for o in 0..MAX_OUTPUTS {
            let half_z = (z[0][o] + (z[1][o] + self.b2[o])) + (z[2][o] + z[3][o]);
            out[o] = madd::<FUSED>(0.5, tanh_f32::<FUSED>(half_z), 0.5);
        }
        std::array::from_fn(|o| f64::from(out[o]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn agrees_with_the_training_form_and_dimensions_are_checked() {
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(2);
        let m = Mlp::init(
            Dims {
                inputs: 6,
                hidden: 13,
                outputs: 6,
            },
            &mut rng,
        );
        let f = FixedMlp::<6, 13, 6>::from_mlp(&m).unwrap();
        let mut worst = 0.0f64;
        for _ in 0..2000 {
            let x: [f64; 6] = std::array::from_fn(|_| rng.random_range(-4.0..4.0));
            let a = f.forward(&x);
            let b = m.forward(&x);
            for o in 0..6 {
                worst = worst.max((a[o] - b[o]).abs());
            }
        }
        assert!(worst < 2e-6, "largest difference {worst}");
        let e = FixedMlp::<6, 12, 6>::from_mlp(&m).unwrap_err();
        assert_eq!(e.to_string(), "model is 6-13-6, this network is 6-12-6");
    }

    #[test]
    fn the_rational_sigmoid_is_accurate_everywhere() {
        let mut worst = 0.0f64;
        for k in -40_000..=40_000 {
            let x = k as f64 * 1e-3;
            let exact = 1.0 / (1.0 + (-x).exp());
            // The sigmoid the layers compute: 0.5 + 0.5 tanh(x / 2).
            let s = 0.5 + 0.5 * tanh_f32::<false>(0.5 * x as f32);
            worst = worst.max((f64::from(s) - exact).abs());
        }
        assert!(worst < 3e-7, "{worst}");
        // The fused form (as the AVX2 + FMA copy computes it) is as accurate.
        let mut worst = 0.0f64;
        for k in -20_000..=20_000 {
            let x = k as f64 * 1e-3;
            worst = worst.max((f64::from(tanh_f32::<true>(x as f32)) - x.tanh()).abs());
        }
        assert!(worst < 5e-7, "fused {worst}");
    }
}
