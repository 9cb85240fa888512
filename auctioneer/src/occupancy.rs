//! Who can take part in a step, and how many copies of each resource are
//! free, from the ward's public facts and the grants so far alone
//! (docs/model.md "Wards beyond the paper"): the auctioneer never sees a
//! patient's state, so it keeps the uses it granted. Pure; the service
//! and `scenario replay` both ask it, so that they agree.
//!
//! - Patient `p` is *due* at step `t` when it has arrived and its own
//!   horizon has not ended: `a_p <= t < a_p + tau`.
//! - A grant of `r` at step `t'` is a use that holds one copy of `r` during
//!   steps `t' .. t' + d_r - 1`; the patient is *busy* in the steps after
//!   the grant that the use still covers, `t' < t <= t' + d_r - 1`: it has
//!   nothing eligible, so no round waits for it.
//! - The free copies of `r` at step `t` are `c_r` less the uses of `r`
//!   still going on at `t` by patients in the run (a patient out for good,
//!   or whose horizon has ended, holds nothing; a discharged patient holds
//!   nothing because discharge needs every use over).
//!
//! On the paper's ward (docs/model.md §1.3: one copy, one step, everyone
//! at 0) every patient is due
//! in every step of the horizon, nobody is ever busy and every resource
//! has its one copy: the service's behaviour is the paper's.

use protocol::ward::Ward;
use protocol::{Grant, PatientId, ResourceId};

/// The ward's uses and arrivals, as the auctioneer knows them.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Occupancy {
    copies: Vec<u32>,
    durations: Vec<u32>,
    arrivals: Vec<u32>,
    horizon: u32,
    /// Per patient, the resource of its last use and that use's last step.
    held: Vec<Option<(ResourceId, u32)>>,
}

impl Occupancy {
    /// Nobody holds anything yet.
    pub fn new(ward: &Ward) -> Occupancy {
        Occupancy {
            copies: ward.all_copies(),
            durations: (0..ward.resources).map(|r| ward.duration_of(r)).collect(),
            arrivals: (0..ward.patients).map(|p| ward.arrival_of(p)).collect(),
            horizon: ward.horizon,
            held: vec![None; ward.patients as usize],
        }
    }

    /// Step `step`'s grants begin their uses (grants of unknown patients or
    /// resources are left out: the mechanisms never make them).
    pub fn grant(&mut self, step: u32, grants: impl IntoIterator<Item = Grant>) {
        for g in grants {
            let Some(&d) = self.durations.get(g.resource as usize) else {
                continue;
            };
            if let Some(slot) = self.held.get_mut(g.patient as usize) {
                *slot = Some((g.resource, step.saturating_add(d - 1)));
            }
        }
    }

    /// Patient `p`'s arrival step.
    pub fn arrival(&self, p: PatientId) -> u32 {
        self.arrivals.get(p as usize).copied().unwrap_or(u32::MAX)
    }

    /// Whether `p` has arrived and its own horizon goes on at step `t`.
    pub fn is_due(&self, p: PatientId, t: u32) -> bool {
        protocol::ward::is_due_at(self.arrival(p), self.horizon, t)
    }

    /// Whether `p`'s own horizon ended before step `t`.
    pub fn has_ended(&self, p: PatientId, t: u32) -> bool {
        protocol::ward::has_ended_at(self.arrival(p), self.horizon, t)
    }

    /// Whether `p` is using a resource through step `t` (a use granted
    /// before `t` that lasts into it).
    pub fn is_busy(&self, p: PatientId, t: u32) -> bool {
        self.is_due(p, t) && self.use_at(p, t).is_some()
    }

    fn use_at(&self, p: PatientId, t: u32) -> Option<ResourceId> {
        match self.held.get(p as usize).copied().flatten() {
            Some((r, last)) if last >= t && self.durations[r as usize] > 1 => Some(r),
            _ => None,
        }
    }

    /// The free copies of every resource at step `t`, where `in_run(p)`
    /// says whether `p` is still in the run (not out for good, not
    /// discharged). Call it before step `t`'s grants are recorded.
    pub fn free(&self, t: u32, in_run: impl Fn(PatientId) -> bool) -> Vec<u32> {
        let mut free = self.copies.clone();
        for p in 0..self.held.len() as PatientId {
            if !self.is_due(p, t) || !in_run(p) {
                continue;
            }
            if let Some(r) = self.use_at(p, t) {
                let slot = &mut free[r as usize];
                *slot = slot.saturating_sub(1);
            }
        }
        free
    }

    /// Whether any patient arrives after step `t`.
    pub fn arrives_after(&self, t: u32) -> bool {
        self.arrivals.iter().any(|&a| a > t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::keys::RunId;

    fn ward(copies: Vec<u32>, durations: Vec<u32>, arrivals: Vec<u32>) -> Ward {
        Ward::new(RunId::new("o").expect("run"), 3, 2, 2, 5, "fcfs")
            .and_then(|w| w.with_ward(copies, durations, arrivals))
            .expect("ward")
    }

    fn grant(patient: PatientId, resource: ResourceId) -> Grant {
        Grant { patient, resource }
    }

    #[test]
    fn the_papers_ward_has_everyone_due_and_nobody_busy() {
        let mut o = Occupancy::new(&ward(vec![], vec![], vec![]));
        o.grant(0, [grant(0, 0), grant(1, 1)]);
        for t in 0..5 {
            assert_eq!(o.free(t, |_| true), vec![1, 1]);
            for p in 0..3 {
                assert!(o.is_due(p, t) && !o.is_busy(p, t));
            }
        }
        assert!(o.has_ended(0, 5) && !o.is_due(0, 5));
        assert!(!o.arrives_after(0));
    }

    /// Resource 1 has two copies and takes three steps: a grant at step 1
    /// holds a copy through steps 1, 2 and 3, and its patient is busy in
    /// steps 2 and 3.
    #[test]
    fn a_use_holds_its_copy_for_its_duration() {
        let mut o = Occupancy::new(&ward(vec![1, 2], vec![1, 3], vec![0, 0, 2]));
        assert!(!o.is_due(2, 1) && o.is_due(2, 2) && o.is_due(2, 6) && !o.is_due(2, 7));
        assert!(o.arrives_after(1) && !o.arrives_after(2));
        o.grant(1, [grant(0, 1), grant(1, 0)]);
        assert_eq!(o.free(2, |_| true), vec![1, 1]);
        assert!(o.is_busy(0, 2) && o.is_busy(0, 3) && !o.is_busy(0, 4));
        assert!(!o.is_busy(1, 2), "a one-step use is over with its step");
        o.grant(2, [grant(2, 1)]);
        assert_eq!(o.free(3, |_| true), vec![1, 0]);
        assert_eq!(o.free(4, |_| true), vec![1, 1]);
        assert_eq!(o.free(5, |_| true), vec![1, 2]);
        // A patient out of the run holds nothing.
        assert_eq!(o.free(3, |p| p != 0), vec![1, 1]);
        // Nor does one whose horizon has ended: patient 0's ends after
        // step 4.
        o.grant(4, [grant(0, 1)]);
        assert_eq!(o.free(5, |_| true), vec![1, 2]);
    }
}
