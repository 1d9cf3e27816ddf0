//! Per-robot state of the residual-window model: the kinematic model (with the cell's
//! baseline corrections, its joints' compliances among them: each sample's joints are taken
//! where they are under their load), the factored information matrix, and a ring of
//! per-sample projections with their running sum over the window, and the slow change that
//! is not a fault, tracked. Fixed size; the sum is recomputed from the ring every window to
//! keep rounding from drifting.

use crate::baseline::Baseline;
use crate::features::MAX_WINDOW;
use crate::residual::projector::Projector;
use crate::residual::{NoiseModel, Projection};
use jointwatch_kin::fk::Chain;
use jointwatch_kin::gravity::{deflected, gravity_torques};
use jointwatch_kin::{LinkMasses, ModelError, Payload, Pose, RobotModel};

use super::health::{Drift, HealthEstimate, JointHealth};
use super::nuisance::{
    Nuisance, NuisanceGate, NuisanceSample, NuisanceTracker, TAKE_EVERY, TrackedState, Windows,
};
use super::other_joints::OtherJoints;
use super::sample::Measurement;

/// The state.
#[derive(Debug, Clone)]
pub struct ResidualState {
    /// The (baseline-corrected) kinematic model, its constant parts worked out.
    chain: Chain,
    /// The commissioned joints' compliances (deg per kNm), and the masses whose weight loads
    /// them where a sample has no torques.
    compliance: Option<([f64; 6], LinkMasses)>,
    /// The commissioned base and tool frames, which the tracked creep moves from.
    frames0: (Pose, Pose),
    /// The slow change that is not a fault (the links' growth as the arm warms, the
    /// registrations' creep), tracked while healthy.
    nuisance: Option<NuisanceTracker>,
    /// The last sample pushed, until the decision on it says what of it may be taken in, and
    /// the samples until the next one the tracker sees ([`TAKE_EVERY`]).
    pending: Option<NuisanceSample>,
    until_nuisance: u32,
    /// Every joint's offset from its commissioned zero, from the same samples.
    health: JointHealth,
    /// Other joints off beside a raised one.
    others: OtherJoints,
    projector: Projector,
    window: usize,
    /// [`MAX_WINDOW`] projections, on the heap: several engines are built side by side on a
    /// worker's stack.
    ring: Box<[Projection]>,
    head: usize,
    len: usize,
    sum: Projection,
    since_recompute: usize,
}

/// Why the state cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum ResidualSetupError {
    /// Unknown kinematic model.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The window does not fit.
    #[error("window {0} must be 1..={MAX_WINDOW}")]
    Window(usize),
    /// Singular or not positive definite covariance.
    #[error("the noise covariance is singular or not positive definite")]
    Singular,
}

impl ResidualState {
    /// State for `kin_model`, or for the baseline's commissioned arm and noise when given
    /// (else `default_noise`). Joints arrive in the UR controller's convention.
    pub fn new(
        kin_model: &str,
        window: usize,
        default_noise: &NoiseModel,
        baseline: Option<&Baseline>,
    ) -> Result<Self, ResidualSetupError> {
        if window == 0 || window > MAX_WINDOW {
            return Err(ResidualSetupError::Window(window));
        }
        let (model, noise) = match baseline {
            Some(b) => (b.model.clone(), b.noise),
            // Joints arrive in the UR controller's convention, whatever the model file's is.
            None => (
                RobotModel::resolve(kin_model)?.in_ur_convention()?,
                *default_noise,
            ),
        };
        let projector = noise
            .information()
            .as_ref()
            .and_then(Projector::new)
            .ok_or(ResidualSetupError::Singular)?;
        Ok(ResidualState {
            frames0: (model.base_frame(), model.tool_frame()),
            nuisance: None,
            pending: None,
            until_nuisance: 0,
            health: JointHealth::default(),
            others: OtherJoints::default(),
            compliance: model
                .compliance_deg_per_knm
                .map(|c| (c, LinkMasses::ur10())),
            chain: Chain::new(&model),
            projector,
            window,
            ring: vec![Projection::default(); MAX_WINDOW].into_boxed_slice(),
            head: 0,
            len: 0,
            sum: Projection::default(),
            since_recompute: 0,
        })
    }

    /// Tracks the slow change that is not a fault from now on, over `windows`
    /// ([`super::nuisance`]).
    pub fn track_nuisance(&mut self, windows: Windows) {
        self.nuisance = Some(NuisanceTracker::new(windows));
    }

    /// The nuisance tracked so far (zero for the cell as commissioned), if tracked.
    pub fn nuisance(&self) -> Option<Nuisance> {
        self.nuisance.as_ref().map(NuisanceTracker::nuisance)
    }

    /// What a tracker resumed elsewhere would need to go on from here, if tracked.
    pub fn tracked_state(&self) -> Option<TrackedState> {
        self.nuisance.as_ref().map(NuisanceTracker::tracked_state)
    }

    /// The growth per K of the joints' mean temperature fitted so far, once known.
    pub fn growth_per_k(&self) -> Option<f64> {
        self.nuisance.as_ref()?.growth_per_k()
    }

    /// Goes on from a saved state (see [`NuisanceTracker::resume`]); the chain is moved to it
    /// now. Nothing is done when the nuisance is not tracked.
    pub(crate) fn resume_nuisance(&mut self, saved: &TrackedState) {
        let Some(t) = self.nuisance.as_mut() else {
            return;
        };
        t.resume(saved);
        self.move_chain(&saved.nuisance);
    }

    fn move_chain(&mut self, n: &Nuisance) {
        let (base0, tool0) = &self.frames0;
        self.chain.set_length_scale(1.0 + n.growth);
        self.chain
            .set_frames(n.base_frame(base0), n.tool_frame(tool0));
    }

    /// Takes the last sample in as the decision on it allows ([`NuisanceGate`]); the chain
    /// follows the estimate.
    #[inline]
    pub fn settle_nuisance(&mut self, gate: NuisanceGate) {
        let (Some(t), Some(sample)) = (self.nuisance.as_mut(), self.pending.take()) else {
            return;
        };
        if let Some(n) = t.take(&sample, gate, &self.projector) {
            self.move_chain(&n);
        }
    }

    /// Every joint's offset from its commissioned zero, once the motion has told them apart.
    pub fn health(&self) -> Option<HealthEstimate> {
        self.health.estimate()
    }

    /// A joint newly drifted past `warn_deg` ([`JointHealth::take_drift`]).
    pub(crate) fn take_drift(
        &mut self,
        warn_deg: f64,
        raised: Option<crate::class::JointId>,
    ) -> Option<Drift> {
        self.health.take_drift(warn_deg, raised)
    }

    /// The search for other joints off beside a raised fault ([`OtherJoints`]).
    pub(crate) fn other_joints(&mut self) -> &mut OtherJoints {
        &mut self.others
    }

    /// Forgets the window (a restarted producer).
    pub fn clear(&mut self) {
        self.len = 0;
        self.head = 0;
        self.sum = Projection::default();
        self.since_recompute = 0;
        self.others.stop();
    }

    /// The window length.
    pub fn window(&self) -> usize {
        self.window
    }

    /// The offset of joint `j` (0-based) estimated from the window's samples since the most
    /// likely onset: over every suffix of the window, the one with the largest GLRT statistic
    /// `S^2 / I`. Returns `(S, I, samples)`; the estimate is `S / I`. Unlike the whole-window
    /// estimate it is not diluted by the healthy samples before a recent onset.
    pub(crate) fn onset_estimate(&self, j: usize) -> (f64, f64, usize) {
        let (mut s, mut i) = (0.0, 0.0);
        let mut best = (0.0, 0.0, 0usize, 0.0f64);
        for (k, p) in self.newest_first().enumerate() {
            s += p.s[j];
            i += p.i[j];
            if i > 0.0 && s * s / i > best.3 {
                best = (s, i, k + 1, s * s / i);
            }
        }
        (best.0, best.1, best.2)
    }

    /// The window's projections, newest first. The ring uses only its first `window` slots
    /// (so a short window stays in cache); `head` is the next slot to write.
    fn newest_first(&self) -> impl Iterator<Item = &Projection> {
        let (before, after) = self.ring[..self.window].split_at(self.head);
        before.iter().rev().chain(after.iter().rev()).take(self.len)
    }

    /// The measurement's joints where they are: bent by the commissioned compliances under
    /// gravity's torque (minus the drives' torques where the sample has them, else the
    /// published link masses with the payload it says).
    #[inline]
    fn where_joints_are(&self, m: &Measurement) -> Option<[f64; 6]> {
        let q = m.joints?;
        let Some((c, links)) = &self.compliance else {
            return Some(q);
        };
        let load = match m.torques_nm {
            Some(t) => t.map(|v| -v),
            None => gravity_torques(
                &self.chain.frames(&q),
                links,
                &m.payload.unwrap_or(Payload::NONE),
            ),
        };
        Some(deflected(&q, c, &load))
    }

    /// Adds a measurement; `None` when it has no joints. Returns this sample's projection and,
    /// once the window is full, the window's sum.
    #[inline]
    pub fn push(&mut self, m: &Measurement) -> Option<(Projection, Option<Projection>)> {
        let q = self.where_joints_are(m)?;
        let frames = self.chain.frames(&q);
        self.until_nuisance = self.until_nuisance.saturating_sub(1);
        let p = if self.until_nuisance == 0 {
            self.until_nuisance = TAKE_EVERY;
            let (p, w) = self
                .projector
                .project_whitened(&frames, &m.position, &m.rotation);
            self.health.take(&w, m.sensor_time_ns);
            if self.nuisance.is_some() {
                let temperatures = m.temperatures_c.as_ref();
                self.pending = Some(NuisanceSample::new(&frames, p, w, temperatures));
            }
            p
        } else {
            self.projector.project(&frames, &m.position, &m.rotation)
        };
        self.others.take(&p);
        if self.len == self.window {
            // Full: the slot about to be written holds the oldest.
            self.sum.sub(&self.ring[self.head]);
        } else {
            self.len += 1;
        }
        self.ring[self.head] = p;
        self.head += 1;
        if self.head == self.window {
            self.head = 0;
        }
        self.sum.add(&p);
        self.since_recompute += 1;
        if self.since_recompute >= self.window {
            self.since_recompute = 0;
            let mut s = Projection::default();
            for q in self.newest_first() {
                s.add(q);
            }
            self.sum = s;
        }
        Some((p, (self.len == self.window).then_some(self.sum)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::sample::check;

    /// The ring against the plain definition: the window's sum is the sum of the last `window`
    /// projections, and the onset estimate the best suffix of them, through restarts and wraps.
    #[test]
    fn the_window_sum_and_onset_estimate_match_a_plain_window() {
        let samples = jointwatch_rig::emulator::healthy_samples(400, 1);
        let noise = NoiseModel::isotropic(0.2, 0.05);
        for window in [1, 5, 50, MAX_WINDOW] {
            let mut st = ResidualState::new("ur10", window, &noise, None).unwrap();
            let mut seen: Vec<Projection> = Vec::new();
            for (n, s) in samples.iter().enumerate() {
                if n == 150 {
                    st.clear();
                    seen.clear();
                }
                let m = check(s, 1, None).unwrap();
                let (p, sum) = st.push(&m).unwrap();
                seen.push(p);
                let last = &seen[seen.len().saturating_sub(window)..];
                let mut want = Projection::default();
                for q in last.iter().rev() {
                    want.add(q);
                }
                match sum {
                    Some(got) => {
                        assert_eq!(last.len(), window);
                        for j in 0..6 {
                            let tol = 1e-9 * want.i[j].abs().max(1.0);
                            assert!((got.s[j] - want.s[j]).abs() < tol, "window {window} n {n}");
                            assert!((got.i[j] - want.i[j]).abs() < tol, "window {window} n {n}");
                        }
                    }
                    None => assert!(last.len() < window, "window {window} n {n}"),
                }
                // The best suffix, newest first.
                let j = n % 6;
                let (mut s_acc, mut i_acc, mut best) = (0.0, 0.0, (0.0, 0.0, 0usize, 0.0));
                for (k, q) in last.iter().rev().enumerate() {
                    s_acc += q.s[j];
                    i_acc += q.i[j];
                    if i_acc > 0.0 && s_acc * s_acc / i_acc > best.3 {
                        best = (s_acc, i_acc, k + 1, s_acc * s_acc / i_acc);
                    }
                }
                assert_eq!(st.onset_estimate(j), (best.0, best.1, best.2));
            }
        }
    }
}
