//! Every joint's health: the six joint zeros' offsets from the commissioned ones, estimated
//! together (one least-squares problem over the six Jacobian columns, so that two joints off
//! at once are each named with their own offset) over an exponential window of
//! `TIME_CONSTANT_S`, with their standard errors; and the drift warning, raised once per
//! joint when its estimate has moved past the warning level with confidence, however slowly
//! it got there.
//!
//! It takes the samples the nuisance tracker sees (`super::nuisance::TAKE_EVERY`), in the
//! projector's whitened coordinates: `A = sum w (U J)^T (U J)`, `g = sum w (U J)^T (U r)`,
//! each older sample's weight decayed by `exp(-dt / tau)` on its sensor time. The estimate is
//! `A^-1 g`; with weights `lambda^k` its covariance is `A^-1 / (1 + lambda)` for white
//! residuals (the weights count each sample in `A` once and in the noise twice). It is
//! solved every `SOLVE_EVERY` samples taken (a 6 x 6 Cholesky on the stack). What the
//! standard error does not hold is what the commissioning could not calibrate away: a healthy
//! cell's estimate wanders by its calibration's accuracy as the program moves through the
//! workspace, which is why the warning level is well above it. Fixed size, no allocation.

use nalgebra::{Matrix6, Vector6};

use crate::class::JointId;
use crate::residual::projector::{Whitened, dot};

/// The window's time constant, s: a minute (long against the noise, short against a drift of
/// hundredths of a degree over minutes).
pub(crate) const TIME_CONSTANT_S: f64 = 60.0;

/// Samples taken between two solutions.
pub(crate) const SOLVE_EVERY: u32 = 32;

/// How many standard errors past the warning level an estimate must be to warn: checked
/// about once a second on six joints, 5 sigma keeps chance warnings below one in years.
pub(crate) const DRIFT_SIGMAS: f64 = 5.0;

/// The default warning level, deg.
pub(crate) const DRIFT_WARN_DEG: f64 = 0.02;

/// The six offsets and their standard errors, deg.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthEstimate {
    /// Each joint's offset from its commissioned zero, deg.
    pub offset_deg: [f64; 6],
    /// Its standard error, deg.
    pub se_deg: [f64; 6],
}

impl HealthEstimate {
    /// No estimate: NaN everywhere (the wire's word for "not known").
    pub const UNKNOWN: HealthEstimate = HealthEstimate {
        offset_deg: [f64::NAN; 6],
        se_deg: [f64::NAN; 6],
    };
}

/// A joint whose estimate has drifted past the warning level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drift {
    pub joint: JointId,
    /// Its estimated offset, deg.
    pub offset_deg: f64,
}

/// Adds one whitened sample to the six joints' normal equations: `A += (U J)^T (U J)` (its
/// upper triangle) and `g += (U J)^T (U r)`.
#[inline]
pub(super) fn add_normal_equations(a: &mut [[f64; 6]; 6], g: &mut [f64; 6], w: &Whitened) {
    for r in 0..6 {
        let jr = &w.joints[r];
        g[r] += dot(jr, &w.residual);
        for c in r..6 {
            a[r][c] += dot(jr, &w.joints[c]);
        }
    }
}

/// Seconds after a raised fault (cleared, or moved) during which nothing is warned of: the
/// window still holds the samples of its onset, which constant offsets do not fit, until
/// their weight has decayed to 5% (three time constants).
pub(crate) const QUIET_AFTER_FAULT_S: f64 = 3.0 * TIME_CONSTANT_S;

/// The estimator.
#[derive(Debug, Clone, Copy)]
pub(crate) struct JointHealth {
    a: [[f64; 6]; 6],
    g: [f64; 6],
    /// The decay of one sample's weight at the last sample (for the covariance).
    lambda: f64,
    last_ns: u64,
    until_solve: u32,
    estimate: Option<HealthEstimate>,
    /// Per joint: warned of since its estimate last fell back.
    warned: [bool; 6],
    /// Sensor time before which nothing is warned of: [`QUIET_AFTER_FAULT_S`] after the last
    /// sample a fault was raised on, ns.
    quiet_until_ns: u64,
    pending: Option<Drift>,
}

impl Default for JointHealth {
    fn default() -> Self {
        JointHealth {
            a: [[0.0; 6]; 6],
            g: [0.0; 6],
            lambda: 1.0,
            last_ns: 0,
            until_solve: SOLVE_EVERY,
            estimate: None,
            warned: [false; 6],
            quiet_until_ns: 0,
            pending: None,
        }
    }
}

impl JointHealth {
    /// Takes one whitened sample measured at `sensor_time_ns`.
    #[inline]
    pub fn take(&mut self, w: &Whitened, sensor_time_ns: u64) {
        if self.last_ns > 0 && sensor_time_ns > self.last_ns {
            let dt = (sensor_time_ns - self.last_ns) as f64 * 1e-9;
            self.lambda = (-dt / TIME_CONSTANT_S).exp();
            for r in 0..6 {
                self.g[r] *= self.lambda;
                for c in r..6 {
                    self.a[r][c] *= self.lambda;
                }
            }
        }
        self.last_ns = sensor_time_ns;
        add_normal_equations(&mut self.a, &mut self.g, w);
        self.until_solve -= 1;
        if self.until_solve == 0 {
            self.until_solve = SOLVE_EVERY;
            self.estimate = self.solve();
        }
    }

    /// The estimate from the samples so far (`None` until the motion has told the six joints
    /// apart).
    fn solve(&self) -> Option<HealthEstimate> {
        let a = Matrix6::from_fn(|r, c| self.a[r.min(c)][r.max(c)]);
        let chol = a.cholesky()?;
        let x = chol.solve(&Vector6::from_column_slice(&self.g));
        let cov = chol.inverse() / (1.0 + self.lambda);
        let est = HealthEstimate {
            offset_deg: std::array::from_fn(|j| x[j]),
            se_deg: std::array::from_fn(|j| cov[(j, j)].max(0.0).sqrt()),
        };
        est.offset_deg
            .iter()
            .chain(&est.se_deg)
            .all(|v| v.is_finite())
            .then_some(est)
    }

    /// The latest estimate, once there is one.
    pub fn estimate(&self) -> Option<HealthEstimate> {
        self.estimate
    }

    /// A joint newly drifted past `warn_deg` with confidence ([`DRIFT_SIGMAS`]), once per
    /// joint until its estimate falls back below half of it. Nothing is warned of while a
    /// fault is `raised`, nor for [`QUIET_AFTER_FAULT_S`] after: the window then mixes the
    /// samples before its onset with those after, which constant offsets do not fit (a step on two joints put 0.05-0.1 deg on a
    /// third in the first seconds); the raised joint's growth and other joints off beside it
    /// are followed on the samples since the raise instead ([`super::raised_drift`],
    /// [`super::other_joints`]).
    pub(crate) fn take_drift(&mut self, warn_deg: f64, raised: Option<JointId>) -> Option<Drift> {
        if raised.is_some() {
            self.quiet_until_ns = self.last_ns + (QUIET_AFTER_FAULT_S * 1e9) as u64;
        }
        let quiet = raised.is_some() || self.last_ns < self.quiet_until_ns;
        if let Some(e) = self.estimate.filter(|_| !quiet) {
            for j in 0..6 {
                let x = e.offset_deg[j].abs();
                if x < 0.5 * warn_deg {
                    self.warned[j] = false;
                } else if !self.warned[j]
                    && x - DRIFT_SIGMAS * e.se_deg[j] > warn_deg
                    && self.pending.is_none()
                {
                    self.warned[j] = true;
                    self.pending = JointId::from_index(j).map(|joint| Drift {
                        joint,
                        offset_deg: e.offset_deg[j],
                    });
                }
            }
        }
        self.pending.take()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, RngExt, SeedableRng};
    use rand_distr::{Distribution, StandardNormal};

    /// A whitened sample: random well-conditioned columns, the residual their combination
    /// with `offsets` plus unit white noise.
    pub(crate) fn sample(rng: &mut impl Rng, offsets: &[f64; 6]) -> Whitened {
        let mut w = Whitened::default();
        for j in 0..6 {
            for r in 0..6 {
                w.joints[j][r] =
                    60.0 * rng.random::<f64>() - 30.0 + if r == j { 40.0 } else { 0.0 };
            }
        }
        for r in 0..6 {
            let n: f64 = StandardNormal.sample(rng);
            w.residual[r] = (0..6).map(|j| w.joints[j][r] * offsets[j]).sum::<f64>() + n;
        }
        w
    }

    /// Two joints off together are both estimated, the rest near zero; the estimate agrees
    /// with a weighted least-squares solution by nalgebra's SVD on the stacked samples, and
    /// its standard errors with the spread over repeated runs.
    #[test]
    fn the_six_offsets_are_estimated_together_as_weighted_least_squares_says() {
        let truth = [0.0, 0.25, -0.25, 0.0, 0.0, 0.0];
        let mut rng = rand::rngs::StdRng::seed_from_u64(31);
        let mut errors = Vec::new();
        for run in 0..40 {
            let mut h = JointHealth::default();
            let samples: Vec<Whitened> = (0..640).map(|_| sample(&mut rng, &truth)).collect();
            // 31.25 Hz for 20.48 s.
            for (k, w) in samples.iter().enumerate() {
                h.take(w, 1_000_000_000 + k as u64 * 32_000_000);
            }
            let e = h.estimate().expect("an estimate");
            if run == 0 {
                // The reference: rows scaled by sqrt(weight), solved by SVD.
                let lambda = (-0.032f64 / TIME_CONSTANT_S).exp();
                let n = samples.len();
                let mut m = DMatrix::zeros(6 * n, 6);
                let mut y = DVector::zeros(6 * n);
                for (k, w) in samples.iter().enumerate() {
                    let s = lambda.powi((n - 1 - k) as i32).sqrt();
                    for r in 0..6 {
                        for j in 0..6 {
                            m[(6 * k + r, j)] = s * w.joints[j][r];
                        }
                        y[6 * k + r] = s * w.residual[r];
                    }
                }
                let x = m.svd(true, true).solve(&y, 1e-12).unwrap();
                for j in 0..6 {
                    assert!(
                        (x[j] - e.offset_deg[j]).abs() < 1e-9,
                        "joint {}: {} vs {}",
                        j + 1,
                        e.offset_deg[j],
                        x[j]
                    );
                }
            }
            errors.push((e.offset_deg[1] - truth[1], e.se_deg[1]));
        }
        let rms = (errors.iter().map(|(d, _)| d * d).sum::<f64>() / errors.len() as f64).sqrt();
        let se = errors[0].1;
        assert!(
            rms > 0.6 * se && rms < 1.5 * se,
            "spread {rms:.2e} against a standard error of {se:.2e}"
        );
    }

    /// A slow drift on one joint warns once, on that joint, past the level; an estimate
    /// below it never warns; nothing is warned of while a fault is raised.
    #[test]
    fn a_drift_past_the_level_warns_once_on_its_joint() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(32);
        let mut h = JointHealth::default();
        let mut warnings = Vec::new();
        // 0.05 deg over 600 s on joint 4, 31.25 Hz.
        for k in 0..(700 * 31) {
            let t = k as f64 / 31.25;
            let mut off = [0.0; 6];
            off[3] = 0.05 * (t / 600.0).min(1.0);
            h.take(&sample(&mut rng, &off), 1 + (t * 1e9) as u64);
            if let Some(d) = h.take_drift(DRIFT_WARN_DEG, None) {
                warnings.push((t, d));
            }
        }
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        let (t, d) = warnings[0];
        assert_eq!(d.joint, JointId::new(4).unwrap());
        assert!(d.offset_deg > DRIFT_WARN_DEG, "{d:?}");
        // The window lags the ramp by about its time constant.
        let true_then = 0.05 * t / 600.0;
        assert!(
            true_then < 0.03,
            "warned at {t:.0} s, the offset {true_then:.4} deg"
        );
        let mut h = JointHealth::default();
        for k in 0..(100 * 31) {
            let off = [0.0, 0.0, 0.0, 0.05, 0.0, 0.0];
            h.take(&sample(&mut rng, &off), 1 + k as u64 * 32_000_000);
            assert_eq!(h.take_drift(0.06, None), None, "below the level");
            assert_eq!(h.take_drift(0.02, JointId::new(4)), None, "raised");
        }
        // Cleared: the joint still off is warned of only once the samples of the raise's
        // onset have decayed from the window.
        let cleared_s = (100 * 31) as f64 * 0.032;
        let warned = (100 * 31..1000 * 31).find_map(|k| {
            let off = [0.0, 0.0, 0.0, 0.05, 0.0, 0.0];
            h.take(&sample(&mut rng, &off), 1 + k as u64 * 32_000_000);
            let t = k as f64 * 0.032;
            h.take_drift(0.02, None).map(|d| (t, d))
        });
        let (t, d) = warned.expect("never warned after the quiet time");
        assert_eq!(d.joint, JointId::new(4).unwrap());
        let after = t - cleared_s;
        assert!(
            (QUIET_AFTER_FAULT_S - 0.1..QUIET_AFTER_FAULT_S + 1.0).contains(&after),
            "warned {after:.1} s after the clear"
        );
    }
}
