//! The step under way, shared by the main task and the bid subscriber's
//! callback: the round machine, the publishers it answers through, and the
//! step's timings.

use super::{AuctioneerError, Inbound};
use crate::rounds::{Next, Offer, StepMachine};
use net::{put_now, Drops};
use protocol::wire::{Answer, Message};
use protocol::{Grant, PatientId};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::mpsc;

/// The step under way, shared by the main task and the bid subscriber's
/// callback. Answers are offered to the [`StepMachine`] as they arrive, on
/// zenoh's receiving thread, and the answer that completes a round also
/// publishes what comes next (the next round's announcement or the step's
/// allocation) from that thread, with no hop to the main task: on a loaded
/// machine a thread wake-up is a good part of a round's latency. The main
/// task drives the same machine at a round's deadline and when a patient
/// leaves.
pub(super) struct OpenStep {
    pub(super) machine: StepMachine,
    pub(super) announce_pub: Arc<zenoh::pubsub::Publisher<'static>>,
    pub(super) alloc_pub: Arc<zenoh::pubsub::Publisher<'static>>,
    /// Tells the main task the step's allocation is out (or failed).
    pub(super) tx: mpsc::UnboundedSender<Inbound>,
    /// When the step opened (just before its first announcement).
    pub(super) started: Instant,
    /// When the round being collected opened.
    pub(super) round_opened: Instant,
    /// The step's first round: when its first and last accepted answer
    /// came.
    pub(super) first_answer: Option<Instant>,
    pub(super) last_answer: Option<Instant>,
    /// The step's outcome, once its allocation is published.
    pub(super) outcome: Option<StepOutcome>,
    /// The round under way, for the status queryable, which must not take
    /// the open's lock (a put under that lock can wait on a congested link).
    pub(super) round: Arc<AtomicU32>,
}

/// A step whose allocation has been published.
#[derive(Debug)]
pub(super) struct StepOutcome {
    pub(super) grants: Vec<Grant>,
    pub(super) rounds: u32,
    /// From the step's opening to its allocation's publication.
    pub(super) micros: u64,
    pub(super) first_answer_micros: u64,
    pub(super) last_answer_micros: u64,
}

impl OpenStep {
    /// Offers one answer that came on `key`, counting what is left out;
    /// publishes what comes next if it completes the round.
    pub(super) fn offer(
        &mut self,
        key: &str,
        key_patient: PatientId,
        answer: Answer,
        drops: &Drops,
    ) {
        if !self.machine.is_open() {
            drops.ignore(key, "an answer while no round is open");
            return;
        }
        match self.machine.offer(key_patient, answer) {
            Err(why) => drops.reject(key, why),
            Ok(Offer::Accepted) => {
                if self.machine.round() == 0 {
                    let now = Instant::now();
                    self.first_answer.get_or_insert(now);
                    self.last_answer = Some(now);
                }
                if self.machine.is_complete() {
                    if let Err(e) = self.advance() {
                        let _ = self.tx.send(Inbound::Failed(e));
                    }
                }
            }
            Ok(Offer::Duplicate) => drops.ignore(key, "a duplicate answer"),
            Ok(Offer::Late) => drops.ignore(key, "an answer to an earlier round"),
            Ok(Offer::Early) => drops.ignore(key, "an answer to a round not announced"),
            Ok(Offer::NotExpected) => {
                drops.ignore(key, "an answer from a patient the round does not wait for")
            }
        }
    }

    /// Resolves the complete round and publishes what comes next. Called
    /// with the open locked, so that no answer to the next round can be
    /// offered before that round is open.
    pub(super) fn advance(&mut self) -> Result<(), AuctioneerError> {
        let step = self.machine.step();
        let next = self
            .machine
            .advance()
            .map_err(|e| AuctioneerError::Mechanism {
                step,
                message: e.to_string(),
            })?;
        match next {
            Next::Round(announce) => {
                self.round_opened = Instant::now();
                self.round.store(announce.round, Ordering::Relaxed);
                put_now(&self.announce_pub, &Message::Announce(announce))?;
            }
            Next::Allocate(allocation) => {
                let grants = allocation.grants.clone();
                put_now(&self.alloc_pub, &Message::Allocation(allocation))?;
                let micros = |at: Option<Instant>| {
                    at.map_or(0, |at| at.duration_since(self.started).as_micros() as u64)
                };
                self.outcome = Some(StepOutcome {
                    grants,
                    rounds: self.machine.round() + 1,
                    micros: self.started.elapsed().as_micros() as u64,
                    first_answer_micros: micros(self.first_answer),
                    last_answer_micros: micros(self.last_answer),
                });
                let _ = self.tx.send(Inbound::StepDone);
            }
        }
        Ok(())
    }
}
