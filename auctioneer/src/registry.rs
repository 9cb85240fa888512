//! Which agent holds which patient index: the auctioneer's answer to each
//! registration. Pure bookkeeping, tested without zenoh; the service's
//! registration queryable (`aucmdp/<run>/register/<patient>`) asks it.

use protocol::wire::{Register, Registration, RunCheck};
use protocol::PatientId;

/// Which patient indices are taken, and by which agent (its nonce).
/// Pure: the service's registration queryable asks it, and the tests do.
#[derive(Clone, Debug)]
pub struct Registry {
    check: RunCheck,
    owners: Vec<Option<u64>>,
    /// Once the run starts nobody else can join.
    closed: bool,
}

impl Registry {
    pub fn new(check: RunCheck) -> Registry {
        Registry {
            check,
            owners: vec![None; check.patients as usize],
            closed: false,
        }
    }

    /// The answer to one registration, which came on `key_patient`'s
    /// registration key. The same nonce gets the same answer.
    pub fn register(&mut self, key_patient: PatientId, request: &Register) -> Registration {
        let refuse = |reason: String| Registration::Refused { reason };
        let n = self.owners.len();
        let c = request.claim;
        if c != key_patient {
            return refuse(format!(
                "a claim of patient {c} on patient {key_patient}'s registration key"
            ));
        }
        if c as usize >= n {
            return refuse(format!(
                "patient {c} is out of range: the run has {n} patients (0..{n})"
            ));
        }
        if let Some((field, mine, theirs)) = self.check.mismatch(&request.run) {
            return refuse(format!(
                "the run has {field} {mine}, the agent's card has {field} {theirs}"
            ));
        }
        match self.owners[c as usize] {
            Some(nonce) if nonce == request.nonce => Registration::Accepted { patient: c },
            Some(_) => refuse(format!("patient {c} is taken by another agent")),
            None if self.closed => refuse(format!("patient {c}: the run has started")),
            None => {
                self.owners[c as usize] = Some(request.nonce);
                Registration::Accepted { patient: c }
            }
        }
    }

    pub fn is_registered(&self, patient: PatientId) -> bool {
        self.owners
            .get(patient as usize)
            .is_some_and(|o| o.is_some())
    }

    pub fn close(&mut self) {
        self.closed = true;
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

    fn accepted(patient: PatientId) -> Registration {
        Registration::Accepted { patient }
    }

    fn refused_with(r: &Registration, word: &str) -> bool {
        matches!(r, Registration::Refused { reason } if reason.contains(word))
    }

    #[test]
    fn registration_refuses_a_taken_index_and_repeats_its_answer() {
        let mut reg = Registry::new(CHECK);
        assert_eq!(reg.register(1, &request(1, 10)), accepted(1));
        // The same agent asking again (a lost reply) gets the same answer.
        assert_eq!(reg.register(1, &request(1, 10)), accepted(1));
        assert!(reg.is_registered(1) && !reg.is_registered(0));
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
        assert_eq!(reg.register(0, &request(0, 17)), accepted(0));
        let mut reg = Registry::new(CHECK);
        assert_eq!(reg.register(2, &request(2, 1)), accepted(2));
        reg.close();
        assert!(refused_with(&reg.register(0, &request(0, 1)), "started"));
        // A registered agent asking again after the start is answered.
        assert_eq!(reg.register(2, &request(2, 1)), accepted(2));
    }
}
