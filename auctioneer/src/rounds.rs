//! One step's rounds as a pure state machine: which answers a round takes,
//! when it is complete, and what comes next (another round's announcement,
//! or the step's allocation), computed with the core's mechanisms
//! (`IterativeAuction::resolve_round` for the iterative auctions,
//! `Allocator::allocate` for the others). No I/O: the auctioneer's shell
//! (`service`) feeds it answers from zenoh's callback, departures
//! and deadlines from its main task, and publishes what it returns. Tested
//! here without zenoh, including against `Allocator::allocate` itself.

use crate::{Allocator, IterativeAuction, Mechanism, MechanismError};
use protocol::market::MarketStep;
use protocol::wire::{Allocation, Announce, Answer, Ask};
use protocol::{Bid, Grant, Health, PatientId, PublicAttributes, ResourceId};
use std::collections::BTreeSet;

/// What happened to an answer offered to a round.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Offer {
    Accepted,
    /// A second answer of the same patient to the same round.
    Duplicate,
    /// An answer to an earlier round or step.
    Late,
    /// An answer to a round that has not been announced.
    Early,
    /// An answer from a patient this round does not wait for.
    NotExpected,
}

/// One round's answers: who it waits for, who answered.
#[derive(Clone, Debug, Default)]
pub struct RoundBook {
    step: u32,
    round: u32,
    waiting: BTreeSet<PatientId>,
    answered: BTreeSet<PatientId>,
    answers: Vec<Answer>,
}

impl RoundBook {
    pub fn open(step: u32, round: u32, waiting: BTreeSet<PatientId>) -> RoundBook {
        RoundBook {
            step,
            round,
            waiting,
            answered: BTreeSet::new(),
            answers: Vec::new(),
        }
    }

    /// Records `answer` if it is the first of an expected patient to this
    /// round; anything else is left out.
    pub fn offer(&mut self, answer: Answer) -> Offer {
        match (answer.step, answer.round).cmp(&(self.step, self.round)) {
            std::cmp::Ordering::Less => return Offer::Late,
            std::cmp::Ordering::Greater => return Offer::Early,
            std::cmp::Ordering::Equal => {}
        }
        if self.answered.contains(&answer.patient) {
            return Offer::Duplicate;
        }
        if !self.waiting.remove(&answer.patient) {
            return Offer::NotExpected;
        }
        self.answered.insert(answer.patient);
        self.answers.push(answer);
        Offer::Accepted
    }

    /// Stops waiting for `patient` (it left, or its deadline passed).
    pub fn give_up(&mut self, patient: PatientId) {
        self.waiting.remove(&patient);
    }

    pub fn waiting(&self) -> &BTreeSet<PatientId> {
        &self.waiting
    }

    pub fn is_complete(&self) -> bool {
        self.waiting.is_empty()
    }

    /// The accepted answers, by patient.
    pub fn into_answers(mut self) -> Vec<Answer> {
        self.answers.sort_by_key(|a| a.patient);
        self.answers
    }
}

/// Checks an answer against the round it claims to answer: the key's
/// patient, known resources, and the shape the round's [`Ask`] allows.
/// (The codec already checked that every number is finite and every bid is
/// the answer's own patient's.)
pub fn validate_answer(
    answer: &Answer,
    key_patient: PatientId,
    ask: Ask,
    n_resources: usize,
    free: &[ResourceId],
) -> Result<(), String> {
    validate_answer_of(answer, key_patient, ask, n_resources, free, 1)
}

/// [`validate_answer`] where an attributes round takes up to `declared`
/// eligible resources (a pathway that is a partial order has several at
/// once; the ward's pathway length bounds them).
pub fn validate_answer_of(
    answer: &Answer,
    key_patient: PatientId,
    ask: Ask,
    n_resources: usize,
    free: &[ResourceId],
    declared: usize,
) -> Result<(), String> {
    if answer.patient != key_patient {
        return Err(format!(
            "an answer of patient {} on patient {key_patient}'s key",
            answer.patient
        ));
    }
    if let Some(b) = answer
        .bids
        .iter()
        .find(|b| b.resource as usize >= n_resources)
    {
        return Err(format!(
            "a bid on resource {}, but there are only {n_resources} resources",
            b.resource
        ));
    }
    let mut resources: Vec<ResourceId> = answer.bids.iter().map(|b| b.resource).collect();
    resources.sort_unstable();
    if resources.windows(2).any(|w| w[0] == w[1]) {
        return Err("two bids on the same resource".to_string());
    }
    match ask {
        Ask::Iterative(_) => {
            if answer.bids.len() > 1 {
                return Err(format!(
                    "{} bids in an iterative round, which takes at most one",
                    answer.bids.len()
                ));
            }
            if let Some(b) = answer.bids.first() {
                if !free.contains(&b.resource) {
                    return Err(format!("a bid on resource {}, which is taken", b.resource));
                }
            }
        }
        Ask::Single(_) => {}
        Ask::Attributes => {
            match &answer.attributes {
                None => return Err("no public attributes in an attributes round".to_string()),
                Some(a) if a.arrival != answer.patient => {
                    return Err(format!(
                        "patient {} claims arrival {}",
                        answer.patient, a.arrival
                    ))
                }
                Some(_) => {}
            }
            if answer.bids.len() > declared {
                return Err(format!(
                    "{} eligible resources declared, at most {} allowed",
                    answer.bids.len(),
                    if declared == 1 {
                        "one".to_string()
                    } else {
                        declared.to_string()
                    }
                ));
            }
        }
    }
    Ok(())
}

/// What a complete round leads to.
#[derive(Clone, Debug, PartialEq)]
pub enum Next {
    /// Another round of the same step: announce it, and collect its answers.
    Round(Announce),
    /// The step is over: publish its allocation.
    Allocate(Allocation),
}

/// One step's rounds under one mechanism. [`StepMachine::start`] opens a
/// step's first round; answers are [`offered`](StepMachine::offer) as they
/// come; once the round [is complete](StepMachine::is_complete) (every
/// expected patient answered, was given up at the deadline, or departed),
/// [`advance`](StepMachine::advance) resolves it.
///
/// The rounds, and so the grants, are those of `Allocator::allocate` on the
/// bids the agents hold: an iterative round asks every unassigned bidder
/// for its best bid on a free resource, and the next round waits only for
/// the round's losers that said they hold `more` bids on free resources (a
/// winner is done, and an agent that did not bid is done because the free
/// set only shrinks). The step ends when a round has no bids or nobody is
/// left to wait for. `regret-single` and the heuristics take one round.
#[derive(Debug)]
pub struct StepMachine {
    mechanism: Mechanism,
    ask: Ask,
    n: usize,
    m: usize,
    auction: IterativeAuction,
    allocator: Allocator,
    step: u32,
    round: u32,
    free: Vec<ResourceId>,
    /// The step's free copies of each resource (docs/model.md "Mechanisms
    /// with copies"): all ones on the paper's ward (docs/model.md §1.3).
    copies: Vec<u32>,
    /// The most eligible resources an attributes round takes from one
    /// patient.
    declared: usize,
    book: RoundBook,
    /// Patients out for good: not waited for, never granted.
    departed: Vec<bool>,
    /// The step's allocation has been computed; nothing more is taken.
    done: bool,
    /// Every bid of the step's rounds so far, for its market statistics.
    step_bids: Vec<Bid>,
    /// The last allocated step's market statistics.
    market: MarketStep,
}

impl StepMachine {
    /// A machine for `n` patients and `m` resources, with no step open.
    pub fn new(mechanism: Mechanism, n: usize, m: usize) -> StepMachine {
        let kind = mechanism.bid_kind();
        let ask = if is_iterative(mechanism) {
            Ask::Iterative(kind)
        } else if mechanism.uses_attributes() {
            Ask::Attributes
        } else {
            Ask::Single(kind)
        };
        StepMachine {
            mechanism,
            ask,
            n,
            m,
            auction: IterativeAuction::new(n, m),
            allocator: Allocator::new(),
            step: 0,
            round: 0,
            free: Vec::new(),
            copies: vec![1; m],
            declared: 1,
            book: RoundBook::default(),
            departed: vec![false; n],
            done: true,
            step_bids: Vec::new(),
            market: MarketStep::default(),
        }
    }

    /// What every round of this mechanism asks.
    pub fn ask(&self) -> Ask {
        self.ask
    }

    /// The same machine, taking from each patient of an attributes round
    /// up to `k` eligible resources (the ward's pathway length: on a
    /// partial order several are eligible at once).
    pub fn declaring(mut self, k: usize) -> StepMachine {
        self.declared = k.max(1);
        self
    }

    /// Opens step `step`'s first round, waiting for `active` (with every
    /// resource free, one copy each); returns its announcement.
    pub fn start(&mut self, step: u32, active: BTreeSet<PatientId>) -> Announce {
        let ones = vec![1; self.m];
        self.start_with(step, active, &ones)
    }

    /// [`start`](Self::start) where resource `r` has `free[r]` free copies
    /// this step (its copies less those held by busy patients; a resource
    /// with none is not announced free).
    pub fn start_with(&mut self, step: u32, active: BTreeSet<PatientId>, free: &[u32]) -> Announce {
        self.copies.clear();
        self.copies
            .extend((0..self.m).map(|r| free.get(r).copied().unwrap_or(0)));
        self.auction.reset_with(self.n, &self.copies);
        self.step = step;
        self.round = 0;
        self.free = self.auction.free_resources().collect();
        // Withdrawals last one step: the service's roster keeps who is out.
        self.departed.iter_mut().for_each(|d| *d = false);
        let waiting = active
            .into_iter()
            .filter(|&p| !self.is_departed(p))
            .collect();
        self.book = RoundBook::open(step, 0, waiting);
        self.done = false;
        self.step_bids.clear();
        Announce {
            step,
            round: 0,
            ask: self.ask,
            free: self.free.clone(),
            granted: Vec::new(),
        }
    }

    pub fn step(&self) -> u32 {
        self.step
    }

    /// The market statistics of the last allocated step
    /// (`protocol::market`): every bid its rounds received, and its grants.
    pub fn market(&self) -> &MarketStep {
        &self.market
    }

    /// The round being collected (or the step's last one, once done).
    pub fn round(&self) -> u32 {
        self.round
    }

    /// Whether a step's rounds are under way (started, not yet allocated).
    pub fn is_open(&self) -> bool {
        !self.done
    }

    /// Whether the open round has nobody left to wait for.
    pub fn is_complete(&self) -> bool {
        !self.done && self.book.is_complete()
    }

    /// The open round's announcement, as it was published when the round
    /// opened: for a patient that comes back while the round waits for it
    /// (its first copy went out while its link was down). `None` once the
    /// step is allocated.
    pub fn announcement(&self) -> Option<Announce> {
        if self.done {
            return None;
        }
        Some(Announce {
            step: self.step,
            round: self.round,
            ask: self.ask,
            free: self.free.clone(),
            granted: if self.round == 0 {
                Vec::new()
            } else {
                self.auction.grants().to_vec()
            },
        })
    }

    /// Whether the open round waits for `patient`'s answer.
    pub fn waits_for(&self, patient: PatientId) -> bool {
        !self.done && self.book.waiting().contains(&patient)
    }

    /// The patients the open round still waits for.
    pub fn waiting(&self) -> Vec<PatientId> {
        if self.done {
            return Vec::new();
        }
        self.book.waiting().iter().copied().collect()
    }

    /// Validates `answer`, received on `key_patient`'s key, and offers it
    /// to the open round. `Err` is a malformed answer, to be dropped; an
    /// answer to an earlier round, or to a step already allocated, is
    /// `Ok(Offer::Late)` whatever its shape.
    pub fn offer(&mut self, key_patient: PatientId, answer: Answer) -> Result<Offer, String> {
        if self.done {
            return Ok(Offer::Late);
        }
        if let Err(why) = validate_answer_of(
            &answer,
            key_patient,
            self.ask,
            self.m,
            &self.free,
            self.declared,
        ) {
            // A stale answer is judged by its round, not its shape.
            if (answer.step, answer.round) < (self.step, self.round) {
                return Ok(Offer::Late);
            }
            return Err(why);
        }
        Ok(self.book.offer(answer))
    }

    /// Stops waiting for `patient` in this round: its deadline passed, and
    /// it counts as resigned for the round.
    pub fn give_up(&mut self, patient: PatientId) {
        self.book.give_up(patient);
    }

    /// Whether `patient`'s answer to the open round has been accepted.
    pub fn has_answered(&self, patient: PatientId) -> bool {
        !self.done && self.book.answered.contains(&patient)
    }

    /// `patient` leaves the step (its liveliness token went away): no round
    /// of this step waits for it again, and the step grants it nothing, not
    /// even what it won in an earlier round. An answer it already gave to
    /// the open round still counts in that round's resolution. The next
    /// [`start`](Self::start) forgets it: the caller decides who takes part.
    pub fn depart(&mut self, patient: PatientId) {
        if let Some(d) = self.departed.get_mut(patient as usize) {
            *d = true;
        }
        self.book.give_up(patient);
    }

    fn is_departed(&self, patient: PatientId) -> bool {
        self.departed.get(patient as usize).copied().unwrap_or(true)
    }

    /// Resolves the complete round: the next round's announcement, or the
    /// step's allocation (grants sorted by patient, none to a departed
    /// patient). Call it only when [`is_complete`](Self::is_complete).
    pub fn advance(&mut self) -> Result<Next, MechanismError> {
        debug_assert!(self.is_complete());
        let answers = std::mem::take(&mut self.book).into_answers();
        self.step_bids
            .extend(answers.iter().flat_map(|a| a.bids.iter().copied()));
        let mut grants: Vec<Grant> = if is_iterative(self.mechanism) {
            let bids: Vec<Bid> = answers
                .iter()
                .filter_map(|a| a.bids.first().copied())
                .collect();
            if !bids.is_empty() {
                self.auction.resolve_round(&bids);
                let waiting: BTreeSet<PatientId> = answers
                    .iter()
                    .filter(|a| {
                        !a.bids.is_empty()
                            && a.more
                            && !self.auction.is_assigned(a.patient)
                            && !self.is_departed(a.patient)
                    })
                    .map(|a| a.patient)
                    .collect();
                if !waiting.is_empty() {
                    self.round += 1;
                    self.free = self.auction.free_resources().collect();
                    self.book = RoundBook::open(self.step, self.round, waiting);
                    return Ok(Next::Round(Announce {
                        step: self.step,
                        round: self.round,
                        ask: self.ask,
                        free: self.free.clone(),
                        granted: self.auction.grants().to_vec(),
                    }));
                }
            }
            self.auction.grants().to_vec()
        } else {
            let bids: Vec<Bid> = answers
                .iter()
                .flat_map(|a| a.bids.iter().copied())
                .collect();
            // Only bidders' attributes are read; the others are never
            // looked at, whatever they hold.
            let mut attributes: Vec<PublicAttributes> = (0..self.n as u32)
                .map(|i| PublicAttributes {
                    arrival: i,
                    health: Health::Sick,
                    criticality: 1.0,
                })
                .collect();
            for a in &answers {
                if let Some(attr) = a.attributes {
                    attributes[a.patient as usize] = attr;
                }
            }
            match self.allocator.allocate_with(
                self.mechanism,
                self.n,
                &self.copies,
                &bids,
                &attributes,
            ) {
                Ok(grants) => grants.to_vec(),
                Err(e) => {
                    // The round's answers are gone: the step is over, and
                    // nothing may resolve it again.
                    self.done = true;
                    return Err(e);
                }
            }
        };
        self.done = true;
        grants.sort_unstable();
        grants.retain(|g| !self.is_departed(g.patient));
        self.market = MarketStep::of_step(
            self.m as u32,
            &self.step_bids,
            &grants,
            !self.mechanism.uses_attributes(),
        );
        Ok(Next::Allocate(Allocation {
            step: self.step,
            grants,
        }))
    }
}

fn is_iterative(mechanism: Mechanism) -> bool {
    matches!(
        mechanism,
        Mechanism::RegretIterative | Mechanism::ValueIterative
    )
}

/// What an honest agent holding `bids` answers to `announce` in the tests,
/// by the agents' own rule (`agent::answer::answer_round`): under the
/// heuristics it declares its first bid's resource as eligible.
#[cfg(test)]
fn honest_answer(patient: PatientId, bids: &[Bid], announce: &Announce) -> Answer {
    match announce.ask {
        Ask::Attributes => agent::answer::answer_round(
            patient,
            &bids[..bids.len().min(1)],
            Some(test_attributes(patient)),
            announce,
        ),
        Ask::Single(_) | Ask::Iterative(_) => {
            agent::answer::answer_round(patient, bids, None, announce)
        }
    }
}

/// The public attributes an honest agent declares in the tests: arrival
/// order is the patient id, health and criticality vary with it.
#[cfg(test)]
fn test_attributes(patient: PatientId) -> PublicAttributes {
    PublicAttributes {
        arrival: patient,
        health: if patient.is_multiple_of(3) {
            Health::Critical
        } else {
            Health::Sick
        },
        criticality: 1.0 + (patient % 2) as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::BidKind;

    fn answer(step: u32, round: u32, patient: PatientId) -> Answer {
        Answer {
            step,
            round,
            patient,
            bids: vec![Bid {
                patient,
                resource: 0,
                amount: 1.0,
            }],
            more: false,
            attributes: None,
        }
    }

    #[test]
    fn a_round_takes_the_first_answer_of_each_expected_patient() {
        let mut book = RoundBook::open(5, 1, [0, 1].into_iter().collect());
        assert_eq!(book.offer(answer(5, 0, 0)), Offer::Late);
        assert_eq!(book.offer(answer(4, 3, 0)), Offer::Late);
        assert_eq!(book.offer(answer(5, 2, 0)), Offer::Early);
        assert_eq!(book.offer(answer(5, 1, 2)), Offer::NotExpected);
        assert_eq!(book.offer(answer(5, 1, 1)), Offer::Accepted);
        assert_eq!(book.offer(answer(5, 1, 1)), Offer::Duplicate);
        assert!(!book.is_complete());
        book.give_up(0);
        assert!(book.is_complete());
        assert_eq!(book.into_answers(), vec![answer(5, 1, 1)]);
    }

    #[test]
    fn answers_must_fit_their_round() {
        let iterative = Ask::Iterative(BidKind::Regret);
        let ok = answer(0, 0, 1);
        assert_eq!(validate_answer(&ok, 1, iterative, 2, &[0, 1]), Ok(()));
        let mut two = ok.clone();
        two.bids.push(Bid {
            patient: 1,
            resource: 1,
            amount: 2.0,
        });
        let mut same = ok.clone();
        same.bids.push(ok.bids[0]);
        let mut unknown = ok.clone();
        unknown.bids[0].resource = 7;
        let mut liar = ok.clone();
        liar.attributes = Some(PublicAttributes {
            arrival: 0,
            health: Health::Critical,
            criticality: 2.0,
        });
        let cases: Vec<(&Answer, PatientId, Ask, &[ResourceId], &str)> = vec![
            (&ok, 2, iterative, &[0, 1], "patient 2's key"),
            (&ok, 1, iterative, &[1], "taken"),
            (&two, 1, iterative, &[0, 1], "at most one"),
            (
                &same,
                1,
                Ask::Single(BidKind::Regret),
                &[0, 1],
                "same resource",
            ),
            (&unknown, 1, iterative, &[0, 1], "only 2 resources"),
            (&ok, 1, Ask::Attributes, &[0, 1], "no public attributes"),
            (&liar, 1, Ask::Attributes, &[0, 1], "claims arrival 0"),
        ];
        for (a, key, ask, free, word) in cases {
            let err = validate_answer(a, key, ask, 2, free).expect_err(word);
            assert!(err.contains(word), "{err}");
        }
        assert_eq!(
            validate_answer(&two, 1, Ask::Single(BidKind::Value), 2, &[0, 1]),
            Ok(())
        );
    }

    use proptest::prelude::*;

    /// Runs a step to its allocation with every patient answering honestly
    /// from `held[p]`; returns the grants and the number of rounds.
    fn run_honest(
        mechanism: Mechanism,
        m: usize,
        held: &[Vec<Bid>],
        depart_after_round0: Option<PatientId>,
    ) -> (Vec<Grant>, u32) {
        let (grants, rounds, _) = run_honest_market(mechanism, m, held, depart_after_round0);
        (grants, rounds)
    }

    /// [`run_honest`], and the step's market statistics.
    fn run_honest_market(
        mechanism: Mechanism,
        m: usize,
        held: &[Vec<Bid>],
        depart_after_round0: Option<PatientId>,
    ) -> (Vec<Grant>, u32, MarketStep) {
        let n = held.len();
        let mut machine = StepMachine::new(mechanism, n, m);
        let mut announce = machine.start(7, (0..n as PatientId).collect());
        loop {
            for p in machine.waiting() {
                let a = honest_answer(p, &held[p as usize], &announce);
                assert_eq!(machine.offer(p, a), Ok(Offer::Accepted));
            }
            assert!(machine.is_complete());
            if announce.round == 0 {
                if let Some(p) = depart_after_round0 {
                    machine.depart(p);
                }
            }
            match machine.advance().expect("allocates") {
                Next::Round(next) => {
                    assert_eq!(next.round, announce.round + 1);
                    announce = next;
                }
                Next::Allocate(al) => {
                    assert_eq!(al.step, 7);
                    assert!(!machine.is_open());
                    return (al.grants, machine.round() + 1, machine.market().clone());
                }
            }
        }
    }

    fn bid(patient: PatientId, resource: ResourceId, amount: f64) -> Bid {
        Bid {
            patient,
            resource,
            amount,
        }
    }

    #[test]
    fn a_loser_with_more_bids_is_asked_again_on_what_is_left() {
        // Patient 0 wins resource 0 against patient 1; patient 1 also holds
        // a bid on resource 1, so a second round asks only it.
        let held = [
            vec![bid(0, 0, 5.0)],
            vec![bid(1, 0, 3.0), bid(1, 1, 1.0)],
            vec![],
        ];
        let mut machine = StepMachine::new(Mechanism::RegretIterative, 3, 2);
        let a0 = machine.start(0, [0, 1, 2].into_iter().collect());
        assert_eq!(a0.free, vec![0, 1]);
        // A patient back in time hears the open round as it was announced.
        assert_eq!(machine.announcement().as_ref(), Some(&a0));
        assert!(machine.waits_for(2));
        for p in 0..3 {
            let a = honest_answer(p, &held[p as usize], &a0);
            machine.offer(p, a).expect("a valid answer");
        }
        let Next::Round(a1) = machine.advance().expect("allocates") else {
            panic!("a second round")
        };
        assert_eq!(a1.free, vec![1]);
        assert_eq!(
            a1.granted,
            vec![Grant {
                patient: 0,
                resource: 0
            }]
        );
        assert_eq!(machine.waiting(), vec![1]);
        assert_eq!(machine.announcement().as_ref(), Some(&a1));
        assert!(machine.waits_for(1) && !machine.waits_for(0));
        // An answer to round 0 now is late; one to round 1 is taken.
        let stale = honest_answer(1, &held[1], &a0);
        assert_eq!(machine.offer(1, stale), Ok(Offer::Late));
        machine
            .offer(1, honest_answer(1, &held[1], &a1))
            .expect("a valid answer");
        let Next::Allocate(al) = machine.advance().expect("allocates") else {
            panic!("the allocation")
        };
        assert_eq!(
            al.grants,
            vec![
                Grant {
                    patient: 0,
                    resource: 0
                },
                Grant {
                    patient: 1,
                    resource: 1
                }
            ]
        );
        // After the allocation every answer is late, and no round is
        // announced again.
        assert_eq!(
            machine.offer(1, honest_answer(1, &held[1], &a1)),
            Ok(Offer::Late)
        );
        assert_eq!(machine.announcement(), None);
        assert!(!machine.waits_for(1));
    }

    #[test]
    fn a_departed_patient_is_not_waited_for_and_keeps_nothing() {
        let held = vec![vec![bid(0, 0, 5.0)], vec![bid(1, 1, 1.0)]];
        let (grants, rounds) = run_honest(Mechanism::RegretIterative, 2, &held, Some(0));
        assert_eq!(
            grants,
            vec![Grant {
                patient: 1,
                resource: 1
            }]
        );
        assert_eq!(rounds, 1);
        // Departing mid-round completes the round for the others.
        let mut machine = StepMachine::new(Mechanism::Fcfs, 2, 2);
        machine.start(3, [0, 1].into_iter().collect());
        assert!(!machine.is_complete());
        machine.depart(1);
        assert_eq!(machine.waiting(), vec![0]);
        machine.give_up(0);
        assert!(machine.is_complete());
        assert_eq!(
            machine.advance().expect("allocates"),
            Next::Allocate(Allocation {
                step: 3,
                grants: vec![]
            })
        );
        // A withdrawal lasts the step: who takes part in the next one is
        // the caller's (the service's roster) to say.
        machine.start(4, [0, 1].into_iter().collect());
        assert_eq!(machine.waiting(), vec![0, 1]);
        machine.start(5, [0].into_iter().collect());
        assert_eq!(machine.waiting(), vec![0]);
    }

    /// An attributes round takes one eligible resource per patient on
    /// the paper's ward (docs/model.md §5.4) and up to the pathway length on a ward that declares
    /// it (`declaring`); a resource with no free copy is not announced.
    #[test]
    fn declarations_and_free_copies_bound_what_a_round_takes() {
        let two = |p: PatientId| Answer {
            step: 1,
            round: 0,
            patient: p,
            bids: vec![bid(p, 0, 0.0), bid(p, 2, 0.0)],
            more: false,
            attributes: Some(test_attributes(p)),
        };
        let mut spec = StepMachine::new(Mechanism::Fcfs, 2, 3);
        spec.start(1, [0, 1].into_iter().collect());
        let err = spec.offer(0, two(0)).expect_err("two declarations");
        assert!(
            err.contains("2 eligible resources declared, at most one"),
            "{err}"
        );
        let mut ward = StepMachine::new(Mechanism::Fcfs, 2, 3).declaring(2);
        let a = ward.start_with(1, [0, 1].into_iter().collect(), &[2, 0, 1]);
        assert_eq!(a.free, vec![0, 2]);
        assert_eq!(ward.offer(0, two(0)), Ok(Offer::Accepted));
        assert_eq!(ward.offer(1, two(1)), Ok(Offer::Accepted));
        // fcfs: resource 0's two copies go to both, so resource 2 goes to
        // nobody else (each patient gets at most one resource).
        let Next::Allocate(al) = ward.advance().expect("allocates") else {
            panic!("one round")
        };
        assert_eq!(
            al.grants,
            vec![
                Grant {
                    patient: 0,
                    resource: 0
                },
                Grant {
                    patient: 1,
                    resource: 0
                }
            ]
        );
        let mut iterative = StepMachine::new(Mechanism::RegretIterative, 1, 3);
        let a = iterative.start_with(1, [0].into_iter().collect(), &[0, 1, 1]);
        let mut taken = honest_answer(0, &[], &a);
        taken.bids = vec![bid(0, 0, 1.0)];
        let err = iterative.offer(0, taken).expect_err("no copy left");
        assert!(err.contains("resource 0, which is taken"), "{err}");
    }

    #[test]
    fn a_malformed_answer_is_refused_and_a_stale_one_is_late() {
        let mut machine = StepMachine::new(Mechanism::RegretIterative, 2, 2);
        let a = machine.start(2, [0, 1].into_iter().collect());
        let mut two = honest_answer(0, &[], &a);
        two.bids = vec![bid(0, 0, 1.0), bid(0, 1, 1.0)];
        assert!(machine
            .offer(0, two.clone())
            .expect_err("two bids")
            .contains("at most one"));
        two.step = 1;
        assert_eq!(machine.offer(0, two), Ok(Offer::Late));
        assert_eq!(machine.waiting(), vec![0, 1]);
    }

    fn held_bids(n: usize, m: usize, single: bool) -> impl Strategy<Value = Vec<Vec<Bid>>> {
        let one = proptest::collection::vec((0..m as u32, -3i32..6), 0..=m.min(3));
        proptest::collection::vec(one, n).prop_map(move |rows| {
            rows.into_iter()
                .enumerate()
                .map(|(p, row)| {
                    let mut seen = BTreeSet::new();
                    let mut bids: Vec<Bid> = row
                        .into_iter()
                        .filter(|(r, _)| seen.insert(*r))
                        .map(|(r, a)| bid(p as PatientId, r, a as f64 * 0.5))
                        .collect();
                    if single {
                        bids.truncate(1);
                    }
                    bids
                })
                .collect()
        })
    }

    proptest! {
        /// The rounds over the wire give exactly `Allocator::allocate`'s
        /// grants, for every mechanism.
        #[test]
        fn the_rounds_allocate_as_the_core_does(
            (m, held) in (1usize..5).prop_flat_map(|m| (Just(m), held_bids(6, m, false)))
        ) {
            for mechanism in Mechanism::ALL {
                let (grants, rounds) = run_honest(mechanism, m, &held, None);
                // The heuristics' agents declare one eligible resource.
                let all: Vec<Bid> = if mechanism.uses_attributes() {
                    held.iter().filter_map(|b| b.first().copied()).collect()
                } else {
                    held.iter().flatten().copied().collect()
                };
                let attributes: Vec<PublicAttributes> =
                    (0..held.len() as u32).map(test_attributes).collect();
                let expected = Allocator::new()
                    .allocate(mechanism, held.len(), m, &all, &attributes)
                    .expect("valid bids")
                    .to_vec();
                prop_assert_eq!(grants, expected);
                if !matches!(mechanism, Mechanism::RegretIterative | Mechanism::ValueIterative) {
                    prop_assert_eq!(rounds, 1);
                }
            }
        }

        /// With copies (a resource with `copies[r]` free copies this step)
        /// and several eligible resources declared per patient (a partial
        /// order), the rounds over the wire still give exactly
        /// `Allocator::allocate_with`'s grants, for every mechanism.
        #[test]
        fn the_rounds_allocate_with_copies_as_the_core_does(
            (copies, held) in (1usize..5).prop_flat_map(|m| (
                proptest::collection::vec(0u32..3, m),
                held_bids(6, m, false),
            ))
        ) {
            let m = copies.len();
            for mechanism in Mechanism::ALL {
                let mut machine = StepMachine::new(mechanism, held.len(), m).declaring(3);
                let mut announce =
                    machine.start_with(2, (0..held.len() as PatientId).collect(), &copies);
                prop_assert!(announce.free.iter().all(|&r| copies[r as usize] > 0));
                let grants = loop {
                    for p in machine.waiting() {
                        let held = &held[p as usize];
                        let a = match announce.ask {
                            Ask::Attributes => agent::answer::answer_round(
                                p, held, Some(test_attributes(p)), &announce,
                            ),
                            _ => agent::answer::answer_round(p, held, None, &announce),
                        };
                        prop_assert_eq!(machine.offer(p, a), Ok(Offer::Accepted));
                    }
                    match machine.advance().expect("allocates") {
                        Next::Round(next) => announce = next,
                        Next::Allocate(al) => break al.grants,
                    }
                };
                let all: Vec<Bid> = held.iter().flatten().copied().collect();
                let attributes: Vec<PublicAttributes> =
                    (0..held.len() as u32).map(test_attributes).collect();
                let expected = Allocator::new()
                    .allocate_with(mechanism, held.len(), &copies, &all, &attributes)
                    .expect("valid bids")
                    .to_vec();
                prop_assert_eq!(grants, expected, "{}", mechanism);
            }
        }

        /// With one bid per patient (linear pathways) a step is one round.
        #[test]
        fn one_bid_each_is_one_round(held in held_bids(8, 3, true)) {
            let (_, rounds) = run_honest(Mechanism::RegretIterative, 3, &held, None);
            prop_assert_eq!(rounds, 1);
        }

        /// With one bid per patient (linear pathways), the step's market
        /// statistics over the wire are the simulator's: those of every
        /// bid the agents hold and the grants, for every mechanism.
        #[test]
        fn the_rounds_market_is_the_simulators(
            (m, held) in (1usize..5).prop_flat_map(|m| (Just(m), held_bids(7, m, true)))
        ) {
            for mechanism in Mechanism::ALL {
                let (grants, _, market) = run_honest_market(mechanism, m, &held, None);
                let all: Vec<Bid> = held.iter().flatten().copied().collect();
                let expected =
                    MarketStep::of_step(m as u32, &all, &grants, !mechanism.uses_attributes());
                prop_assert_eq!(market, expected);
            }
        }
    }
}
