//! A patient's priced problem (docs/model.md §6.5 and "Priced beliefs"):
//! its own MDP with its own health model where any resource it is
//! eligible for is always obtained, at a price `lambda[t][r]` for every
//! step `t` a copy of `r` is its own (the step it is granted and each step
//! its use goes on). The Lagrangian bound solves it for every patient at
//! the dual's prices; a patient with `beliefs = "priced"` solves it at the
//! prices the tâtonnement published, answers its expected use of each
//! resource at each step, and bids the regret read off the priced values.
//!
//! [`PricedProblem::solve`] is the backward pass over own times from any
//! step of the patient's horizon; [`PricedProblem::demand`] the forward
//! pass from one state (or the start) under that solution's policy, which
//! prefers nothing, then the earlier pathway position, on a tie; and
//! [`PricedProblem::policy`] turns a solution into a [`Policy`] whose bids
//! are read off the priced values by the solver's own rule.

use crate::model::{is_discharge, Space, REWARD};
use crate::patient::Patient;
use crate::solver::Policy;
use crate::{PatientModel, ResourceState};
use protocol::prices::{Plan, Prices};
use protocol::Health;

/// One patient's priced problem: its states, true dynamics and uses.
#[derive(Clone, Debug)]
pub struct PricedProblem {
    arrival: u32,
    horizon: u32,
    space: Space,
    /// Per resource state: the 3x3 health rows (by the state before the
    /// allocation) and the expected immediate reward by health.
    trans: Vec<[[f64; 3]; 3]>,
    reward: Vec<[f64; 3]>,
    /// Per resource state and health: discharged (absorbing, earning and
    /// using nothing).
    discharged: Vec<[bool; 3]>,
    /// Per resource state: the resource whose copy it holds through the
    /// step (a use with steps left).
    hold: Vec<Option<usize>>,
    /// Per resource state: the successor without a grant, and each
    /// eligible resource with the successor it grants.
    idle: Vec<usize>,
    grants: Vec<Vec<(usize, usize)>>,
    start: usize,
    /// With [`Plan::Belief`]: per resource state and health, the
    /// patient's own belief that a bid on its eligible resource wins
    /// (`None`: every resource is obtained, [`Plan::Relaxed`]).
    belief: Option<Vec<[f64; 3]>>,
}

/// The priced values and the policy from own time `from` to the horizon.
#[derive(Clone, Debug)]
pub struct PricedSolution {
    from: u32,
    /// `values[o - from][s][h]` for own times `o` in `from..=horizon`; the
    /// last is zero.
    values: Vec<[f64; 3]>,
    /// `choice[o - from][s][h]`: the grant taken (an index into the
    /// state's grants), or none.
    choice: Vec<[Option<u8>; 3]>,
}

impl PricedProblem {
    /// The problem of a patient arriving at `arrival` with `horizon` steps
    /// of its own, planning as `plan` says.
    pub fn with_plan(
        model: &PatientModel,
        arrival: u32,
        horizon: u32,
        plan: Plan,
    ) -> PricedProblem {
        let mut problem = PricedProblem::new(model, arrival, horizon);
        if plan == Plan::Belief {
            let beliefs = crate::belief::ObtentionTable::of_model(model);
            problem.belief = Some(beliefs.p);
        }
        problem
    }

    /// The Lagrangian bound's problem ([`Plan::Relaxed`]) of a patient
    /// arriving at `arrival` with `horizon` steps of its own.
    pub fn new(model: &PatientModel, arrival: u32, horizon: u32) -> PricedProblem {
        let k = model.k();
        let shape = model.shape();
        let space = Space::of(shape);
        let index = |s: ResourceState| space.index(s).expect("a successor is in the space");
        let n = space.len();
        let mut r = PricedProblem {
            arrival,
            horizon,
            trans: Vec::with_capacity(n),
            reward: Vec::with_capacity(n),
            discharged: Vec::with_capacity(n),
            hold: Vec::with_capacity(n),
            idle: Vec::with_capacity(n),
            grants: Vec::with_capacity(n),
            start: index(ResourceState::START),
            space: space.clone(),
            belief: None,
        };
        for &s in space.states() {
            let mut trans = [[0.0; 3]; 3];
            let mut reward = [0.0; 3];
            let mut discharged = [false; 3];
            for h in Health::ALL {
                let row = model.health.row(h, s.category(k));
                trans[h.index()] = row;
                reward[h.index()] = (0..3).map(|h2| row[h2] * REWARD[h.index()][h2]).sum();
                discharged[h.index()] = is_discharge(h, s, k);
            }
            r.trans.push(trans);
            r.reward.push(reward);
            r.discharged.push(discharged);
            r.hold.push(model.held(s).map(|res| res as usize));
            r.idle.push(index(model.advance(s, None)));
            r.grants.push(
                model
                    .eligible_resources(s)
                    .map(|res| (res as usize, index(model.advance(s, Some(res)))))
                    .collect(),
            );
        }
        r
    }

    /// The index of the start state (sick is the start's health).
    pub fn start(&self) -> usize {
        self.start
    }

    /// The backward pass at `prices` over own times `from..horizon`.
    pub fn solve(&self, prices: &Prices, from: u32) -> PricedSolution {
        let states = self.trans.len();
        let from = from.min(self.horizon);
        let steps = (self.horizon - from) as usize;
        let m = prices.m as usize;
        let mut values = vec![[0.0f64; 3]; (steps + 1) * states];
        let mut choice = vec![[None::<u8>; 3]; steps * states];
        let mut price = vec![0.0; m];
        for o in (0..steps).rev() {
            let t = self.arrival + from + o as u32;
            for (r, p) in price.iter_mut().enumerate() {
                *p = prices.at(t, r);
            }
            let (now, next) = values.split_at_mut((o + 1) * states);
            let now = &mut now[o * states..];
            for s in 0..states {
                for h in 0..3 {
                    if self.discharged[s][h] {
                        now[s][h] = 0.0;
                        continue;
                    }
                    let row = &self.trans[s][h];
                    let expect = |succ: usize| {
                        let v = &next[succ];
                        row[0] * v[0] + row[1] * v[1] + row[2] * v[2]
                    };
                    let idle = expect(self.idle[s]);
                    let mut best = idle;
                    let mut taken = None;
                    for (g, &(res, succ)) in self.grants[s].iter().enumerate() {
                        let q = expect(succ) - price.get(res).copied().unwrap_or(0.0);
                        if q > best {
                            best = q;
                            taken = Some(g as u8);
                        }
                    }
                    // With the patient's belief, the best grant is bid on,
                    // won with that belief and paid only when won.
                    if let (Some(belief), Some(_)) = (&self.belief, taken) {
                        best = idle + belief[s][h] * (best - idle);
                    }
                    let held =
                        self.hold[s].map_or(0.0, |res| price.get(res).copied().unwrap_or(0.0));
                    now[s][h] = self.reward[s][h] - held + best;
                    choice[o * states + s][h] = taken;
                }
            }
        }
        PricedSolution {
            from,
            values,
            choice,
        }
    }

    /// The priced value at the solution's first own time, in state `s`
    /// (an index into the pathway's [`Space`]) and health `h`.
    pub fn value(&self, solution: &PricedSolution, s: usize, h: Health) -> f64 {
        solution.values[s][h.index()]
    }

    /// The expected uses under the solution's policy from state `s` and
    /// health `h` at its first own time, added to `uses` at
    /// `(t - window.from) * m + r` for every step `t` of `window`.
    pub fn demand(
        &self,
        solution: &PricedSolution,
        s: usize,
        h: Health,
        window: &Prices,
        uses: &mut [f64],
    ) {
        let states = self.trans.len();
        let m = window.m as usize;
        let steps = (self.horizon - solution.from) as usize;
        let mut mass = vec![[0.0f64; 3]; states];
        mass[s][h.index()] = 1.0;
        let mut following = vec![[0.0f64; 3]; states];
        for o in 0..steps {
            let t = self.arrival + solution.from + o as u32;
            let cell = t
                .checked_sub(window.from)
                .map(|d| d as usize * m)
                .filter(|&c| c + m <= uses.len());
            following.iter_mut().for_each(|v| *v = [0.0; 3]);
            for s in 0..states {
                for h in 0..3 {
                    let p = mass[s][h];
                    if p == 0.0 {
                        continue;
                    }
                    if self.discharged[s][h] {
                        following[s][h] += p;
                        continue;
                    }
                    if let (Some(c), Some(res)) = (cell, self.hold[s]) {
                        if res < m {
                            uses[c + res] += p;
                        }
                    }
                    let (succ, won) = match solution.choice[o * states + s][h] {
                        Some(g) => {
                            let (res, succ) = self.grants[s][g as usize];
                            let won = self.belief.as_ref().map_or(1.0, |b| b[s][h]);
                            if let (Some(c), true) = (cell, res < m) {
                                uses[c + res] += p * won;
                            }
                            (succ, won)
                        }
                        None => (self.idle[s], 0.0),
                    };
                    for (h2, &q) in self.trans[s][h].iter().enumerate() {
                        following[succ][h2] += won * p * q;
                        if won < 1.0 {
                            following[self.idle[s]][h2] += (1.0 - won) * p * q;
                        }
                    }
                }
            }
            std::mem::swap(&mut mass, &mut following);
        }
    }

    /// Where `patient` stands at the run's step `t` for the priced problem:
    /// its own time and its state (the start, sick, before it arrives), or
    /// `None` once it is discharged or its horizon is over.
    fn position(&self, patient: &Patient, t: u32) -> Option<(u32, usize, Health)> {
        if patient.discharged {
            return None;
        }
        match patient.own_time(t) {
            None => Some((0, self.start, Health::Sick)),
            Some(own) if own < self.horizon => {
                let s = self.space.index(patient.resources)?;
                Some((own, s, patient.health))
            }
            Some(_) => None,
        }
    }

    /// The patient's answer to a round of the tâtonnement at the run's
    /// step `t`: its expected use of each resource at each step of
    /// `prices`' window, from its state now, under its best policy at
    /// those prices. All zero once it is discharged or gone.
    pub fn demand_at(&self, patient: &Patient, t: u32, prices: &Prices) -> Vec<f64> {
        let mut uses = vec![0.0; prices.prices.len()];
        if let Some((own, s, h)) = self.position(patient, t) {
            let solution = self.solve(prices, own);
            self.demand(&solution, s, h, prices, &mut uses);
        }
        uses
    }

    /// The policy a priced patient bids from after a solve at the run's
    /// step `t`: `V` is the priced values from its own time at `t` on
    /// (zero before, where nothing reads it), and its regret of a
    /// resource is read off them by [`Policy::bids`]: the priced value of
    /// the state the grant leads to less that of the state without it.
    pub fn policy(
        &self,
        model: &PatientModel,
        patient: &Patient,
        t: u32,
        prices: &Prices,
    ) -> Policy {
        let own = patient.own_time(t).unwrap_or(0).min(self.horizon);
        let solution = self.solve(prices, own);
        let states = self.trans.len();
        Policy::with_values(model, self.horizon, |o, s, h| {
            if o < solution.from {
                return 0.0;
            }
            let layer = (o - solution.from) as usize;
            solution.values[layer * states + s][h]
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::tests::model;
    use protocol::BidKind;

    /// At zero prices nothing is scarce: the priced value is the value
    /// of a patient who always obtains what it asks for, and its policy
    /// takes every resource at once.
    #[test]
    fn at_zero_prices_the_patient_takes_every_resource_when_eligible() {
        let m = model();
        let horizon = 12;
        let problem = PricedProblem::new(&m, 0, horizon);
        let prices = Prices::zero(0, horizon, 4);
        let patient = Patient::admit(0);
        let uses = problem.demand_at(&patient, 0, &prices);
        for u in &uses {
            assert!((0.0..=1.0 + 1e-12).contains(u), "{u}");
        }
        // The first position's resource at step 0 is taken for sure.
        let first = m.pathway[0] as usize;
        assert_eq!(uses[first], 1.0);
    }

    /// A high price on the first resource at step 0 makes waiting a step
    /// better: the demand moves to step 1, and the regret of not getting
    /// it now is small.
    #[test]
    fn a_high_price_now_moves_the_demand_later() {
        let m = model();
        let horizon = 12;
        let problem = PricedProblem::new(&m, 0, horizon);
        let first = m.pathway[0] as usize;
        let mut prices = Prices::zero(0, horizon, 4);
        prices.prices[first] = 100.0;
        let patient = Patient::admit(0);
        let uses = problem.demand_at(&patient, 0, &prices);
        assert_eq!(uses[first], 0.0);
        assert!(uses[4 + first] > 0.99, "{}", uses[4 + first]);
        // A policy at zero prices bids; its values are the priced ones.
        let policy = problem.policy(&m, &patient, 0, &Prices::zero(0, horizon, 4));
        assert!(policy
            .bid(BidKind::Regret, 0, Health::Sick, ResourceState::START)
            .is_some());
    }
}
