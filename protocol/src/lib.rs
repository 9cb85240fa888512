//! The values that cross from a patient agent to the auctioneer and back.
//!
//! The auctioneer never sees a patient's model: what it learns of a patient
//! is exactly what this crate can express, one [`Bid`] per bid (a resource and
//! an amount), a resignation (no bid), and, for the heuristic baselines only,
//! the patient's [`PublicAttributes`]. What the auctioneer sends back is a set
//! of [`Grant`]s.
//!
//! # Layout
//!
//! - [`Health`]: the three health levels and their severity.
//! - [`Bid`], [`BidKind`]: one patient's bid on one resource, and whether the
//!   amount is an expected regret or an expected value.
//! - [`PublicAttributes`]: what `fcfs` and `sickest-first` need to know.
//! - [`Grant`]: one resource given to one patient for one step.
//!
//! - [`wire`]: every message of the networked system, one struct each, the
//!   closed [`wire::Message`] enum and [`wire::PROTOCOL_VERSION`].
//! - [`codec`]: bytes to messages and back (bincode behind one module), with
//!   a byte limit and typed errors.
//! - [`keys`]: every key expression of a run, under `aucmdp/<run>/`.
//! - [`prices`]: the tâtonnement on the resources' prices
//!   (`beliefs = "priced"`): its update rule, its settings and the check
//!   of a patient's demand, which the simulator and the auctioneer share.
//! - [`round`]: the rule of an iterative round both sides follow
//!   ([`round::best_free_bid`]).
//! - [`ward`]: the run's public facts (`ward.json`) and their digest.
//! - [`input`]: the one error type for input files ([`input::InputError`]:
//!   file, field, message) and JSON parsing that names the field.
//!
//! This crate knows nothing of sessions, sockets or the clock; the wire
//! encoding lives beside these types, never inside the services.

pub mod codec;
pub mod input;
pub mod keys;
pub mod market;
pub mod prices;
pub mod round;
pub mod ward;
pub mod wire;

use serde::{Deserialize, Serialize};

/// A patient's index. Patients are numbered in arrival order, so a smaller
/// index is an earlier arrival; every tie in every mechanism goes to it.
pub type PatientId = u32;

/// A resource's index, `0..M`. Two copies of a scanner are two resources.
pub type ResourceId = u32;

/// A patient's health level.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Health {
    Healthy,
    Sick,
    Critical,
}

impl Health {
    /// All levels, in the order used by every table (`Healthy, Sick, Critical`).
    pub const ALL: [Health; 3] = [Health::Healthy, Health::Sick, Health::Critical];

    /// The level's position in [`Health::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The level at position `index` of [`Health::ALL`].
    pub fn from_index(index: usize) -> Option<Health> {
        Health::ALL.get(index).copied()
    }

    /// The paper's severity `nu(h) = 0, 1, 2`, used by `sickest-first`.
    pub fn severity(self) -> u8 {
        self as u8
    }

    /// The lowercase name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Health::Healthy => "healthy",
            Health::Sick => "sick",
            Health::Critical => "critical",
        }
    }
}

impl std::fmt::Display for Health {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What a bid's amount means. The agent computes it; the auctioneer only
/// compares amounts and never needs to know which kind it holds, but a run
/// announces the kind so that every agent bids the same way.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BidKind {
    /// The expected regret of not receiving the resource (`Q - Qbar`).
    Regret,
    /// The expected value of receiving the resource (`Q`).
    Value,
}

/// One patient's bid on one resource for the current step.
///
/// A patient may send several (the paper's worked example bids on every
/// resource); with a linear pathway it sends at most one, on its eligible
/// resource. Not bidding at all is a resignation for the step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bid {
    pub patient: PatientId,
    pub resource: ResourceId,
    /// Finite; larger wins. Mechanisms reject NaN and infinities.
    pub amount: f64,
}

/// The attributes the heuristic baselines allocate by. Sending them trades
/// privacy for the baseline: they reveal health and criticality, which the
/// auctions never see.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PublicAttributes {
    /// Arrival order; smaller is earlier. `fcfs` serves the smallest first.
    pub arrival: u32,
    /// Current health; `sickest-first` serves the highest severity first.
    pub health: Health,
    /// The condition's criticality `c_d` in `[1, 2]`; `sickest-first` breaks
    /// severity ties by the highest criticality.
    pub criticality: f64,
}

/// One resource given to one patient for one step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Grant {
    pub patient: PatientId,
    pub resource: ResourceId,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn health_round_trips_through_its_index_and_name() {
        for (i, h) in Health::ALL.iter().enumerate() {
            assert_eq!(h.index(), i);
            assert_eq!(Health::from_index(i), Some(*h));
            assert_eq!(h.severity() as usize, i);
            let json = serde_json::to_string(h).expect("serialise");
            assert_eq!(json, format!("\"{}\"", h.name()));
        }
        assert_eq!(Health::from_index(3), None);
    }
}
