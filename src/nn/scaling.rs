//! Input scaling to [-1, 1] per feature from the training set (MATLAB's `mapminmax`); stored
//! with the model so that inference scales exactly as training did.

use serde::{Deserialize, Serialize};

/// `x' = 2 (x - min) / (max - min) - 1` per feature; a constant feature maps to 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MinMax {
    /// Per-feature minimum over the training set.
    pub min: Vec<f64>,
    /// Per-feature maximum over the training set.
    pub max: Vec<f64>,
}

impl MinMax {
    /// Fits the scaling on the rows `rows` of a row-major matrix with `dim` columns.
    pub fn fit<'a>(dim: usize, rows: impl IntoIterator<Item = &'a [f64]>) -> Self {
        let mut min = vec![f64::INFINITY; dim];
        let mut max = vec![f64::NEG_INFINITY; dim];
        for r in rows {
            for c in 0..dim {
                min[c] = min[c].min(r[c]);
                max[c] = max[c].max(r[c]);
            }
        }
        MinMax { min, max }
    }

    /// The first input whose range is empty or inverted (`max - min` not above 1e-12): such
    /// a scaling ignores that input, which no fit on varied data produces.
    pub fn degenerate_input(&self) -> Option<usize> {
        self.min
            .iter()
            .zip(&self.max)
            .position(|(&lo, &hi)| (hi - lo).is_nan() || hi - lo <= 1e-12)
    }

    /// Gain and offset per feature: `x' = gain * x + offset`.
    pub fn gain_offset(&self) -> (Vec<f64>, Vec<f64>) {
        self.min
            .iter()
            .zip(&self.max)
            .map(|(&lo, &hi)| {
                let span = hi - lo;
                if span > 1e-12 {
                    (2.0 / span, -2.0 * lo / span - 1.0)
                } else {
                    (0.0, 0.0)
                }
            })
            .unzip()
    }

    /// Scales one row in place.
    pub fn apply(&self, x: &mut [f64]) {
        let (g, o) = self.gain_offset();
        for ((v, g), o) in x.iter_mut().zip(&g).zip(&o) {
            *v = *v * g + o;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_the_training_range_onto_minus_one_one() {
        let rows: [&[f64]; 3] = [&[0.0, 5.0], &[10.0, 5.0], &[5.0, 5.0]];
        let s = MinMax::fit(2, rows);
        let mut a = [0.0, 5.0];
        s.apply(&mut a);
        assert_eq!(a, [-1.0, 0.0]);
        let mut b = [10.0, 7.0];
        s.apply(&mut b);
        assert_eq!(b, [1.0, 0.0]);
    }
}
