//! What a trial's patients plan with as the trial goes on: under
//! `beliefs = "learned"` each patient's learner and the run's market
//! totals, under `beliefs = "priced"` each patient's priced problem and
//! the prices of every solve; under the other modes the draw's own
//! policies throughout. The simulator and the Python ward both drive a
//! trial through this, so that a patient's policy at a step is the same
//! function of the trial so far in both.
//!
//! A trial calls [`TrialBeliefs::before_step`] at every step it visits,
//! steps that nobody bids in included (the learners look at the totals,
//! the prices are solved again on their schedule), and
//! [`TrialBeliefs::after_allocation`] with every step's bids and grants.

use crate::world::population::Population;
use crate::world::step::find_prices;
use agent::belief::BeliefMode;
use agent::learner::Learner;
use agent::priced::PricedProblem;
use agent::{Patient, Policy};
use auctioneer::Mechanism;
use protocol::market::{MarketStep, MarketTotals};
use protocol::prices::Prices;
use protocol::{Bid, Grant};

/// The moving part of a trial's beliefs (nothing under the stationary
/// modes).
#[derive(Debug, Default)]
pub struct TrialBeliefs {
    mode: Moving,
    /// `learned`: each patient's learner, and the trial's market totals so
    /// far.
    learners: Vec<Learner>,
    totals: MarketTotals,
    /// `priced`: each patient's priced problem, the policy it bids from
    /// since the last solve, and the prices of every solve so far.
    pricers: Vec<PricedProblem>,
    priced: Vec<Policy>,
    solves: Vec<Prices>,
    /// Per patient, how many times its policy has changed this trial.
    changes: Vec<u32>,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
enum Moving {
    #[default]
    No,
    Learned,
    Priced,
}

impl TrialBeliefs {
    /// The start of a trial of `population` under `mechanism` (`None`:
    /// a method that reads no bid, as UCT). Only the bid mechanisms read
    /// a policy: the heuristics and UCT learn nothing, and their results
    /// are the same in every mode.
    pub fn start(&mut self, population: &Population, mechanism: Option<Mechanism>) {
        let reads_bids = mechanism.is_some_and(|m| !m.uses_attributes());
        self.mode = match population.point.beliefs {
            BeliefMode::Learned if reads_bids => Moving::Learned,
            BeliefMode::Priced if reads_bids => Moving::Priced,
            _ => Moving::No,
        };
        let n = population.n_patients();
        self.learners.clear();
        self.totals = MarketTotals::default();
        self.pricers.clear();
        self.priced.clear();
        self.solves.clear();
        self.changes.clear();
        self.changes.resize(n, 0);
        match self.mode {
            Moving::No => {}
            Moving::Learned => {
                self.learners
                    .extend(population.patients.iter().map(Learner::new));
                self.totals = MarketTotals::new(population.n_resources() as u32);
            }
            Moving::Priced => {
                let tau = population.horizon();
                let plan = population.point.priced.plan;
                self.pricers.extend(
                    population
                        .patients
                        .iter()
                        .zip(&population.arrivals)
                        .map(|(model, &a)| PricedProblem::with_plan(model, a, tau, plan)),
                );
            }
        }
    }

    /// Before the bids of step `t`, with the patients as they are now:
    /// each learner takes in the totals through step `t - 1`, and the
    /// prices are solved again where their schedule says so.
    pub fn before_step(&mut self, population: &Population, patients: &[Patient], t: u32) {
        match self.mode {
            Moving::No => {}
            Moving::Learned => {
                if t == 0 {
                    return;
                }
                for (i, p) in patients.iter().enumerate() {
                    if !p.discharged
                        && self.learners[i].observe(
                            &population.patients[i],
                            population.horizon(),
                            &self.totals,
                        )
                    {
                        self.changes[i] += 1;
                    }
                }
            }
            Moving::Priced => {
                let settings = population.point.priced;
                if !settings.resolves_at(t) {
                    return;
                }
                // The prices from every patient's state now, and each
                // patient's policy at them until the next solve.
                let prices = find_prices(
                    &settings,
                    &self.pricers,
                    patients,
                    t,
                    population.run_steps(),
                    &population.copies,
                    self.solves.last(),
                );
                self.priced.clear();
                for ((problem, model), p) in
                    self.pricers.iter().zip(&population.patients).zip(patients)
                {
                    self.priced.push(problem.policy(model, p, t, &prices));
                }
                for c in &mut self.changes {
                    *c += 1;
                }
                self.solves.push(prices);
            }
        }
    }

    /// After step `t`'s allocation: the market totals take in its bids and
    /// grants (`amounts_read`: whether the mechanism read the amounts).
    pub fn after_allocation(
        &mut self,
        resources: usize,
        bids: &[Bid],
        grants: &[Grant],
        amounts_read: bool,
    ) {
        if self.mode == Moving::Learned {
            self.totals.add(&MarketStep::of_step(
                resources as u32,
                bids,
                grants,
                amounts_read,
            ));
        }
    }

    /// The policy patient `i` bids from now.
    pub fn policy<'a>(&'a self, population: &'a Population, i: usize) -> &'a Policy {
        let base = &population.policies[i];
        match self.mode {
            Moving::No => base,
            Moving::Learned => self.learners[i].policy(base),
            Moving::Priced => self.priced.get(i).unwrap_or(base),
        }
    }

    /// How many times patient `i`'s policy has changed this trial: a new
    /// count means a new policy.
    pub fn changes(&self, i: usize) -> u32 {
        self.changes.get(i).copied().unwrap_or(0)
    }

    /// The prices of every solve so far, in step order (`priced` only).
    pub fn solves(&self) -> &[Prices] {
        &self.solves
    }

    /// The market totals so far (`learned` only; empty otherwise).
    pub fn totals(&self) -> &MarketTotals {
        &self.totals
    }
}
