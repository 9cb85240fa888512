//! The iterative auction (docs/model.md §5.2, `regret-iterative` and
//! `value-iterative`) as rounds: every unassigned bidder bids its highest
//! amount on a still-free resource, each resource goes to its highest bidder,
//! and losers bid again on what is left, until a round has no bids.

use protocol::{Bid, Grant, PatientId, ResourceId};

/// The state of one step's iterative auction between rounds.
#[derive(Clone, Debug)]
pub struct IterativeAuction {
    /// Per resource, the copies nobody has won yet.
    left: Vec<u32>,
    assigned: Vec<bool>,
    grants: Vec<Grant>,
    rounds: u32,
    /// Per resource, this round's best `(amount, patient)`.
    best: Vec<Option<(f64, PatientId)>>,
    /// A round's bids on resources with several copies left, best first.
    ranked: Vec<Bid>,
}

impl IterativeAuction {
    /// An auction over `n_resources` free resources and `n_patients`
    /// unassigned patients (ids `0..n_patients`).
    pub fn new(n_patients: usize, n_resources: usize) -> IterativeAuction {
        IterativeAuction {
            left: vec![1; n_resources],
            assigned: vec![false; n_patients],
            grants: Vec::new(),
            rounds: 0,
            best: vec![None; n_resources],
            ranked: Vec::new(),
        }
    }

    /// Starts a new step with the same sizes, keeping the buffers.
    pub fn reset(&mut self, n_patients: usize, n_resources: usize) {
        self.left.clear();
        self.left.resize(n_resources, 1);
        self.reset_rest(n_patients, n_resources);
    }

    /// Starts a new step where resource `r` has `copies[r]` free copies
    /// (docs/model.md "Mechanisms with copies").
    pub fn reset_with(&mut self, n_patients: usize, copies: &[u32]) {
        self.left.clear();
        self.left.extend_from_slice(copies);
        self.reset_rest(n_patients, copies.len());
    }

    fn reset_rest(&mut self, n_patients: usize, n_resources: usize) {
        self.assigned.clear();
        self.assigned.resize(n_patients, false);
        self.grants.clear();
        self.rounds = 0;
        self.best.clear();
        self.best.resize(n_resources, None);
    }

    /// Whether a copy of `resource` is still free.
    pub fn is_free(&self, resource: ResourceId) -> bool {
        self.left.get(resource as usize).is_some_and(|&c| c > 0)
    }

    pub fn is_assigned(&self, patient: PatientId) -> bool {
        self.assigned
            .get(patient as usize)
            .copied()
            .unwrap_or(false)
    }

    /// The resources nobody has won yet, in id order.
    pub fn free_resources(&self) -> impl Iterator<Item = ResourceId> + '_ {
        self.left
            .iter()
            .enumerate()
            .filter(|(_, &c)| c > 0)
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
    /// among unassigned patients, ties to the smaller patient id; a
    /// resource with `f` copies left goes to its `f` highest. A round's
    /// bids should hold at most one bid per patient; a bid from an assigned
    /// patient, on a taken or unknown resource, or a second win of the same
    /// patient in this round is ignored. Returns the number of new grants.
    pub fn resolve_round(&mut self, round_bids: &[Bid]) -> usize {
        self.rounds += 1;
        for slot in self.best.iter_mut() {
            *slot = None;
        }
        self.ranked.clear();
        for bid in round_bids {
            if (bid.patient as usize) >= self.assigned.len()
                || self.is_assigned(bid.patient)
                || !self.is_free(bid.resource)
            {
                continue;
            }
            if self.left[bid.resource as usize] > 1 {
                self.ranked.push(*bid);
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
        // Several copies: by resource, then the highest amounts (equal
        // ones: the earlier arrival), each resource's first `left` win.
        self.ranked.sort_by(|a, b| {
            a.resource
                .cmp(&b.resource)
                .then(
                    b.amount
                        .partial_cmp(&a.amount)
                        .unwrap_or(std::cmp::Ordering::Equal),
                )
                .then(a.patient.cmp(&b.patient))
        });
        let before = self.grants.len();
        let mut next = 0;
        for resource in 0..self.best.len() {
            if let Some((_, patient)) = self.best[resource] {
                if self.assigned[patient as usize] {
                    continue;
                }
                self.assigned[patient as usize] = true;
                self.left[resource] -= 1;
                self.grants.push(Grant {
                    patient,
                    resource: resource as ResourceId,
                });
                continue;
            }
            while next < self.ranked.len() && (self.ranked[next].resource as usize) < resource {
                next += 1;
            }
            while next < self.ranked.len() && self.ranked[next].resource as usize == resource {
                let patient = self.ranked[next].patient;
                next += 1;
                if self.left[resource] == 0 || self.assigned[patient as usize] {
                    continue;
                }
                self.assigned[patient as usize] = true;
                self.left[resource] -= 1;
                self.grants.push(Grant {
                    patient,
                    resource: resource as ResourceId,
                });
            }
        }
        self.grants.len() - before
    }
}
