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
        Patient {
            id,
            health: Health::Sick,
            resources: ResourceState::START,
            discharged: false,
        }
    }

    pub fn active(&self) -> bool {
        !self.discharged
    }

    /// The resource this patient can receive now, if it is active.
    pub fn eligible(&self, model: &PatientModel) -> Option<ResourceId> {
        if self.discharged {
            return None;
        }
        model.eligible_resource(self.resources)
    }

    /// The patient's bid at step `t`, or `None` when it resigns.
    pub fn bid(&self, model: &PatientModel, policy: &Policy, kind: BidKind, t: u32) -> Option<Bid> {
        let resource = self.eligible(model)?;
        let amount = policy.bid(kind, t, self.health, self.resources)?;
        Some(Bid {
            patient: self.id,
            resource,
            amount,
        })
    }

    /// The patient's answer to `request` at step `t`, or `None` when it has
    /// nothing to ask for. The simulator and a patient's own process both
    /// call this, so a bid is formed in one place.
    pub fn request(
        &self,
        model: &PatientModel,
        policy: &Policy,
        request: Request,
        t: u32,
    ) -> Option<Bid> {
        match request {
            Request::Bid(kind) => self.bid(model, policy, kind, t),
            Request::Eligibility => self.eligible(model).map(|resource| Bid {
                patient: self.id,
                resource,
                amount: 0.0,
            }),
        }
    }

    /// What the heuristic baselines see of this patient.
    pub fn attributes(&self, model: &PatientModel) -> PublicAttributes {
        PublicAttributes {
            arrival: self.id,
            health: self.health,
            criticality: model.criticality,
        }
    }

    /// Advances one step (SPEC section 2, steps 2 to 4): health moves by the
    /// category of the resource state before this step's allocation, the
    /// reward is earned, resources advance, and a healthy patient with every
    /// position `Had` is discharged. `u` is this step's health uniform.
    ///
    /// A discharged patient does not move and earns nothing. `granted` on a
    /// patient with nothing eligible is ignored; the mechanisms never do it.
    pub fn step(&mut self, model: &PatientModel, granted: bool, u: f64) -> StepOutcome {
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
        let granted = granted && self.resources.eligible_position(k).is_some();
        self.resources = self.resources.advance(granted);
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
        assert_eq!(
            p.resources,
            ResourceState {
                had: 1,
                have: false
            }
        );
    }
}
