//! Calibrated beliefs (`beliefs = "calibrated"`, docs/model.md): the
//! experimenter's offline fixed point of the obtention beliefs.
//!
//! Starting from the paper's beliefs, repeat: run [`TRIALS`] trials of
//! `regret-iterative` (the paper's mechanism) on the draw, with trial
//! indices from [`TRIAL_BASE`] up (health streams of their own, never the
//! experiment's trials); count, for each patient and each step `t`, health
//! `h` and resource state `s`, the bids it made in that situation and how
//! many won (pooled over the states the model cannot tell apart, the exact
//! solver's classes, which keeps their beliefs equal); move each belief
//! `p(t, h, s)` half-way to its measured rate,
//! shrunk in two levels (to the patient's rate in its health level and
//! obtention case, itself shrunk to the paper's belief, each with the
//! weight of [`agent::belief::PRIOR_WEIGHT`] bids); solve every patient's
//! MDP again with the time-dependent table; stop when no belief moved by
//! more than [`TOLERANCE`], or after [`MAX_ITERATIONS`]. A situation never
//! met keeps its belief. The run then plans with these beliefs, fixed: the
//! policy is stationary, so `scenario optimum` evaluates it exactly.
//!
//! Deterministic: every count is an integer summed over trials, and the
//! trials' outcomes do not depend on the thread count.

use crate::config::method::Method;
use crate::config::{SweepPoint, Ward};
use crate::sim::simulate::Simulator;
use crate::world::population::Population;
use crate::world::prior::PriorError;
use agent::belief::BeliefMode;
use agent::belief::{ObtentionTable, PRIOR_WEIGHT};
use agent::{Policy, ResourceState};
use auctioneer::{Mechanism, MechanismError};
use rayon::prelude::*;

/// Calibration trials per iteration.
pub const TRIALS: u32 = 400;
/// The first calibration trial's index (the experiment's trials are below).
pub const TRIAL_BASE: u32 = 1 << 31;
/// The largest move of any belief at the fixed point.
pub const TOLERANCE: f64 = 1e-3;
/// Iterations at most.
pub const MAX_ITERATIONS: u32 = 40;
/// How far an iteration moves a belief towards its measured rate.
pub const STEP: f64 = 0.5;

pub use crate::world::population::Calibration;

/// Why a run's population could not be drawn: its prior, or the
/// calibration of its beliefs.
#[derive(Debug, thiserror::Error)]
pub enum DrawError {
    #[error(transparent)]
    Prior(#[from] PriorError),
    /// A mechanism refused the calibration trials' bids.
    #[error("calibrating the obtention beliefs: {0}")]
    Calibration(MechanismError),
}

/// A run's population: drawn (`Population::draw_in`) and then, with
/// `beliefs = "calibrated"`, its beliefs calibrated, a step of its own.
pub fn draw(seed: u64, point: SweepPoint, ward: &Ward, draw: u32) -> Result<Population, DrawError> {
    let mut population = Population::draw_in(seed, point, ward, draw)?;
    if point.beliefs == BeliefMode::Calibrated {
        let c = calibrate(&mut population).map_err(DrawError::Calibration)?;
        population.calibration = Some(c);
    }
    Ok(population)
}

/// Replaces every patient's belief by the calibrated fixed point (a table
/// per patient, `population.tables`) and solves its MDP again for it.
pub fn calibrate(population: &mut Population) -> Result<Calibration, MechanismError> {
    let n = population.n_patients();
    let horizon = population.horizon() as usize;
    let k = population.point.point.pathway_length;
    let states = ResourceState::count(k);
    let cells = horizon * 3 * states;
    let method = Method::Auction(Mechanism::RegretIterative);
    let classes = crate::world::classes::resource_classes(k);
    // Per class: its member of lowest index.
    let representative: Vec<usize> = (0..states)
        .map(|c| classes.iter().position(|&x| x == c).unwrap_or(0))
        .collect();
    // Start: the paper's belief at every step.
    let mut tables: Vec<ObtentionTable> = population
        .patients
        .iter()
        .map(|m| {
            let mut t = ObtentionTable::of_model(m);
            t.by_step = vec![t.p.clone(); horizon];
            t
        })
        .collect();
    let mut last_move = f64::INFINITY;
    for iteration in 1..=MAX_ITERATIONS {
        // One accumulator per worker (integer sums: any order gives the
        // same counts).
        let zero = || vec![vec![(0u64, 0u64); cells]; n];
        let mut counts = (0..TRIALS)
            .into_par_iter()
            .try_fold(
                || (Simulator::new(), zero()),
                |(mut sim, mut acc), trial| {
                    sim.run_counting(population, method, TRIAL_BASE + trial, &mut acc)?;
                    Ok::<_, MechanismError>((sim, acc))
                },
            )
            .map(|r| r.map(|(_, acc)| acc))
            .try_reduce(zero, |mut a, b| {
                for (x, y) in a.iter_mut().zip(&b) {
                    for (u, v) in x.iter_mut().zip(y) {
                        u.0 += v.0;
                        u.1 += v.1;
                    }
                }
                Ok(a)
            })?;
        // Pooled over the states the model cannot tell apart (the exact
        // solver's classes): their beliefs stay equal.
        for c in counts.iter_mut() {
            for t in 0..horizon {
                for h in 0..3 {
                    let base = (t * 3 + h) * states;
                    for s in 0..states {
                        let rep = representative[classes[s]];
                        if rep != s {
                            let (b, w) = c[base + s];
                            c[base + rep].0 += b;
                            c[base + rep].1 += w;
                        }
                    }
                    for s in 0..states {
                        c[base + s] = c[base + representative[classes[s]]];
                    }
                }
            }
        }
        last_move = 0.0;
        for (i, model) in population.patients.iter().enumerate() {
            // The patient's rate by health and case, over every step.
            let mut coarse = [[(0u64, 0u64); 2]; 3];
            for t in 0..horizon {
                for h in 0..3 {
                    for s in ResourceState::all(k) {
                        // Each class once (its members hold its pooled counts).
                        let si = s.index(k);
                        if representative[classes[si]] != si {
                            continue;
                        }
                        if let Some(c) = s.obtention_case(k) {
                            let (b, w) = counts[i][(t * 3 + h) * states + si];
                            coarse[h][c.index()].0 += b;
                            coarse[h][c.index()].1 += w;
                        }
                    }
                }
            }
            for t in 0..horizon {
                for h in 0..3 {
                    for s in ResourceState::all(k) {
                        let Some(c) = s.obtention_case(k) else {
                            continue;
                        };
                        let (bids, wins) = counts[i][(t * 3 + h) * states + s.index(k)];
                        if bids == 0 {
                            continue;
                        }
                        let p0 = model.obtention.p[h][c.index()];
                        let (cb, cw) = coarse[h][c.index()];
                        let rate = (PRIOR_WEIGHT * p0 + cw as f64) / (PRIOR_WEIGHT + cb as f64);
                        let measured =
                            (PRIOR_WEIGHT * rate + wins as f64) / (PRIOR_WEIGHT + bids as f64);
                        let slot = &mut tables[i].by_step[t][s.index(k)][h];
                        let new = *slot + STEP * (measured - *slot);
                        last_move = last_move.max((new - *slot).abs());
                        *slot = new;
                    }
                }
            }
        }
        population.policies = population
            .patients
            .iter()
            .zip(&tables)
            .map(|(m, t)| Policy::solve_with(m, horizon as u32, t))
            .collect();
        if last_move < TOLERANCE {
            population.tables = tables;
            return Ok(Calibration {
                iterations: iteration,
                last_move,
                converged: true,
            });
        }
    }
    population.tables = tables;
    Ok(Calibration {
        iterations: MAX_ITERATIONS,
        last_move,
        converged: false,
    })
}

#[cfg(test)]
mod tests {
    use crate::config::SweepPoint;
    use crate::world::population::Population;
    use agent::belief::BeliefMode;

    fn calibrated(threads: usize) -> Population {
        let point = SweepPoint::new(3, 4, 4, 4, 12).with_beliefs(BeliefMode::Calibrated);
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool")
            .install(|| super::draw(7, point, &crate::config::Ward::default(), 1).expect("draws"))
    }

    #[test]
    fn calibration_is_the_same_whatever_the_thread_count() {
        let one = calibrated(1);
        let three = calibrated(3);
        assert_eq!(one.tables, three.tables);
        let c = one.calibration.expect("calibrated");
        assert!(c.iterations >= 1);
        // A table per patient, one row per step, probabilities only, and
        // moved from the paper's belief somewhere.
        let paper = Population::draw(7, SweepPoint::new(3, 4, 4, 4, 12), 1).expect("draws");
        let mut moved = false;
        for t in &one.tables {
            assert_eq!(t.by_step.len(), 12);
            for row in &t.by_step {
                for (s, p) in row.iter().enumerate() {
                    assert!(p.iter().all(|x| (0.0..=1.0).contains(x)));
                    moved |= *p != t.p[s];
                }
            }
        }
        assert!(moved, "the calibration moved no belief");
        // The true models are untouched: only the beliefs differ.
        assert_eq!(one.patients, paper.patients);
        assert!(paper.tables.is_empty() && paper.calibration.is_none());
    }
}
