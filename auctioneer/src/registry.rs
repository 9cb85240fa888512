//! Which agent holds which patient index: the auctioneer's answer to each
//! registration. Pure bookkeeping, tested without zenoh; the service's
//! registration queryable (`aucmdp/<run>/register/<patient>`) asks it.

use protocol::wire::{Register, RunCheck};
use protocol::PatientId;

/// Why a registration was refused, and whether asking again may help.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Refusal {
    pub reason: String,
    pub retry: bool,
}

/// Which patient indices are taken, and by which agent (its nonce), and
/// who may come back. Pure: the service's registration queryable asks it,
/// and the tests do.
///
/// A patient's index is held by the agent that registered it while that
/// agent's liveliness token is there ([`set_present`](Registry::set_present)).
/// Once the token is gone (the process was killed, or its link dropped), an
/// agent with the same card may register again, with a new nonce, and
/// rejoin; a patient out for good ([`depart`](Registry::depart)) may not.
/// Only the holder of patient `p`'s credentials can ask on `p`'s key: the
/// router's access control decides that, not this table.
#[derive(Clone, Debug)]
pub struct Registry {
    check: RunCheck,
    owners: Vec<Option<u64>>,
    present: Vec<bool>,
    departed: Vec<Option<u32>>,
}

impl Registry {
    pub fn new(check: RunCheck) -> Registry {
        let n = check.patients as usize;
        Registry {
            check,
            owners: vec![None; n],
            present: vec![false; n],
            departed: vec![None; n],
        }
    }

    /// The answer to one registration, which came on `key_patient`'s
    /// registration key: the patient admitted, or why not. The same nonce
    /// gets the same answer.
    pub fn register(
        &mut self,
        key_patient: PatientId,
        request: &Register,
    ) -> Result<PatientId, Refusal> {
        let refuse = |reason: String| Refusal {
            reason,
            retry: false,
        };
        let n = self.owners.len();
        let c = request.claim;
        if c != key_patient {
            return Err(refuse(format!(
                "a claim of patient {c} on patient {key_patient}'s registration key"
            )));
        }
        if c as usize >= n {
            return Err(refuse(format!(
                "patient {c} is out of range: the run has {n} patients (0..{n})"
            )));
        }
        if let Some((field, mine, theirs)) = self.check.mismatch(&request.run) {
            return Err(refuse(format!(
                "the run has {field} {mine}, the agent's card has {field} {theirs}"
            )));
        }
        let i = c as usize;
        if let Some(step) = self.departed[i] {
            return Err(refuse(format!(
                "patient {c} left the run for good at step {step} (gone for longer than the grace period)"
            )));
        }
        match self.owners[i] {
            Some(nonce) if nonce == request.nonce => Ok(c),
            Some(_) if self.present[i] => Err(Refusal {
                reason: format!("patient {c} is taken by another agent"),
                retry: true,
            }),
            // Free, or its holder's token is gone: a restart rejoins.
            _ => {
                self.owners[i] = Some(request.nonce);
                Ok(c)
            }
        }
    }

    pub fn is_registered(&self, patient: PatientId) -> bool {
        self.owners
            .get(patient as usize)
            .is_some_and(|o| o.is_some())
    }

    /// Whether `patient`'s liveliness token is there.
    pub fn set_present(&mut self, patient: PatientId, present: bool) {
        if let Some(p) = self.present.get_mut(patient as usize) {
            *p = present;
        }
    }

    /// `patient` is out for good since `step`: it may not register again.
    pub fn depart(&mut self, patient: PatientId, step: u32) {
        if let Some(d) = self.departed.get_mut(patient as usize) {
            d.get_or_insert(step);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CHECK: RunCheck = RunCheck {
        ward: [1; 32],
        patients: 3,
        resources: 2,
        pathway_length: 2,
        horizon: 30,
    };

    fn request(claim: PatientId, nonce: u64) -> Register {
        Register {
            claim,
            nonce,
            run: CHECK,
        }
    }

    fn refused_with(r: &Result<PatientId, Refusal>, word: &str) -> bool {
        matches!(r, Err(refusal) if refusal.reason.contains(word))
    }

    #[test]
    fn registration_refuses_a_taken_index_and_repeats_its_answer() {
        let mut reg = Registry::new(CHECK);
        assert_eq!(reg.register(1, &request(1, 10)), Ok(1));
        // The same agent asking again (a lost reply) gets the same answer.
        assert_eq!(reg.register(1, &request(1, 10)), Ok(1));
        assert!(reg.is_registered(1) && !reg.is_registered(0));
        reg.set_present(1, true);
        let cases: &[(PatientId, Register, &str)] = &[
            (1, request(1, 11), "patient 1 is taken"),
            (3, request(3, 12), "out of range"),
            (
                0,
                request(2, 13),
                "a claim of patient 2 on patient 0's registration key",
            ),
        ];
        for (key, r, word) in cases {
            let answer = reg.register(*key, r);
            assert!(refused_with(&answer, word), "{answer:?}");
        }
        let mut other = request(0, 16);
        other.run.horizon = 31;
        assert!(refused_with(
            &reg.register(0, &other),
            "horizon 30, the agent's card has horizon 31"
        ));
        other.run = CHECK;
        other.run.ward = [2; 32];
        assert!(refused_with(
            &reg.register(0, &other),
            "ward digest sha256:0101"
        ));
        assert_eq!(reg.register(0, &request(0, 17)), Ok(0));
        // A holder whose token is there keeps its index; once its token is
        // gone, an agent with the same card (a new nonce) rejoins.
        reg.set_present(0, true);
        let taken = reg.register(0, &request(0, 18));
        assert!(refused_with(&taken, "taken") && taken.is_err_and(|r| r.retry));
        reg.set_present(0, false);
        assert_eq!(reg.register(0, &request(0, 18)), Ok(0));
        // The old holder, back with its nonce, has lost the index.
        reg.set_present(0, true);
        assert!(refused_with(&reg.register(0, &request(0, 17)), "taken"));
        // Out for good: nobody comes back as patient 2, not even its agent.
        reg.depart(2, 7);
        assert!(refused_with(
            &reg.register(2, &request(2, 1)),
            "patient 2 left the run for good at step 7"
        ));
    }
}
