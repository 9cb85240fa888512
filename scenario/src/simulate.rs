//! The ground-truth simulator (SPEC sections 2 and 7): one trial of one
//! method on one population, with common random numbers.
//!
//! Every patient's health moves by one uniform per step from its own stream
//! `agent::seed::health_rng(seed, point, draw, trial, patient)`, consumed
//! whether or not the patient is still active, so the same trial of every
//! method sees the same health randomness and a patient's own process can
//! replay its stream alone.

use crate::method::Method;
use crate::population::Population;
use agent::seed::health_rng;
use agent::Patient;
use auctioneer::{Allocator, MechanismError};
use protocol::{Bid, Grant, PublicAttributes};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// What one trial produced.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialOutcome {
    /// Each patient's total reward over the horizon.
    pub rewards: Vec<f64>,
    /// Every grant, as `(step, grant)`, in step then patient order. Empty
    /// unless the trial was run with `record`.
    pub allocations: Vec<(u32, Grant)>,
}

impl TrialOutcome {
    /// The figure the paper reports: total reward divided by `N`.
    pub fn average_reward(&self) -> f64 {
        self.rewards.iter().sum::<f64>() / self.rewards.len() as f64
    }
}

/// Runs trials, keeping its buffers between them.
#[derive(Debug, Default)]
pub struct Simulator {
    allocator: Allocator,
    bids: Vec<Bid>,
    attributes: Vec<PublicAttributes>,
    granted: Vec<bool>,
    patients: Vec<Patient>,
    streams: Vec<ChaCha8Rng>,
}

impl Simulator {
    pub fn new() -> Simulator {
        Simulator::default()
    }

    /// One trial of `method` on `population`. With `record`, the outcome
    /// lists every allocation.
    pub fn run(
        &mut self,
        population: &Population,
        method: Method,
        trial: u32,
        record: bool,
    ) -> Result<TrialOutcome, MechanismError> {
        let n = population.n_patients();
        let m = population.n_resources();
        let point = population.point.point;
        self.patients.clear();
        self.patients.extend((0..n as u32).map(Patient::admit));
        self.streams.clear();
        self.streams.extend(
            (0..n as u32).map(|i| health_rng(population.seed, point, population.draw, trial, i)),
        );
        let mut rewards = vec![0.0; n];
        let mut allocations = Vec::new();
        let Method::Auction(mechanism) = method;
        let kind = mechanism.bid_kind();

        for t in 0..population.horizon() {
            if self.patients.iter().all(|p| p.discharged) {
                break;
            }
            self.bids.clear();
            self.attributes.clear();
            for (p, model) in self.patients.iter().zip(&population.patients) {
                self.attributes.push(p.attributes(model));
                if mechanism.uses_attributes() {
                    if let Some(resource) = p.eligible(model) {
                        self.bids.push(Bid {
                            patient: p.id,
                            resource,
                            amount: 0.0,
                        });
                    }
                } else if let Some(bid) = p.bid(model, &population.policies[p.id as usize], kind, t)
                {
                    self.bids.push(bid);
                }
            }
            let grants = self
                .allocator
                .allocate(mechanism, n, m, &self.bids, &self.attributes)?;
            self.granted.clear();
            self.granted.resize(n, false);
            for g in grants {
                self.granted[g.patient as usize] = true;
                if record {
                    allocations.push((t, *g));
                }
            }
            for (i, (p, model)) in self
                .patients
                .iter_mut()
                .zip(&population.patients)
                .enumerate()
            {
                let u: f64 = self.streams[i].random();
                rewards[i] += p.step(model, self.granted[i], u).reward;
            }
        }
        Ok(TrialOutcome {
            rewards,
            allocations,
        })
    }
}
