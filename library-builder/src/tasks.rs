//! The task set of a library: targets sampled uniformly in a box (a smaller N gives a prefix
//! of a larger one) or on a grid, and, for a library over a range of pole positions, each
//! task's pole axis (drawn from its own stream of the run seed, so the targets of a run are
//! the same with and without a range).

use crate::error::{BuildError, Result};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// The baseline's box U([0.55,0.75] x [0.05,0.55] x [-0.25,0.25]) (half-sitting base frame).
pub const DEFAULT_BOX: ([f64; 3], [f64; 3]) = ([0.55, 0.05, -0.25], [0.75, 0.55, 0.25]);

/// One task: the hand target and, when the library's tasks draw their pole, its axis (both in
/// the task frame). The task key `theta` is the target followed by the pole axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Task {
    /// Hand target.
    pub target: [f64; 3],
    /// Pole axis `(x, y)` of this task (`None`: the library's one pole).
    pub pole: Option<[f64; 2]>,
}

impl Task {
    /// A task with the library's pole.
    pub fn at(target: [f64; 3]) -> Self {
        Task { target, pole: None }
    }

    /// The task of a key of 3 or 5 entries (`None` for another length).
    pub fn from_key(k: &[f64]) -> Option<Self> {
        match *k {
            [x, y, z] => Some(Task::at([x, y, z])),
            [x, y, z, px, py] => Some(Task {
                target: [x, y, z],
                pole: Some([px, py]),
            }),
            _ => None,
        }
    }

    /// The task key: `[x, y, z]` or `[x, y, z, pole x, pole y]`.
    pub fn key(&self) -> Vec<f64> {
        let mut k = self.target.to_vec();
        k.extend(self.pole.iter().flatten());
        k
    }
}

/// Stream of the pole positions: the run seed mixed with this constant, apart from the targets'.
const POLE_STREAM: u64 = 0x706f_6c65_5f78_7921;

/// The tasks of a run: the targets, each with a pole axis drawn in `range` when one is given.
pub fn tasks(
    targets: Vec<[f64; 3]>,
    range: Option<&memmo_scenario::PoleRange>,
    seed: u64,
) -> Vec<Task> {
    match range {
        None => targets.into_iter().map(Task::at).collect(),
        Some(r) => {
            let poles = r.sample(targets.len(), seed ^ POLE_STREAM);
            targets
                .into_iter()
                .zip(poles)
                .map(|(target, p)| Task {
                    target,
                    pole: Some(p),
                })
                .collect()
        }
    }
}

/// How the targets are chosen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Targets {
    /// `n` targets uniform in the box `[lo, hi]`, drawn from the run seed.
    Uniform {
        /// Lower corner.
        lo: [f64; 3],
        /// Upper corner.
        hi: [f64; 3],
    },
    /// The grid of `counts[k]` points per axis spanning `[lo, hi]` (x fastest... z slowest).
    Grid {
        /// Lower corner.
        lo: [f64; 3],
        /// Upper corner.
        hi: [f64; 3],
        /// Points per axis (>= 1).
        counts: [usize; 3],
    },
}

impl Default for Targets {
    fn default() -> Self {
        Targets::Uniform {
            lo: DEFAULT_BOX.0,
            hi: DEFAULT_BOX.1,
        }
    }
}

impl Targets {
    /// The targets of a run with `n` tasks (ignored for a grid, whose size is fixed).
    pub fn generate(&self, n: usize, seed: u64) -> Result<Vec<[f64; 3]>> {
        match self {
            Targets::Uniform { lo, hi } => {
                check_box(lo, hi)?;
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                Ok((0..n)
                    .map(|_| {
                        let mut t = [0.0; 3];
                        for k in 0..3 {
                            t[k] = if hi[k] > lo[k] {
                                rng.random_range(lo[k]..hi[k])
                            } else {
                                lo[k]
                            };
                        }
                        t
                    })
                    .collect())
            }
            Targets::Grid { lo, hi, counts } => {
                check_box(lo, hi)?;
                if counts.contains(&0) {
                    return Err(BuildError::InvalidArgument(
                        "grid counts must be >= 1".into(),
                    ));
                }
                let at = |k: usize, i: usize| {
                    if counts[k] == 1 {
                        0.5 * (lo[k] + hi[k])
                    } else {
                        lo[k] + (hi[k] - lo[k]) * i as f64 / (counts[k] - 1) as f64
                    }
                };
                let mut out = Vec::with_capacity(counts.iter().product());
                for iz in 0..counts[2] {
                    for iy in 0..counts[1] {
                        for ix in 0..counts[0] {
                            out.push([at(0, ix), at(1, iy), at(2, iz)]);
                        }
                    }
                }
                Ok(out)
            }
        }
    }

    /// Number of tasks for a requested `n`.
    pub fn count(&self, n: usize) -> usize {
        match self {
            Targets::Uniform { .. } => n,
            Targets::Grid { counts, .. } => counts.iter().product(),
        }
    }
}

fn check_box(lo: &[f64; 3], hi: &[f64; 3]) -> Result<()> {
    if lo.iter().chain(hi).any(|v| !v.is_finite()) || (0..3).any(|k| hi[k] < lo[k]) {
        return Err(BuildError::InvalidArgument(format!(
            "bad target box {lo:?} .. {hi:?}"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn prefix_and_grid() {
        let t = Targets::default();
        let a = t.generate(10, 3).unwrap();
        let b = t.generate(20, 3).unwrap();
        assert_eq!(a[..], b[..10]);
        assert!(a
            .iter()
            .all(|p| (0..3).all(|k| p[k] >= DEFAULT_BOX.0[k] && p[k] <= DEFAULT_BOX.1[k])));
        let g = Targets::Grid {
            lo: [0.65, 0.1, -0.2],
            hi: [0.65, 0.5, 0.2],
            counts: [1, 3, 2],
        };
        let p = g.generate(0, 0).unwrap();
        assert_eq!(p.len(), 6);
        assert_eq!(p[0], [0.65, 0.1, -0.2]);
        assert_eq!(p[5], [0.65, 0.5, 0.2]);
        assert!(Targets::Uniform {
            lo: [1.0; 3],
            hi: [0.0; 3]
        }
        .generate(1, 0)
        .is_err());
    }

    #[test]
    fn poles_are_drawn_in_the_range_apart_from_the_targets() {
        let range = memmo_scenario::PoleRange {
            x: [0.5, 0.7],
            y: [0.2, 0.4],
        };
        let targets = Targets::default().generate(50, 7).unwrap();
        let plain = tasks(targets.clone(), None, 7);
        let ranged = tasks(targets.clone(), Some(&range), 7);
        assert!(plain.iter().all(|t| t.pole.is_none() && t.key().len() == 3));
        assert!(ranged
            .iter()
            .zip(&targets)
            .all(|(t, g)| t.target == *g && t.key().len() == 5 && range.contains(t.pole.unwrap())));
        // a prefix of a larger run, and not a copy of the target stream
        let more = tasks(Targets::default().generate(80, 7).unwrap(), Some(&range), 7);
        assert_eq!(ranged[..], more[..50]);
        let p: Vec<[f64; 2]> = ranged.iter().map(|t| t.pole.unwrap()).collect();
        assert!(p.windows(2).any(|w| w[0] != w[1]));
        assert_ne!(tasks(targets, Some(&range), 8), ranged);
    }
}
