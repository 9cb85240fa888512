//! The main task's state, [`RunState`], and how it takes up where a log
//! of this run left off. Its loop is in `steps`, its status document in
//! `status`.

use super::config::AuctioneerConfig;
use super::error::{lock, AuctioneerError};
use super::inbound::Inbound;
use super::open_step::OpenStep;
use super::outage::Outage;
use super::roster::Roster;
use crate::journal::{Journal, Record, Standing};
use crate::occupancy::Occupancy;
use crate::registry::Registry;
use net::Drops;
use protocol::keys::Keys;
use protocol::prices::Prices;
use protocol::wire::{Report, Status};
use protocol::{Grant, PatientId};
use std::sync::atomic::AtomicU32;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::mpsc;

/// The running auctioneer's state.
pub(super) struct RunState<'a> {
    pub(super) config: &'a AuctioneerConfig,
    pub(super) keys: Keys,
    pub(super) n: usize,
    pub(super) rx: mpsc::UnboundedReceiver<Inbound>,
    pub(super) open: Arc<Mutex<OpenStep>>,
    pub(super) roster: Roster,
    pub(super) registry: Arc<Mutex<Registry>>,
    pub(super) drops: Arc<Drops>,
    pub(super) status: Arc<Mutex<Status>>,
    pub(super) departed: Vec<(PatientId, u32)>,
    pub(super) step: u32,
    /// The first step this process runs (after the steps of the log it
    /// resumed).
    pub(super) first_step: u32,
    /// Every grant logged so far, as `(step, grant)`.
    pub(super) allocations: Vec<(u32, Grant)>,
    /// Reports of the step being allocated that came before the main task
    /// learnt that its allocation was out (at most one per patient).
    pub(super) early_reports: Vec<(PatientId, Report)>,
    /// The round under way (shared with the open and the status queryable).
    pub(super) round: Arc<AtomicU32>,
    /// Who is due and who is busy in a step, and the free copies, from
    /// the ward and the grants so far.
    pub(super) occupancy: Occupancy,
    /// This process's own link to its router: while it is down, the
    /// patients' clock stands still.
    pub(super) outage: Outage,
    /// How far the patients' deadlines have moved on for outages so far:
    /// a wait that began when it was `c` ends `offline - c` later.
    pub(super) offline: Duration,
    /// `beliefs = "priced"`: the publisher of the price rounds, and the
    /// last solve's prices (the next solve starts from them).
    pub(super) prices_pub: Arc<zenoh::pubsub::Publisher<'static>>,
    pub(super) last_solve: Option<Prices>,
    /// When the step's solve result goes out again, for the patients back
    /// since it went out (`pricing::result_again`).
    pub(super) result_due: Option<tokio::time::Instant>,
}

impl RunState<'_> {
    /// Takes up where a log of this run left off: its steps, who is out
    /// for good or discharged.
    pub(super) fn restore(&mut self, journal: &Journal) {
        self.step = journal.logged();
        self.first_step = journal.logged();
        self.allocations = journal.allocations();
        self.last_solve = journal.last_solve().map(|s| s.prices.clone());
        for s in &journal.steps {
            self.occupancy.grant(s.step, s.grants());
        }
        for (p, standing) in journal.standing.iter().enumerate() {
            match *standing {
                Standing::Departed { step } => {
                    self.roster.departed[p] = Some(step);
                    lock(&self.registry).depart(p as PatientId, step);
                    self.departed.push((p as PatientId, step));
                }
                Standing::Discharged { .. } => self.roster.discharged[p] = true,
                Standing::In | Standing::Absent { .. } => {}
            }
        }
        let mut s = lock(&self.status);
        s.allocations = self
            .allocations
            .iter()
            .map(|(t, g)| [*t, g.patient, g.resource])
            .collect();
    }

    /// Appends a record to the log (flushed; synced with the next step).
    pub(super) fn record(&mut self, record: Record) -> Result<(), AuctioneerError> {
        lock(&self.open).log.write(&record, false)
    }
}
