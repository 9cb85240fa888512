//! The step under way, shared by the main task and the bid subscriber's
//! callback: the round machine, the publishers it answers through, the
//! write-ahead log every allocation is synced to before it goes out, the
//! ledger registrations are answered from, and the step's timings.

use super::error::{lock, AuctioneerError};
use super::inbound::Inbound;
use super::log::Log;
use crate::journal::{Record, StepRecord};
use crate::rounds::{Next, Offer, StepMachine};
use net::{put_now, Drops};
use protocol::market::{MarketStep, MarketTotals};
use protocol::prices::Prices;
use protocol::wire::{Answer, History, Market, Message};
use protocol::{Grant, PatientId};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::sync::mpsc;

/// What the log holds, for the registration queryable: how many steps,
/// and each patient's granted steps. Updated after a step is synced to the
/// log and before it is published.
#[derive(Debug, Default)]
pub(super) struct Ledger {
    logged: u32,
    /// Per patient, its grants `(step, resource)` in step order.
    granted: Vec<Vec<(u32, protocol::ResourceId)>>,
    /// The market totals of the logged steps.
    market: MarketTotals,
    /// The last solve of the prices logged.
    prices: Option<Prices>,
}

impl Ledger {
    pub(super) fn new(n: usize, m: usize) -> Ledger {
        Ledger {
            logged: 0,
            granted: vec![Vec::new(); n],
            market: MarketTotals::new(m as u32),
            prices: None,
        }
    }

    /// A solve of the prices is logged.
    pub(super) fn log_prices(&mut self, prices: Prices) {
        self.prices = Some(prices);
    }

    /// Step `step` is logged: its grants and its market statistics.
    pub(super) fn log_step(
        &mut self,
        step: u32,
        grants: impl Iterator<Item = Grant>,
        market: &MarketStep,
    ) {
        for g in grants {
            if let Some(steps) = self.granted.get_mut(g.patient as usize) {
                steps.push((step, g.resource));
            }
        }
        self.logged = self.logged.max(step + 1);
        self.market.add(market);
    }

    /// The market totals of the logged steps.
    pub(super) fn market(&self) -> &MarketTotals {
        &self.market
    }

    /// Steps `0..logged()` are in the log.
    pub(super) fn logged(&self) -> u32 {
        self.logged
    }

    pub(super) fn history(&self, patient: PatientId) -> History {
        let steps = self
            .granted
            .get(patient as usize)
            .cloned()
            .unwrap_or_default();
        History::new(self.logged, steps)
            .with_market(self.market.clone())
            .with_prices(self.prices.clone())
    }
}

/// Who took part in the step under way, as its log record says it.
#[derive(Debug, Default)]
pub(super) struct Participation {
    pub(super) active: Vec<PatientId>,
    pub(super) silent: Vec<[u32; 2]>,
    pub(super) withdrawn: Vec<[u32; 3]>,
}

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
    /// The public market statistics, published after each step's record
    /// is synced and before its allocation.
    pub(super) market_pub: Arc<zenoh::pubsub::Publisher<'static>>,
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
    /// The write-ahead log: every record of the run goes through here.
    pub(super) log: Log,
    pub(super) ledger: Arc<Mutex<Ledger>>,
    pub(super) participation: Participation,
    /// Patients of the step under way whose token went and who may still
    /// come back in time (their allowance, kept by the main task): the
    /// step is not allocated while one of them is away, so that a blip
    /// costs nobody the step.
    pub(super) away: BTreeSet<PatientId>,
    /// Patients of the open round that came back and heard it again, with
    /// when: each has a round deadline from then to answer.
    pub(super) heard_again: BTreeMap<PatientId, Instant>,
}

/// A step whose allocation has been logged and published.
#[derive(Debug)]
pub(super) struct StepOutcome {
    pub(super) grants: Vec<Grant>,
}

impl OpenStep {
    /// `patient` is withdrawn from the step under way (its token went and
    /// it did not come back in time); returns the round, and resolves the
    /// round if it waited only for it.
    pub(super) fn withdraw(&mut self, patient: PatientId) -> Result<u32, AuctioneerError> {
        let round = self.machine.round();
        self.away.remove(&patient);
        if self.machine.is_open() {
            let answered = self.machine.has_answered(patient);
            self.machine.depart(patient);
            self.participation
                .withdrawn
                .push([patient, round, u32::from(answered)]);
            self.advance_if_complete()?;
        }
        Ok(round)
    }

    /// `patient`'s token went: if it takes part in the step under way,
    /// the step waits for it (the main task withdraws it when its
    /// allowance ends).
    pub(super) fn went(&mut self, patient: PatientId) {
        let withdrawn = self.participation.withdrawn.iter().any(|w| w[0] == patient);
        if self.machine.is_open()
            && !withdrawn
            && self.participation.active.binary_search(&patient).is_ok()
        {
            self.away.insert(patient);
        }
    }

    /// `patient` is back (registered again, its token there): if the step
    /// under way waited for it, it hears the open round again (the first
    /// copy may have gone out while its link was down), and the round
    /// resolves if it waited only for its return.
    pub(super) fn came_back(&mut self, patient: PatientId) -> Result<(), AuctioneerError> {
        if !self.away.remove(&patient) {
            return Ok(());
        }
        if self.machine.waits_for(patient) {
            if let Some(announce) = self.machine.announcement() {
                self.heard_again.insert(patient, Instant::now());
                put_now(&self.announce_pub, &Message::Announce(announce))?;
            }
        }
        self.advance_if_complete()
    }

    /// Resolves the open round once nothing is left to wait for: every
    /// answer in, and nobody of the step away.
    pub(super) fn advance_if_complete(&mut self) -> Result<(), AuctioneerError> {
        if self.machine.is_complete() && self.away.is_empty() {
            self.advance()?;
        }
        Ok(())
    }

    /// Opens step `t` for `active`, with `free[r]` free copies of each
    /// resource, of whom `away` are away but may come back in time:
    /// returns its first announcement.
    pub(super) fn open(
        &mut self,
        t: u32,
        active: BTreeSet<PatientId>,
        away: BTreeSet<PatientId>,
        free: &[u32],
    ) -> protocol::wire::Announce {
        self.participation = Participation {
            active: active.iter().copied().collect(),
            ..Participation::default()
        };
        self.away = away;
        self.heard_again.clear();
        let announce = self.machine.start_with(t, active, free);
        let now = Instant::now();
        self.started = now;
        self.round_opened = now;
        self.first_answer = None;
        self.last_answer = None;
        self.outcome = None;
        self.round.store(0, Ordering::Relaxed);
        announce
    }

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
                if let Err(e) = self.advance_if_complete() {
                    let _ = self.tx.send(Inbound::Failed(e));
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
                self.heard_again.clear();
                self.round.store(announce.round, Ordering::Relaxed);
                put_now(&self.announce_pub, &Message::Announce(announce))?;
            }
            Next::Allocate(allocation) => {
                let micros = |at: Option<Instant>| {
                    at.map_or(0, |at| at.duration_since(self.started).as_micros() as u64)
                };
                let participation = std::mem::take(&mut self.participation);
                // Written ahead: synced to disk before anyone hears of it,
                // so that a restarted auctioneer never decides a step twice
                // and never forgets one an agent acted on.
                let mut record = StepRecord {
                    step,
                    rounds: self.machine.round() + 1,
                    grants: allocation
                        .grants
                        .iter()
                        .map(|g| [g.patient, g.resource])
                        .collect(),
                    active: participation.active,
                    silent: participation.silent,
                    withdrawn: participation.withdrawn,
                    micros: 0,
                    first_answer_micros: micros(self.first_answer),
                    last_answer_micros: micros(self.last_answer),
                    market: self.machine.market().clone(),
                };
                record.micros = self.started.elapsed().as_micros() as u64;
                self.log.write(&Record::Allocation(record), true)?;
                let totals = {
                    let mut ledger = lock(&self.ledger);
                    ledger.log_step(
                        step,
                        allocation.grants.iter().copied(),
                        self.machine.market(),
                    );
                    ledger.market().clone()
                };
                let grants = allocation.grants.clone();
                // The market first: a learning patient needs it before the
                // next step's announcement, which follows the allocation.
                put_now(
                    &self.market_pub,
                    &Message::Market(Market {
                        step,
                        resources: self.machine.market().clone(),
                        totals,
                    }),
                )?;
                put_now(&self.alloc_pub, &Message::Allocation(allocation))?;
                self.outcome = Some(StepOutcome { grants });
                let _ = self.tx.send(Inbound::StepDone);
            }
        }
        Ok(())
    }
}
