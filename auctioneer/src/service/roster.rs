//! Where each patient stands, as the main task sees it: joined, its token
//! there or away (and since when), out for good, discharged.

use protocol::PatientId;
use std::collections::BTreeSet;
use std::time::Instant;

/// Where each patient stands.
#[derive(Debug)]
pub(super) struct Roster {
    /// Registered and its token seen, by this process.
    pub(super) joined: Vec<bool>,
    /// Its liveliness token is there, registered or not.
    pub(super) token: Vec<bool>,
    /// Its token is there now.
    pub(super) present: Vec<bool>,
    /// Its token went away at this instant, and has not come back.
    pub(super) absent_since: Vec<Option<Instant>>,
    /// Out for good since this step.
    pub(super) departed: Vec<Option<u32>>,
    pub(super) discharged: Vec<bool>,
    pub(super) collector: bool,
}

impl Roster {
    pub(super) fn new(n: usize) -> Roster {
        Roster {
            joined: vec![false; n],
            token: vec![false; n],
            present: vec![false; n],
            absent_since: vec![None; n],
            departed: vec![None; n],
            discharged: vec![false; n],
            collector: false,
        }
    }

    /// Whether `p` is still in the run: not out for good, not discharged.
    pub(super) fn is_in(&self, p: usize) -> bool {
        self.departed[p].is_none() && !self.discharged[p]
    }

    fn is_active(&self, p: usize) -> bool {
        self.present[p] && self.is_in(p)
    }

    pub(super) fn active(&self) -> BTreeSet<PatientId> {
        (0..self.joined.len())
            .filter(|&p| self.is_active(p))
            .map(|p| p as PatientId)
            .collect()
    }

    /// Patients in the run whose token is away.
    pub(super) fn absent(&self) -> Vec<PatientId> {
        (0..self.joined.len())
            .filter(|&p| self.is_in(p) && !self.present[p])
            .map(|p| p as PatientId)
            .collect()
    }

    pub(super) fn present(&self) -> usize {
        self.present.iter().filter(|&&p| p).count()
    }
}
