//! The slow change of a commissioned cell that is not a joint fault, tracked online: the
//! links' uniform growth as the arm warms (one scale on every a and d, which moves the tool
//! along its position from the base), and the creep of the two registrations, the camera's
//! (the base frame: three translations, two tilts) and the marker body's on the flange (three
//! translations, two tilts at the tool point). The turn of either about its own z axis is left
//! out: the base's is exactly joint 1's zero, the body's about the flange axis exactly
//! joint 6's, so no motion tells them apart and neither may be taken as creep.
//!
//! Each sample the tracker sees (one in `TAKE_EVERY`) gives the whitened least-squares
//! terms of the eleven parameters from its residual against the chain as now tracked; the
//! terms are averaged over exponential windows by their information, and the chain is moved
//! to the estimate every 64 samples. The growth, which a warm-up drives in tens of minutes,
//! has a window of a minute; the creep, which takes hours, one of five minutes. Each waits a
//! fifth of its window before it first moves the chain, so that neither chases the
//! commissioned residual of the few poses of the first seconds (the growth's did: a joint-3
//! offset of 0.01 deg raised in a healthy stream's first two seconds), and the creep's ten
//! parameters do not chase what a warm-up's change leaves in a minute's residual
//! (`docs/commissioning.md` has what each cost). Each of the
//! two is solved with the other held at its current value; the residual is always against
//! both, so the pair settles on the joint solution. A small prior holds the estimate where it
//! is along directions the recent motion does not excite (a tool that keeps its orientation
//! cannot tell the camera's translation from its own). Fixed size, no allocation.
//!
//! A joint offset is never taken in. While the decision is healthy every sample counts; while
//! the reference test suspects a fault not yet raised, none does (the window is long, minutes,
//! against the milliseconds a fault takes to be raised); while a fault is raised on a joint,
//! each sample gives only the information orthogonal to that joint's column (the nuisance
//! and that joint's offset estimated together), so the arm's drift goes on being followed
//! under a fault of any size and length and the fault is not absorbed.
//!
//! A tracker can go on from another's [`TrackedState`] (a restarted daemon): the nuisance
//! and the growth's fit against the joints' temperatures ([`super::thermal`]), which moves
//! the growth to the temperature of the resumed tracker's first sample.

use nalgebra::{Rotation3, SMatrix, SVector, Translation3, Vector3};
use serde::{Deserialize, Serialize};

use super::thermal::GrowthByTemperature;

use crate::residual::Projection;
use crate::residual::projector::{Projector, Whitened, dot};
use jointwatch_kin::Pose;
use jointwatch_kin::fk::ChainFrames;

/// The windows the tracker averages over, in samples of the stream (of which it takes every
/// `TAKE_EVERY`-th).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Windows {
    /// The growth's.
    pub growth: f64,
    /// The creep's.
    pub creep: f64,
}

/// The daemon's windows at 250 Hz: the growth's a minute (long against the milliseconds a
/// fault takes to be raised, short against a warm-up's tens of minutes), the creep's five
/// (a creep of 0.3-0.4 mm an hour at the tool is followed without a false event; one twice
/// as fast is not: `docs/commissioning.md`).
pub const WINDOWS: Windows = Windows {
    growth: 15_000.0,
    creep: 75_000.0,
};
/// The tracker sees every this many samples of the stream: its windows are minutes, so an
/// eighth of their samples still determines it to a few micrometres at the tool (at a few
/// tenths of a millimetre of noise), at an eighth of the cost per sample.
pub(crate) const TAKE_EVERY: u32 = 8;
/// Samples the tracker takes between two updates of the chain (every 64 of the stream).
pub(crate) const UPDATE_EVERY: u32 = 8;
/// The number of parameters.
pub(crate) const PARAMETERS: usize = 11;

/// Each parameter's largest value (the growth of a 40 K rise of aluminium is 9.2e-4; creep
/// beyond a few millimetres or a quarter of a degree is a cell to commission again) and the
/// prior's sigma that keeps the estimate where it is along what the motion does not excite.
const LIMITS: [(f64, f64); PARAMETERS] = [
    (2e-3, 1e-3),
    (5.0, 1.0),
    (5.0, 1.0),
    (5.0, 1.0),
    (0.25, 0.05),
    (0.25, 0.05),
    (5.0, 1.0),
    (5.0, 1.0),
    (5.0, 1.0),
    (0.25, 0.05),
    (0.25, 0.05),
];

/// Which of a sample's information the tracker takes, by the decision on the sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NuisanceGate {
    /// Nothing raised or suspected: all of it.
    Healthy,
    /// A fault raised on this joint (index 0..6): the part its offset cannot explain.
    Raised(usize),
    /// A fault suspected, not yet raised: none.
    Hold,
}

/// The nuisance as tracked: the growth and the two registrations' creep.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Nuisance {
    /// Scale on every link length, less 1.
    pub growth: f64,
    /// The base frame's creep in the world frame: translation mm, then the tilts about the
    /// commissioned base's x and y axes (deg, about its origin).
    pub base: [f64; 5],
    /// The marker body's creep: translation along the flange's axes mm, then the tilts about
    /// the flange's x and y axes at the tool point (deg).
    pub tool: [f64; 5],
}

/// What a tracker needs to go on where another left off (a restarted daemon): the nuisance
/// and what the temperatures told so far. The windows' sums are not kept: the resumed
/// tracker holds the nuisance where it was until its own samples move it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackedState {
    pub nuisance: Nuisance,
    /// The growth against the joints' temperature.
    pub thermal: GrowthByTemperature,
}

impl TrackedState {
    /// Whether every number is finite and within the tracker's limits (a saved state read
    /// back).
    pub(crate) fn is_plausible(&self) -> bool {
        let v = self.nuisance.to_vector();
        self.thermal.is_finite()
            && (0..PARAMETERS).all(|k| v[k].is_finite() && v[k].abs() <= LIMITS[k].0)
    }
}

impl Nuisance {
    fn to_vector(self) -> SVector<f64, PARAMETERS> {
        SVector::from_fn(|k, _| match k {
            0 => self.growth,
            1..=5 => self.base[k - 1],
            _ => self.tool[k - 6],
        })
    }

    fn from_vector(v: &SVector<f64, PARAMETERS>) -> Self {
        Nuisance {
            growth: v[0],
            base: std::array::from_fn(|i| v[1 + i]),
            tool: std::array::from_fn(|i| v[6 + i]),
        }
    }

    /// The base frame crept from `base0`: `x -> o + R (x - o) + t` with `o` its origin.
    pub fn base_frame(&self, base0: &Pose) -> Pose {
        let [tx, ty, tz, rx, ry] = self.base;
        let r0 = base0.rotation;
        let tilt = Rotation3::from_scaled_axis(
            (r0 * Vector3::x()) * rx.to_radians() + (r0 * Vector3::y()) * ry.to_radians(),
        );
        Pose::from_parts(
            Translation3::from(base0.translation.vector + Vector3::new(tx, ty, tz)),
            tilt * r0,
        )
    }

    /// The tool frame (on the flange) crept from `tool0`: moved along the flange's axes, and
    /// turned about the flange's x and y axes at the tool point.
    pub fn tool_frame(&self, tool0: &Pose) -> Pose {
        let [tx, ty, tz, rx, ry] = self.tool;
        let tilt = Rotation3::from_scaled_axis(Vector3::new(rx.to_radians(), ry.to_radians(), 0.0));
        Pose::from_parts(
            Translation3::from(tool0.translation.vector + Vector3::new(tx, ty, tz)),
            tilt * tool0.rotation,
        )
    }
}

/// One sample's inputs, kept until the decision on it says what may be taken: its whitened
/// residual and joint columns, and the frames its nuisance directions come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct NuisanceSample {
    whitened: Whitened,
    projection: Projection,
    /// Base origin, flange origin, tool point (world, mm).
    base_origin: Vector3<f64>,
    flange_origin: Vector3<f64>,
    tool_point: Vector3<f64>,
    /// The base's x and y axes, the flange's x, y and z axes (world).
    base_axes: [Vector3<f64>; 2],
    flange_axes: [Vector3<f64>; 3],
    /// The joints' mean temperature, deg C, where the sample has them.
    mean_temperature_c: Option<f64>,
}

impl NuisanceSample {
    /// The sample at `frames` with its projection and whitened form, and the joints'
    /// temperatures where it has them.
    #[inline]
    pub fn new(
        frames: &ChainFrames,
        projection: Projection,
        whitened: Whitened,
        temperatures_c: Option<&[f64; 6]>,
    ) -> Self {
        let (b, f) = (&frames.joint[0], &frames.joint[6]);
        let axis = |p: &Pose, i: usize| p.rotation.matrix().column(i).into_owned();
        NuisanceSample {
            whitened,
            projection,
            base_origin: b.translation.vector,
            flange_origin: f.translation.vector,
            tool_point: frames.tool.translation.vector,
            base_axes: [axis(b, 0), axis(b, 1)],
            flange_axes: [axis(f, 0), axis(f, 1), axis(f, 2)],
            mean_temperature_c: temperatures_c.map(|t| t.iter().sum::<f64>() / 6.0),
        }
    }

    /// The eleven directions whitened (linear rows mm, angular rows deg per unit).
    #[inline]
    fn directions(&self, u: &Projector) -> [[f64; 6]; PARAMETERS] {
        let lin = |v: Vector3<f64>| [v.x, v.y, v.z, 0.0, 0.0, 0.0];
        // A turn about axis `a` through `o`, per degree: the joint columns' form.
        let turn = |a: &Vector3<f64>, o: &Vector3<f64>| {
            let l = a.cross(&(self.tool_point - o)) * std::f64::consts::PI / 180.0;
            [l.x, l.y, l.z, a.x, a.y, a.z]
        };
        let at_tool = |a: &Vector3<f64>| [0.0, 0.0, 0.0, a.x, a.y, a.z];
        let [bx, by] = &self.base_axes;
        let [fx, fy, fz] = &self.flange_axes;
        [
            lin(self.flange_origin - self.base_origin),
            lin(Vector3::x()),
            lin(Vector3::y()),
            lin(Vector3::z()),
            turn(bx, &self.base_origin),
            turn(by, &self.base_origin),
            lin(*fx),
            lin(*fy),
            lin(*fz),
            at_tool(fx),
            at_tool(fy),
        ]
        .map(|c| u.whiten(&c))
    }
}

/// The creep's parameters (all but the growth).
const CREEP: usize = PARAMETERS - 1;

/// The tracker.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct NuisanceTracker {
    /// The estimate the chain is moved by.
    theta: SVector<f64, PARAMETERS>,
    /// Exponentially weighted sums of each sample's `c^T W (r + c theta)` and `c^T W c`
    /// for the growth, and the same for the creep's ten parameters.
    growth_eta: f64,
    growth_info: f64,
    creep_eta: SVector<f64, CREEP>,
    creep_info: SMatrix<f64, CREEP, CREEP>,
    /// The weight kept per sample, growth and creep.
    keep: (f64, f64),
    /// Samples taken before the creep may move the chain, and those taken so far (a fifth of
    /// its window: the creep's ten parameters are not fitted to the few poses of the first
    /// seconds, whose commissioned residual they would take for creep).
    creep_settle: u32,
    /// The same for the growth: a fifth of its window (it too would take the commissioned
    /// residual of the first seconds' few poses for a growth; a warm-up moves it by
    /// micrometres in that time).
    growth_settle: u32,
    taken: u32,
    since_update: u32,
    /// The growth against the joints' mean temperature, where the samples have them.
    thermal: GrowthByTemperature,
    /// Resumed from a saved state and no sample taken since: the first temperature moves the
    /// growth along the fitted line.
    resumed: bool,
}

impl NuisanceTracker {
    /// A tracker averaging over about `windows` samples.
    pub fn new(windows: Windows) -> Self {
        let every = f64::from(TAKE_EVERY);
        let keep = |n: f64| 1.0 - 1.0 / (n / every).max(1.0);
        NuisanceTracker {
            theta: SVector::zeros(),
            growth_eta: 0.0,
            growth_info: 0.0,
            creep_eta: SVector::zeros(),
            creep_info: SMatrix::zeros(),
            keep: (keep(windows.growth), keep(windows.creep)),
            creep_settle: (windows.creep / 5.0 / every).clamp(1.0, f64::from(u32::MAX)) as u32,
            growth_settle: (windows.growth / 5.0 / every).clamp(1.0, f64::from(u32::MAX)) as u32,
            taken: 0,
            since_update: 0,
            thermal: GrowthByTemperature::default(),
            resumed: false,
        }
    }

    /// Goes on from `saved` (checked with [`TrackedState::is_plausible`]): the nuisance is
    /// held there, the creep waits for its own samples as at a start, and the first sample's
    /// temperature moves the growth along the saved fit when there is one.
    pub fn resume(&mut self, saved: &TrackedState) {
        self.theta = saved.nuisance.to_vector();
        self.thermal = saved.thermal;
        self.resumed = true;
    }

    /// What a resumed tracker would need to go on from here.
    pub fn tracked_state(&self) -> TrackedState {
        TrackedState {
            nuisance: self.nuisance(),
            thermal: self.thermal,
        }
    }

    /// The growth per K of the joints' mean temperature fitted so far, once it is known.
    pub fn growth_per_k(&self) -> Option<f64> {
        self.thermal.slope_per_k()
    }

    /// The nuisance tracked.
    pub fn nuisance(&self) -> Nuisance {
        Nuisance::from_vector(&self.theta)
    }

    /// Takes `sample` in as `gate` allows (its residual against the chain moved by
    /// [`Self::nuisance`]); returns the new nuisance when the chain is to be moved to it.
    #[inline]
    pub fn take(
        &mut self,
        sample: &NuisanceSample,
        gate: NuisanceGate,
        u: &Projector,
    ) -> Option<Nuisance> {
        let beside = match gate {
            NuisanceGate::Hold => return None,
            NuisanceGate::Healthy => None,
            NuisanceGate::Raised(j) => Some(j),
        };
        if let Some(moved) = self.take_temperature(sample.mean_temperature_c) {
            return Some(moved);
        }
        let c = sample.directions(u);
        let r = &sample.whitened.residual;
        let mut b = SVector::<f64, PARAMETERS>::from_fn(|k, _| dot(&c[k], r));
        let mut h = SMatrix::<f64, PARAMETERS, PARAMETERS>::zeros();
        for k in 0..PARAMETERS {
            for l in k..PARAMETERS {
                let v = dot(&c[k], &c[l]);
                h[(k, l)] = v;
                h[(l, k)] = v;
            }
        }
        // Beside a raised joint: the Schur complement of its column, so that its offset,
        // whatever its size, moves the estimate not at all.
        if let Some(j) = beside {
            let (s, i) = (sample.projection.s[j], sample.projection.i[j]);
            if i > 0.0 {
                let uj = &sample.whitened.joints[j];
                let g = SVector::<f64, PARAMETERS>::from_fn(|k, _| dot(&c[k], uj));
                b -= g * (s / i);
                h -= g * g.transpose() / i;
            }
        }
        if !(b.iter().all(|v| v.is_finite()) && h.iter().all(|v| v.is_finite())) {
            return None;
        }
        // The sample's estimate of each part, the other held where it is, is the current one
        // plus its step: keep the information-weighted mean of those estimates.
        let (kg, kc) = self.keep;
        self.growth_eta = self.growth_eta * kg + b[0] + h[(0, 0)] * self.theta[0];
        self.growth_info = self.growth_info * kg + h[(0, 0)];
        let hc = h.fixed_view::<CREEP, CREEP>(1, 1);
        let creep = self.theta.fixed_rows::<CREEP>(1);
        self.creep_eta = self.creep_eta * kc + b.fixed_rows::<CREEP>(1) + hc * creep;
        self.creep_info = self.creep_info * kc + hc;
        self.taken = self.taken.saturating_add(1);
        self.since_update += 1;
        if self.since_update < UPDATE_EVERY {
            return None;
        }
        self.since_update = 0;
        self.solve()
    }

    /// Takes a sample's mean temperature into the fit's lagged mean. A resumed tracker's first
    /// sample moves the growth to where the fit puts this temperature, and returns it.
    #[inline]
    fn take_temperature(&mut self, mean_c: Option<f64>) -> Option<Nuisance> {
        let resumed = std::mem::take(&mut self.resumed);
        let t = mean_c?;
        if resumed {
            let moved = self.thermal.growth_at(t, self.theta[0]);
            self.thermal.restart_lag_at(t);
            let g = moved?;
            self.theta[0] = g.clamp(-LIMITS[0].0, LIMITS[0].0);
            return Some(self.nuisance());
        }
        self.thermal.take_temperature(t, self.keep.0);
        None
    }

    /// The estimate from the sums, held where it is by the prior along what they do not
    /// determine (the creep held as it is until it has settled); `None` (nothing moved) if
    /// the creep's system is not positive definite.
    fn solve(&mut self) -> Option<Nuisance> {
        let prior = SVector::<f64, PARAMETERS>::from_fn(|k, _| LIMITS[k].1.powi(-2));
        let growth = if self.taken < self.growth_settle {
            self.theta[0]
        } else {
            (self.growth_eta + prior[0] * self.theta[0]) / (self.growth_info + prior[0])
        };
        let held = self.theta.fixed_rows::<CREEP>(1).into_owned();
        let creep = if self.taken < self.creep_settle {
            held
        } else {
            let pc = prior.fixed_rows::<CREEP>(1);
            let a = self.creep_info + SMatrix::from_diagonal(&pc);
            a.cholesky()?
                .solve(&(self.creep_eta + pc.component_mul(&held)))
        };
        if !(growth.is_finite() && creep.iter().all(|v| v.is_finite())) {
            return None;
        }
        let solved = |k: usize| if k == 0 { growth } else { creep[k - 1] };
        self.theta = SVector::from_fn(|k, _| solved(k).clamp(-LIMITS[k].0, LIMITS[k].0));
        self.thermal.take_growth(self.theta[0]);
        Some(self.nuisance())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::residual::NoiseModel;
    use jointwatch_kin::RobotModel;
    use jointwatch_kin::fk::Chain;
    use rand::rngs::ChaCha8Rng;
    use rand::{RngExt, SeedableRng};

    /// A nominal arm whose links have grown and whose registrations have crept, seen through
    /// a chain that the tracker moves, with a joint offset `(joint, deg)` raised beside the
    /// tracker (`raised`) or unseen by the decision. Returns what was tracked and the offset
    /// the joint's test still sees over the last 500 samples.
    fn run(truth: &Nuisance, offset: Option<(usize, f64)>, raised: bool) -> (Nuisance, f64) {
        let m = RobotModel::ur10();
        let mut real = m.clone();
        for j in &mut real.joints {
            j.a_mm *= 1.0 + truth.growth;
            j.d_mm *= 1.0 + truth.growth;
        }
        let (base0, tool0) = (m.base_frame(), m.tool_frame());
        let mut real_chain = Chain::new(&real);
        real_chain.set_frames(truth.base_frame(&base0), truth.tool_frame(&tool0));
        let u = Projector::new(&NoiseModel::isotropic(0.2, 0.05).information().unwrap()).unwrap();
        let mut chain = Chain::new(&m);
        let mut t = NuisanceTracker::new(Windows {
            growth: 2000.0,
            creep: 2000.0,
        });
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (joint, deg) = offset.unwrap_or((0, 0.0));
        let gate = if raised {
            NuisanceGate::Raised(joint)
        } else {
            NuisanceGate::Healthy
        };
        let (mut s, mut i) = (0.0, 0.0);
        for k in 0..3000 {
            let q: [f64; 6] = std::array::from_fn(|i| {
                rng.random_range(-150.0..150.0) * if i == 1 { 0.5 } else { 1.0 }
            });
            let mut qt = q;
            qt[joint] += deg;
            let seen = real_chain.frames(&qt).tool;
            let frames = chain.frames(&q);
            let (p, w) = u.project_whitened(&frames, &seen.translation.vector, &seen.rotation);
            if k >= 2500 {
                s += p.s[joint];
                i += p.i[joint];
            }
            if let Some(n) = t.take(&NuisanceSample::new(&frames, p, w, None), gate, &u) {
                chain.set_length_scale(1.0 + n.growth);
                chain.set_frames(n.base_frame(&base0), n.tool_frame(&tool0));
            }
        }
        (t.nuisance(), s / i)
    }

    /// The growth is not moved before a fifth of its window has been taken: fitted on the
    /// first few poses, it takes their commissioned residual for a growth.
    #[test]
    fn the_growth_waits_for_a_fifth_of_its_window() {
        let m = RobotModel::ur10();
        let mut real = m.clone();
        for j in &mut real.joints {
            (j.a_mm, j.d_mm) = (j.a_mm * (1.0 + 3e-4), j.d_mm * (1.0 + 3e-4));
        }
        let (real_chain, mut chain) = (Chain::new(&real), Chain::new(&m));
        let u = Projector::new(&NoiseModel::isotropic(0.2, 0.05).information().unwrap()).unwrap();
        let windows = Windows {
            growth: 2000.0,
            creep: 1e6,
        };
        let settle = (windows.growth / 5.0 / f64::from(TAKE_EVERY)) as usize;
        let mut t = NuisanceTracker::new(windows);
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let mut first_moved = None;
        for k in 0..400 {
            let q: [f64; 6] = std::array::from_fn(|_| rng.random_range(-150.0..150.0));
            let seen = real_chain.frames(&q).tool;
            let frames = chain.frames(&q);
            let (p, w) = u.project_whitened(&frames, &seen.translation.vector, &seen.rotation);
            let sample = NuisanceSample::new(&frames, p, w, None);
            if let Some(n) = t.take(&sample, NuisanceGate::Healthy, &u) {
                chain.set_length_scale(1.0 + n.growth);
                if n.growth != 0.0 {
                    first_moved.get_or_insert(k + 1);
                }
            }
        }
        let moved = first_moved.expect("the growth is found once it may move");
        assert!(
            moved >= settle,
            "moved after {moved} samples, before {settle}"
        );
        assert!(
            (t.nuisance().growth - 3e-4).abs() < 2e-5,
            "{:?}",
            t.nuisance()
        );
    }

    fn truth() -> Nuisance {
        Nuisance {
            growth: 3e-4,
            base: [0.3, -0.2, 0.25, 0.02, -0.015],
            tool: [0.1, -0.08, 0.12, -0.02, 0.01],
        }
    }

    fn assert_near(got: &Nuisance, want: &Nuisance, what: &str) {
        assert!((got.growth - want.growth).abs() < 2e-6, "{what}: {got:?}");
        for i in 0..5 {
            let tol = if i < 3 { 2e-3 } else { 2e-4 };
            assert!(
                (got.base[i] - want.base[i]).abs() < tol,
                "{what}: base {i} {got:?}"
            );
            assert!(
                (got.tool[i] - want.tool[i]).abs() < tol,
                "{what}: tool {i} {got:?}"
            );
        }
    }

    #[test]
    fn the_growth_and_creep_are_found_and_a_raised_offset_is_not_taken() {
        assert_near(&run(&truth(), None, false).0, &truth(), "healthy");
        for j in 0..6 {
            let (got, seen) = run(&truth(), Some((j, 0.1)), true);
            let what = format!("beside joint {}", j + 1);
            assert_near(&got, &truth(), &what);
            // And the joint's test still sees all of its offset.
            assert!((seen - 0.1).abs() < 0.005, "{what}: {seen}");
        }
    }

    #[test]
    fn the_turns_that_are_joint_zeros_are_not_creep() {
        // A joint-1 or joint-6 offset that the decision never raised, taken as healthy
        // running for minutes: the turn that is exactly its zero is no creep parameter, so
        // nearly all of it stays in view of the joint's test (0.191 and 0.200 of 0.2 deg
        // here; the creep takes only the part of joint 1's column its tilts and
        // translations share over the motion).
        for j in [0, 5] {
            let (_, seen) = run(&Nuisance::default(), Some((j, 0.2)), false);
            assert!(seen > 0.18, "joint {}: {seen}", j + 1);
        }
    }

    /// A tracker resumed from a saved state holds it; where the samples have temperatures and
    /// the saved fit has a slope, the first one moves the growth along it (the arm cooled by
    /// 5 K while the daemon was down), and nothing else.
    #[test]
    fn a_resumed_tracker_goes_on_from_the_saved_state_and_its_temperature() {
        let mut thermal = GrowthByTemperature::default();
        for k in 0..=5000 {
            // A warm-up from 25 to 35 deg C at 2e-5 per K (no lag: the weight kept is 0).
            let t = 25.0 + 10.0 * f64::from(k) / 5000.0;
            thermal.take_temperature(t, 0.0);
            thermal.take_growth(2e-5 * (t - 25.0));
        }
        let saved = TrackedState {
            nuisance: Nuisance {
                growth: 2e-4,
                ..truth()
            },
            thermal,
        };
        assert!(saved.is_plausible());
        let m = RobotModel::ur10();
        let u = Projector::new(&NoiseModel::isotropic(0.2, 0.05).information().unwrap()).unwrap();
        let frames = m.frames(&[10.0, -80.0, 70.0, -60.0, 80.0, 20.0]);
        let (p, w) = u.project_whitened(
            &frames,
            &frames.tool.translation.vector,
            &frames.tool.rotation,
        );
        let windows = Windows {
            growth: 2000.0,
            creep: 2000.0,
        };
        let at_30 = NuisanceSample::new(&frames, p, w, Some(&[30.0; 6]));
        let mut t = NuisanceTracker::new(windows);
        t.resume(&saved);
        assert_eq!(t.nuisance(), saved.nuisance);
        let moved = t.take(&at_30, NuisanceGate::Healthy, &u).unwrap();
        assert!((moved.growth - 1e-4).abs() < 1e-9, "{moved:?}");
        assert_eq!(
            (moved.base, moved.tool),
            (saved.nuisance.base, saved.nuisance.tool)
        );
        // Only the first sample: the next ones are the tracker's own again.
        assert_eq!(t.take(&at_30, NuisanceGate::Healthy, &u), None);
        // Without temperatures the first sample moves nothing.
        let mut t = NuisanceTracker::new(windows);
        t.resume(&saved);
        let no_temperature = NuisanceSample::new(&frames, p, w, None);
        assert_eq!(t.take(&no_temperature, NuisanceGate::Healthy, &u), None);
        assert_eq!(t.nuisance(), saved.nuisance);
        // A state beyond what a tracker holds is not plausible.
        let mut wild = saved;
        wild.nuisance.base[0] = 50.0;
        assert!(!wild.is_plausible());
        wild.nuisance.base[0] = f64::NAN;
        assert!(!wild.is_plausible());
    }

    #[test]
    fn nonsense_is_not_taken() {
        let m = RobotModel::ur10();
        let u = Projector::new(&NoiseModel::isotropic(0.2, 0.05).information().unwrap()).unwrap();
        let frames = m.frames(&[10.0, -80.0, 70.0, -60.0, 80.0, 20.0]);
        let (p, mut w) = u.project_whitened(
            &frames,
            &frames.tool.translation.vector,
            &frames.tool.rotation,
        );
        w.residual[2] = f64::NAN;
        let mut t = NuisanceTracker::new(Windows {
            growth: 10.0,
            creep: 10.0,
        });
        for _ in 0..2 * UPDATE_EVERY {
            assert_eq!(
                t.take(
                    &NuisanceSample::new(&frames, p, w, None),
                    NuisanceGate::Healthy,
                    &u
                ),
                None
            );
        }
        assert_eq!(t.nuisance(), Nuisance::default());
    }
}
