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
//! The bookkeeping ([`Registry`], [`RoundBook`], [`validate_answer`]) is pure
//! and tested here without zenoh.

use super::{decode_payload, decode_sample, publisher, put, Drops};
use auctioneer::{Allocator, IterativeAuction, Mechanism};
use protocol::keys::{Family, Keys, RunId};
use protocol::wire::{
    Allocation, Announce, Answer, Ask, Finish, Message, Register, Registration, Report, RunCheck,
    Status,
};
use protocol::{Bid, Grant, Health, PatientId, PublicAttributes, ResourceId};
use serde_json::json;
use std::collections::BTreeSet;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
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
            if answer.bids.len() > 1 {
                return Err(format!(
                    "{} eligible resources declared, at most one allowed",
                    answer.bids.len()
                ));
            }
        }
    }
    Ok(())
}

/// The round being collected, shared with the bid subscriber's callback.
/// Answers are offered to it as they arrive, on zenoh's receiving thread,
/// and the main task is woken once, when the round is complete, rather than
/// once per answer.
#[derive(Debug, Default)]
struct Gate {
    open: Option<OpenRound>,
}

#[derive(Debug)]
struct OpenRound {
    book: RoundBook,
    ask: Ask,
    free: Vec<ResourceId>,
    n_resources: usize,
    /// The main task has been told the round is complete.
    signalled: bool,
    opened: Instant,
    /// When the first and the last accepted answer came.
    first_answer: Option<Instant>,
    last_answer: Option<Instant>,
}

impl OpenRound {
    /// Validates and offers one answer, counting what is left out.
    fn offer(&mut self, key: &str, key_patient: PatientId, answer: Answer, drops: &Drops) {
        if let Err(why) =
            validate_answer(&answer, key_patient, self.ask, self.n_resources, &self.free)
        {
            // A stale answer is judged by its round, not its shape.
            if (answer.step, answer.round) < (self.book.step, self.book.round) {
                drops.ignore(key, "an answer to an earlier round");
            } else {
                drops.reject(key, why);
            }
            return;
        }
        match self.book.offer(answer) {
            Offer::Accepted => {
                let now = Instant::now();
                self.first_answer.get_or_insert(now);
                self.last_answer = Some(now);
            }
            Offer::Duplicate => drops.ignore(key, "a duplicate answer"),
            Offer::Late => drops.ignore(key, "an answer to an earlier round"),
            Offer::Early => drops.ignore(key, "an answer to a round not announced"),
            Offer::NotExpected => {
                drops.ignore(key, "an answer from a patient the round does not wait for")
            }
        }
    }
}

/// What the subscribers pass to the main loop, in arrival order.
#[derive(Debug)]
enum Inbound {
    /// An answer that came while no round was open.
    Answer(PatientId),
    /// The open round has every answer it waits for.
    RoundComplete,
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
    m: usize,
    rx: mpsc::UnboundedReceiver<Inbound>,
    gate: Arc<Mutex<Gate>>,
    roster: Roster,
    drops: Arc<Drops>,
    status: Arc<Mutex<Status>>,
    log: Log,
    departed: Vec<(PatientId, u32)>,
    step: u32,
    round: u32,
    /// This step's first round: microseconds from opening it to its first
    /// and its last accepted answer (for the benchmark's breakdown).
    first_round_micros: (u64, u64),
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

    let gate: Arc<Mutex<Gate>> = Arc::default();
    let (t, d, k, g) = (tx.clone(), drops.clone(), keys.clone(), gate.clone());
    let _bids = session
        .declare_subscriber(keys.bids())
        .callback(move |sample| {
            let key = sample.key_expr().as_str();
            let Some(patient) = k.patient_of(Family::Bid, key) else {
                d.reject(key, "not a patient's bid key");
                return;
            };
            match decode_sample(&sample) {
                Ok(Message::Answer(a)) => {
                    let mut gate = lock(&g);
                    match gate.open.as_mut() {
                        Some(round) => {
                            round.offer(key, patient, a, &d);
                            if round.book.is_complete() && !round.signalled {
                                round.signalled = true;
                                let _ = t.send(Inbound::RoundComplete);
                            }
                        }
                        None => {
                            let _ = t.send(Inbound::Answer(patient));
                        }
                    }
                }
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

    let (s, d) = (status.clone(), drops.clone());
    let _status = session
        .declare_queryable(keys.status())
        .callback(move |query| {
            let doc = {
                let mut doc = lock(&s).clone();
                doc.dropped = d.dropped();
                doc.ignored = d.ignored();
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
    let announce_pub = publisher(session, keys.announce()).await?;
    let alloc_pub = publisher(session, keys.alloc()).await?;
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
        m,
        rx,
        gate,
        roster: Roster::new(n),
        drops,
        status,
        log,
        departed: Vec::new(),
        step: 0,
        round: 0,
        first_round_micros: (0, 0),
    };
    auction.join(&registry).await?;
    lock(&registry).close();
    let summary = auction.run_steps(&announce_pub, &alloc_pub).await?;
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
                    tracing::warn!(
                        "patient {p} left at step {} round {}",
                        self.step,
                        self.round
                    );
                    self.log.line(json!({
                        "event": "left",
                        "patient": p,
                        "step": self.step,
                        "round": self.round,
                    }))?;
                    self.log.flush()?;
                }
            }
            Inbound::CollectorJoined => self.roster.collector = true,
            Inbound::Answer(_) | Inbound::Report(..) | Inbound::RoundComplete => {}
        }
        self.publish_status();
        Ok(())
    }

    fn publish_status(&self) {
        let mut s = lock(&self.status);
        s.step = self.step;
        s.round = self.round;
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
                    Inbound::Answer(p) => self
                        .drops
                        .ignore(&self.keys.bid(p), "an answer before the run"),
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

    /// Opens a round (before its announcement goes out, so that no answer
    /// can arrive before the round is there to take it).
    fn open_round(&mut self, book: RoundBook, ask: Ask, free: &[ResourceId]) {
        lock(&self.gate).open = Some(OpenRound {
            book,
            ask,
            free: free.to_vec(),
            n_resources: self.m,
            signalled: false,
            opened: Instant::now(),
            first_answer: None,
            last_answer: None,
        });
    }

    /// Collects the open round's answers until every expected agent
    /// answered, left, or the deadline passed.
    async fn collect_round(&mut self) -> Result<Vec<Answer>, AuctioneerError> {
        let deadline = tokio::time::Instant::now() + self.config.round_timeout;
        loop {
            if lock(&self.gate)
                .open
                .as_ref()
                .is_none_or(|r| r.book.is_complete())
            {
                break;
            }
            let inbound = match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                Ok(Some(inbound)) => inbound,
                Err(_) | Ok(None) => {
                    let silent: Vec<PatientId> = lock(&self.gate)
                        .open
                        .as_mut()
                        .map(|r| {
                            let silent: Vec<PatientId> = r.book.waiting().iter().copied().collect();
                            for &p in &silent {
                                r.book.give_up(p);
                            }
                            silent
                        })
                        .unwrap_or_default();
                    for p in silent {
                        tracing::warn!(
                            "patient {p} silent past the deadline of step {} round {}: resigned for the round",
                            self.step,
                            self.round
                        );
                        self.log.line(json!({
                            "event": "silent",
                            "patient": p,
                            "step": self.step,
                            "round": self.round,
                        }))?;
                    }
                    break;
                }
            };
            match inbound {
                Inbound::RoundComplete => {}
                Inbound::Answer(p) => self
                    .drops
                    .ignore(&self.keys.bid(p), "an answer to an earlier round"),
                Inbound::Report(p, report) => self.late_report(p, report),
                Inbound::Left(p) => {
                    self.note(&Inbound::Left(p), None)?;
                    if let Some(r) = lock(&self.gate).open.as_mut() {
                        r.book.give_up(p);
                    }
                }
                other => self.note(&other, None)?,
            }
        }
        let round = lock(&self.gate).open.take();
        Ok(round
            .map(|r| {
                if self.round == 0 {
                    let micros = |at: Option<Instant>| {
                        at.map_or(0, |at| at.duration_since(r.opened).as_micros() as u64)
                    };
                    self.first_round_micros = (micros(r.first_answer), micros(r.last_answer));
                }
                r.book.into_answers()
            })
            .unwrap_or_default())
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
                Inbound::Report(p, report) => {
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
                Inbound::Answer(p) => self
                    .drops
                    .ignore(&self.keys.bid(p), "an answer between steps"),
                Inbound::Left(p) => {
                    self.note(&Inbound::Left(p), None)?;
                    expected.remove(&p);
                }
                other => self.note(&other, None)?,
            }
        }
        Ok(())
    }

    async fn run_steps(
        &mut self,
        announce_pub: &zenoh::pubsub::Publisher<'_>,
        alloc_pub: &zenoh::pubsub::Publisher<'_>,
    ) -> Result<RunSummary, AuctioneerError> {
        let mechanism = self.config.mechanism;
        let kind = mechanism.bid_kind();
        let iterative = matches!(
            mechanism,
            Mechanism::RegretIterative | Mechanism::ValueIterative
        );
        let (n, m) = (self.n, self.m);
        let mut auction = IterativeAuction::new(n, m);
        let mut allocator = Allocator::new();
        let mut allocations = Vec::new();
        let mut steps = 0;
        for t in 0..self.config.check.horizon {
            // As the simulator does: stop once nobody takes part any more.
            if self.roster.active().is_empty() {
                break;
            }
            self.step = t;
            self.round = 0;
            self.first_round_micros = (0, 0);
            let started = Instant::now();
            let mut grants: Vec<Grant> = if iterative {
                auction.reset(n, m);
                let ask = Ask::Iterative(kind);
                let mut waiting = self.roster.active();
                let mut round = 0;
                while !waiting.is_empty() {
                    self.round = round;
                    self.publish_status();
                    let free: Vec<ResourceId> = auction.free_resources().collect();
                    let announce = Announce {
                        step: t,
                        round,
                        ask,
                        free: free.clone(),
                        granted: auction.grants().to_vec(),
                    };
                    self.open_round(RoundBook::open(t, round, waiting), ask, &free);
                    put(announce_pub, &Message::Announce(announce)).await?;
                    let answers = self.collect_round().await?;
                    let bids: Vec<Bid> = answers
                        .iter()
                        .filter_map(|a| a.bids.first().copied())
                        .collect();
                    if bids.is_empty() {
                        break;
                    }
                    auction.resolve_round(&bids);
                    // Who bids again: a loser with other bids on free
                    // resources. A winner is done, and so is an agent that
                    // resigned (the free resources only shrink).
                    waiting = answers
                        .iter()
                        .filter(|a| {
                            !a.bids.is_empty()
                                && a.more
                                && !auction.is_assigned(a.patient)
                                && self.roster.is_active(a.patient as usize)
                        })
                        .map(|a| a.patient)
                        .collect();
                    round += 1;
                }
                auction.grants().to_vec()
            } else {
                let ask = if mechanism.uses_attributes() {
                    Ask::Attributes
                } else {
                    Ask::Single(kind)
                };
                self.publish_status();
                let free: Vec<ResourceId> = (0..m as ResourceId).collect();
                let announce = Announce {
                    step: t,
                    round: 0,
                    ask,
                    free: free.clone(),
                    granted: Vec::new(),
                };
                self.open_round(RoundBook::open(t, 0, self.roster.active()), ask, &free);
                put(announce_pub, &Message::Announce(announce)).await?;
                let answers = self.collect_round().await?;
                let bids: Vec<Bid> = answers
                    .iter()
                    .flat_map(|a| a.bids.iter().copied())
                    .collect();
                // Only bidders' attributes are read; the others are never
                // looked at, whatever they hold.
                let mut attributes: Vec<PublicAttributes> = (0..n as u32)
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
                allocator
                    .allocate(mechanism, n, m, &bids, &attributes)
                    .map_err(|e| AuctioneerError::Mechanism {
                        step: t,
                        message: e.to_string(),
                    })?
                    .to_vec()
            };
            grants.sort_unstable();
            // A patient that left during the step takes nothing.
            grants.retain(|g| !self.roster.departed[g.patient as usize]);
            let stepping = self.roster.active();
            put(
                alloc_pub,
                &Message::Allocation(Allocation {
                    step: t,
                    grants: grants.clone(),
                }),
            )
            .await?;
            let micros = started.elapsed().as_micros() as u64;
            let pairs: Vec<[u32; 2]> = grants.iter().map(|g| [g.patient, g.resource]).collect();
            self.log.line(json!({
                "event": "allocation",
                "step": t,
                "rounds": self.round + 1,
                "grants": pairs,
                "micros": micros,
                "first_answer_micros": self.first_round_micros.0,
                "last_answer_micros": self.first_round_micros.1,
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
        self.round = 0;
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
    use protocol::BidKind;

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
}
