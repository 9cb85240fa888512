//! The auctioneer's process: it registers the agents, waits for their
//! liveliness tokens, runs each step's rounds with the core's mechanisms
//! (`IterativeAuction::resolve_round` for the iterative auctions,
//! `Allocator::allocate` for the others), publishes each step's allocation,
//! appends it to a JSON-lines log and answers `aucmdp/<run>/status`.
//!
//! A round waits for an answer from every agent it expects, until the
//! round's deadline: an agent still silent then is taken as resigned for the
//! round. An agent whose liveliness token goes away keeps its place in the
//! step under way for one round deadline (the step is not allocated while
//! it is away, and it hears the open round again when it is back); after
//! that it is absent: withdrawn from the step and resigned for the steps
//! until it comes back, and out for good only once it has been away for
//! the grace period. While this process has no router (a client), no
//! deadline runs against the patients (`outage`). With `--log`, each
//! step's allocation is synced to the log before it is published, and a
//! restarted auctioneer resumes from the log.
//!
//! The bookkeeping is pure and tested without zenoh: [`Registry`] and the
//! rounds ([`StepMachine`], `RoundBook`, `validate_answer`) live in the
//! crate's pure modules. Here, by job:
//!
//! - this file: [`run`] (which declares every subscriber) and
//!   [`check_log`];
//! - `config`: the configuration, [`AuctioneerConfig`];
//! - `error`: the errors, [`AuctioneerError`], and the lock that
//!   survives a panicked holder;
//! - `summary`: how the run went, [`RunSummary`];
//! - `inbound`: the events the subscribers pass to the main task, and the
//!   subscription to a family of the patients' keys;
//! - `roster`: where each patient stands;
//! - `state`: the main task's state, [`RunState`];
//! - [`registration`]: the registration queryable;
//! - [`open_step`]: the step under way, shared with the bid callback;
//! - [`steps`]: the main task's loop: join, rounds, reports, linger;
//! - `pricing`: a solve of the prices over the wire before a step's
//!   bids (`beliefs = "priced"`): its rounds, the demands, its record;
//! - [`outage`]: this process's own link to its router, and the patients'
//!   clock that stands still while it is down;
//! - [`log`]: the write-ahead log on disk (its records: `crate::journal`);
//! - [`status`]: the status document and its queryable.

mod config;
mod error;
mod inbound;
mod log;
mod open_step;
mod outage;
mod pricing;
mod registration;
mod roster;
mod state;
mod status;
mod steps;
mod summary;

pub use config::AuctioneerConfig;
pub use error::AuctioneerError;
pub use summary::RunSummary;

use crate::journal::{StartRecord, JOURNAL_FORMAT};
use crate::occupancy::Occupancy;
use crate::registry::Registry;
use crate::rounds::StepMachine;
use error::lock;
use inbound::{subscribe_patients, Inbound};
use log::Log;
use net::{publisher, put, Drops};
use open_step::{Ledger, OpenStep};
use outage::Outage;
use protocol::keys::{Family, Keys};
use protocol::wire::{Finish, Message, Status};
use roster::Roster;
use state::RunState;
use std::collections::BTreeSet;
use std::sync::atomic::AtomicU32;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use zenoh::sample::SampleKind;
use zenoh::Session;

/// The start record of `config`'s run.
fn start_record(config: &AuctioneerConfig) -> StartRecord {
    StartRecord {
        format: JOURNAL_FORMAT,
        run: config.ward.run.to_string(),
        mechanism: config.mechanism.name().to_string(),
        patients: config.ward.patients,
        resources: config.ward.resources,
        horizon: config.ward.horizon,
        pathway_length: config.ward.pathway_length,
        ward: config.ward.digest.clone(),
        run_steps: Some(config.ward.run_steps()).filter(|&s| s != config.ward.horizon),
        copies: config.ward.copies.clone(),
    }
}

/// Checks, before anything connects, that `config`'s log can be written
/// for this run: absent or empty (a new run), or a log of this very run
/// that has not finished (a resume). The service checks it again when it
/// opens the log.
pub fn check_log(config: &AuctioneerConfig) -> Result<(), AuctioneerError> {
    let Some(path) = &config.log else {
        return Ok(());
    };
    let refused = |message: String| AuctioneerError::LogRefused {
        path: path.clone(),
        message,
    };
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => {
            return Err(AuctioneerError::Log {
                path: path.clone(),
                message: e.to_string(),
            })
        }
    };
    log::lock(&file).map_err(refused)?;
    let text = std::fs::read(path)
        .map_err(|e| AuctioneerError::Log {
            path: path.clone(),
            message: e.to_string(),
        })
        .and_then(|bytes| {
            String::from_utf8(bytes).map_err(|e| {
                refused(format!(
                    "byte {} is not UTF-8: not a log of this system",
                    e.utf8_error().valid_up_to()
                ))
            })
        })?;
    drop(file);
    if text.is_empty() || log::is_torn_start(&text) {
        return Ok(());
    }
    log::check(&text, &start_record(config))
        .map(|_| ())
        .map_err(|message| AuctioneerError::LogRefused {
            path: path.clone(),
            message,
        })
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
    // any agent registers with it; a log of this run is resumed.
    let start = start_record(config);
    let (log, journal) = Log::open(config.log.clone(), &start)?;
    let mut ledger = Ledger::new(n, m);
    if let Some(j) = &journal {
        for s in &j.steps {
            ledger.log_step(s.step, s.grants(), &s.market);
        }
        if let Some(solve) = j.last_solve() {
            ledger.log_prices(solve.prices.clone());
        }
        tracing::info!(
            "resuming run {} from step {} (life {} of this run)",
            config.ward.run,
            j.logged(),
            j.resumes + 1
        );
    }
    let ledger = Arc::new(Mutex::new(ledger));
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
    let market_pub = Arc::new(publisher(session, keys.market()).await?);
    let prices_pub = Arc::new(publisher(session, keys.prices()).await?);
    let open = Arc::new(Mutex::new(OpenStep {
        machine: StepMachine::new(config.mechanism, n, m)
            .declaring(config.ward.pathway_length as usize),
        announce_pub: announce_pub.clone(),
        alloc_pub,
        market_pub,
        tx: tx.clone(),
        started: Instant::now(),
        round_opened: Instant::now(),
        first_answer: None,
        last_answer: None,
        outcome: None,
        round: round.clone(),
        log,
        ledger: ledger.clone(),
        participation: Default::default(),
        away: BTreeSet::new(),
        heard_again: Default::default(),
    }));
    let (d, g) = (drops.clone(), open.clone());
    let _bids = subscribe_patients(
        session,
        &keys,
        Family::Bid,
        &drops,
        move |p, key, m| match m {
            Message::Answer(a) => {
                lock(&g).offer(key, p, a, &d);
                Ok(())
            }
            other => Err(other.name()),
        },
    )
    .await?;
    let t = tx.clone();
    let _reports = subscribe_patients(
        session,
        &keys,
        Family::Report,
        &drops,
        move |p, _, m| match m {
            Message::Report(r) => {
                let _ = t.send(Inbound::Report(p, r));
                Ok(())
            }
            other => Err(other.name()),
        },
    )
    .await?;
    let t = tx.clone();
    let _demands = subscribe_patients(
        session,
        &keys,
        Family::Demand,
        &drops,
        move |p, _, m| match m {
            Message::Demand(demand) => {
                let _ = t.send(Inbound::Demand(p, demand));
                Ok(())
            }
            other => Err(other.name()),
        },
    )
    .await?;
    let (t, d, k, r) = (tx.clone(), drops.clone(), keys.clone(), registry.clone());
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
            // The registry learns of the token at once (a restarted agent
            // may register before the main task has read this event); the
            // main task applies it to the run.
            let put = sample.kind() == SampleKind::Put;
            lock(&r).set_present(patient, put);
            let _ = t.send(if put {
                Inbound::Joined(patient)
            } else {
                Inbound::Left(patient)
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

    if config.through_router {
        tokio::spawn(watch_router(session.clone(), tx.clone()));
    }
    let _status = status::declare(session, &keys, &status, &drops, &round).await?;
    let _register = registration::declare(session, &keys, &registry, &ledger, &drops, &tx).await?;
    drop(tx);
    let _token = session
        .liveliness()
        .declare_token(keys.auctioneer_token())
        .await
        .map_err(|e| anyhow::anyhow!("declaring {}: {e}", keys.auctioneer_token()))?;

    let mut auction = RunState {
        config,
        keys,
        n,
        rx,
        open,
        roster: Roster::new(n),
        registry: registry.clone(),
        drops,
        status,
        departed: Vec::new(),
        step: 0,
        first_step: 0,
        allocations: Vec::new(),
        early_reports: Vec::new(),
        round,
        occupancy: Occupancy::new(&config.ward),
        outage: Outage::new(config.grace),
        offline: Duration::ZERO,
        prices_pub,
        last_solve: None,
        result_due: None,
    };
    match &journal {
        None => auction.join().await?,
        Some(j) => {
            auction.restore(j);
            auction.rejoin().await?;
        }
    }
    let summary = auction.run_steps().await?;
    if summary.complete {
        let finish = Message::Finish(Finish {
            steps: summary.steps,
            collector: config.wait_collector || auction.roster.collector,
        });
        put(&announce_pub, &finish).await?;
        auction.linger(&announce_pub, &finish).await;
    }
    Ok(summary)
}

/// Tells the main task when this client's session loses its router and
/// when it has one again, until the main task is gone. zenoh reconnects by
/// itself; a link lost shows at once when its peer closes it (a killed
/// router), and at the lease's end when it goes silent.
async fn watch_router(session: Session, tx: mpsc::UnboundedSender<Inbound>) {
    let mut linked = true;
    loop {
        tokio::time::sleep(Duration::from_millis(50)).await;
        if tx.is_closed() {
            return;
        }
        let now = session.info().routers_zid().await.next().is_some();
        if now != linked {
            linked = now;
            let event = if now {
                Inbound::RouterBack
            } else {
                Inbound::RouterLost
            };
            if tx.send(event).is_err() {
                return;
            }
        }
    }
}
