//! Public market statistics (docs/network.md, "Market statistics"): what
//! any patient may fairly know of the market after a step, with no patient
//! identity in it. Per resource: how many patients bid on it, how many
//! copies were granted, and a coarse summary of the winning bid; and the
//! run's totals so far, which is all a learning patient needs (so a lost or
//! late message costs nothing once a later one arrives).
//!
//! The in-process simulator and the auctioneer's step machine compute a
//! step's statistics with the same function, [`MarketStep::of_step`], from
//! the bids the step's rounds received and its grants.

use crate::{Bid, Grant, ResourceId};
use serde::{Deserialize, Serialize};

/// One resource in one step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ResourceMarket {
    /// The number of patients that bid on the resource in any round of the
    /// step (each patient counted once).
    pub bids: u32,
    /// The number of copies granted (0 or 1: a resource has one copy).
    pub grants: u32,
    /// The winning bid's binary order of magnitude: `e` such that
    /// `2^e <= amount < 2^(e+1)`, clamped to `-64..=63`; `None` when
    /// nothing was granted or the mechanism does not read amounts (`fcfs`,
    /// `sickest-first`). The amount itself is never published: with the
    /// allocation's grants it would be the winner's exact regret.
    pub winning: Option<i8>,
}

/// One step's statistics, per resource in id order.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MarketStep {
    pub resources: Vec<ResourceMarket>,
}

/// The binary order of magnitude of a positive finite amount (see
/// [`ResourceMarket::winning`]); `None` for anything else.
pub fn magnitude(amount: f64) -> Option<i8> {
    if !(amount.is_finite() && amount > 0.0) {
        return None;
    }
    Some(amount.log2().floor().clamp(-64.0, 63.0) as i8)
}

impl MarketStep {
    /// The statistics of a step of `resources` resources whose rounds
    /// received `bids` (every bid of every round; a patient's repeated bid
    /// on one resource counts once) and granted `grants`. `amounts_read`
    /// says whether the mechanism read the amounts. Bids or grants on a
    /// resource outside the ward are ignored (the mechanisms refuse them
    /// before this is called).
    pub fn of_step(
        resources: u32,
        bids: &[Bid],
        grants: &[Grant],
        amounts_read: bool,
    ) -> MarketStep {
        let mut out = vec![ResourceMarket::default(); resources as usize];
        let mut seen: Vec<(ResourceId, u32)> =
            bids.iter().map(|b| (b.resource, b.patient)).collect();
        seen.sort_unstable();
        seen.dedup();
        for (r, _) in seen {
            if let Some(slot) = out.get_mut(r as usize) {
                slot.bids += 1;
            }
        }
        for g in grants {
            let Some(slot) = out.get_mut(g.resource as usize) else {
                continue;
            };
            slot.grants += 1;
            if amounts_read {
                // The winner's highest bid on the resource this step.
                let best = bids
                    .iter()
                    .filter(|b| b.patient == g.patient && b.resource == g.resource)
                    .map(|b| b.amount)
                    .fold(f64::NEG_INFINITY, f64::max);
                let m = magnitude(best);
                slot.winning = match (slot.winning, m) {
                    (Some(a), Some(b)) => Some(a.max(b)),
                    (a, b) => a.or(b),
                };
            }
        }
        MarketStep { resources: out }
    }
}

/// The run's statistics so far: steps `0..steps`, summed per resource.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MarketTotals {
    /// The number of steps summed.
    pub steps: u32,
    /// Per resource: bids over those steps.
    pub bids: Vec<u64>,
    /// Per resource: grants over those steps.
    pub grants: Vec<u64>,
}

impl MarketTotals {
    /// No step yet, for a ward of `resources` resources.
    pub fn new(resources: u32) -> MarketTotals {
        MarketTotals {
            steps: 0,
            bids: vec![0; resources as usize],
            grants: vec![0; resources as usize],
        }
    }

    /// Adds the next step.
    pub fn add(&mut self, step: &MarketStep) {
        self.steps += 1;
        for (r, m) in step.resources.iter().enumerate() {
            if let (Some(b), Some(g)) = (self.bids.get_mut(r), self.grants.get_mut(r)) {
                *b += u64::from(m.bids);
                *g += u64::from(m.grants);
            }
        }
    }

    /// What a message's totals may not be: of another size, or with more
    /// grants than bids on a resource (every grant answers a bid).
    pub fn check(&self, resources: u32) -> Result<(), String> {
        if self.bids.len() != resources as usize || self.grants.len() != resources as usize {
            return Err(format!(
                "market totals for {} and {} resources in a ward of {resources}",
                self.bids.len(),
                self.grants.len()
            ));
        }
        if let Some(r) = (0..self.bids.len()).find(|&r| self.grants[r] > self.bids[r]) {
            return Err(format!(
                "market totals grant resource {r} {} times on {} bids",
                self.grants[r], self.bids[r]
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bid(patient: u32, resource: u32, amount: f64) -> Bid {
        Bid {
            patient,
            resource,
            amount,
        }
    }

    #[test]
    fn magnitudes_are_binary_orders() {
        let cases = [
            (1.0, Some(0)),
            (1.5, Some(0)),
            (2.0, Some(1)),
            (0.3, Some(-2)),
            (1e30, Some(63)),
            (1e-30, Some(-64)),
            (0.0, None),
            (-1.0, None),
            (f64::NAN, None),
            (f64::INFINITY, None),
        ];
        for (x, want) in cases {
            assert_eq!(magnitude(x), want, "{x}");
        }
    }

    #[test]
    fn a_step_counts_bidders_once_and_grants() {
        // Patient 0 bids twice on resource 1 (two rounds); patient 1 bids
        // on 1 and wins; patient 2 on 0, unserved.
        let bids = [
            bid(0, 1, 0.5),
            bid(0, 1, 0.5),
            bid(1, 1, 3.0),
            bid(2, 0, 9.0),
        ];
        let grants = [Grant {
            patient: 1,
            resource: 1,
        }];
        let s = MarketStep::of_step(3, &bids, &grants, true);
        assert_eq!(
            s.resources,
            vec![
                ResourceMarket {
                    bids: 1,
                    grants: 0,
                    winning: None
                },
                ResourceMarket {
                    bids: 2,
                    grants: 1,
                    winning: Some(1)
                },
                ResourceMarket::default(),
            ]
        );
        let unread = MarketStep::of_step(3, &bids, &grants, false);
        assert_eq!(unread.resources[1].winning, None);
        let mut t = MarketTotals::new(3);
        t.add(&s);
        t.add(&s);
        assert_eq!(t.steps, 2);
        assert_eq!(t.bids, vec![2, 4, 0]);
        assert_eq!(t.grants, vec![0, 2, 0]);
        assert!(t.check(3).is_ok());
        assert!(t.check(4).is_err());
        let mut bad = t.clone();
        bad.grants[2] = 1;
        assert!(bad
            .check(3)
            .expect_err("over-granted")
            .contains("resource 2"));
    }
}
