//! One patient moving through a run. The in-process simulator and a patient's
//! own process both drive this type, so a step is computed the same way in
//! both.

use crate::model::{is_discharge, reward, PatientModel, ResourceState};
use crate::solver::Policy;
use protocol::{Bid, BidKind, Health, PatientId, PublicAttributes, ResourceId};
use serde::{Deserialize, Serialize};

/// A patient's state during a run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Patient {
    pub id: PatientId,
    pub health: Health,
    pub resources: ResourceState,
    /// Once true the patient earns nothing and takes part in nothing.
    pub discharged: bool,
    /// The step it arrives at (docs/model.md "Arrivals over time"): its own
    /// time, which its policy and health stream are indexed by, is
    /// `t - arrival`. Zero in the paper's model (docs/model.md §1.1).
    #[serde(default)]
    pub arrival: u32,
}

/// What a mechanism asks of a patient each step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Request {
    /// A regret or value bid on the eligible resource, made only when the
    /// regret is positive (the auctions).
    Bid(BidKind),
    /// A declaration of the eligible resource, whatever the regret, with an
    /// amount of 0 that nobody reads (the heuristics, which serve every
    /// eligible patient; docs/model.md).
    Eligibility,
}

/// What one step did to a patient.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepOutcome {
    /// `Phi(h, h')`, or 0 for a patient already discharged.
    pub reward: f64,
    pub health: Health,
    pub discharged: bool,
}

impl Patient {
    /// A patient at `t = 0`: sick, every position `Need`.
    pub fn admit(id: PatientId) -> Patient {
        Patient::admit_at(id, 0)
    }

    /// A patient arriving at step `arrival`: sick, every position `Need`.
    pub fn admit_at(id: PatientId, arrival: u32) -> Patient {
        Patient {
            id,
            health: Health::Sick,
            resources: ResourceState::START,
            discharged: false,
            arrival,
        }
    }

    pub fn active(&self) -> bool {
        !self.discharged
    }

    /// The patient's own time at the run's step `t`: `t - arrival`, or
    /// `None` before it arrives.
    pub fn own_time(&self, t: u32) -> Option<u32> {
        t.checked_sub(self.arrival)
    }

    /// Whether the patient takes part in step `t` of a run whose patients
    /// each have `horizon` steps of their own: arrived, within its horizon,
    /// not discharged.
    pub fn present(&self, t: u32, horizon: u32) -> bool {
        !self.discharged && self.is_due(t, horizon)
    }

    /// Whether step `t` is within the patient's own horizon (arrived, not
    /// yet gone), discharged or not: `protocol::ward::is_due_at`.
    pub fn is_due(&self, t: u32, horizon: u32) -> bool {
        protocol::ward::is_due_at(self.arrival, horizon, t)
    }

    /// Whether the patient's own horizon ended before step `t`.
    pub fn has_ended(&self, t: u32, horizon: u32) -> bool {
        protocol::ward::has_ended_at(self.arrival, horizon, t)
    }

    /// The first resource this patient can receive now, if it is active:
    /// on a chain, the only one.
    pub fn eligible(&self, model: &PatientModel) -> Option<ResourceId> {
        self.eligible_all(model).next()
    }

    /// Every resource this patient can receive now, if it is active, by
    /// pathway position.
    pub fn eligible_all<'a>(
        &self,
        model: &'a PatientModel,
    ) -> impl Iterator<Item = ResourceId> + 'a {
        let state = self.resources;
        let active = !self.discharged;
        model.eligible_resources(state).filter(move |_| active)
    }

    /// The patient's first bid at step `t` (on a chain, its only one), or
    /// `None` when it resigns.
    pub fn bid(&self, model: &PatientModel, policy: &Policy, kind: BidKind, t: u32) -> Option<Bid> {
        self.bids(model, policy, kind, t).next()
    }

    /// The patient's bids at step `t` of the run: one per eligible
    /// resource whose regret is positive (on a chain, at most one), none
    /// before its arrival.
    pub fn bids<'a>(
        &self,
        model: &PatientModel,
        policy: &'a Policy,
        kind: BidKind,
        t: u32,
    ) -> impl Iterator<Item = Bid> + 'a {
        let (id, health, state) = (self.id, self.health, self.resources);
        let own = if self.discharged || model.k() == 0 {
            None
        } else {
            self.own_time(t)
        };
        own.into_iter().flat_map(move |own| {
            policy
                .bids(kind, own, health, state)
                .map(move |(resource, amount)| Bid {
                    patient: id,
                    resource,
                    amount,
                })
        })
    }

    /// The patient's answer to `request` at step `t`: its bids, or nothing
    /// when it has nothing to ask for. The simulator and a patient's own
    /// process both call this, so a bid is formed in one place.
    pub fn request<'a>(
        &self,
        model: &'a PatientModel,
        policy: &'a Policy,
        request: Request,
        t: u32,
    ) -> impl Iterator<Item = Bid> + 'a {
        let (id, arrival, horizon) = (self.id, self.arrival, policy.horizon());
        let due = move |t| protocol::ward::is_due_at(arrival, horizon, t);
        let (bids, declared) = match request {
            Request::Bid(kind) => (Some(self.bids(model, policy, kind, t)), None),
            Request::Eligibility => (
                None,
                Some(
                    self.eligible_all(model)
                        .filter(move |_| due(t))
                        .map(move |resource| Bid {
                            patient: id,
                            resource,
                            amount: 0.0,
                        }),
                ),
            ),
        };
        bids.into_iter()
            .flatten()
            .chain(declared.into_iter().flatten())
    }

    /// The resource this patient holds a copy of through this step, if it
    /// is busy (a use with steps left; docs/model.md "Resources: copies and
    /// durations").
    pub fn holding(&self, model: &PatientModel) -> Option<ResourceId> {
        model.held(self.resources)
    }

    /// What the heuristic baselines see of this patient.
    pub fn attributes(&self, model: &PatientModel) -> PublicAttributes {
        PublicAttributes {
            arrival: self.id,
            health: self.health,
            criticality: model.criticality,
        }
    }

    /// Advances one step (docs/model.md §2.4, steps 2 to 4): health moves by the
    /// category of the resource state before this step's allocation, the
    /// reward is earned, resources advance, and a healthy patient with every
    /// position `Had` is discharged. `u` is this step's health uniform.
    ///
    /// A discharged patient does not move and earns nothing. `granted` on a
    /// patient with nothing eligible is ignored; the mechanisms never do it.
    pub fn step(&mut self, model: &PatientModel, granted: bool, u: f64) -> StepOutcome {
        let grant = if granted { self.eligible(model) } else { None };
        self.step_in(model, grant, u)
    }

    /// [`Patient::step`] on any pathway: `grant` is the resource granted
    /// this step, if any (ignored unless it is eligible).
    pub fn step_in(
        &mut self,
        model: &PatientModel,
        grant: Option<ResourceId>,
        u: f64,
    ) -> StepOutcome {
        if self.discharged {
            return StepOutcome {
                reward: 0.0,
                health: self.health,
                discharged: true,
            };
        }
        let k = model.k();
        let next = model.next_health(self.health, self.resources, u);
        let earned = reward(self.health, next);
        self.resources = model.advance(self.resources, grant);
        self.health = next;
        self.discharged = is_discharge(next, self.resources, k);
        StepOutcome {
            reward: earned,
            health: next,
            discharged: self.discharged,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{HealthModel, ObtentionModel};

    fn model() -> PatientModel {
        PatientModel {
            condition: 0,
            criticality: 1.0,
            pathway: vec![2],
            health: HealthModel {
                weights: [[0.5, 0.25, 0.25]; 4],
            },
            obtention: ObtentionModel { p: [[0.5; 2]; 3] },
            after: Vec::new(),
            durations: Vec::new(),
            copies: Vec::new(),
        }
    }

    #[test]
    fn a_healthy_patient_with_everything_had_is_discharged_and_earns_nothing() {
        let m = model();
        let mut p = Patient::admit(0);
        assert_eq!(p.eligible(&m), Some(2));
        // Granted; health Sick -> Healthy (u = 0 picks the first level).
        let out = p.step(&m, true, 0.0);
        assert_eq!(out.reward, 15.0);
        assert!(!out.discharged, "still holds the resource");
        assert_eq!(p.eligible(&m), None);
        let out = p.step(&m, false, 0.0);
        assert_eq!(out.reward, 10.0);
        assert!(out.discharged);
        let out = p.step(&m, false, 0.99);
        assert_eq!(out.reward, 0.0);
        assert!(p.discharged);
        assert_eq!(p.eligible(&m), None);
    }

    #[test]
    fn a_grant_without_an_eligible_resource_is_ignored() {
        let m = model();
        let mut p = Patient::admit(0);
        p.step(&m, true, 0.9);
        p.step(&m, true, 0.9);
        assert_eq!(p.resources, ResourceState::chain(1, false));
    }
}
