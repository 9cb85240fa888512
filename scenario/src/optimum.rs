//! Exact finite-horizon dynamic programming over the joint state of a draw
//! (SPEC section 6): the optimal policy's expected average reward per patient,
//! and the exact expected value of each mechanism's policy by policy
//! evaluation over the same joint state.
//!
//! The joint state at step `t` is every patient's `(h, had, have)` (a
//! discharged patient is the healthy, all-`Had` state, which is absorbing and
//! earns nothing). Values are stored per resource-state combination `s` (a
//! mixed-radix number with base `2K + 1`, patient 0 the lowest digit) as a
//! block of `3^N` health combinations (base 3, patient 0 the lowest digit).
//!
//! Two facts make this fast enough for `N = 4`, `K = 4`, `tau = 40`:
//!
//! - which joint actions are feasible depends only on `s` (eligibility is a
//!   function of the resource state), and health moves by the resource state
//!   *before* the allocation, so the expected immediate reward does not depend
//!   on the action at all;
//! - the health transition is a product over patients, so `E[V_{t+1}]` for
//!   all `3^N` current health combinations at once is a contraction of the
//!   next block with one 3x3 matrix per patient: `N * 3^(N+1)`
//!   multiply-adds instead of `9^N`.
//!
//! A mechanism is a deterministic function of the joint state and `t` (its
//! bids are read off the agents' solved MDPs, as in the simulator, through the
//! simulator's own [`collect_bids`]), so its value is computed exactly the same
//! way with the max over actions replaced by the mechanism's action.

use crate::mmdp::ActionSpace;
use crate::population::Population;
use crate::simulate::collect_bids;
use agent::model::{is_discharge, REWARD};
use agent::{Patient, ResourceState};
use auctioneer::{Allocator, Mechanism, MechanismError};
use protocol::{Bid, Grant, Health, PublicAttributes};
use rayon::prelude::*;

/// The largest joint state space (resource combinations x health
/// combinations) the exact solver takes on: `N = 4`, `K = 4` is 531,441.
pub const MAX_JOINT_STATES: usize = 2_000_000;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptimumError {
    #[error("the joint state space of N = {patients}, K = {k} has {states} states, more than the exact solver's limit of {MAX_JOINT_STATES}")]
    TooLarge {
        patients: usize,
        k: u32,
        states: u128,
    },
    #[error("patients with pathways of different lengths are not supported by the exact solver")]
    MixedPathways,
    #[error(transparent)]
    Mechanism(#[from] MechanismError),
}

/// What to maximise over at each joint state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Objective {
    /// The best joint action: the optimal policy.
    Optimal,
    /// The action `mechanism` takes: its policy's value.
    Policy(Mechanism),
}

/// Per patient and resource state: the 3x3 health transition (rows current
/// `h`, columns next `h'`) and the expected one-step reward per `h`.
struct PatientTables {
    trans: Vec<[[f64; 3]; 3]>,
    reward: Vec<[f64; 3]>,
}

struct Joint<'a> {
    population: &'a Population,
    n: usize,
    k: u32,
    n_states: usize,
    h_combos: usize,
    s_combos: usize,
    tables: Vec<PatientTables>,
    s_weights: Vec<usize>,
}

impl<'a> Joint<'a> {
    fn new(population: &'a Population) -> Result<Joint<'a>, OptimumError> {
        let n = population.n_patients();
        let k = population.patients.first().map_or(0, |m| m.k());
        if population.patients.iter().any(|m| m.k() != k) {
            return Err(OptimumError::MixedPathways);
        }
        let n_states = ResourceState::count(k);
        let states = (n_states as u128).pow(n as u32) * 3u128.pow(n as u32);
        if states > MAX_JOINT_STATES as u128 {
            return Err(OptimumError::TooLarge {
                patients: n,
                k,
                states,
            });
        }
        let tables = population
            .patients
            .iter()
            .map(|model| {
                let mut trans = Vec::with_capacity(n_states);
                let mut reward = Vec::with_capacity(n_states);
                for s in ResourceState::all(k) {
                    let mut t = [[0.0; 3]; 3];
                    let mut r = [0.0; 3];
                    for h in Health::ALL {
                        if is_discharge(h, s, k) {
                            // Absorbing and earning nothing.
                            t[h.index()] = [1.0, 0.0, 0.0];
                            continue;
                        }
                        let row = model.health.row(h, s.category(k));
                        t[h.index()] = row;
                        r[h.index()] = (0..3).map(|h2| row[h2] * REWARD[h.index()][h2]).sum();
                    }
                    trans.push(t);
                    reward.push(r);
                }
                PatientTables { trans, reward }
            })
            .collect();
        let s_weights = (0..n).map(|i| n_states.pow(i as u32)).collect();
        Ok(Joint {
            population,
            n,
            k,
            n_states,
            h_combos: 3usize.pow(n as u32),
            s_combos: n_states.pow(n as u32),
            tables,
            s_weights,
        })
    }

    fn resource_states(&self, s_combo: usize, out: &mut Vec<ResourceState>) {
        out.clear();
        let mut rest = s_combo;
        for _ in 0..self.n {
            out.push(ResourceState::from_index(rest % self.n_states, self.k));
            rest /= self.n_states;
        }
    }

    /// The resource combination after granting the patients in `granted`
    /// (a bit per patient).
    fn successor(&self, states: &[ResourceState], granted: u64) -> usize {
        states
            .iter()
            .enumerate()
            .map(|(i, s)| s.advance(granted & (1 << i) != 0).index(self.k) * self.s_weights[i])
            .sum()
    }

    /// `out[h] = E[V_{t+1}(h', next)]` for every current health combination
    /// `h`, by contracting `next` with each patient's transition matrix.
    fn expectation(&self, states: &[ResourceState], next: &[f64], out: &mut [f64]) {
        out.copy_from_slice(next);
        let mut stride = 1;
        for (i, s) in states.iter().enumerate() {
            let m = &self.tables[i].trans[s.index(self.k)];
            let block = 3 * stride;
            for high in (0..self.h_combos).step_by(block) {
                for low in 0..stride {
                    let base = high + low;
                    let v = [out[base], out[base + stride], out[base + 2 * stride]];
                    for (h, row) in m.iter().enumerate() {
                        out[base + h * stride] = row[0] * v[0] + row[1] * v[1] + row[2] * v[2];
                    }
                }
            }
            stride = block;
        }
    }

    fn immediate_reward(&self, states: &[ResourceState], h_combo: usize) -> f64 {
        let mut rest = h_combo;
        let mut total = 0.0;
        for (i, s) in states.iter().enumerate() {
            total += self.tables[i].reward[s.index(self.k)][rest % 3];
            rest /= 3;
        }
        total
    }
}

/// Per-thread scratch space.
#[derive(Default)]
struct Scratch {
    states: Vec<ResourceState>,
    patients: Vec<Patient>,
    expect: Vec<f64>,
    grants: Vec<Grant>,
    bids: Vec<Bid>,
    attributes: Vec<PublicAttributes>,
    allocator: Allocator,
    masks: Vec<u64>,
    distinct: Vec<u64>,
}

/// The exact expected total reward of `objective` from the start (everyone
/// sick, every position `Need`), divided by `N`: the expected average reward
/// per patient.
pub fn expected_average_reward(
    population: &Population,
    objective: Objective,
) -> Result<f64, OptimumError> {
    let joint = Joint::new(population)?;
    let h = joint.h_combos;
    let mut next = vec![0.0; joint.s_combos * h];
    let mut current = vec![0.0; joint.s_combos * h];
    for t in (0..population.horizon()).rev() {
        current.par_chunks_mut(h).enumerate().try_for_each_init(
            Scratch::default,
            |scratch, (s_combo, block)| {
                fill_block(&joint, objective, t, s_combo, &next, block, scratch)
            },
        )?;
        std::mem::swap(&mut next, &mut current);
    }
    // Everyone starts sick (health digit 1) at resource combination 0.
    let start: usize = (0..joint.n).map(|i| 3usize.pow(i as u32)).sum();
    Ok(next[start] / joint.n as f64)
}

fn fill_block(
    joint: &Joint<'_>,
    objective: Objective,
    t: u32,
    s_combo: usize,
    next: &[f64],
    block: &mut [f64],
    scratch: &mut Scratch,
) -> Result<(), OptimumError> {
    let h = joint.h_combos;
    joint.resource_states(s_combo, &mut scratch.states);
    scratch.expect.resize(h, 0.0);
    match objective {
        Objective::Optimal => {
            // Feasibility depends only on the resource states.
            scratch.patients.clear();
            scratch
                .patients
                .extend(scratch.states.iter().enumerate().map(|(i, &s)| Patient {
                    id: i as u32,
                    health: Health::Sick,
                    resources: s,
                    discharged: false,
                }));
            let space = ActionSpace::new(
                &scratch.patients,
                &joint.population.patients,
                joint.population.n_resources(),
            );
            block.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
            for action in 0..space.count() {
                space.decode(action, &mut scratch.grants);
                let mask = scratch
                    .grants
                    .iter()
                    .fold(0u64, |m, g| m | (1 << g.patient));
                let succ = joint.successor(&scratch.states, mask);
                joint.expectation(
                    &scratch.states,
                    &next[succ * h..(succ + 1) * h],
                    &mut scratch.expect,
                );
                for (v, e) in block.iter_mut().zip(&scratch.expect) {
                    *v = v.max(*e);
                }
            }
        }
        Objective::Policy(mechanism) => {
            scratch.masks.clear();
            for h_combo in 0..h {
                scratch.patients.clear();
                let mut rest = h_combo;
                for (i, &s) in scratch.states.iter().enumerate() {
                    let health = Health::ALL[rest % 3];
                    rest /= 3;
                    scratch.patients.push(Patient {
                        id: i as u32,
                        health,
                        resources: s,
                        discharged: is_discharge(health, s, joint.k),
                    });
                }
                collect_bids(
                    mechanism,
                    t,
                    &scratch.patients,
                    joint.population,
                    &mut scratch.bids,
                    &mut scratch.attributes,
                );
                let grants = scratch.allocator.allocate(
                    mechanism,
                    joint.n,
                    joint.population.n_resources(),
                    &scratch.bids,
                    &scratch.attributes,
                )?;
                scratch
                    .masks
                    .push(grants.iter().fold(0u64, |m, g| m | (1 << g.patient)));
            }
            scratch.distinct.clear();
            scratch.distinct.extend_from_slice(&scratch.masks);
            scratch.distinct.sort_unstable();
            scratch.distinct.dedup();
            for &mask in &scratch.distinct {
                let succ = joint.successor(&scratch.states, mask);
                joint.expectation(
                    &scratch.states,
                    &next[succ * h..(succ + 1) * h],
                    &mut scratch.expect,
                );
                for ((v, e), m) in block.iter_mut().zip(&scratch.expect).zip(&scratch.masks) {
                    if *m == mask {
                        *v = *e;
                    }
                }
            }
        }
    }
    for (h_combo, v) in block.iter_mut().enumerate() {
        *v += joint.immediate_reward(&scratch.states, h_combo);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uct::{Budget, UctConfig};
    use crate::{Method, Simulator};

    fn population(n: u32, tau: u32, draw: u32) -> Population {
        let point = crate::SweepPoint::new(n, 4, 4, 4, tau);
        Population::draw(17, point, draw).expect("valid")
    }

    /// Monte Carlo mean and standard error of a method's average reward.
    fn monte_carlo(
        sim: &mut Simulator,
        pop: &Population,
        method: Method,
        trials: u32,
    ) -> (f64, f64) {
        let xs: Vec<f64> = (0..trials)
            .map(|t| {
                sim.run(pop, method, t, false)
                    .expect("runs")
                    .average_reward()
            })
            .collect();
        let (mean, std) = crate::experiment::mean_std(&xs);
        (mean, std / f64::from(trials).sqrt())
    }

    #[test]
    fn the_optimum_is_at_least_every_mechanism() {
        for (n, tau) in [(1, 10), (2, 12), (3, 10)] {
            for draw in 0..3 {
                let pop = population(n, tau, draw);
                let best = expected_average_reward(&pop, Objective::Optimal).expect("solves");
                for m in Mechanism::ALL {
                    let v = expected_average_reward(&pop, Objective::Policy(m)).expect("solves");
                    assert!(
                        v <= best + 1e-9,
                        "N={n} draw {draw}: {m} {v} > optimum {best}"
                    );
                }
            }
        }
    }

    /// The exact policy value agrees with the simulator's Monte Carlo mean
    /// within four standard errors, for every mechanism.
    #[test]
    fn exact_policy_values_match_the_simulator() {
        let mut sim = Simulator::new();
        for (n, tau, draw) in [(2, 12, 0), (3, 9, 1)] {
            let pop = population(n, tau, draw);
            for m in Mechanism::ALL {
                let exact = expected_average_reward(&pop, Objective::Policy(m)).expect("solves");
                let (mean, se) = monte_carlo(&mut sim, &pop, Method::Auction(m), 4000);
                assert!(
                    (exact - mean).abs() <= 4.0 * se + 1e-9,
                    "N={n} {m}: exact {exact}, simulated {mean} ± {se}"
                );
            }
        }
    }

    /// With one patient there is no competition: the optimum bids for every
    /// resource it benefits from, so it is at least what the myopic regret
    /// rule gets, and with nobody to compete with every auction is the same
    /// policy.
    #[test]
    fn one_patient_auctions_are_one_policy() {
        let pop = population(1, 10, 2);
        let a = expected_average_reward(&pop, Objective::Policy(Mechanism::RegretIterative))
            .expect("solves");
        for m in [
            Mechanism::ValueIterative,
            Mechanism::RegretSingle,
            Mechanism::RegretMatching,
        ] {
            let b = expected_average_reward(&pop, Objective::Policy(m)).expect("solves");
            assert_eq!(a.to_bits(), b.to_bits(), "{m}");
        }
    }

    /// UCT with a large rollout budget comes within 5% (of the spread between
    /// the optimum and the worst mechanism, or 0.25 reward per patient,
    /// whichever is larger) of the exact optimum.
    #[test]
    fn uct_with_a_large_budget_approaches_the_optimum() {
        for (n, tau, draw, rollouts, trials) in [(1, 8, 0, 3000, 150), (2, 8, 1, 3000, 150)] {
            let pop = population(n, tau, draw);
            let best = expected_average_reward(&pop, Objective::Optimal).expect("solves");
            let worst = Mechanism::ALL
                .iter()
                .map(|&m| expected_average_reward(&pop, Objective::Policy(m)).expect("solves"))
                .fold(f64::INFINITY, f64::min);
            let mut sim = Simulator::with_uct(UctConfig {
                budget: Budget::Rollouts(rollouts),
                exploration: 1.0,
                threads: 1,
                trials: None,
            });
            let (mean, se) = monte_carlo(&mut sim, &pop, Method::Uct, trials);
            let tolerance = (0.05 * (best - worst)).max(0.25) + 3.0 * se;
            assert!(
                mean >= best - tolerance,
                "N={n}: UCT {mean} ± {se}, optimum {best}, worst mechanism {worst}"
            );
        }
    }

    #[test]
    fn too_large_instances_are_refused() {
        let pop = population(6, 5, 0);
        let err = expected_average_reward(&pop, Objective::Optimal).expect_err("too large");
        assert!(
            matches!(err, OptimumError::TooLarge { patients: 6, .. }),
            "{err}"
        );
    }
}
