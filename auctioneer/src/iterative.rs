//! The iterative auction (SPEC section 5, `regret-iterative` and
//! `value-iterative`) as rounds: every unassigned bidder bids its highest
//! amount on a still-free resource, each resource goes to its highest bidder,
//! and losers bid again on what is left, until a round has no bids.

use protocol::{Bid, Grant, PatientId, ResourceId};

/// The state of one step's iterative auction between rounds.
#[derive(Clone, Debug)]
pub struct IterativeAuction {
    free: Vec<bool>,
    assigned: Vec<bool>,
    grants: Vec<Grant>,
    rounds: u32,
    /// Per resource, this round's best `(amount, patient)`.
    best: Vec<Option<(f64, PatientId)>>,
}

impl IterativeAuction {
    /// An auction over `n_resources` free resources and `n_patients`
    /// unassigned patients (ids `0..n_patients`).
    pub fn new(n_patients: usize, n_resources: usize) -> IterativeAuction {
        IterativeAuction {
            free: vec![true; n_resources],
            assigned: vec![false; n_patients],
            grants: Vec::new(),
            rounds: 0,
            best: vec![None; n_resources],
        }
    }

    /// Starts a new step with the same sizes, keeping the buffers.
    pub fn reset(&mut self, n_patients: usize, n_resources: usize) {
        self.free.clear();
        self.free.resize(n_resources, true);
        self.assigned.clear();
        self.assigned.resize(n_patients, false);
        self.grants.clear();
        self.rounds = 0;
        self.best.clear();
        self.best.resize(n_resources, None);
    }

    pub fn is_free(&self, resource: ResourceId) -> bool {
        self.free.get(resource as usize).copied().unwrap_or(false)
    }

    pub fn is_assigned(&self, patient: PatientId) -> bool {
        self.assigned
            .get(patient as usize)
            .copied()
            .unwrap_or(false)
    }

    /// The resources nobody has won yet, in id order.
    pub fn free_resources(&self) -> impl Iterator<Item = ResourceId> + '_ {
        self.free
            .iter()
            .enumerate()
            .filter(|(_, &f)| f)
            .map(|(r, _)| r as ResourceId)
    }

    /// The grants made so far, in the order they were won.
    pub fn grants(&self) -> &[Grant] {
        &self.grants
    }

    /// The number of rounds resolved so far.
    pub fn rounds(&self) -> u32 {
        self.rounds
    }

    /// Resolves one round: each free resource goes to its highest bidder
    /// among unassigned patients, ties to the smaller patient id. A round's
    /// bids should hold at most one bid per patient; a bid from an assigned
    /// patient, on a taken or unknown resource, or a second win of the same
    /// patient in this round is ignored. Returns the number of new grants.
    pub fn resolve_round(&mut self, round_bids: &[Bid]) -> usize {
        self.rounds += 1;
        for slot in self.best.iter_mut() {
            *slot = None;
        }
        for bid in round_bids {
            if self.is_assigned(bid.patient)
                || !self.is_free(bid.resource)
                || (bid.patient as usize) >= self.assigned.len()
            {
                continue;
            }
            let slot = &mut self.best[bid.resource as usize];
            let better = match *slot {
                None => true,
                Some((amount, patient)) => {
                    bid.amount > amount || (bid.amount == amount && bid.patient < patient)
                }
            };
            if better {
                *slot = Some((bid.amount, bid.patient));
            }
        }
        let before = self.grants.len();
        for resource in 0..self.best.len() {
            if let Some((_, patient)) = self.best[resource] {
                if self.assigned[patient as usize] {
                    continue;
                }
                self.assigned[patient as usize] = true;
                self.free[resource] = false;
                self.grants.push(Grant {
                    patient,
                    resource: resource as ResourceId,
                });
            }
        }
        self.grants.len() - before
    }
}
