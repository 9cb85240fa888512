//! Calibrated beliefs (`beliefs = "calibrated"`, docs/model.md): the
//! experimenter's offline fixed point of the obtention beliefs.
//!
//! Starting from the paper's beliefs, repeat: run [`TRIALS`] trials of
//! `regret-iterative` (the paper's mechanism) on the draw, with trial
//! indices from [`TRIAL_BASE`] up (health streams of their own, never the
//! experiment's trials), count for each patient, health level and
//! obtention case the bids it made and how many won, and move each belief
//! half-way to the measured rate shrunk to the paper's prior,
//! `(w p0 + wins) / (w + bids)` with `w = agent::belief::PRIOR_WEIGHT`;
//! solve every patient's MDP again; stop when no belief moved by more than
//! [`TOLERANCE`], or after [`MAX_ITERATIONS`]. The run then plans with
//! these beliefs, fixed: the policy is stationary, so `scenario optimum`
//! evaluates it exactly.
//!
//! Deterministic: every count is an integer summed over trials, and the
//! trials' outcomes do not depend on the thread count.

use crate::method::Method;
use crate::population::Population;
use crate::simulate::{ObtentionCounts, Simulator};
use agent::belief::PRIOR_WEIGHT;
use agent::model::ObtentionModel;
use agent::Policy;
use auctioneer::{Mechanism, MechanismError};
use rayon::prelude::*;

/// Calibration trials per iteration.
pub const TRIALS: u32 = 200;
/// The first calibration trial's index (the experiment's trials are below).
pub const TRIAL_BASE: u32 = 1 << 31;
/// The largest move of any belief at the fixed point.
pub const TOLERANCE: f64 = 1e-3;
/// Iterations at most.
pub const MAX_ITERATIONS: u32 = 40;
/// How far an iteration moves a belief towards its measured rate.
pub const STEP: f64 = 0.5;

/// How a calibration ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibration {
    pub iterations: u32,
    /// The largest move of a belief in the last iteration.
    pub last_move: f64,
    pub converged: bool,
}

/// Replaces every patient's obtention belief by the calibrated fixed point
/// and solves its MDP again for it. `prior` is the paper's belief of each
/// patient (the population's models before the call).
pub fn calibrate(population: &mut Population) -> Result<Calibration, MechanismError> {
    let prior: Vec<ObtentionModel> = population
        .patients
        .iter()
        .map(|m| m.obtention.clone())
        .collect();
    let n = population.n_patients();
    let method = Method::Auction(Mechanism::RegretIterative);
    let mut last_move = f64::INFINITY;
    for iteration in 1..=MAX_ITERATIONS {
        let counts = (0..TRIALS)
            .into_par_iter()
            .map_init(Simulator::new, |sim, trial| {
                let mut counts: ObtentionCounts = vec![[[(0, 0); 2]; 3]; n];
                sim.run_counting(population, method, TRIAL_BASE + trial, &mut counts)?;
                Ok(counts)
            })
            .try_reduce(
                || vec![[[(0, 0); 2]; 3]; n],
                |mut a, b| {
                    for (x, y) in a.iter_mut().zip(&b) {
                        for h in 0..3 {
                            for c in 0..2 {
                                x[h][c].0 += y[h][c].0;
                                x[h][c].1 += y[h][c].1;
                            }
                        }
                    }
                    Ok(a)
                },
            )?;
        last_move = 0.0;
        for (i, model) in population.patients.iter_mut().enumerate() {
            for h in 0..3 {
                for c in 0..2 {
                    let (bids, wins) = counts[i][h][c];
                    if bids == 0 {
                        continue;
                    }
                    let p0 = prior[i].p[h][c];
                    let measured = (PRIOR_WEIGHT * p0 + wins as f64) / (PRIOR_WEIGHT + bids as f64);
                    let old = model.obtention.p[h][c];
                    let new = old + STEP * (measured - old);
                    last_move = last_move.max((new - old).abs());
                    model.obtention.p[h][c] = new;
                }
            }
        }
        let horizon = population.horizon();
        population.policies = population
            .patients
            .iter()
            .map(|m| Policy::solve(m, horizon))
            .collect();
        if last_move < TOLERANCE {
            return Ok(Calibration {
                iterations: iteration,
                last_move,
                converged: true,
            });
        }
    }
    Ok(Calibration {
        iterations: MAX_ITERATIONS,
        last_move,
        converged: false,
    })
}
