//! Motion programs the emulated arm runs: the paper's trajectory back and forth, seeded random
//! point-to-point moves in joint space, or waypoints from a CSV file. Joint angles are in the
//! kinematic model's own convention.

use std::path::Path;

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

use jointwatch_kin::traj::{Interp, JointMove, PAPER_DURATION_S, PAPER_END, PAPER_START};
use jointwatch_kin::{JointConvention, Joints, RobotModel, ToUr};
use jointwatch_util::table::{TableError, TableReader};

/// Converts joint angles from the paper's convention (`ur10-paper`) to `model`'s: the same
/// physical configuration. A model whose convention cannot be told is taken as the UR
/// controller's.
pub(crate) fn from_paper_convention(q_paper: &Joints, model: &RobotModel) -> Joints {
    let q_ur = ToUr::from_convention(JointConvention::Paper).apply(q_paper);
    model_to_ur(model).invert(&q_ur)
}

fn model_to_ur(model: &RobotModel) -> ToUr {
    model.to_ur().unwrap_or(ToUr::IDENTITY)
}

/// Joint ranges (deg, UR controller convention) from which random targets are drawn: a wide
/// working box in front of the robot, elbow up, that stays 8 deg away from the wrist
/// singularity (q5 = 0 or 180, where joints 4 and 6 cannot be told apart) and from a straight
/// elbow (q3 = 0).
const RANDOM_BOX: [(f64, f64); 6] = [
    (-90.0, 90.0),
    (-150.0, -30.0),
    (30.0, 150.0),
    (-180.0, 0.0),
    (8.0, 172.0),
    (-180.0, 180.0),
];

/// A motion program: a sequence of timed joint-space moves, repeated forever.
#[derive(Debug)]
pub struct Program {
    moves: Vec<JointMove>,
    random: Option<(ChaCha8Rng, f64, Joints)>,
    /// What rebuilds the program from its start: the moves it began with (the first one
    /// for a random program) and, for a random program, its seed.
    origin: (Vec<JointMove>, Option<u64>),
    start_s: f64,
    index: usize,
    /// Moves ended since the start.
    moves_done: u64,
    name: String,
}

/// Why a program could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ProgramError {
    /// The waypoint file is malformed.
    #[error(transparent)]
    File(#[from] TableError),
    /// A waypoint row is malformed.
    #[error(transparent)]
    Row(#[from] jointwatch_util::table::LineError),
    /// Too few waypoints.
    #[error("program {0} needs at least two waypoints")]
    TooShort(String),
    /// A waypoint's duration is not a positive number of seconds.
    #[error("program {0}: every waypoint after the first needs a duration > 0 s")]
    BadDuration(String),
}

impl Program {
    /// The paper's trajectory (Table II start to end in 4 s) and back, repeated.
    pub fn paper(model: &RobotModel) -> Self {
        let a = from_paper_convention(&PAPER_START, model);
        let b = from_paper_convention(&PAPER_END, model);
        let moves = vec![
            JointMove {
                start: a,
                end: b,
                duration_s: PAPER_DURATION_S,
                interp: Interp::Quintic,
            },
            JointMove {
                start: b,
                end: a,
                duration_s: PAPER_DURATION_S,
                interp: Interp::Quintic,
            },
        ];
        Program {
            origin: (moves.clone(), None),
            moves,
            random: None,
            start_s: 0.0,
            index: 0,
            moves_done: 0,
            name: "paper".into(),
        }
    }

    /// Random point-to-point moves (quintic, at most `speed_deg_s` on the joint that moves
    /// most, at least 1 s each), seeded. Targets are drawn in the UR convention and converted
    /// to `model`'s.
    pub fn random(model: &RobotModel, seed: u64, speed_deg_s: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // From the UR convention to the model's.
        let to_ur = model_to_ur(model);
        let offsets: Joints = to_ur.invert(&[0.0; 6]);
        let draw = |rng: &mut ChaCha8Rng| -> Joints {
            std::array::from_fn(|i| rng.random_range(RANDOM_BOX[i].0..RANDOM_BOX[i].1) + offsets[i])
        };
        let start = draw(&mut rng);
        let mut p = Program {
            moves: Vec::with_capacity(1),
            random: Some((rng, speed_deg_s, offsets)),
            origin: (Vec::new(), Some(seed)),
            start_s: 0.0,
            index: 0,
            moves_done: 0,
            name: format!("random (seed {seed})"),
        };
        let first = p.next_random(start);
        p.moves.push(first);
        p.origin.0 = p.moves.clone();
        p
    }

    /// A production cycle: `moves` random point-to-point moves drawn as [`Self::random`]
    /// draws them (the last returns to the first point), repeated forever, as a cell runs one
    /// program all shift.
    pub fn cycle(model: &RobotModel, seed: u64, speed_deg_s: f64, moves: usize) -> Self {
        let mut r = Program::random(model, seed, speed_deg_s);
        let mut points = vec![(r.moves[0].start, 0.0)];
        for _ in 0..moves.max(2) - 1 {
            let mv = r.moves[0];
            points.push((mv.end, mv.duration_s));
            let next = r.next_random(mv.end);
            r.moves[0] = next;
        }
        // The move back to the start takes the time its travel needs, as a drawn one would.
        let travel = points[points.len() - 1]
            .0
            .iter()
            .zip(&points[0].0)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        points[0].1 = (1.875 * travel / speed_deg_s).max(1.0);
        let name = format!("production cycle of {moves} moves (seed {seed})");
        Self::waypoints(&points, name).expect("two or more waypoints, durations > 0")
    }

    /// The same program from its start (the same moves, a random one's from the same seed):
    /// what a second clock reading the same motion at another instant follows.
    pub fn restarted(&self) -> Program {
        let (moves, seed) = &self.origin;
        let random = match (&self.random, seed) {
            (Some((_, speed, offsets)), Some(seed)) => {
                let mut rng = ChaCha8Rng::seed_from_u64(*seed);
                // The draws that made the start point and the first target, as `random` did.
                for i in 0..12 {
                    let _ = rng.random_range(RANDOM_BOX[i % 6].0..RANDOM_BOX[i % 6].1);
                }
                Some((rng, *speed, *offsets))
            }
            _ => None,
        };
        Program {
            moves: moves.clone(),
            random,
            origin: self.origin.clone(),
            start_s: 0.0,
            index: 0,
            moves_done: 0,
            name: self.name.clone(),
        }
    }

    fn next_random(&mut self, from: Joints) -> JointMove {
        let (rng, speed, offsets) = self.random.as_mut().expect("random program");
        let to: Joints = std::array::from_fn(|i| {
            rng.random_range(RANDOM_BOX[i].0..RANDOM_BOX[i].1) + offsets[i]
        });
        let travel = from
            .iter()
            .zip(&to)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        // A quintic's peak speed is 1.875 x the mean.
        let duration_s = (1.875 * travel / *speed).max(1.0);
        JointMove {
            start: from,
            end: to,
            duration_s,
            interp: Interp::Quintic,
        }
    }

    /// Waypoints from a CSV with columns `q1_deg..q6_deg,duration_s` (the time to reach that
    /// waypoint from the previous one; the first row's is ignored), looped.
    pub fn from_file(path: &Path) -> Result<Self, ProgramError> {
        let name = path.display().to_string();
        let f = std::fs::File::open(path).map_err(|source| TableError::Io {
            source_name: name.clone(),
            source,
        })?;
        let mut t = TableReader::new(std::io::BufReader::new(f), &name)?;
        let qcols: Vec<usize> = jointwatch_feed::JOINT_COLUMNS
            .iter()
            .map(|c| t.require(c))
            .collect::<Result<_, _>>()?;
        let dcol = t.require("duration_s")?;
        let mut points: Vec<(Joints, f64)> = Vec::new();
        while let Some(rec) = t.next_record() {
            let rec = rec?;
            let mut q = [0.0; 6];
            for (i, &c) in qcols.iter().enumerate() {
                q[i] = t.number(&rec, c)?;
            }
            let d = t.number(&rec, dcol)?;
            if !points.is_empty() && d <= 0.0 {
                return Err(t.error(rec.line, Some("duration_s"), "must be > 0").into());
            }
            points.push((q, d));
        }
        Self::waypoints(&points, name)
    }

    /// Waypoints `(q, duration_s)` in the model's convention (each duration the time to reach
    /// that waypoint from the previous one; the first is ignored), looped.
    pub fn waypoints(points: &[(Joints, f64)], name: String) -> Result<Self, ProgramError> {
        if points.len() < 2 {
            return Err(ProgramError::TooShort(name));
        }
        if !points[1..].iter().all(|p| p.1.is_finite() && p.1 > 0.0) {
            return Err(ProgramError::BadDuration(name));
        }
        let n = points.len();
        let moves: Vec<JointMove> = (0..n)
            .map(|i| {
                let (a, _) = points[i];
                let (b, d) = points[(i + 1) % n];
                JointMove {
                    start: a,
                    end: b,
                    duration_s: if i + 1 == n { d.max(1.0) } else { d },
                    interp: Interp::Quintic,
                }
            })
            .collect();
        Ok(Program {
            origin: (moves.clone(), None),
            moves,
            random: None,
            start_s: 0.0,
            index: 0,
            moves_done: 0,
            name,
        })
    }

    /// A short description.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// How many moves had ended by the last [`Self::at`]: a payload program changes what the
    /// arm carries at these boundaries.
    pub(crate) fn moves_done(&self) -> u64 {
        self.moves_done
    }

    /// The commanded configuration at time `t_s` (non-decreasing between calls).
    pub fn at(&mut self, t_s: f64) -> Joints {
        loop {
            let mv = self.moves[self.index];
            if t_s < self.start_s + mv.duration_s {
                return mv.at(t_s - self.start_s);
            }
            self.start_s += mv.duration_s;
            self.moves_done += 1;
            if self.random.is_some() {
                let next = self.next_random(mv.end);
                self.moves[0] = next;
            } else {
                self.index = (self.index + 1) % self.moves.len();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_program_goes_back_and_forth_in_any_convention() {
        let ur = RobotModel::ur10();
        let mut p = Program::paper(&ur);
        let q0 = p.at(0.0);
        assert_eq!(q0, [0.0, -180.0, 90.0, -90.0, 0.0, 0.0]);
        let q4 = p.at(4.0);
        let q8 = p.at(8.0);
        assert!((q8[0] - q0[0]).abs() < 1e-9 && (q4[0] - 30.0).abs() < 1e-9);
        // Same physical pose in both conventions (up to the models' d4 difference).
        let paper = RobotModel::ur10_paper();
        let d = (ur.fk(&q4).translation.vector - paper.fk(&PAPER_END).translation.vector).norm();
        assert!(d < 0.1, "{d}");
    }

    #[test]
    fn a_restarted_program_follows_the_same_motion() {
        let m = RobotModel::ur10();
        for mut p in [Program::random(&m, 9, 60.0), Program::paper(&m)] {
            let mut twin = p.restarted();
            for k in 0..5000 {
                let t = k as f64 * 0.01;
                assert_eq!(p.at(t), twin.at(t), "t {t}");
            }
        }
    }

    #[test]
    fn a_production_cycle_repeats_its_moves_and_closes() {
        let m = RobotModel::ur10();
        let mut p = Program::cycle(&m, 5, 60.0, 8);
        let period: f64 = p.moves.iter().map(|mv| mv.duration_s).sum();
        assert_eq!(p.moves.len(), 8);
        for (a, b) in p.moves.iter().zip(p.moves.iter().cycle().skip(1)) {
            assert_eq!(a.end, b.start);
        }
        for k in 0..200 {
            let t = k as f64 * 0.37;
            let (x, y) = (p.at(t), p.restarted().at(t));
            assert_eq!(x, y);
            let later = p.restarted().at(t + period);
            let d = x
                .iter()
                .zip(&later)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(d < 1e-6, "t {t}: {d} deg a period later");
        }
    }

    #[test]
    fn random_program_is_seeded_and_continuous() {
        let m = RobotModel::ur10();
        let (mut a, mut b) = (Program::random(&m, 3, 60.0), Program::random(&m, 3, 60.0));
        let mut prev = a.at(0.0);
        for k in 1..3000 {
            let t = k as f64 * 0.004;
            let qa = a.at(t);
            assert_eq!(qa, b.at(t));
            let step = qa
                .iter()
                .zip(&prev)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            assert!(step < 0.5, "jump of {step} deg at {t}");
            prev = qa;
        }
        assert_ne!(
            Program::random(&m, 4, 60.0).at(1.0),
            Program::random(&m, 3, 60.0).at(1.0)
        );
    }
}
