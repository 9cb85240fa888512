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
//! The bookkeeping is pure and tested without zenoh: [`Registry`] here, the
//! rounds in [`super::rounds`] ([`StepMachine`], `RoundBook`,
//! `validate_answer`).

use super::rounds::{Next, Offer, StepMachine};
use super::{decode_payload, decode_sample, publisher, put, put_now, Drops};
use auctioneer::Mechanism;
use protocol::keys::{Family, Keys, RunId};
use protocol::wire::{Answer, Finish, Message, Register, Registration, Report, RunCheck, Status};
use protocol::{Grant, PatientId};
use serde_json::json;
use std::collections::BTreeSet;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use zenoh::bytes::Encoding;
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

/// What the auctioneer needs to know before it starts.
#[derive(Clone, Debug)]
pub struct AuctioneerConfig {
    pub run: RunId,
    pub mechanism: Mechanism,
    /// The run's parameters; agents claiming another run are refused.
    pub check: RunCheck,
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

/// Which patient indices are taken, and by which agent (its nonce).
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

    /// The answer to one registration. The same nonce gets the same answer.
    pub fn register(&mut self, request: &Register) -> Registration {
        let refuse = |reason: String| Registration::Refused { reason };
        if let Some((field, mine, theirs)) = self.check.mismatch(&request.run) {
            return refuse(format!(
                "the run has {field} = {mine}, the agent was started with {field} = {theirs}"
            ));
        }
        if let Some(p) = self.owners.iter().position(|o| *o == Some(request.nonce)) {
            if request.claim.is_none_or(|c| c as usize == p) {
                return Registration::Accepted {
                    patient: p as PatientId,
                };
            }
        }
        let n = self.owners.len();
        let patient = match request.claim {
            Some(c) if c as usize >= n => {
                return refuse(format!(
                    "patient {c} is out of range: the run has {n} patients (0..{n})"
                ))
            }
            Some(c) if self.owners[c as usize].is_some() => {
                return refuse(format!("patient {c} is taken by another agent"))
            }
            Some(c) => c as usize,
            None => match self.owners.iter().position(Option::is_none) {
                Some(p) => p,
                None => return refuse(format!("the run is full: all {n} patients are taken")),
            },
        };
        if self.closed {
            return refuse(format!("patient {patient}: the run has started"));
        }
        self.owners[patient] = Some(request.nonce);
        Registration::Accepted {
            patient: patient as PatientId,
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

/// The step under way, shared by the main task and the bid subscriber's
/// callback. Answers are offered to the [`StepMachine`] as they arrive, on
/// zenoh's receiving thread, and the answer that completes a round also
/// publishes what comes next (the next round's announcement or the step's
/// allocation) from that thread, with no hop to the main task: on a loaded
/// machine a thread wake-up is a good part of a round's latency. The main
/// task drives the same machine at a round's deadline and when a patient
/// leaves.
struct Gate {
    machine: StepMachine,
    announce_pub: Arc<zenoh::pubsub::Publisher<'static>>,
    alloc_pub: Arc<zenoh::pubsub::Publisher<'static>>,
    /// Tells the main task the step's allocation is out (or failed).
    tx: mpsc::UnboundedSender<Inbound>,
    /// When the step opened (just before its first announcement).
    started: Instant,
    /// When the round being collected opened.
    round_opened: Instant,
    /// The step's first round: when its first and last accepted answer
    /// came.
    first_answer: Option<Instant>,
    last_answer: Option<Instant>,
    /// The step's outcome, once its allocation is published.
    outcome: Option<StepOutcome>,
    /// The round under way, for the status queryable, which must not take
    /// the gate's lock (a put under that lock can wait on a congested link).
    round: Arc<AtomicU32>,
}

/// A step whose allocation has been published.
#[derive(Debug)]
struct StepOutcome {
    grants: Vec<Grant>,
    rounds: u32,
    /// From the step's opening to its allocation's publication.
    micros: u64,
    first_answer_micros: u64,
    last_answer_micros: u64,
}

impl Gate {
    /// Offers one answer that came on `key`, counting what is left out;
    /// publishes what comes next if it completes the round.
    fn offer(&mut self, key: &str, key_patient: PatientId, answer: Answer, drops: &Drops) {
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
    /// with the gate locked, so that no answer to the next round can be
    /// offered before that round is open.
    fn advance(&mut self) -> Result<(), AuctioneerError> {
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

/// What the subscribers pass to the main loop, in arrival order.
#[derive(Debug)]
enum Inbound {
    /// The step's allocation is published; its outcome is in the gate.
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
struct Roster {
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

/// The JSON-lines log: one line per event, flushed after every step.
struct Log {
    path: PathBuf,
    out: Option<BufWriter<File>>,
}

impl Log {
    fn open(path: Option<PathBuf>) -> Result<Log, AuctioneerError> {
        let Some(path) = path else {
            return Ok(Log {
                path: PathBuf::new(),
                out: None,
            });
        };
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| AuctioneerError::Log {
                path: path.clone(),
                message: e.to_string(),
            })?;
        Ok(Log {
            path,
            out: Some(BufWriter::new(file)),
        })
    }

    fn line(&mut self, value: serde_json::Value) -> Result<(), AuctioneerError> {
        if let Some(out) = &mut self.out {
            serde_json::to_writer(&mut *out, &value)
                .map_err(std::io::Error::from)
                .and_then(|()| out.write_all(b"\n"))
                .map_err(|e| AuctioneerError::Log {
                    path: self.path.clone(),
                    message: e.to_string(),
                })?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), AuctioneerError> {
        if let Some(out) = &mut self.out {
            out.flush().map_err(|e| AuctioneerError::Log {
                path: self.path.clone(),
                message: e.to_string(),
            })?;
        }
        Ok(())
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The running auctioneer's state.
struct Auction<'a> {
    config: &'a AuctioneerConfig,
    keys: Keys,
    n: usize,
    rx: mpsc::UnboundedReceiver<Inbound>,
    gate: Arc<Mutex<Gate>>,
    roster: Roster,
    drops: Arc<Drops>,
    status: Arc<Mutex<Status>>,
    log: Log,
    departed: Vec<(PatientId, u32)>,
    step: u32,
    /// Reports of the step being allocated that came before the main task
    /// learnt that its allocation was out (at most one per patient).
    early_reports: Vec<(PatientId, Report)>,
    /// The round under way (shared with the gate and the status queryable).
    round: Arc<AtomicU32>,
}

/// Runs the auctioneer until the run ends.
pub async fn run(
    session: &Session,
    config: &AuctioneerConfig,
) -> Result<RunSummary, AuctioneerError> {
    let keys = Keys::new(&config.run);
    let n = config.check.patients as usize;
    let m = config.check.resources as usize;
    let drops = Arc::new(Drops::default());
    let registry = Arc::new(Mutex::new(Registry::new(config.check)));
    let status = Arc::new(Mutex::new(Status {
        run: config.run.to_string(),
        mechanism: config.mechanism.name().to_string(),
        phase: "joining".to_string(),
        ..Status::default()
    }));
    let (tx, rx) = mpsc::unbounded_channel::<Inbound>();

    let round = Arc::new(AtomicU32::new(0));
    // Publishers first: the gate publishes from the bid callback.
    let announce_pub = Arc::new(publisher(session, keys.announce()).await?);
    let alloc_pub = Arc::new(publisher(session, keys.alloc()).await?);
    let gate = Arc::new(Mutex::new(Gate {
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
    let (d, k, g) = (drops.clone(), keys.clone(), gate.clone());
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

    let (s, d, r) = (status.clone(), drops.clone(), round.clone());
    let _status = session
        .declare_queryable(keys.status())
        .callback(move |query| {
            let doc = {
                let mut doc = lock(&s).clone();
                doc.dropped = d.dropped();
                doc.ignored = d.ignored();
                if doc.phase == "running" {
                    doc.round = r.load(Ordering::Relaxed);
                }
                doc
            };
            let body = serde_json::to_vec(&doc).unwrap_or_default();
            if let Err(e) = query
                .reply(query.key_expr().clone(), body)
                .encoding(Encoding::APPLICATION_JSON)
                .wait()
            {
                tracing::warn!("replying to a status query: {e}");
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("declaring {}: {e}", keys.status()))?;
    let (r, d, key) = (registry.clone(), drops.clone(), keys.register());
    let _register = session
        .declare_queryable(keys.register())
        .callback(move |query| {
            let request = match query.payload().map(decode_payload) {
                None => {
                    d.reject(&key, "a registration query without a payload");
                    return;
                }
                Some(Err(e)) => {
                    d.reject(&key, e);
                    return;
                }
                Some(Ok(Message::Register(request))) => request,
                Some(Ok(other)) => {
                    d.reject(&key, format!("an unexpected {} message", other.name()));
                    return;
                }
            };
            let answer = lock(&r).register(&request);
            match &answer {
                Registration::Accepted { patient } => {
                    tracing::info!("registered patient {patient}")
                }
                Registration::Refused { reason } => {
                    tracing::warn!("refused a registration: {reason}")
                }
            }
            match super::encode(&Message::Registration(answer)) {
                Ok(bytes) => {
                    if let Err(e) = query.reply(query.key_expr().clone(), bytes).wait() {
                        tracing::warn!("replying to a registration: {e}");
                    }
                }
                Err(e) => tracing::warn!("{e:#}"),
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("declaring {}: {e}", keys.register()))?;
    let _token = session
        .liveliness()
        .declare_token(keys.auctioneer_token())
        .await
        .map_err(|e| anyhow::anyhow!("declaring {}: {e}", keys.auctioneer_token()))?;

    let mut log = Log::open(config.log.clone())?;
    log.line(json!({
        "event": "start",
        "run": config.run.as_str(),
        "mechanism": config.mechanism.name(),
        "patients": n,
        "resources": m,
        "horizon": config.check.horizon,
        "draw": config.check.draw,
        "trial": config.check.trial,
    }))?;
    log.flush()?;
    let mut auction = Auction {
        config,
        keys,
        n,
        rx,
        gate,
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

impl Auction<'_> {
    /// Applies a join or a departure; answers and reports go to the caller.
    fn note(
        &mut self,
        inbound: &Inbound,
        registry: Option<&Mutex<Registry>>,
    ) -> Result<(), AuctioneerError> {
        match *inbound {
            Inbound::Joined(p) => {
                let pi = p as usize;
                if pi >= self.n {
                    self.drops
                        .reject(&self.keys.agent_token(p), "a token for an unknown patient");
                } else if registry.is_some_and(|r| !lock(r).is_registered(p)) {
                    self.drops.reject(
                        &self.keys.agent_token(p),
                        "a token of an unregistered patient",
                    );
                } else if !self.roster.joined[pi] && registry.is_some() {
                    self.roster.joined[pi] = true;
                    tracing::info!("patient {p} joined");
                }
            }
            Inbound::Left(p) => {
                let pi = p as usize;
                if pi < self.n && self.roster.joined[pi] && !self.roster.departed[pi] {
                    self.roster.departed[pi] = true;
                    self.departed.push((p, self.step));
                    // Out for good: the open round stops waiting for it, and
                    // the step grants it nothing.
                    let round = {
                        let mut gate = lock(&self.gate);
                        let round = gate.machine.round();
                        gate.machine.depart(p);
                        if gate.machine.is_complete() {
                            gate.advance()?;
                        }
                        round
                    };
                    tracing::warn!("patient {p} left at step {} round {round}", self.step);
                    self.log.line(json!({
                        "event": "left",
                        "patient": p,
                        "step": self.step,
                        "round": round,
                    }))?;
                    self.log.flush()?;
                }
            }
            Inbound::CollectorJoined => self.roster.collector = true,
            Inbound::Report(..) | Inbound::StepDone | Inbound::Failed(_) => {}
        }
        self.publish_status();
        Ok(())
    }

    fn publish_status(&self) {
        let mut s = lock(&self.status);
        s.step = self.step;
        s.round = self.round.load(Ordering::Relaxed);
        s.active = self.roster.active().into_iter().collect();
        s.departed = (0..self.n)
            .filter(|&p| self.roster.departed[p])
            .map(|p| p as PatientId)
            .collect();
    }

    async fn join(&mut self, registry: &Mutex<Registry>) -> Result<(), AuctioneerError> {
        let deadline = tokio::time::Instant::now() + self.config.join_timeout;
        loop {
            let all = self.roster.joined.iter().all(|&j| j);
            if all && (self.roster.collector || !self.config.wait_collector) {
                break;
            }
            match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                Err(_) | Ok(None) => {
                    let patients: Vec<PatientId> = (0..self.n)
                        .filter(|&p| !self.roster.joined[p])
                        .map(|p| p as PatientId)
                        .collect();
                    let collector = if self.config.wait_collector && !self.roster.collector {
                        ", and the statistics collector had not joined"
                    } else {
                        ""
                    };
                    return Err(AuctioneerError::JoinTimeout {
                        seconds: self.config.join_timeout.as_secs(),
                        missing: patients.len(),
                        expected: self.n as u32,
                        patients,
                        collector,
                    });
                }
                Ok(Some(inbound)) => match inbound {
                    Inbound::Report(p, _) => self
                        .drops
                        .ignore(&self.keys.report(p), "a report before the run"),
                    other => self.note(&other, Some(registry))?,
                },
            }
        }
        tracing::info!("all {} agents joined run {}", self.n, self.config.run);
        lock(&self.status).phase = "running".to_string();
        Ok(())
    }

    /// Runs step `t`'s rounds for the active patients until its allocation
    /// is published: announces the first round, then waits while the bid
    /// callback drives the rounds. At a round's deadline the patients it
    /// still waits for are taken as resigned for the round (`silent`), and
    /// the main task drives the round on.
    async fn run_step(&mut self, t: u32) -> Result<StepOutcome, AuctioneerError> {
        let announce = {
            let mut gate = lock(&self.gate);
            let announce = gate.machine.start(t, self.roster.active());
            let now = Instant::now();
            gate.started = now;
            gate.round_opened = now;
            gate.first_answer = None;
            gate.last_answer = None;
            gate.outcome = None;
            gate.round.store(0, Ordering::Relaxed);
            announce
        };
        self.publish_status();
        let announce_pub = lock(&self.gate).announce_pub.clone();
        put(&announce_pub, &Message::Announce(announce)).await?;
        loop {
            let (deadline, round) = {
                let mut gate = lock(&self.gate);
                if let Some(outcome) = gate.outcome.take() {
                    return Ok(outcome);
                }
                let opened = tokio::time::Instant::from_std(gate.round_opened);
                (opened + self.config.round_timeout, gate.machine.round())
            };
            let inbound = match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                Ok(Some(inbound)) => inbound,
                Ok(None) => {
                    return Err(AuctioneerError::Zenoh(anyhow::anyhow!(
                        "the subscribers closed during step {t}"
                    )))
                }
                Err(_) => {
                    let silent = {
                        let mut gate = lock(&self.gate);
                        // The callback may have moved on to another round.
                        if !gate.machine.is_open() || gate.machine.round() != round {
                            continue;
                        }
                        let silent = gate.machine.waiting();
                        for &p in &silent {
                            gate.machine.give_up(p);
                        }
                        gate.advance()?;
                        silent
                    };
                    for p in silent {
                        tracing::warn!(
                            "patient {p} silent past the deadline of step {t} round {round}: resigned for the round"
                        );
                        self.log.line(json!({
                            "event": "silent",
                            "patient": p,
                            "step": t,
                            "round": round,
                        }))?;
                    }
                    continue;
                }
            };
            match inbound {
                Inbound::StepDone => {}
                Inbound::Failed(e) => return Err(e),
                // The allocation goes out from the bid callback, so a fast
                // agent's report of this step can come before the main task
                // hears that the step is done: once the allocation is out,
                // the first such report of each patient is kept for the
                // step's report collection. Anything else is late.
                Inbound::Report(p, report)
                    if report.step == t
                        && report.patient == p
                        && !lock(&self.gate).machine.is_open()
                        && !self.early_reports.iter().any(|(q, _)| *q == p) =>
                {
                    self.early_reports.push((p, report))
                }
                Inbound::Report(p, report) => self.late_report(p, report),
                other => self.note(&other, None)?,
            }
        }
    }

    /// A report that arrived after its step's deadline still counts for
    /// discharge.
    fn late_report(&mut self, p: PatientId, report: Report) {
        let key = self.keys.report(p);
        if report.patient != p || p as usize >= self.n {
            self.drops.reject(&key, "a report of another patient");
            return;
        }
        if report.discharged {
            self.roster.discharged[p as usize] = true;
        }
        self.drops.ignore(&key, "a report after its step");
    }

    /// Waits for the reports of step `t` from `expected`.
    async fn collect_reports(
        &mut self,
        t: u32,
        mut expected: BTreeSet<PatientId>,
    ) -> Result<(), AuctioneerError> {
        for (p, report) in std::mem::take(&mut self.early_reports) {
            self.take_report(t, &mut expected, p, report);
        }
        let deadline = tokio::time::Instant::now() + self.config.report_timeout;
        while !expected.is_empty() {
            let inbound = match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                Ok(Some(inbound)) => inbound,
                Err(_) | Ok(None) => {
                    for p in &expected {
                        tracing::warn!("no report of patient {p} for step {t}");
                        self.log
                            .line(json!({"event": "no-report", "patient": p, "step": t}))?;
                    }
                    break;
                }
            };
            match inbound {
                Inbound::Report(p, report) => self.take_report(t, &mut expected, p, report),
                Inbound::Left(p) => {
                    self.note(&Inbound::Left(p), None)?;
                    expected.remove(&p);
                }
                Inbound::Failed(e) => return Err(e),
                other => self.note(&other, None)?,
            }
        }
        Ok(())
    }

    /// One report while step `t`'s reports are collected.
    fn take_report(
        &mut self,
        t: u32,
        expected: &mut BTreeSet<PatientId>,
        p: PatientId,
        report: Report,
    ) {
        let key = self.keys.report(p);
        if report.patient != p || p as usize >= self.n {
            self.drops.reject(&key, "a report of another patient");
        } else if report.step != t {
            self.drops
                .ignore(&key, format!("a report of step {}", report.step));
        } else if expected.remove(&p) {
            if report.discharged {
                self.roster.discharged[p as usize] = true;
            }
        } else {
            self.drops.ignore(&key, "a duplicate report");
        }
    }

    async fn run_steps(&mut self) -> Result<RunSummary, AuctioneerError> {
        let mut allocations = Vec::new();
        let mut steps = 0;
        for t in 0..self.config.check.horizon {
            // As the simulator does: stop once nobody takes part any more.
            if self.roster.active().is_empty() {
                break;
            }
            self.step = t;
            let outcome = self.run_step(t).await?;
            // Who reports: every patient still active once the step is out.
            let stepping = self.roster.active();
            let grants = outcome.grants;
            let pairs: Vec<[u32; 2]> = grants.iter().map(|g| [g.patient, g.resource]).collect();
            self.log.line(json!({
                "event": "allocation",
                "step": t,
                "rounds": outcome.rounds,
                "grants": pairs,
                "micros": outcome.micros,
                "first_answer_micros": outcome.first_answer_micros,
                "last_answer_micros": outcome.last_answer_micros,
            }))?;
            self.log.flush()?;
            {
                let mut s = lock(&self.status);
                s.allocations
                    .extend(grants.iter().map(|g| [t, g.patient, g.resource]));
            }
            allocations.extend(grants.iter().map(|g| (t, *g)));
            steps = t + 1;
            self.collect_reports(t, stepping).await?;
            if !self.config.pace.is_zero() {
                tokio::time::sleep(self.config.pace).await;
            }
        }
        self.step = steps;
        self.round.store(0, Ordering::Relaxed);
        self.publish_status();
        lock(&self.status).phase = "finished".to_string();
        self.log.line(json!({
            "event": "finish",
            "steps": steps,
            "departed": self.departed,
            "dropped": self.drops.dropped(),
            "ignored": self.drops.ignored(),
        }))?;
        self.log.flush()?;
        Ok(RunSummary {
            steps,
            allocations,
            departed: self.departed.clone(),
            dropped: self.drops.dropped(),
            ignored: self.drops.ignored(),
        })
    }

    /// After the finish message, waits (at most `linger`) for the agents to
    /// leave, so that none misses the message because this process closed.
    async fn linger(&mut self) {
        let deadline = tokio::time::Instant::now() + self.config.linger;
        while self.roster.present() > 0 {
            match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                Ok(Some(Inbound::Left(p))) => {
                    let pi = p as usize;
                    if pi < self.n {
                        self.roster.departed[pi] = true;
                    }
                }
                Ok(Some(_)) => {}
                Err(_) | Ok(None) => break,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CHECK: RunCheck = RunCheck {
        seed: 1,
        patients: 3,
        resources: 2,
        pathway_length: 2,
        horizon: 30,
        draw: 0,
        trial: 0,
    };

    fn request(claim: Option<PatientId>, nonce: u64) -> Register {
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
        assert_eq!(reg.register(&request(Some(1), 10)), accepted(1));
        // The same agent asking again (a lost reply) gets the same answer.
        assert_eq!(reg.register(&request(Some(1), 10)), accepted(1));
        assert!(refused_with(
            &reg.register(&request(Some(1), 11)),
            "patient 1 is taken"
        ));
        assert!(refused_with(
            &reg.register(&request(Some(3), 12)),
            "out of range"
        ));
        assert_eq!(reg.register(&request(None, 13)), accepted(0));
        assert_eq!(reg.register(&request(None, 13)), accepted(0));
        assert_eq!(reg.register(&request(None, 14)), accepted(2));
        assert!(refused_with(&reg.register(&request(None, 15)), "full"));
        let mut other = request(None, 16);
        other.run.trial = 4;
        assert!(refused_with(
            &Registry::new(CHECK).register(&other),
            "trial = 4"
        ));
        let mut reg = Registry::new(CHECK);
        reg.close();
        assert!(refused_with(&reg.register(&request(Some(0), 1)), "started"));
    }
}
