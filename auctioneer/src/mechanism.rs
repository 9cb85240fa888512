//! The mechanism names and [`Allocator`], which runs one step of any of them.

use crate::iterative::{best_free_bid, IterativeAuction};
use protocol::{Bid, BidKind, Grant, PatientId, PublicAttributes, ResourceId};
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;

/// An allocation mechanism that works from bids (SPEC section 5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mechanism {
    /// AucMDP-RegIter: the iterative auction on regret bids.
    RegretIterative,
    /// AucMDP-Reg: only the single highest regret bid is granted.
    RegretSingle,
    /// AucMDP-Iter: the iterative auction on value bids `Q`.
    ValueIterative,
    /// First come, first served, by arrival.
    Fcfs,
    /// Highest severity, then highest criticality, then arrival.
    SickestFirst,
}

impl Mechanism {
    pub const ALL: [Mechanism; 5] = [
        Mechanism::RegretIterative,
        Mechanism::RegretSingle,
        Mechanism::ValueIterative,
        Mechanism::Fcfs,
        Mechanism::SickestFirst,
    ];

    /// The name used in scenario files, on the command line and in output.
    pub fn name(self) -> &'static str {
        match self {
            Mechanism::RegretIterative => "regret-iterative",
            Mechanism::RegretSingle => "regret-single",
            Mechanism::ValueIterative => "value-iterative",
            Mechanism::Fcfs => "fcfs",
            Mechanism::SickestFirst => "sickest-first",
        }
    }

    pub fn from_name(name: &str) -> Option<Mechanism> {
        Mechanism::ALL.into_iter().find(|m| m.name() == name)
    }

    /// What the agents bid under this mechanism. The heuristics read no
    /// amounts: a patient's "bid" there only declares its eligible resource,
    /// and every active patient with an eligible resource makes one, since a
    /// hospital serving by arrival or severity does not ask patients whether
    /// they want the resource.
    pub fn bid_kind(self) -> BidKind {
        match self {
            Mechanism::ValueIterative => BidKind::Value,
            _ => BidKind::Regret,
        }
    }

    /// True for the heuristics, which allocate by [`PublicAttributes`] and
    /// serve every eligible patient rather than only positive bidders.
    pub fn uses_attributes(self) -> bool {
        matches!(self, Mechanism::Fcfs | Mechanism::SickestFirst)
    }
}

impl std::fmt::Display for Mechanism {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a step's bids were refused. Nothing is allocated for a refused step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MechanismError {
    #[error("bid of patient {patient} on resource {resource} has amount {amount}, which is not a finite number")]
    NonFinite {
        patient: PatientId,
        resource: ResourceId,
        amount: f64,
    },
    #[error("bid of patient {patient} names resource {resource}, but there are only {n_resources} resources")]
    UnknownResource {
        patient: PatientId,
        resource: ResourceId,
        n_resources: usize,
    },
    #[error("bid names patient {patient}, but there are only {n_patients} patients")]
    UnknownPatient {
        patient: PatientId,
        n_patients: usize,
    },
    #[error("patient {patient} bid twice on resource {resource}")]
    DuplicateBid {
        patient: PatientId,
        resource: ResourceId,
    },
    #[error("{mechanism} needs the public attributes of patient {patient}, which were not given")]
    MissingAttributes {
        mechanism: Mechanism,
        patient: PatientId,
    },
}

/// Runs mechanisms over one step's bids, keeping its buffers between steps so
/// that a long simulation allocates no memory per step.
#[derive(Debug, Default)]
pub struct Allocator {
    sorted: Vec<Bid>,
    round: Vec<Bid>,
    auction: Option<IterativeAuction>,
    assigned: Vec<bool>,
    grants: Vec<Grant>,
}

impl Allocator {
    pub fn new() -> Allocator {
        Allocator::default()
    }

    /// One step's allocation under `mechanism`.
    ///
    /// `bids` may hold several bids per patient, in any order; patient ids are
    /// `0..n_patients` in arrival order. `attributes[p]` are patient `p`'s
    /// public attributes; only `fcfs` and `sickest-first` read them. The
    /// grants come back sorted by patient.
    pub fn allocate(
        &mut self,
        mechanism: Mechanism,
        n_patients: usize,
        n_resources: usize,
        bids: &[Bid],
        attributes: &[PublicAttributes],
    ) -> Result<&[Grant], MechanismError> {
        self.check(mechanism, n_patients, n_resources, bids, attributes)?;
        self.grants.clear();
        match mechanism {
            Mechanism::RegretIterative | Mechanism::ValueIterative => {
                self.iterative(n_patients, n_resources)
            }
            Mechanism::RegretSingle => self.single(),
            Mechanism::Fcfs => self.by_priority(n_patients, |a, b| {
                let (pa, pb) = (
                    &attributes[a.patient as usize],
                    &attributes[b.patient as usize],
                );
                pa.arrival.cmp(&pb.arrival).then(a.patient.cmp(&b.patient))
            }),
            Mechanism::SickestFirst => self.by_priority(n_patients, |a, b| {
                let (pa, pb) = (
                    &attributes[a.patient as usize],
                    &attributes[b.patient as usize],
                );
                pb.health
                    .severity()
                    .cmp(&pa.health.severity())
                    .then(pb.criticality.total_cmp(&pa.criticality))
                    .then(pa.arrival.cmp(&pb.arrival))
                    .then(a.patient.cmp(&b.patient))
            }),
        }
        self.grants.sort_unstable();
        Ok(&self.grants)
    }

    /// Validates the bids and leaves them in `sorted`, by patient then
    /// resource.
    fn check(
        &mut self,
        mechanism: Mechanism,
        n_patients: usize,
        n_resources: usize,
        bids: &[Bid],
        attributes: &[PublicAttributes],
    ) -> Result<(), MechanismError> {
        for bid in bids {
            if !bid.amount.is_finite() {
                return Err(MechanismError::NonFinite {
                    patient: bid.patient,
                    resource: bid.resource,
                    amount: bid.amount,
                });
            }
            if bid.patient as usize >= n_patients {
                return Err(MechanismError::UnknownPatient {
                    patient: bid.patient,
                    n_patients,
                });
            }
            if bid.resource as usize >= n_resources {
                return Err(MechanismError::UnknownResource {
                    patient: bid.patient,
                    resource: bid.resource,
                    n_resources,
                });
            }
            if mechanism.uses_attributes() && bid.patient as usize >= attributes.len() {
                return Err(MechanismError::MissingAttributes {
                    mechanism,
                    patient: bid.patient,
                });
            }
        }
        self.sorted.clear();
        self.sorted.extend_from_slice(bids);
        self.sorted
            .sort_unstable_by_key(|b| (b.patient, b.resource));
        if let Some(w) = self
            .sorted
            .windows(2)
            .find(|w| w[0].patient == w[1].patient && w[0].resource == w[1].resource)
        {
            return Err(MechanismError::DuplicateBid {
                patient: w[0].patient,
                resource: w[0].resource,
            });
        }
        Ok(())
    }

    fn iterative(&mut self, n_patients: usize, n_resources: usize) {
        let auction = self
            .auction
            .get_or_insert_with(|| IterativeAuction::new(n_patients, n_resources));
        auction.reset(n_patients, n_resources);
        loop {
            self.round.clear();
            for group in self.sorted.chunk_by(|a, b| a.patient == b.patient) {
                if auction.is_assigned(group[0].patient) {
                    continue;
                }
                if let Some(bid) = best_free_bid(group, |r| auction.is_free(r)) {
                    self.round.push(bid);
                }
            }
            if self.round.is_empty() {
                break;
            }
            auction.resolve_round(&self.round);
        }
        self.grants.extend_from_slice(auction.grants());
    }

    fn single(&mut self) {
        // `sorted` is by patient then resource, so the first maximum is the
        // earliest arrival's lowest resource.
        let mut best: Option<Bid> = None;
        for bid in &self.sorted {
            if best.is_none_or(|b| bid.amount > b.amount) {
                best = Some(*bid);
            }
        }
        if let Some(b) = best {
            self.grants.push(Grant {
                patient: b.patient,
                resource: b.resource,
            });
        }
    }

    /// Each resource in id order goes to the first patient, by `priority`,
    /// among those who declared it and hold nothing yet.
    fn by_priority(&mut self, n_patients: usize, priority: impl Fn(&Bid, &Bid) -> Ordering) {
        self.sorted
            .sort_unstable_by(|a, b| a.resource.cmp(&b.resource).then_with(|| priority(a, b)));
        self.assigned.clear();
        self.assigned.resize(n_patients, false);
        for group in self.sorted.chunk_by(|a, b| a.resource == b.resource) {
            if let Some(bid) = group.iter().find(|b| !self.assigned[b.patient as usize]) {
                self.assigned[bid.patient as usize] = true;
                self.grants.push(Grant {
                    patient: bid.patient,
                    resource: bid.resource,
                });
            }
        }
    }
}
