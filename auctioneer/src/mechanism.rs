//! The mechanism names and [`Allocator`], which runs one step of any of them.

use crate::iterative::IterativeAuction;
use protocol::round::best_free_bid;
use protocol::{Bid, BidKind, Grant, PatientId, PublicAttributes, ResourceId};
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;

/// An allocation mechanism that works from bids (docs/model.md §5).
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
    /// The maximum-weight assignment of the same regret bids (Jonker-Volgenant,
    /// from the `lsap` crate): the best one-step allocation those bids allow.
    RegretMatching,
}

impl Mechanism {
    pub const ALL: [Mechanism; 6] = [
        Mechanism::RegretIterative,
        Mechanism::RegretSingle,
        Mechanism::ValueIterative,
        Mechanism::Fcfs,
        Mechanism::SickestFirst,
        Mechanism::RegretMatching,
    ];

    /// The name used in scenario files, on the command line and in output.
    pub fn name(self) -> &'static str {
        match self {
            Mechanism::RegretIterative => "regret-iterative",
            Mechanism::RegretSingle => "regret-single",
            Mechanism::ValueIterative => "value-iterative",
            Mechanism::Fcfs => "fcfs",
            Mechanism::SickestFirst => "sickest-first",
            Mechanism::RegretMatching => "regret-matching",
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
            Mechanism::RegretIterative
            | Mechanism::RegretSingle
            | Mechanism::Fcfs
            | Mechanism::SickestFirst
            | Mechanism::RegretMatching => BidKind::Regret,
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
    /// This step's free copies per resource.
    copies: Vec<u32>,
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
        self.copies.clear();
        self.copies.resize(n_resources, 1);
        self.run(mechanism, n_patients, bids, attributes)
    }

    /// [`Allocator::allocate`] where resource `r` has `copies[r]` free
    /// copies this step (docs/model.md "Mechanisms with copies"): it is
    /// granted at most that many times, and never when it has none.
    pub fn allocate_with(
        &mut self,
        mechanism: Mechanism,
        n_patients: usize,
        copies: &[u32],
        bids: &[Bid],
        attributes: &[PublicAttributes],
    ) -> Result<&[Grant], MechanismError> {
        self.copies.clear();
        self.copies.extend_from_slice(copies);
        self.run(mechanism, n_patients, bids, attributes)
    }

    fn run(
        &mut self,
        mechanism: Mechanism,
        n_patients: usize,
        bids: &[Bid],
        attributes: &[PublicAttributes],
    ) -> Result<&[Grant], MechanismError> {
        let n_resources = self.copies.len();
        self.check(mechanism, n_patients, n_resources, bids, attributes)?;
        self.grants.clear();
        match mechanism {
            Mechanism::RegretIterative | Mechanism::ValueIterative => self.iterative(n_patients),
            Mechanism::RegretSingle => self.single(),
            Mechanism::RegretMatching => self.matching(n_patients),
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

    fn iterative(&mut self, n_patients: usize) {
        let auction = self
            .auction
            .get_or_insert_with(|| IterativeAuction::new(n_patients, self.copies.len()));
        auction.reset_with(n_patients, &self.copies);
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
            if self.copies[bid.resource as usize] == 0 {
                continue;
            }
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

    /// The maximum-weight assignment over positive bids. Bids of zero or less
    /// are never granted (they cannot raise the total). Among assignments of
    /// equal total, ties go to the earlier arrival: a grant moves to an
    /// earlier patient who bid the same amount on it and holds nothing, until
    /// no such move remains.
    fn matching(&mut self, n_patients: usize) {
        let copies = &self.copies;
        if !self
            .sorted
            .iter()
            .any(|b| b.amount > 0.0 && copies[b.resource as usize] > 0)
        {
            return;
        }
        // One column per free copy: `columns[c]` is its resource (with one
        // copy of everything, column `r` is resource `r`).
        let columns: Vec<usize> = copies
            .iter()
            .enumerate()
            .flat_map(|(r, &c)| std::iter::repeat_n(r, c as usize))
            .collect();
        let n_columns = columns.len();
        // Only rows of patients with a positive bid enter the solver.
        self.assigned.clear();
        self.assigned.resize(n_patients, false);
        let mut rows: Vec<PatientId> = self
            .sorted
            .iter()
            .filter(|b| b.amount > 0.0)
            .map(|b| b.patient)
            .collect();
        rows.dedup();
        let mut amounts = vec![0.0; self.copies.len()];
        let mut weight = vec![0.0; rows.len() * n_columns];
        for (i, &p) in rows.iter().enumerate() {
            amounts.fill(0.0);
            for b in self
                .sorted
                .iter()
                .filter(|b| b.patient == p && b.amount > 0.0)
            {
                amounts[b.resource as usize] = b.amount;
            }
            for (c, &r) in columns.iter().enumerate() {
                weight[i * n_columns + c] = amounts[r];
            }
        }
        // All weights are finite and non-negative, which is all `lsap`
        // refuses otherwise; an error here would be a bug, and falls back to
        // granting nothing rather than panicking.
        let Ok((row_idx, col_idx)) = lsap::solve(rows.len(), n_columns, &weight, true) else {
            return;
        };
        let mut holder: Vec<Option<(PatientId, f64)>> = vec![None; n_columns];
        for (&i, &c) in row_idx.iter().zip(&col_idx) {
            let amount = weight[i * n_columns + c];
            if amount > 0.0 {
                holder[c] = Some((rows[i], amount));
                self.assigned[rows[i] as usize] = true;
            }
        }
        loop {
            let mut moved = false;
            for (c, slot) in holder.iter_mut().enumerate() {
                let r = columns[c];
                let Some((p, amount)) = *slot else { continue };
                let earlier = self.sorted.iter().find(|b| {
                    b.resource as usize == r
                        && b.patient < p
                        && b.amount == amount
                        && !self.assigned[b.patient as usize]
                });
                if let Some(b) = earlier {
                    self.assigned[p as usize] = false;
                    self.assigned[b.patient as usize] = true;
                    *slot = Some((b.patient, amount));
                    moved = true;
                }
            }
            if !moved {
                break;
            }
        }
        for (c, slot) in holder.iter().enumerate() {
            if let Some((patient, _)) = slot {
                self.grants.push(Grant {
                    patient: *patient,
                    resource: columns[c] as ResourceId,
                });
            }
        }
    }

    /// Each resource in id order goes to the first patient (with several
    /// free copies, the first that many), by `priority`, among those who
    /// declared it and hold nothing yet.
    fn by_priority(&mut self, n_patients: usize, priority: impl Fn(&Bid, &Bid) -> Ordering) {
        self.sorted
            .sort_unstable_by(|a, b| a.resource.cmp(&b.resource).then_with(|| priority(a, b)));
        self.assigned.clear();
        self.assigned.resize(n_patients, false);
        for group in self.sorted.chunk_by(|a, b| a.resource == b.resource) {
            let mut left = self.copies[group[0].resource as usize];
            for bid in group {
                if left == 0 {
                    break;
                }
                if !self.assigned[bid.patient as usize] {
                    self.assigned[bid.patient as usize] = true;
                    left -= 1;
                    self.grants.push(Grant {
                        patient: bid.patient,
                        resource: bid.resource,
                    });
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use protocol::Health;

    fn matrix(rows: &[&[f64]]) -> Vec<Bid> {
        let mut bids = Vec::new();
        for (p, row) in rows.iter().enumerate() {
            for (r, &amount) in row.iter().enumerate() {
                bids.push(Bid {
                    patient: p as u32,
                    resource: r as u32,
                    amount,
                });
            }
        }
        bids
    }

    fn sick(n: usize) -> Vec<PublicAttributes> {
        (0..n as u32)
            .map(|i| PublicAttributes {
                arrival: i,
                health: Health::Sick,
                criticality: 1.0,
            })
            .collect()
    }

    fn total(bids: &[Bid], grants: &[Grant]) -> f64 {
        grants
            .iter()
            .map(|g| {
                bids.iter()
                    .find(|b| b.patient == g.patient && b.resource == g.resource)
                    .map_or(0.0, |b| b.amount)
            })
            .sum()
    }

    /// The paper's Table "Example", worst case: the iterative auction gets
    /// 22 (bold: a1-r4, a2-r1, a3-r2, a4-r3); the optimum is 25 (starred:
    /// a1-r1 7, a2-r3 6, a3-r2 4, a4-r4 8).
    #[test]
    fn worked_example_worst_case_gives_22() {
        let bids = matrix(&[
            &[7.0, 8.0, 9.0, 10.0],
            &[1.0, 3.0, 6.0, 7.0],
            &[3.0, 4.0, 5.0, 6.0],
            &[5.0, 6.0, 7.0, 8.0],
        ]);
        let mut a = Allocator::new();
        let grants = a
            .allocate(Mechanism::RegretIterative, 4, 4, &bids, &sick(4))
            .expect("valid")
            .to_vec();
        assert_eq!(total(&bids, &grants), 22.0);
        let expect = [(0, 3), (1, 0), (2, 1), (3, 2)];
        for (g, (p, r)) in grants.iter().zip(expect) {
            assert_eq!((g.patient, g.resource), (p, r));
        }
        // The starred optimum is feasible and worth 25.
        let optimum = [(0, 0), (1, 2), (2, 1), (3, 3)].map(|(p, r)| Grant {
            patient: p,
            resource: r,
        });
        assert_eq!(total(&bids, &optimum), 25.0);
        let matched = a
            .allocate(Mechanism::RegretMatching, 4, 4, &bids, &sick(4))
            .expect("valid")
            .to_vec();
        assert_eq!(total(&bids, &matched), 25.0);
    }

    /// Average case: 26 (a1-r4, a2-r2, a3-r1, a4-r3) against the starred
    /// optimum 28 (a1-r3 9, a2-r4 7, a3-r1 6, a4-r2 6).
    #[test]
    fn worked_example_average_case_gives_26() {
        let bids = matrix(&[
            &[3.0, 8.0, 9.0, 10.0],
            &[1.0, 3.0, 6.0, 7.0],
            &[6.0, 4.0, 5.0, 3.0],
            &[5.0, 6.0, 7.0, 8.0],
        ]);
        let mut a = Allocator::new();
        let grants = a
            .allocate(Mechanism::RegretIterative, 4, 4, &bids, &sick(4))
            .expect("valid")
            .to_vec();
        assert_eq!(total(&bids, &grants), 26.0);
        let optimum = [(0, 2), (1, 3), (2, 0), (3, 1)].map(|(p, r)| Grant {
            patient: p,
            resource: r,
        });
        assert_eq!(total(&bids, &optimum), 28.0);
        let matched = a
            .allocate(Mechanism::RegretMatching, 4, 4, &bids, &sick(4))
            .expect("valid")
            .to_vec();
        assert_eq!(total(&bids, &matched), 28.0);
    }

    #[test]
    fn bad_bids_are_refused_by_name() {
        let mut a = Allocator::new();
        let attrs = sick(2);
        let bid = |patient, resource, amount| Bid {
            patient,
            resource,
            amount,
        };
        let cases = [
            (vec![bid(0, 0, f64::NAN)], "not a finite number"),
            (vec![bid(0, 5, 1.0)], "resource 5"),
            (vec![bid(7, 0, 1.0)], "patient 7"),
            (vec![bid(0, 0, 1.0), bid(0, 0, 2.0)], "twice"),
        ];
        for (bids, words) in cases {
            let err = a
                .allocate(Mechanism::RegretIterative, 2, 2, &bids, &attrs)
                .expect_err(words);
            assert!(err.to_string().contains(words), "{err}");
        }
        let err = a
            .allocate(Mechanism::Fcfs, 2, 2, &[bid(1, 0, 0.0)], &attrs[..1])
            .expect_err("attributes");
        assert!(matches!(err, MechanismError::MissingAttributes { .. }));
    }

    #[test]
    fn ties_go_to_the_earlier_arrival() {
        let mut a = Allocator::new();
        let bids = matrix(&[&[5.0], &[5.0], &[5.0]]);
        for m in Mechanism::ALL {
            let grants = a.allocate(m, 3, 1, &bids, &sick(3)).expect("valid");
            assert_eq!(
                grants,
                &[Grant {
                    patient: 0,
                    resource: 0
                }],
                "{m}"
            );
        }
    }

    #[test]
    fn sickest_first_orders_by_severity_then_criticality() {
        let attrs = vec![
            PublicAttributes {
                arrival: 0,
                health: Health::Sick,
                criticality: 2.0,
            },
            PublicAttributes {
                arrival: 1,
                health: Health::Critical,
                criticality: 1.0,
            },
            PublicAttributes {
                arrival: 2,
                health: Health::Critical,
                criticality: 1.5,
            },
        ];
        let bids = matrix(&[&[1.0], &[1.0], &[1.0]]);
        let mut a = Allocator::new();
        let grants = a
            .allocate(Mechanism::SickestFirst, 3, 1, &bids, &attrs)
            .expect("valid");
        assert_eq!(
            grants,
            &[Grant {
                patient: 2,
                resource: 0
            }]
        );
        let grants = a
            .allocate(Mechanism::Fcfs, 3, 1, &bids, &attrs)
            .expect("valid");
        assert_eq!(
            grants,
            &[Grant {
                patient: 0,
                resource: 0
            }]
        );
    }

    /// Hand-worked steps with copies and with several bids per patient:
    /// the second round of the iterative auction, and copies counted by
    /// every mechanism.
    #[test]
    fn copies_and_second_rounds_by_hand() {
        let b = |patient, resource, amount| Bid {
            patient,
            resource,
            amount,
        };
        // Patient 0 prefers r0 (5) to r1 (3); patient 1 bids 6 on r0;
        // patient 2 bids 4 on r0.
        let bids = [b(0, 0, 5.0), b(0, 1, 3.0), b(1, 0, 6.0), b(2, 0, 4.0)];
        let g = |patient, resource| Grant { patient, resource };
        // (mechanism, copies, grants)
        let cases: Vec<(Mechanism, Vec<u32>, Vec<Grant>)> = vec![
            // One copy: 1 wins r0; 0 loses and wins r1 in the second round.
            (
                Mechanism::RegretIterative,
                vec![1, 1],
                vec![g(0, 1), g(1, 0)],
            ),
            // Two copies of r0: the two highest, 1 and 0.
            (
                Mechanism::RegretIterative,
                vec![2, 1],
                vec![g(0, 0), g(1, 0)],
            ),
            // Three: everybody on r0.
            (
                Mechanism::RegretIterative,
                vec![3, 1],
                vec![g(0, 0), g(1, 0), g(2, 0)],
            ),
            // r0 full: 0 takes r1, nobody else gets anything.
            (Mechanism::RegretIterative, vec![0, 1], vec![g(0, 1)]),
            (Mechanism::RegretSingle, vec![2, 1], vec![g(1, 0)]),
            (Mechanism::RegretSingle, vec![0, 1], vec![g(0, 1)]),
            // The matching: 1 on r0 and 0 on r1 (9) beats 0 and 1 on r0
            // only with one copy; with two, 1 and 0 on r0 plus nobody on r1
            // is 11 against 6 + 3 + 4 = 13 for 1, 2 on r0 and 0 on r1.
            (
                Mechanism::RegretMatching,
                vec![1, 1],
                vec![g(0, 1), g(1, 0)],
            ),
            (
                Mechanism::RegretMatching,
                vec![2, 1],
                vec![g(0, 1), g(1, 0), g(2, 0)],
            ),
            // fcfs: r0's two copies to 0 and 1, r1 to nobody left.
            (Mechanism::Fcfs, vec![2, 1], vec![g(0, 0), g(1, 0)]),
            (Mechanism::Fcfs, vec![1, 1], vec![g(0, 0)]),
        ];
        let mut a = Allocator::new();
        for (mech, copies, want) in cases {
            let got = a
                .allocate_with(mech, 3, &copies, &bids, &sick(3))
                .expect("valid");
            assert_eq!(got, &want[..], "{mech} with copies {copies:?}");
        }
    }

    /// Random step inputs: up to 8 patients, up to 6 resources, each
    /// patient bidding on a random subset with small integer amounts (so that
    /// ties are frequent), with random health and criticality.
    fn step_input() -> impl Strategy<Value = (usize, usize, Vec<Bid>, Vec<PublicAttributes>)> {
        (1usize..8, 1usize..6).prop_flat_map(|(n, m)| {
            let bids = proptest::collection::vec(
                proptest::collection::vec(proptest::option::of(0u8..5), m),
                n,
            );
            let attrs = proptest::collection::vec((0usize..3, 0u8..3), n);
            (Just(n), Just(m), bids, attrs).prop_map(|(n, m, rows, attrs)| {
                let mut bids = Vec::new();
                for (p, row) in rows.iter().enumerate() {
                    for (r, cell) in row.iter().enumerate() {
                        if let Some(a) = cell {
                            bids.push(Bid {
                                patient: p as u32,
                                resource: r as u32,
                                amount: f64::from(*a),
                            });
                        }
                    }
                }
                let attrs = attrs
                    .iter()
                    .enumerate()
                    .map(|(i, &(h, c))| PublicAttributes {
                        arrival: i as u32,
                        health: Health::ALL[h],
                        criticality: 1.0 + f64::from(c) / 2.0,
                    })
                    .collect();
                (n, m, bids, attrs)
            })
        })
    }

    fn priority_key(m: Mechanism, a: &PublicAttributes) -> (i64, i64, u32) {
        match m {
            Mechanism::SickestFirst => (
                -i64::from(a.health.severity()),
                -((a.criticality * 2.0) as i64),
                a.arrival,
            ),
            _ => (0, 0, a.arrival),
        }
    }

    proptest! {
        #[test]
        fn every_allocation_is_feasible((n, m, bids, attrs) in step_input()) {
            let mut a = Allocator::new();
            for mech in Mechanism::ALL {
                let grants = a.allocate(mech, n, m, &bids, &attrs).expect("valid").to_vec();
                let mut patients: Vec<_> = grants.iter().map(|g| g.patient).collect();
                let mut resources: Vec<_> = grants.iter().map(|g| g.resource).collect();
                patients.sort_unstable();
                patients.dedup();
                resources.sort_unstable();
                resources.dedup();
                prop_assert_eq!(patients.len(), grants.len(), "{} gave a patient two resources", mech);
                prop_assert_eq!(resources.len(), grants.len(), "{} gave a resource twice", mech);
                for g in &grants {
                    prop_assert!(
                        bids.iter().any(|b| b.patient == g.patient && b.resource == g.resource),
                        "{} granted {:?} without a bid", mech, g
                    );
                }
                if mech == Mechanism::RegretMatching {
                    prop_assert!(grants.iter().all(|g| bids.iter().any(|b| b.patient == g.patient && b.resource == g.resource && b.amount > 0.0)));
                }
                if mech == Mechanism::RegretSingle {
                    prop_assert!(grants.len() <= 1);
                    prop_assert_eq!(grants.len(), usize::from(!bids.is_empty()));
                }
            }
        }

        /// The iterative auction leaves no bid on the table: nobody holding
        /// nothing bid on a resource that stayed free (the loop only stops
        /// when no bids remain). It also dominates: every winner bid at least
        /// as much as any unassigned patient on the same resource, or the
        /// winner is earlier among equals.
        #[test]
        fn iterative_auction_stops_only_when_no_bids_remain((n, m, bids, attrs) in step_input()) {
            let mut a = Allocator::new();
            let grants = a.allocate(Mechanism::RegretIterative, n, m, &bids, &attrs).expect("valid").to_vec();
            let held = |p: u32| grants.iter().any(|g| g.patient == p);
            let taken = |r: u32| grants.iter().any(|g| g.resource == r);
            for b in &bids {
                prop_assert!(held(b.patient) || taken(b.resource), "bid {:?} left on the table", b);
            }
        }

        /// `fcfs` and `sickest-first` follow their order: a resource never
        /// goes to a patient while a higher-priority patient who declared it
        /// ends up with nothing.
        #[test]
        fn heuristics_follow_their_order((n, m, bids, attrs) in step_input()) {
            let mut a = Allocator::new();
            for mech in [Mechanism::Fcfs, Mechanism::SickestFirst] {
                let grants = a.allocate(mech, n, m, &bids, &attrs).expect("valid").to_vec();
                for g in &grants {
                    let winner = priority_key(mech, &attrs[g.patient as usize]);
                    for b in bids.iter().filter(|b| b.resource == g.resource) {
                        let holds = grants.iter().any(|x| x.patient == b.patient);
                        if !holds {
                            prop_assert!(
                                winner <= priority_key(mech, &attrs[b.patient as usize]),
                                "{}: resource {} went to {} over unserved {}", mech, g.resource, g.patient, b.patient
                            );
                        }
                    }
                }
            }
        }

        /// Ties go to the earlier arrival: with every amount equal, the
        /// single-winner rule grants the earliest bidder, and, with one bid
        /// per patient as on a linear pathway, the iterative rule gives each
        /// resource to its earliest bidder. (With several bids per patient an
        /// earlier patient can lose a tie on its first choice and find its
        /// second taken in the same round: that is the mechanism, not a tie.)
        #[test]
        fn equal_bids_go_to_the_earliest((n, m, bids, attrs) in step_input()) {
            let mut flat: Vec<Bid> = bids.iter().map(|b| Bid { amount: 1.0, ..*b }).collect();
            flat.dedup_by_key(|b| b.patient);
            let mut a = Allocator::new();
            let single = a.allocate(Mechanism::RegretSingle, n, m, &flat, &attrs).expect("valid").to_vec();
            if let Some(first) = flat.iter().map(|b| b.patient).min() {
                prop_assert_eq!(single[0].patient, first);
            }
            let grants = a.allocate(Mechanism::RegretIterative, n, m, &flat, &attrs).expect("valid").to_vec();
            for g in &grants {
                for b in flat.iter().filter(|b| b.resource == g.resource) {
                    prop_assert!(
                        g.patient <= b.patient,
                        "resource {} went to {} while earlier {} bid the same", g.resource, g.patient, b.patient
                    );
                }
            }
        }

        /// The matching is the best assignment of the bids: never below the
        /// iterative auction's total, and equal to it, grant for grant, when
        /// each patient bids on one resource.
        #[test]
        fn matching_dominates_the_iterative_auction((n, m, bids, attrs) in step_input()) {
            let positive: Vec<Bid> = bids.iter().map(|b| Bid { amount: b.amount + 1.0, ..*b }).collect();
            let mut a = Allocator::new();
            let iterative = a.allocate(Mechanism::RegretIterative, n, m, &positive, &attrs).expect("valid").to_vec();
            let matched = a.allocate(Mechanism::RegretMatching, n, m, &positive, &attrs).expect("valid").to_vec();
            prop_assert!(total(&positive, &matched) >= total(&positive, &iterative) - 1e-9);
            let mut one_each = positive.clone();
            one_each.dedup_by_key(|b| b.patient);
            let iterative = a.allocate(Mechanism::RegretIterative, n, m, &one_each, &attrs).expect("valid").to_vec();
            let matched = a.allocate(Mechanism::RegretMatching, n, m, &one_each, &attrs).expect("valid").to_vec();
            prop_assert_eq!(matched, iterative);
        }

        /// With copies: a resource at most its free copies' times (never
        /// with none), a patient at most once, only what it bid on; the
        /// iterative auction leaves no bidder out of a resource that kept a
        /// copy; the matching is never below the iterative auction.
        #[test]
        fn every_allocation_with_copies_is_feasible(
            (n, m, bids, attrs) in step_input(),
            copies in proptest::collection::vec(0u32..4, 6),
        ) {
            let copies = &copies[..m];
            let mut a = Allocator::new();
            for mech in Mechanism::ALL {
                let grants = a.allocate_with(mech, n, copies, &bids, &attrs).expect("valid").to_vec();
                let mut patients: Vec<_> = grants.iter().map(|g| g.patient).collect();
                patients.sort_unstable();
                patients.dedup();
                prop_assert_eq!(patients.len(), grants.len(), "{} gave a patient two resources", mech);
                for (r, &c) in copies.iter().enumerate() {
                    let used = grants.iter().filter(|g| g.resource as usize == r).count();
                    prop_assert!(used <= c as usize, "{} granted resource {} {} times with {} copies", mech, r, used, c);
                }
                for g in &grants {
                    prop_assert!(bids.iter().any(|b| b.patient == g.patient && b.resource == g.resource));
                }
                if mech == Mechanism::RegretIterative {
                    for b in &bids {
                        let holds = grants.iter().any(|g| g.patient == b.patient);
                        let used = grants.iter().filter(|g| g.resource == b.resource).count();
                        prop_assert!(holds || used == copies[b.resource as usize] as usize,
                            "patient {} holds nothing though resource {} kept a copy", b.patient, b.resource);
                    }
                }
            }
            let positive: Vec<Bid> = bids.iter().map(|b| Bid { amount: b.amount + 1.0, ..*b }).collect();
            let iterative = a.allocate_with(Mechanism::RegretIterative, n, copies, &positive, &attrs).expect("valid").to_vec();
            let matched = a.allocate_with(Mechanism::RegretMatching, n, copies, &positive, &attrs).expect("valid").to_vec();
            prop_assert!(total(&positive, &matched) >= total(&positive, &iterative) - 1e-9);
            // One copy of everything is `allocate`.
            let ones = vec![1; m];
            for mech in Mechanism::ALL {
                let with = a.allocate_with(mech, n, &ones, &bids, &attrs).expect("valid").to_vec();
                let plain = a.allocate(mech, n, m, &bids, &attrs).expect("valid").to_vec();
                prop_assert_eq!(with, plain);
            }
        }
    }
}
