//! The commissioning fit: Levenberg-Marquardt on the whitened pose residuals of a healthy
//! recording, over the parameters of [`super::params`], each step taken only in the directions
//! the recording identifies (`super::spectrum`); the dependent combinations stay at the
//! starting model. A recording that leaves more unidentified than the model's structural
//! dependencies, or whose calibrated model would be uncertain by more than
//! `PREDICTION_SD_LIMIT` of the noise somewhere in its working range, is refused with what
//! motion to add. With compliance, each joint's turn under gravity's torque is fitted with the
//! geometry (an elasto-geometric calibration): a joint whose load the recording hardly varies
//! is reported as not excited and held rigid.

use nalgebra::{DMatrix, DVector, Matrix6, Rotation3, Vector3, Vector6};

use super::ident::jacobian;
use super::params::{Param, Scope, apply, parameters, values};
use super::spectrum::{Spectrum, groups, joints_of, structural_spectrum, worst_prediction};
use super::track::JointTrack;
use crate::residual::{NoiseModel, residual};
use jointwatch_kin::gravity::deflected;
use jointwatch_kin::{Joints, Payload, RobotModel};

/// Largest standard deviation of the calibrated model's own error anywhere in the recording's
/// joint ranges, in units of the per-sample noise: beyond it the recording does not pin the
/// model down well enough for a detector that averages 50 samples.
pub(crate) const PREDICTION_SD_LIMIT: f64 = 0.1;
/// The stream delay is searched within +-this, ms.
pub const MAX_DELAY_MS: f64 = 100.0;
/// A joint whose load varies by less than this over a recording (between its 5th and 95th
/// percentiles, so that noise and the drives' friction in measured torques do not count as
/// excitation), Nm, does not excite its compliance: it is held rigid and reported.
pub const MIN_LOAD_RANGE_NM: f64 = 5.0;
/// Fewest usable rows and seconds a commissioning recording must have.
pub(crate) const MIN_ROWS: usize = 1000;
/// See [`MIN_ROWS`].
pub(crate) const MIN_SECONDS: f64 = 20.0;

/// One measured pose of a recording.
#[derive(Debug, Clone, Copy)]
pub struct Observation {
    /// The pose's time stamp, s.
    pub t_s: f64,
    /// Measured tool position, mm, base frame.
    pub position: Vector3<f64>,
    /// Measured tool orientation.
    pub rotation: Rotation3<f64>,
    /// Gravity's torque on each joint at this pose, Nm (minus the drives' torques where the
    /// controller reports them, else the gravity model with the payload it is set to): what
    /// a joint's compliance turns it by.
    pub load_nm: [f64; 6],
}

/// What the fit may move and where it starts.
#[derive(Debug, Clone, Copy)]
pub struct FitOptions {
    /// Which parameters.
    pub scope: Scope,
    /// Whether the stream delay is estimated.
    pub delay: bool,
    /// Whether the joints' compliances are fitted (with [`Scope::Full`]).
    pub compliance: bool,
    /// The heaviest payload of the recording, for the commissioned model's uncertainty where
    /// the arm works.
    pub(crate) heaviest_payload: Payload,
    /// The most the model's error may reach where the arm works, noise sigmas
    /// ([`PREDICTION_SD_LIMIT`] to commission).
    pub(crate) max_prediction_sd: f64,
}

/// A joint whose compliance the recording does not excite.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Unexcited {
    /// The joint, 1..6.
    pub joint: usize,
    /// How much its load varied over the recording, Nm.
    pub load_range_nm: f64,
}

/// One parameter's estimate.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Estimate {
    /// Its name (`joint2.d_mm`, `base.rz_deg`, `delay_ms`).
    pub name: String,
    /// Change against the starting model (mm, deg or ms).
    pub value: f64,
    /// Standard error; `None` when the recording cannot identify it on its own.
    pub standard_error: Option<f64>,
}

/// The outcome of a fit.
#[derive(Debug, Clone)]
pub struct Fitted {
    /// The calibrated model.
    pub model: RobotModel,
    /// The stream delay, ms (0 when not estimated).
    pub delay_ms: f64,
    /// Its standard error, ms.
    pub delay_se_ms: Option<f64>,
    /// Every parameter.
    pub estimates: Vec<Estimate>,
    /// Groups of parameters no recording can tell apart (held at the starting model).
    pub(crate) structural_groups: Vec<Vec<String>>,
    /// Directions the recording identifies, and the model's structural rank.
    pub rank: usize,
    /// The most any recording can identify.
    pub structural_rank: usize,
    /// Largest standard deviation of the calibrated model's error in the recording's joint
    /// ranges, in noise sigmas.
    pub worst_prediction_sd: f64,
    /// Residual noise after the fit.
    pub noise: NoiseModel,
    /// Residual RMS per axis at the start (mm, deg).
    pub rms_before: [f64; 6],
    /// Residual RMS per axis after the fit.
    pub rms_after: [f64; 6],
    /// Observations used.
    pub used: usize,
    /// Iterations over both passes.
    pub(crate) iterations: usize,
    /// Each joint's range in the recording, deg.
    pub(crate) joint_range_deg: Joints,
    /// The joints whose compliance was not fitted for want of a varying load (with
    /// compliance asked for).
    pub unexcited_compliance: Vec<Unexcited>,
}

/// Why a recording cannot be commissioned from.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// Too few rows or seconds.
    #[error(
        "the recording has {rows} usable rows over {seconds:.1} s; commissioning needs at least {MIN_ROWS} rows over {MIN_SECONDS} s of motion"
    )]
    TooShort {
        /// Usable rows.
        rows: usize,
        /// Their span, s.
        seconds: f64,
    },
    /// The recording leaves combinations unidentified that a richer one would identify.
    #[error(
        "the recording does not move the arm enough: {extra} parameter combination(s) beyond the {structural} no recording identifies are left undetermined, mostly of joint(s) {joints}; each joint's range of motion was {ranges}. Record a program that moves every joint through at least 30 deg in varied combinations (for example `jointwatch produce emulate --program random` on an emulated cell){load_hint}"
    )]
    NotExcited {
        /// What to add when a joint's compliance cannot be told from its geometry (else
        /// empty).
        load_hint: String,
        /// Unidentified directions beyond the structural ones.
        extra: usize,
        /// The structural ones.
        structural: usize,
        /// The joints whose parameters make up most of them.
        joints: String,
        /// Each joint's range, formatted.
        ranges: String,
    },
    /// Identified, but too loosely.
    #[error(
        "the recording pins the arm's model down too loosely: its error could reach {sd:.2} noise sigmas (limit {PREDICTION_SD_LIMIT}) where the arm works, mostly through joint(s) {joints}; record longer, or move joint(s) {joints} through more of their range"
    )]
    IllConditioned {
        /// The worst prediction standard deviation.
        sd: f64,
        /// The joints behind the weakest direction.
        joints: String,
    },
    /// The delay came out beyond the search range.
    #[error(
        "the pose stream is {0:.1} ms off the joint stream, beyond the +-{MAX_DELAY_MS} ms commissioning searches: check the time stamps"
    )]
    DelayOutOfRange(f64),
}

/// The normal equations of one evaluation.
struct Normal {
    a: DMatrix<f64>,
    b: DVector<f64>,
    cost: f64,
    used: usize,
}

/// Upper triangular `U` with `U^T U = W`.
fn whitener(noise: &NoiseModel) -> Matrix6<f64> {
    let w = noise.information().unwrap_or_else(|| {
        NoiseModel::isotropic(0.3, 0.05)
            .information()
            .expect("regular")
    });
    let l = w
        .cholesky()
        .map(|c| c.unpack())
        .unwrap_or_else(Matrix6::identity);
    l.transpose()
}

struct Problem<'a> {
    obs: &'a [Observation],
    track: &'a JointTrack,
    params: Vec<Param>,
}

impl Problem<'_> {
    /// Residuals (measured minus model) at the current state, one per usable observation, in
    /// order.
    fn residuals(&self, model: &RobotModel, delay_ms: f64) -> Vec<Vector6<f64>> {
        let mut hint = 0;
        self.obs
            .iter()
            .filter_map(|o| {
                let (q, _) = self.track.at(o.t_s - 1e-3 * delay_ms, &mut hint)?;
                let q = bent(model, &q, o);
                Some(residual(&o.position, &o.rotation, &model.fk(&q)))
            })
            .collect()
    }

    /// The normal equations (or, without `jac`, only the cost) over a range of observations.
    fn accumulate_range(
        &self,
        model: &RobotModel,
        delay_ms: f64,
        u: &Matrix6<f64>,
        jac: bool,
        range: std::ops::Range<usize>,
    ) -> Normal {
        let np = self.params.len();
        let mut n = Normal {
            a: DMatrix::zeros(if jac { np } else { 0 }, if jac { np } else { 0 }),
            b: DVector::zeros(if jac { np } else { 0 }),
            cost: 0.0,
            used: 0,
        };
        let mut cols = vec![[0.0; 6]; np];
        let mut h = DMatrix::<f64>::zeros(6, np);
        let mut hint = 0;
        for o in &self.obs[range] {
            let Some((q, qdot)) = self.track.at(o.t_s - 1e-3 * delay_ms, &mut hint) else {
                continue;
            };
            let q = bent(model, &q, o);
            let tool = if jac {
                jacobian(model, &q, &qdot, &o.load_nm, &self.params, &mut cols)
            } else {
                model.fk(&q)
            };
            let r = residual(&o.position, &o.rotation, &tool);
            let e = u * r;
            n.cost += e.norm_squared();
            n.used += 1;
            if !jac {
                continue;
            }
            for (c, col) in cols.iter().enumerate() {
                let g = Vector6::from_column_slice(col);
                h.set_column(c, &(u * g));
            }
            // A += H^T H (upper triangle), b += H^T e.
            for i in 0..np {
                let hi = h.column(i);
                n.b[i] += hi.dot(&e);
                for j in i..np {
                    n.a[(i, j)] += hi.dot(&h.column(j));
                }
            }
        }
        n
    }

    /// [`Self::accumulate_range`] over every observation, split across the cores.
    fn accumulate(&self, model: &RobotModel, delay_ms: f64, u: &Matrix6<f64>, jac: bool) -> Normal {
        let threads = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .clamp(1, 8);
        let len = self.obs.len();
        let chunk = len.div_ceil(threads).max(1);
        let parts: Vec<Normal> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..len)
                .step_by(chunk)
                .map(|start| {
                    let end = (start + chunk).min(len);
                    s.spawn(move || self.accumulate_range(model, delay_ms, u, jac, start..end))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("accumulation does not panic"))
                .collect()
        });
        let mut it = parts.into_iter();
        let mut total = it.next().expect("at least one part");
        for p in it {
            if jac {
                total.a += p.a;
                total.b += p.b;
            }
            total.cost += p.cost;
            total.used += p.used;
        }
        if jac {
            for i in 0..total.a.nrows() {
                for j in 0..i {
                    total.a[(i, j)] = total.a[(j, i)];
                }
            }
        }
        total
    }
}

/// The joints where they are under the observation's load, by the model's compliance.
fn bent(model: &RobotModel, q: &Joints, o: &Observation) -> Joints {
    match &model.compliance_deg_per_knm {
        Some(c) => deflected(q, c, &o.load_nm),
        None => *q,
    }
}

/// The compliances the recording excites (joints 2-6 whose load varies by
/// [`MIN_LOAD_RANGE_NM`] or more between its 5th and 95th percentiles), and the joints it
/// does not.
fn excited_compliance(obs: &[Observation]) -> (Vec<Param>, Vec<Unexcited>) {
    let (mut fitted, mut not) = (Vec::new(), Vec::new());
    for i in 1..6 {
        let mut load: Vec<f64> = obs.iter().map(|o| o.load_nm[i]).collect();
        load.sort_by(f64::total_cmp);
        let n = load.len();
        let range = if n == 0 {
            0.0
        } else {
            load[n * 19 / 20] - load[n / 20]
        };
        if range >= MIN_LOAD_RANGE_NM {
            fitted.push(Param::Compliance(i));
        } else {
            not.push(Unexcited {
                joint: i + 1,
                load_range_nm: range,
            });
        }
    }
    (fitted, not)
}

/// Levenberg-Marquardt from `model`/`delay` under whitener `u`; returns the iterations taken.
fn minimise(
    prob: &Problem,
    model: &mut RobotModel,
    delay_ms: &mut f64,
    u: &Matrix6<f64>,
    max_iter: usize,
) -> usize {
    let mut mu = 1e-4;
    for iter in 0..max_iter {
        let n = prob.accumulate(model, *delay_ms, u, true);
        let spectrum = Spectrum::of(&n.a);
        let per_row = n.cost / n.used.max(1) as f64;
        let mut accepted = None;
        for _ in 0..12 {
            let step = spectrum.step(&n.b, mu);
            let (mut m, mut d) = (model.clone(), *delay_ms);
            apply(&mut m, &mut d, &prob.params, step.as_slice());
            let t = prob.accumulate(&m, d, u, false);
            let c = t.cost / t.used.max(1) as f64;
            if t.used > 0 && c < per_row {
                accepted = Some((m, d, c));
                mu = (mu / 3.0).max(1e-12);
                break;
            }
            mu *= 8.0;
        }
        let Some((m, d, c)) = accepted else {
            return iter + 1;
        };
        *model = m;
        *delay_ms = d;
        if per_row - c < 1e-10 * per_row.max(1e-300) {
            return iter + 1;
        }
    }
    max_iter
}

/// The residual covariance and per-axis RMS of residuals.
fn stats(rs: &[Vector6<f64>]) -> (NoiseModel, [f64; 6]) {
    let n = rs.len().max(2) as f64;
    let mean = rs.iter().fold(Vector6::zeros(), |a, r| a + r) / n;
    let mut cov = [[0.0; 6]; 6];
    let mut ms = [0.0; 6];
    for r in rs {
        let d = r - mean;
        for a in 0..6 {
            ms[a] += r[a] * r[a] / n;
            for b in 0..6 {
                cov[a][b] += d[a] * d[b] / (n - 1.0);
            }
        }
    }
    (NoiseModel { covariance: cov }, ms.map(f64::sqrt))
}

/// Fits `start` (in the UR joint convention) to a healthy recording: observations and the
/// joints' track, both on one clock.
// Long (181 lines): one sequence over the shared problem, whitener and spectrum: usable rows,
// two minimisation passes, the excitation and conditioning checks, then the estimates
pub fn fit(
    start: &RobotModel,
    obs: &[Observation],
    track: &JointTrack,
    opts: FitOptions,
) -> Result<Fitted, FitError> {
    // Keep the poses whose instant has joints around it for any delay searched.
    let margin = 1e-3 * if opts.delay { MAX_DELAY_MS } else { 0.0 };
    let mut hint = 0;
    let usable: Vec<Observation> = obs
        .iter()
        .copied()
        .filter(|o| {
            track.at(o.t_s - margin, &mut hint).is_some()
                && track.at(o.t_s + margin, &mut 0).is_some()
        })
        .collect();
    let seconds = match (usable.first(), usable.last()) {
        (Some(a), Some(b)) => b.t_s - a.t_s,
        _ => 0.0,
    };
    if usable.len() < MIN_ROWS || seconds < MIN_SECONDS {
        return Err(FitError::TooShort {
            rows: usable.len(),
            seconds,
        });
    }
    let mut params = parameters(start, opts.scope, opts.delay);
    let mut unexcited_compliance = Vec::new();
    if opts.compliance && opts.scope == Scope::Full {
        let (fitted, not) = excited_compliance(&usable);
        params.extend(fitted);
        unexcited_compliance = not;
    }
    let prob = Problem {
        obs: &usable,
        track,
        params,
    };
    let rms_before = stats(&prob.residuals(start, 0.0)).1;
    let mut model = start.clone();
    let mut delay_ms = 0.0;
    let u0 = whitener(&NoiseModel::isotropic(0.3, 0.05));
    if opts.delay {
        delay_ms = coarse_delay(&prob, start, &u0);
    }
    let mut iterations = minimise(&prob, &mut model, &mut delay_ms, &u0, 40);
    // Second pass under the noise the first one leaves.
    let (noise0, _) = stats(&prob.residuals(&model, delay_ms));
    let u1 = whitener(&noise0);
    iterations += minimise(&prob, &mut model, &mut delay_ms, &u1, 20);
    if delay_ms.abs() > MAX_DELAY_MS {
        return Err(FitError::DelayOutOfRange(delay_ms));
    }
    let rs = prob.residuals(&model, delay_ms);
    let (noise, rms_after) = stats(&rs);
    let u = whitener(&noise);
    let normal = prob.accumulate(&model, delay_ms, &u, true);
    let spectrum = Spectrum::of(&normal.a);
    let np = prob.params.len();
    // What no recording can identify, against what this one does not.
    let geo: Vec<Param> = prob
        .params
        .iter()
        .copied()
        .filter(|p| *p != Param::Delay)
        .collect();
    let structural = structural_spectrum(&model, &geo, &u);
    let structural_rank = structural.rank() + usize::from(opts.delay);
    let rank = spectrum.rank();
    let joint_range_deg = track.ranges();
    let ranges = joint_range_deg
        .iter()
        .enumerate()
        .map(|(i, r)| format!("joint {} {r:.1} deg", i + 1))
        .collect::<Vec<_>>()
        .join(", ");
    if rank < structural_rank {
        // The directions this recording leaves that generic motion would identify.
        let ps = {
            let p = structural.null_projector();
            // Embed in the full parameter space (the delay, if any, is last).
            DMatrix::from_fn(np, np, |i, j| {
                if i < geo.len() && j < geo.len() {
                    p[(i, j)]
                } else {
                    0.0
                }
            })
        };
        let extra: Vec<DVector<f64>> = (0..np)
            .filter(|&k| !spectrum.identified(k))
            .map(|k| {
                let v: DVector<f64> = spectrum.eig.eigenvectors.column(k).into();
                &v - &ps * &v
            })
            .filter(|v| v.norm() > 0.3)
            .collect();
        let compliance: Vec<(usize, &Param)> = prob
            .params
            .iter()
            .enumerate()
            .filter(|(_, p)| matches!(p, Param::Compliance(_)))
            .collect();
        let bent: Vec<String> = compliance
            .iter()
            .filter(|(k, _)| extra.iter().any(|v| v[*k].abs() > 0.3))
            .filter_map(|(_, p)| p.joint().map(|j| j.to_string()))
            .collect();
        let load_hint = if bent.is_empty() {
            String::new()
        } else {
            format!(
                "; and vary the load on joint(s) {}: configurations that load and unload them, or a payload change, so that their compliance can be told from their geometry (or commission with --rigid)",
                bent.join(", ")
            )
        };
        return Err(FitError::NotExcited {
            load_hint,
            extra: rank.abs_diff(structural_rank),
            structural: np - structural_rank,
            joints: joints_of(&prob.params, &extra),
            ranges,
        });
    }
    let cov = spectrum.covariance();
    let worst = worst_prediction(
        &model,
        &prob.params,
        &u,
        &cov,
        track,
        &opts.heaviest_payload,
    );
    if worst > opts.max_prediction_sd {
        let weakest = (0..np)
            .filter(|&k| spectrum.identified(k))
            .min_by(|&a, &b| spectrum.eig.eigenvalues[a].total_cmp(&spectrum.eig.eigenvalues[b]))
            .map(|k| spectrum.eig.eigenvectors.column(k).into())
            .into_iter()
            .collect::<Vec<DVector<f64>>>();
        return Err(FitError::IllConditioned {
            sd: worst,
            joints: joints_of(&prob.params, &weakest),
        });
    }
    let null = spectrum.null_projector();
    let vals = values(&model, start, delay_ms, &prob.params);
    let estimates: Vec<Estimate> = prob
        .params
        .iter()
        .enumerate()
        .map(|(k, p)| Estimate {
            name: p.name(),
            value: vals[k],
            standard_error: (null[(k, k)] < 0.01).then(|| cov[(k, k)].max(0.0).sqrt()),
        })
        .collect();
    let delay_se_ms = prob
        .params
        .iter()
        .position(|p| *p == Param::Delay)
        .and_then(|k| estimates[k].standard_error);
    Ok(Fitted {
        model,
        delay_ms,
        delay_se_ms,
        estimates,
        structural_groups: groups(&prob.params, &null),
        rank,
        structural_rank,
        worst_prediction_sd: worst,
        noise,
        rms_before,
        rms_after,
        used: normal.used,
        iterations,
        joint_range_deg,
        unexcited_compliance,
    })
}

/// The delay with the lowest cost on a grid over +-[`MAX_DELAY_MS`], every 10th observation.
fn coarse_delay(prob: &Problem, model: &RobotModel, u: &Matrix6<f64>) -> f64 {
    let sub: Vec<Observation> = prob.obs.iter().step_by(10).copied().collect();
    let p = Problem {
        obs: &sub,
        track: prob.track,
        params: Vec::new(),
    };
    let mut best = (f64::INFINITY, 0.0);
    let steps = (2.0 * MAX_DELAY_MS) as i64;
    for k in -steps / 2..=steps / 2 {
        let d = k as f64;
        let n = p.accumulate(model, d, u, false);
        let c = n.cost / n.used.max(1) as f64;
        if c < best.0 {
            best = (c, d);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;
    use jointwatch_kin::{FrameSpec, LinkMasses};
    use jointwatch_rig::emulator::{ArmSpec, CellSpec, Emulator, EmulatorConfig, Program};
    use rand::rngs::ChaCha8Rng;
    use rand::{RngExt, SeedableRng};

    /// A healthy recording of an emulated cell: observations and the joint track.
    pub(crate) fn record(
        cell: CellSpec,
        seconds: f64,
        seed: u64,
    ) -> (Vec<Observation>, JointTrack, RobotModel) {
        let model = RobotModel::ur10();
        let cfg = EmulatorConfig {
            cell,
            ..EmulatorConfig::realistic(model.clone(), 250.0, seed)
        };
        let mut e = Emulator::new(cfg, Program::random(&model, seed, 60.0)).unwrap();
        let truth = e.true_arm().clone();
        let (mut obs, mut pts) = (Vec::new(), Vec::new());
        loop {
            let f = e.next_frame();
            if f.t_s >= seconds {
                break;
            }
            obs.push(Observation {
                t_s: f.t_s,
                position: Vector3::from(f.position_mm),
                rotation: f.rotation,
                load_nm: f.signals.torques_nm.map_or([0.0; 6], |t| t.map(|v| -v)),
            });
            pts.push((f.joints_t_s.unwrap_or(f.t_s), f.q_reported));
        }
        (obs, JointTrack::new(pts), truth)
    }

    /// The reported joints and the payload the controller is set to at each frame of
    /// [`record`]'s run.
    fn payloads(cell: CellSpec, seconds: f64, seed: u64) -> Vec<(Joints, Payload)> {
        let model = RobotModel::ur10();
        let cfg = EmulatorConfig {
            cell,
            ..EmulatorConfig::realistic(model.clone(), 250.0, seed)
        };
        let mut e = Emulator::new(cfg, Program::random(&model, seed, 60.0)).unwrap();
        std::iter::from_fn(|| Some(e.next_frame()))
            .take_while(|f| f.t_s < seconds)
            .map(|f| (f.q_reported, f.signals.payload.unwrap()))
            .collect()
    }

    /// The nominal cell with the same seed: the same noise draws on the nominal arm, so its
    /// residual against the nominal model is the sensor noise alone.
    fn noise_rms(seconds: f64, seed: u64) -> [f64; 6] {
        let (obs, track, _) = record(CellSpec::default(), seconds, seed);
        let p = Problem {
            obs: &obs,
            track: &track,
            params: Vec::new(),
        };
        stats(&p.residuals(&RobotModel::ur10(), 0.0)).1
    }

    fn full() -> FitOptions {
        FitOptions {
            scope: Scope::Full,
            delay: true,
            compliance: false,
            heaviest_payload: Payload::NONE,
            max_prediction_sd: PREDICTION_SD_LIMIT,
        }
    }

    /// An arm off its table by up to 2 mm and 0.1 deg per parameter, a misregistered camera
    /// and tool and a 6 ms stream delay: after commissioning, the residual of a new recording
    /// (another program) is the sensor noise within 10% on every axis, and the delay is found.
    #[test]
    fn recovers_the_arm_and_the_delay_down_to_the_noise() {
        let cell = CellSpec {
            arm: ArmSpec::DhError {
                mm: 2.0,
                deg: 0.1,
                seed: 3,
            },
            camera_error: FrameSpec {
                xyz_mm: [2.0, -1.0, 0.5],
                rotvec_deg: [0.1, -0.2, 0.3],
            },
            tool_error: FrameSpec {
                xyz_mm: [1.0, 0.0, 0.0],
                rotvec_deg: [0.0; 3],
            },
            stream_delay_ms: 6.0,
            ..CellSpec::default()
        };
        let (obs, track, _) = record(cell.clone(), 120.0, 11);
        let f = fit(&RobotModel::ur10(), &obs, &track, full()).unwrap();
        assert_eq!((f.rank, f.structural_rank), (31, 31));
        let se = f.delay_se_ms.unwrap();
        assert!(
            (f.delay_ms - 6.0).abs() < 0.25 && (f.delay_ms - 6.0).abs() < 5.0 * se,
            "{} +- {se}",
            f.delay_ms
        );
        assert!(f.rms_before[1] > 2.0, "{:?}", f.rms_before);
        // A new program on the same cell, against the commissioned model and delay.
        let (obs2, track2, _) = record(cell, 60.0, 12);
        let p = Problem {
            obs: &obs2,
            track: &track2,
            params: Vec::new(),
        };
        let after = stats(&p.residuals(&f.model, f.delay_ms)).1;
        let noise = noise_rms(60.0, 12);
        for a in 0..6 {
            assert!(
                (after[a] / noise[a] - 1.0).abs() < 0.1,
                "axis {a}: {after:?} vs noise {noise:?}"
            );
        }
        // The structural dependencies: the base's yaw and height take joint 1's zero and d,
        // joints 2-4's d slide along their common axis direction, the tool takes link 6's.
        let g = &f.structural_groups;
        assert!(
            g.contains(&vec!["joint1.theta_deg".to_string(), "base.rz_deg".into()]),
            "{g:?}"
        );
        assert!(
            g.contains(&vec![
                "joint2.d_mm".to_string(),
                "joint3.d_mm".into(),
                "joint4.d_mm".into()
            ]),
            "{g:?}"
        );
        let e = |n: &str| f.estimates.iter().find(|e| e.name == n).unwrap().clone();
        assert!(e("joint1.theta_deg").standard_error.is_none());
        assert!(e("joint3.a_mm").standard_error.is_some());
    }

    /// A soft arm carrying a 0/5 kg pick-and-place, cold at the start of its warm-up: the
    /// elasto-geometric fit finds joints 2 and 3's stiffness and leaves the sensor noise (within
    /// 10% on every axis); a rigid fit of the same recording leaves the bending in it. Loads
    /// from the controller's torques and from the gravity model both serve.
    #[test]
    fn a_loaded_soft_arm_is_commissioned_down_to_the_noise_with_its_compliance() {
        use jointwatch_kin::gravity::{compliance_deg_per_knm, gravity_torques};
        use jointwatch_rig::emulator::{MechanicsSpec, Warmup};
        let stiffness = [0.0, 2.5e5, 2.5e5, 5e4, 5e4, 5e4];
        let cell = CellSpec {
            mechanics: MechanicsSpec {
                stiffness_nm_per_rad: stiffness,
                payload_cycle: vec![
                    Payload::NONE,
                    Payload {
                        mass_kg: 5.0,
                        cog_mm: [0.0, 0.0, 60.0],
                    },
                ],
                warmup: Warmup {
                    rise_k: 12.0,
                    ..Warmup::default()
                },
                ..MechanicsSpec::default()
            },
            ..CellSpec::default()
        };
        let (obs, track, _) = record(cell.clone(), 120.0, 31);
        let noise = noise_rms(120.0, 31);
        let opts = FitOptions {
            compliance: true,
            heaviest_payload: Payload {
                mass_kg: 5.0,
                cog_mm: [0.0, 0.0, 60.0],
            },
            ..full()
        };
        let elastic = fit(&RobotModel::ur10(), &obs, &track, opts).unwrap();
        let rigid = fit(&RobotModel::ur10(), &obs, &track, full()).unwrap();
        // Joints 2 and 3's compliance within 10% of the emulated arm's.
        let within_10_percent = |f: &Fitted, loads: &str| {
            let c = f.model.compliance_deg_per_knm.unwrap();
            for j in [1, 2] {
                let want = compliance_deg_per_knm(stiffness[j]);
                assert!(
                    (c[j] / want - 1.0).abs() < 0.1,
                    "{loads}, joint {}: {} vs {want}",
                    j + 1,
                    c[j]
                );
            }
        };
        within_10_percent(&elastic, "torques");
        for a in 0..6 {
            assert!(
                elastic.rms_after[a] / noise[a] < 1.1,
                "axis {a}: {:?} vs noise {noise:?}",
                elastic.rms_after
            );
        }
        // What is left beyond the sensor noise, mm: the rigid fit absorbs some of the bending
        // into the geometry, not all of it.
        let excess = |r: &[f64; 6]| {
            (0..3)
                .map(|a| r[a] * r[a] - noise[a] * noise[a])
                .sum::<f64>()
                .max(0.0)
                .sqrt()
        };
        let (e_rigid, e_elastic) = (excess(&rigid.rms_after), excess(&elastic.rms_after));
        assert!(
            e_rigid > 0.05 && e_elastic < 0.5 * e_rigid,
            "beyond the noise: rigid {e_rigid} mm, elastic {e_elastic} mm"
        );
        // Joint 6 carries a payload on its axis: nothing to excite its compliance.
        assert_eq!(
            elastic
                .unexcited_compliance
                .iter()
                .map(|u| u.joint)
                .collect::<Vec<_>>(),
            [6]
        );
        // Without torques: gravity's, from the published masses and the payload.
        let m = RobotModel::ur10();
        let modelled: Vec<Observation> = obs
            .iter()
            .zip(payloads(cell, 120.0, 31))
            .map(|(o, (q, p))| Observation {
                load_nm: gravity_torques(&m.frames(&q), &LinkMasses::ur10(), &p),
                ..*o
            })
            .collect();
        within_10_percent(&fit(&m, &modelled, &track, opts).unwrap(), "gravity model");
    }

    #[test]
    fn a_negative_delay_is_found_too() {
        let cell = CellSpec {
            stream_delay_ms: -8.5,
            ..CellSpec::default()
        };
        let (obs, track, _) = record(cell, 120.0, 21);
        let f = fit(&RobotModel::ur10(), &obs, &track, full()).unwrap();
        assert!((f.delay_ms + 8.5).abs() < 0.25, "{}", f.delay_ms);
    }

    #[test]
    fn a_recording_that_leaves_a_joint_still_is_refused_naming_it() {
        let model = RobotModel::ur10();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let points: Vec<(Joints, f64)> = (0..40)
            .map(|_| {
                let mut q: Joints = std::array::from_fn(|_| rng.random_range(-60.0..60.0));
                q[1] -= 90.0;
                q[2] = rng.random_range(40.0..120.0);
                q[4] = 45.0; // joint 5 never moves
                (q, 2.0)
            })
            .collect();
        let program = Program::waypoints(&points, "still joint 5".into()).unwrap();
        let cfg = EmulatorConfig::realistic(model.clone(), 250.0, 5);
        let mut e = Emulator::new(cfg, program).unwrap();
        let (mut obs, mut pts) = (Vec::new(), Vec::new());
        for _ in 0..250 * 60 {
            let f = e.next_frame();
            obs.push(Observation {
                t_s: f.t_s,
                position: Vector3::from(f.position_mm),
                rotation: f.rotation,
                load_nm: [0.0; 6],
            });
            pts.push((f.t_s, f.q_reported));
        }
        let err = fit(&model, &obs, &JointTrack::new(pts), full()).unwrap_err();
        let msg = err.to_string();
        let FitError::NotExcited { joints, .. } = &err else {
            panic!("{msg}");
        };
        assert!(joints.split(", ").any(|j| j == "5"), "{msg}");
        assert!(msg.contains("joint 5 0.0 deg"), "{msg}");
    }

    #[test]
    fn a_short_recording_is_refused() {
        let (obs, track, _) = record(CellSpec::default(), 10.0, 2);
        let e = fit(&RobotModel::ur10(), &obs, &track, full()).unwrap_err();
        assert!(matches!(e, FitError::TooShort { .. }), "{e}");
    }
}
