//! The auctioneer's process: it registers the agents, waits for their
//! liveliness tokens, runs each step's rounds with the core's mechanisms
//! (`IterativeAuction::resolve_round` for the iterative auctions,
//! `Allocator::allocate` for the others), publishes each step's allocation,
//! appends it to a JSON-lines log and answers `aucmdp/<run>/status`.
//!
//! A round waits for an answer from every agent it expects, until the
//! round's deadline: an agent still silent then is taken as resigned for the
//! round, and an agent whose liveliness token goes away is out for good.
//!
//! The bookkeeping is pure and tested without zenoh: [`Registry`] and the
//! rounds ([`StepMachine`], `RoundBook`, `validate_answer`) live in the
//! crate's pure modules. Here, by job:
//!
//! - this file: the configuration, the errors, [`run`] (which declares
//!   every subscriber) and the main task's state, [`RunState`];
//! - [`registration`]: the registration queryable;
//! - [`open_step`]: the step under way, shared with the bid callback;
//! - [`steps`]: the main task's loop: join, rounds, reports, linger;
//! - [`log`]: the JSON-lines log;
//! - [`status`]: the status document and its queryable.

mod log;
mod open_step;
mod registration;
mod status;
mod steps;

use crate::registry::Registry;
use crate::rounds::StepMachine;
use crate::Mechanism;
use log::Log;
use net::{decode_sample, publisher, put, Drops};
use open_step::OpenStep;
use protocol::keys::{Family, Keys};
use protocol::ward::Ward;
use protocol::wire::{Finish, Message, Report, Status};
use protocol::{Grant, PatientId};
use serde_json::json;
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::sync::atomic::AtomicU32;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use zenoh::sample::SampleKind;
use zenoh::Session;

/// What the auctioneer needs to know before it starts.
#[derive(Clone, Debug)]
pub struct AuctioneerConfig {
    /// The run's public facts; agents whose card names another ward are
    /// refused.
    pub ward: Ward,
    /// The ward's mechanism, resolved.
    pub mechanism: Mechanism,
    /// How long to wait for every agent to join.
    pub join_timeout: Duration,
    /// How long a round waits for its answers.
    pub round_timeout: Duration,
    /// How long a step waits for its reports.
    pub report_timeout: Duration,
    /// How long to wait, after the run, for the agents to leave.
    pub linger: Duration,
    /// A pause between steps, so that a person (or a test) can watch.
    pub pace: Duration,
    /// Wait for the statistics collector's token before starting.
    pub wait_collector: bool,
    /// The JSON-lines log to append every allocation to.
    pub log: Option<PathBuf>,
}

/// How the run went.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    pub steps: u32,
    /// Every grant, as `(step, grant)`, in step then patient order.
    pub allocations: Vec<(u32, Grant)>,
    /// Patients whose token went away during the run, with the step.
    pub departed: Vec<(PatientId, u32)>,
    pub dropped: u64,
    pub ignored: u64,
}

/// Why the auctioneer could not run.
#[derive(Debug, thiserror::Error)]
pub enum AuctioneerError {
    #[error("join timeout: after {seconds} s, {missing} of {expected} agents had not joined (patients {patients:?}){collector}")]
    JoinTimeout {
        seconds: u64,
        missing: usize,
        expected: u32,
        patients: Vec<PatientId>,
        collector: &'static str,
    },
    #[error("writing the log {path}: {message}")]
    Log { path: PathBuf, message: String },
    #[error("step {step}: {message}")]
    Mechanism { step: u32, message: String },
    #[error("{0:#}")]
    Zenoh(anyhow::Error),
}

impl From<anyhow::Error> for AuctioneerError {
    fn from(e: anyhow::Error) -> AuctioneerError {
        AuctioneerError::Zenoh(e)
    }
}

/// What the subscribers pass to the main loop, in arrival order.
#[derive(Debug)]
pub(super) enum Inbound {
    /// The step's allocation is published; its outcome is in the open.
    StepDone,
    /// Publishing from the bid subscriber's callback failed.
    Failed(AuctioneerError),
    Report(PatientId, Report),
    Joined(PatientId),
    Left(PatientId),
    CollectorJoined,
}

/// Where each patient stands.
#[derive(Debug)]
pub(super) struct Roster {
    joined: Vec<bool>,
    departed: Vec<bool>,
    discharged: Vec<bool>,
    collector: bool,
}

impl Roster {
    fn new(n: usize) -> Roster {
        Roster {
            joined: vec![false; n],
            departed: vec![false; n],
            discharged: vec![false; n],
            collector: false,
        }
    }

    fn is_active(&self, p: usize) -> bool {
        self.joined[p] && !self.departed[p] && !self.discharged[p]
    }

    fn active(&self) -> BTreeSet<PatientId> {
        (0..self.joined.len())
            .filter(|&p| self.is_active(p))
            .map(|p| p as PatientId)
            .collect()
    }

    fn present(&self) -> usize {
        (0..self.joined.len())
            .filter(|&p| self.joined[p] && !self.departed[p])
            .count()
    }
}

pub(super) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The running auctioneer's state.
pub(super) struct RunState<'a> {
    config: &'a AuctioneerConfig,
    keys: Keys,
    n: usize,
    rx: mpsc::UnboundedReceiver<Inbound>,
    open: Arc<Mutex<OpenStep>>,
    roster: Roster,
    drops: Arc<Drops>,
    status: Arc<Mutex<Status>>,
    log: Log,
    departed: Vec<(PatientId, u32)>,
    step: u32,
    /// Reports of the step being allocated that came before the main task
    /// learnt that its allocation was out (at most one per patient).
    early_reports: Vec<(PatientId, Report)>,
    /// The round under way (shared with the open and the status queryable).
    round: Arc<AtomicU32>,
}

/// Runs the auctioneer until the run ends.
pub async fn run(
    session: &Session,
    config: &AuctioneerConfig,
) -> Result<RunSummary, AuctioneerError> {
    let keys = Keys::new(&config.ward.run);
    let n = config.ward.patients as usize;
    let m = config.ward.resources as usize;
    let drops = Arc::new(Drops::default());
    // The log first: an auctioneer that cannot write it must fail before
    // any agent registers with it.
    let mut log = Log::open(config.log.clone())?;
    let registry = Arc::new(Mutex::new(Registry::new(config.ward.check())));
    let status = Arc::new(Mutex::new(Status {
        run: config.ward.run.to_string(),
        mechanism: config.mechanism.name().to_string(),
        phase: "joining".to_string(),
        ..Status::default()
    }));
    let (tx, rx) = mpsc::unbounded_channel::<Inbound>();

    let round = Arc::new(AtomicU32::new(0));
    // Publishers first: the open publishes from the bid callback.
    let announce_pub = Arc::new(publisher(session, keys.announce()).await?);
    let alloc_pub = Arc::new(publisher(session, keys.alloc()).await?);
    let open = Arc::new(Mutex::new(OpenStep {
        machine: StepMachine::new(config.mechanism, n, m),
        announce_pub: announce_pub.clone(),
        alloc_pub,
        tx: tx.clone(),
        started: Instant::now(),
        round_opened: Instant::now(),
        first_answer: None,
        last_answer: None,
        outcome: None,
        round: round.clone(),
    }));
    let (d, k, g) = (drops.clone(), keys.clone(), open.clone());
    let _bids = session
        .declare_subscriber(keys.bids())
        .callback(move |sample| {
            let key = sample.key_expr().as_str();
            let Some(patient) = k.patient_of(Family::Bid, key) else {
                d.reject(key, "not a patient's bid key");
                return;
            };
            match decode_sample(&sample) {
                Ok(Message::Answer(a)) => lock(&g).offer(key, patient, a, &d),
                Ok(other) => d.reject(key, format!("an unexpected {} message", other.name())),
                Err(e) => d.reject(key, e),
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys.bids()))?;
    let (t, d, k) = (tx.clone(), drops.clone(), keys.clone());
    let _reports = session
        .declare_subscriber(keys.reports())
        .callback(move |sample| {
            let key = sample.key_expr().as_str();
            let Some(patient) = k.patient_of(Family::Report, key) else {
                d.reject(key, "not a patient's report key");
                return;
            };
            match decode_sample(&sample) {
                Ok(Message::Report(r)) => {
                    let _ = t.send(Inbound::Report(patient, r));
                }
                Ok(other) => d.reject(key, format!("an unexpected {} message", other.name())),
                Err(e) => d.reject(key, e),
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys.reports()))?;
    let (t, d, k) = (tx.clone(), drops.clone(), keys.clone());
    let _tokens = session
        .liveliness()
        .declare_subscriber(keys.agent_tokens())
        .history(true)
        .callback(move |sample| {
            let key = sample.key_expr().as_str();
            let Some(patient) = k.patient_of(Family::AgentToken, key) else {
                d.reject(key, "not a patient's token key");
                return;
            };
            let _ = t.send(match sample.kind() {
                SampleKind::Put => Inbound::Joined(patient),
                SampleKind::Delete => Inbound::Left(patient),
            });
        })
        .await
        .map_err(|e| anyhow::anyhow!("watching {}: {e}", keys.agent_tokens()))?;
    let t = tx.clone();
    let _collector = session
        .liveliness()
        .declare_subscriber(keys.collector_token())
        .history(true)
        .callback(move |sample| {
            if sample.kind() == SampleKind::Put {
                let _ = t.send(Inbound::CollectorJoined);
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("watching {}: {e}", keys.collector_token()))?;
    drop(tx);

    let _status = status::declare(session, &keys, &status, &drops, &round).await?;
    let _register = registration::declare(session, &keys, &registry, &drops).await?;
    let _token = session
        .liveliness()
        .declare_token(keys.auctioneer_token())
        .await
        .map_err(|e| anyhow::anyhow!("declaring {}: {e}", keys.auctioneer_token()))?;

    log.line(json!({
        "event": "start",
        "run": config.ward.run.as_str(),
        "mechanism": config.mechanism.name(),
        "patients": n,
        "resources": m,
        "horizon": config.ward.horizon,
        "pathway_length": config.ward.pathway_length,
        "ward": config.ward.digest,
    }))?;
    log.flush()?;
    let mut auction = RunState {
        config,
        keys,
        n,
        rx,
        open,
        roster: Roster::new(n),
        drops,
        status,
        log,
        departed: Vec::new(),
        step: 0,
        early_reports: Vec::new(),
        round,
    };
    auction.join(&registry).await?;
    lock(&registry).close();
    let summary = auction.run_steps().await?;
    put(
        &announce_pub,
        &Message::Finish(Finish {
            steps: summary.steps,
        }),
    )
    .await?;
    auction.linger().await;
    Ok(summary)
}
