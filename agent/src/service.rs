//! One patient's process on the wire: it registers with the auctioneer on
//! its own registration key, brings its state up to the run's log (the
//! registration's answer carries it: a process restarted mid-run rejoins),
//! declares its liveliness token, and then feeds every announcement and
//! allocation it hears to its [`AgentMachine`], publishing the answers and
//! reports the machine returns.
//!
//! When it finds it missed a step (a message of a later step than its own:
//! the link dropped, the router restarted), or the auctioneer's token comes
//! back after going away (a restarted auctioneer, a router restart), it
//! registers again and catches up from the log; messages that come in the
//! meantime wait in a bounded buffer. An auctioneer away for longer than
//! the grace period ends the agent with an error. At the run's end, where
//! the run has a statistics collector, it hands the collector its reports
//! and leaves once the collector confirms holding them all ([`handover`]);
//! then it says its farewell to the auctioneer, which lingers until it has
//! heard every patient's.
//!
//! [`handover`]: crate::handover
//!
//! What leaves the process: its answers (bids or resignations; for `fcfs`
//! and `sickest-first` also its public attributes) and its reports. Its
//! card, model and policy never do.

use crate::card::PatientCard;
use crate::handover::{self, Unconfirmed};
use crate::machine::{AgentMachine, MachineError, Priced, Reply};
use net::{batched_publisher, decode_sample, put_now, Drops};
use protocol::keys::{Keys, RunId};
use protocol::wire::{
    Allocation, Announce, Farewell, Finish, History, Market, Message, PriceRound, Register,
    Registration, Report,
};
use protocol::PatientId;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use zenoh::sample::SampleKind;
use zenoh::Session;

/// What an agent process needs to know before it starts.
#[derive(Clone, Debug)]
pub struct AgentConfig {
    pub card: PatientCard,
    /// How long to keep asking for registration before giving up.
    pub join_timeout: Duration,
    /// How long to wait for the auctioneer's next message once registered.
    pub idle_timeout: Duration,
    /// How long the auctioneer may be away (its token gone) before the
    /// agent gives up.
    pub grace: Duration,
}

impl AgentConfig {
    fn run(&self) -> &RunId {
        &self.card.ward.run
    }
}

/// How an agent's run ended well.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentSummary {
    pub patient: PatientId,
    /// The number of allocations it applied.
    pub steps: u32,
    pub total_reward: f64,
    pub discharged: bool,
    pub dropped: u64,
    pub ignored: u64,
}

/// Why an agent stopped before the run's end.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("the auctioneer refused the registration: {0}")]
    Refused(String),
    #[error("no auctioneer answered the registration query on {key} within {seconds} s")]
    NoAuctioneer { key: String, seconds: u64 },
    #[error("the auctioneer gave patient {given} to an agent whose card is patient {claimed}'s")]
    WrongPatient {
        claimed: PatientId,
        given: PatientId,
    },
    #[error("the auctioneer's liveliness token went away before the run finished, and did not come back within the grace period ({0:?})")]
    AuctioneerLeft(Duration),
    #[error("no message from the auctioneer for {0:?}")]
    Idle(Duration),
    #[error(transparent)]
    Unconfirmed(#[from] Unconfirmed),
    #[error(transparent)]
    Run(#[from] MachineError),
    #[error("{0:#}")]
    Zenoh(anyhow::Error),
}

impl From<anyhow::Error> for AgentError {
    fn from(e: anyhow::Error) -> AgentError {
        AgentError::Zenoh(e)
    }
}

/// What the agent's callbacks tell its main task.
enum Event {
    Finished(Finish),
    Failed(AgentError),
    /// A message showed that this patient missed a step: catch up.
    Missed,
    AuctioneerGone,
    AuctioneerBack,
}

/// The most messages kept while the agent catches up; past it they are
/// dropped (and counted), and the agent catches up again.
const BUFFERED: usize = 4096;

/// A message from the auctioneer's keys that the agent acts on.
#[derive(Clone)]
enum Heard {
    Announce(Announce),
    Allocation(Allocation),
    Finish(Finish),
    Market(Market),
    Prices(PriceRound),
}

/// What `aucmdp/<run>/announce` carries.
fn on_announce_key(m: Message) -> Result<Heard, &'static str> {
    match m {
        Message::Announce(a) => Ok(Heard::Announce(a)),
        Message::Finish(f) => Ok(Heard::Finish(f)),
        other => Err(other.name()),
    }
}

/// What `aucmdp/<run>/market` carries.
fn on_market_key(m: Message) -> Result<Heard, &'static str> {
    match m {
        Message::Market(market) => Ok(Heard::Market(market)),
        other => Err(other.name()),
    }
}

/// What `aucmdp/<run>/prices` carries.
fn on_prices_key(m: Message) -> Result<Heard, &'static str> {
    match m {
        Message::Prices(p) => Ok(Heard::Prices(p)),
        other => Err(other.name()),
    }
}

/// What `aucmdp/<run>/alloc` carries.
fn on_alloc_key(m: Message) -> Result<Heard, &'static str> {
    match m {
        Message::Allocation(al) => Ok(Heard::Allocation(al)),
        other => Err(other.name()),
    }
}

/// The patient on the wire: its machine and its two publishers. The
/// subscribers' callbacks drive it directly, on zenoh's receiving thread:
/// an announcement is answered without a hop to another thread, which is
/// most of a round's latency on a loaded machine. One link delivers
/// announcements and allocations in the order the auctioneer published
/// them, and the lock keeps them in it.
struct Bedside {
    machine: AgentMachine,
    keys: Keys,
    bid_pub: zenoh::pubsub::Publisher<'static>,
    demand_pub: zenoh::pubsub::Publisher<'static>,
    report_pub: zenoh::pubsub::Publisher<'static>,
    /// While set, the agent is catching up with the log (at the start, too):
    /// messages wait in `buffer`. Once `done`, it is over and nothing more
    /// is done.
    syncing: bool,
    buffer: std::collections::VecDeque<Heard>,
    /// Every report of the run, in step order: after an outage the recent
    /// ones are published again for the auctioneer, and at the end all of
    /// them are handed to the collector.
    sent: Vec<Report>,
    /// The price round (step, round) this agent last answered while the
    /// auctioneer stayed in sight: a copy of it (the round goes out again
    /// for a patient back, to every agent) is not answered twice, its
    /// answer having gone out on a link that held. The auctioneer's token
    /// going or coming, or a registration, clears it: what was sent
    /// before may have died with a link.
    demanded: Option<(u32, u32)>,
    done: bool,
    last_heard: Instant,
}

/// How catching up went.
enum Caught {
    Up,
    /// Another gap showed while the buffered messages were applied.
    Again,
    Finished(Finish),
}

impl Bedside {
    /// Feeds one message from the auctioneer's keys to the machine and
    /// publishes its reply. `Ok(Some(f))` is the run's end.
    fn hear(&mut self, message: Heard, drops: &Drops) -> Result<Option<Finish>, AgentError> {
        self.last_heard = Instant::now();
        match message {
            Heard::Announce(a) => match self.machine.announce(&a)? {
                Reply::Send(answer) => put_now(&self.bid_pub, &Message::Answer(answer))?,
                Reply::Quiet => {}
                // Counted: the answer waits for the step before's market
                // statistics, or for the step's prices (a reordering, or
                // a loss the next ones mend).
                Reply::Wait => drops.ignore(
                    &self.keys.announce(),
                    format!(
                        "announcement of step {} held until what it is bid from comes (the market statistics of step {}, or the step's prices)",
                        a.step,
                        a.step.saturating_sub(1)
                    ),
                ),
                Reply::Stale { step } => drops.ignore(
                    &self.keys.announce(),
                    format!("announcement of past step {step}"),
                ),
                Reply::Invalid(why) => drops.reject(&self.keys.announce(), why),
            },
            Heard::Market(m) => match self.machine.market(&m)? {
                Reply::Send(answer) => put_now(&self.bid_pub, &Message::Answer(answer))?,
                Reply::Quiet | Reply::Wait => {}
                Reply::Stale { step } => drops.ignore(
                    &self.keys.market(),
                    format!("market statistics of past step {step}"),
                ),
                Reply::Invalid(why) => drops.reject(&self.keys.market(), why),
            },
            Heard::Prices(p) if !p.last && self.demanded == Some((p.step, p.round)) => drops
                .ignore(
                    &self.keys.prices(),
                    format!(
                        "a copy of step {}'s price round {}, answered already",
                        p.step, p.round
                    ),
                ),
            Heard::Prices(p) => match self.machine.prices(&p)? {
                Reply::Send(Priced::Demand(d)) => {
                    self.demanded = Some((d.step, d.round));
                    put_now(&self.demand_pub, &Message::Demand(d))?
                }
                Reply::Send(Priced::Answer(answer)) => {
                    put_now(&self.bid_pub, &Message::Answer(answer))?
                }
                Reply::Quiet | Reply::Wait => {}
                Reply::Stale { step } => {
                    drops.ignore(&self.keys.prices(), format!("prices of past step {step}"))
                }
                Reply::Invalid(why) => drops.reject(&self.keys.prices(), why),
            },
            Heard::Allocation(al) => match self.machine.allocation(&al)? {
                Reply::Send(report) => {
                    put_now(&self.report_pub, &Message::Report(report.clone()))?;
                    self.sent.push(report);
                }
                Reply::Quiet | Reply::Wait => {}
                Reply::Stale { step } => drops.ignore(
                    &self.keys.alloc(),
                    format!("allocation of past step {step}"),
                ),
                Reply::Invalid(why) => drops.reject(&self.keys.alloc(), why),
            },
            // A finish after steps this patient has not heard: catch up
            // first (the caller buffers it and asks the log).
            Heard::Finish(f) if f.steps > self.machine.steps() => {
                return Err(AgentError::Run(MachineError::Missed {
                    expected: self.machine.steps(),
                    found: f.steps,
                }))
            }
            Heard::Finish(f) => return Ok(Some(f)),
        }
        Ok(None)
    }
}

type Shared = Arc<Mutex<Bedside>>;

fn lock(bedside: &Shared) -> MutexGuard<'_, Bedside> {
    bedside.lock().unwrap_or_else(|p| p.into_inner())
}

/// Subscribes `key` with a callback that passes the messages `accept`
/// takes to the bedside (and drops the others), and tells the main task of the run's end or of a
/// failure.
async fn listen(
    session: &Session,
    key: String,
    shared: &Shared,
    tx: &mpsc::UnboundedSender<Event>,
    drops: &Arc<Drops>,
    accept: fn(Message) -> Result<Heard, &'static str>,
) -> Result<zenoh::pubsub::Subscriber<()>, AgentError> {
    let (b, t, d, k) = (shared.clone(), tx.clone(), drops.clone(), key.clone());
    session
        .declare_subscriber(&key)
        .callback(move |sample| {
            let message = match decode_sample(&sample).map(accept) {
                Ok(Ok(m)) => m,
                Ok(Err(other)) => return d.reject(&k, format!("an unexpected {other} message")),
                Err(e) => return d.reject(&k, e),
            };
            let mut bedside = lock(&b);
            if bedside.done {
                return d.ignore(&k, "a message after the end");
            }
            if bedside.syncing {
                if bedside.buffer.len() >= BUFFERED {
                    return d.ignore(&k, "a message while catching up, past the buffer");
                }
                bedside.buffer.push_back(message);
                return;
            }
            let replay = message.clone();
            let event = match bedside.hear(message, &d) {
                Ok(None) => return,
                Ok(Some(f)) => Event::Finished(f),
                Err(AgentError::Run(MachineError::Missed { .. })) => {
                    bedside.syncing = true;
                    bedside.buffer.push_back(replay);
                    let _ = t.send(Event::Missed);
                    return;
                }
                Err(e) => Event::Failed(e),
            };
            bedside.done = true;
            let _ = t.send(event);
        })
        .await
        .map_err(|e| AgentError::Zenoh(anyhow::anyhow!("subscribing to {key}: {e}")))
}

/// Runs one patient until the auctioneer finishes the run.
pub async fn run(session: &Session, config: &AgentConfig) -> Result<AgentSummary, AgentError> {
    let keys = Keys::new(config.run());
    let id = config.card.patient;
    let drops = Arc::new(Drops::default());
    let shared: Shared = Arc::new(Mutex::new(Bedside {
        machine: AgentMachine::new(&config.card),
        keys: keys.clone(),
        bid_pub: batched_publisher(session, keys.bid(id)).await?,
        demand_pub: batched_publisher(session, keys.demand(id)).await?,
        report_pub: batched_publisher(session, keys.report(id)).await?,
        syncing: true,
        buffer: Default::default(),
        sent: Vec::new(),
        demanded: None,
        done: false,
        last_heard: Instant::now(),
    }));

    // Subscribers first: the liveliness token, declared last, tells the
    // auctioneer that they are in place.
    let (tx, mut rx) = mpsc::unbounded_channel::<Event>();
    let _announcements = listen(
        session,
        keys.announce(),
        &shared,
        &tx,
        &drops,
        on_announce_key,
    )
    .await?;
    let _allocations = listen(session, keys.alloc(), &shared, &tx, &drops, on_alloc_key).await?;
    // The public market statistics: a learning patient's beliefs move with
    // them (the others count and ignore them).
    let _market = listen(session, keys.market(), &shared, &tx, &drops, on_market_key).await?;
    // The price rounds: a priced patient answers them (the others count
    // and drop them).
    let _prices = listen(session, keys.prices(), &shared, &tx, &drops, on_prices_key).await?;
    let t = tx.clone();
    // With its history: an agent started while the auctioneer's token is
    // there must hear of it going (a liveliness subscriber is told of the
    // end only of the tokens it was told of).
    let _auctioneer_watch = session
        .liveliness()
        .declare_subscriber(keys.auctioneer_token())
        .history(true)
        .callback(move |sample| {
            let _ = t.send(match sample.kind() {
                SampleKind::Delete => Event::AuctioneerGone,
                SampleKind::Put => Event::AuctioneerBack,
            });
        })
        .await
        .map_err(|e| anyhow::anyhow!("watching {}: {e}", keys.auctioneer_token()))?;
    drop(tx);

    let nonce: u64 = rand::random();
    let ctx = Ctx {
        session,
        keys: &keys,
        config,
        drops: &drops,
        nonce,
        shared: &shared,
    };
    let mut finished = None;
    match catch_up(&ctx, config.join_timeout, None).await? {
        Caught::Up => {}
        Caught::Again => lock(&shared).syncing = true,
        Caught::Finished(f) => finished = Some(f),
    }
    let mut pending_gap = lock(&shared).syncing;
    let _token = session
        .liveliness()
        .declare_token(keys.agent_token(id))
        .await
        .map_err(|e| anyhow::anyhow!("declaring {}: {e}", keys.agent_token(id)))?;
    tracing::info!("patient {id} joined run {}", config.run());

    let mut auctioneer_gone: Option<Instant> = None;
    // After an outage: publish the reports again from this step.
    let mut republish: Option<u32> = None;
    let outcome = loop {
        if let Some(f) = finished.take() {
            tracing::info!("patient {id}: run finished after {} steps", f.steps);
            if f.collector {
                let reports = lock(&shared).sent.clone();
                match handover::hand_over(session, &keys, id, &reports, config.grace, &drops).await
                {
                    Ok(queries) => tracing::info!(
                        "patient {id}: the collector holds its {} reports ({queries} queries)",
                        reports.len()
                    ),
                    Err(e) => break Err(e.into()),
                }
            }
            say_farewell(session, &keys, id, f.steps, &drops).await;
            break Ok(());
        }
        if pending_gap && auctioneer_gone.is_none() {
            pending_gap = false;
            let again = republish.take();
            match catch_up(&ctx, config.grace, again).await {
                Ok(Caught::Up) => {}
                Ok(Caught::Again) => {
                    pending_gap = true;
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
                Ok(Caught::Finished(f)) => {
                    finished = Some(f);
                    continue;
                }
                Err(e) => break Err(e),
            }
        }
        match tokio::time::timeout(Duration::from_millis(500), rx.recv()).await {
            Ok(Some(Event::Finished(f))) => finished = Some(f),
            Ok(Some(Event::Failed(e))) => break Err(e),
            Ok(Some(Event::Missed)) => {
                tracing::warn!("patient {id} missed a step: catching up from the log");
                pending_gap = true;
            }
            Ok(Some(Event::AuctioneerGone)) => {
                tracing::warn!(
                    "patient {id}: the auctioneer went away; waiting for it for at most {:?}",
                    config.grace
                );
                auctioneer_gone.get_or_insert_with(Instant::now);
                lock(&shared).demanded = None;
                // Reports in flight when the link went may be lost too.
                let steps = lock(&shared).machine.steps();
                republish = Some(republish.map_or(steps, |r| r.min(steps)).saturating_sub(2));
            }
            Ok(Some(Event::AuctioneerBack)) => {
                // Back after going, or an auctioneer token this agent had
                // not heard of (a restarted auctioneer whose predecessor's
                // end it missed): register again and catch up. (The first
                // one, the token's history, costs one registration more.)
                if auctioneer_gone.take().is_some() {
                    tracing::info!("patient {id}: the auctioneer is back: catching up");
                }
                {
                    let mut bedside = lock(&shared);
                    bedside.syncing = true;
                    bedside.demanded = None;
                }
                pending_gap = true;
            }
            Ok(None) => break Err(AgentError::AuctioneerLeft(config.grace)),
            Err(_) => {
                if auctioneer_gone.is_some_and(|at| at.elapsed() > config.grace) {
                    break Err(AgentError::AuctioneerLeft(config.grace));
                }
                // Until the auctioneer's first message, the run may still
                // be waiting for other agents to join: allow for that too.
                let (elapsed, heard) = {
                    let bedside = lock(&shared);
                    (bedside.last_heard.elapsed(), bedside.machine.heard_any())
                };
                let limit = if heard {
                    config.idle_timeout
                } else {
                    config.idle_timeout + config.join_timeout
                };
                if auctioneer_gone.is_none() && elapsed > limit {
                    break Err(AgentError::Idle(limit));
                }
            }
        }
    };
    let mut bedside = lock(&shared);
    bedside.done = true;
    outcome?;
    Ok(AgentSummary {
        patient: id,
        steps: bedside.machine.steps(),
        total_reward: bedside.machine.total_reward(),
        discharged: bedside.machine.discharged(),
        dropped: drops.dropped(),
        ignored: drops.ignored(),
    })
}

/// What catching up needs of the running agent.
#[derive(Clone, Copy)]
struct Ctx<'a> {
    session: &'a Session,
    keys: &'a Keys,
    config: &'a AgentConfig,
    drops: &'a Drops,
    nonce: u64,
    shared: &'a Shared,
}

/// Registers (again) and brings the patient up to the log: the steps the
/// registration's history holds that the machine has not applied, with
/// their reports republished for the auctioneer; then the messages that
/// came meanwhile, in order.
async fn catch_up(
    ctx: &Ctx<'_>,
    patience: Duration,
    republish: Option<u32>,
) -> Result<Caught, AgentError> {
    let Ctx {
        session,
        keys,
        config,
        drops,
        nonce,
        shared,
    } = *ctx;
    lock(shared).syncing = true;
    let history = register(session, keys, config, drops, nonce, patience).await?;
    let mut bedside = lock(shared);
    bedside.demanded = None;
    let from = bedside.machine.steps();
    let reports = bedside.machine.sync(&history)?;
    if history.logged != from {
        tracing::info!(
            "patient {}: caught up from step {from} to step {} of the log",
            config.card.patient,
            history.logged
        );
    }
    bedside.sent.extend(reports);
    if let Reply::Send(answer) = bedside.machine.release_held()? {
        put_now(&bedside.bid_pub, &Message::Answer(answer))?;
    }
    // Again every report since `republish` (the steps around an outage),
    // which includes those of the steps just caught up.
    let again = republish.unwrap_or(from);
    let start = bedside.sent.partition_point(|r| r.step < again);
    for i in start..bedside.sent.len() {
        put_now(
            &bedside.report_pub,
            &Message::Report(bedside.sent[i].clone()),
        )?;
    }
    bedside.last_heard = Instant::now();
    while let Some(message) = bedside.buffer.pop_front() {
        match bedside.hear(message, drops) {
            Ok(None) => {}
            Ok(Some(f)) => {
                bedside.buffer.clear();
                bedside.syncing = false;
                bedside.done = true;
                return Ok(Caught::Finished(f));
            }
            Err(AgentError::Run(MachineError::Missed { .. })) => {
                bedside.buffer.clear();
                return Ok(Caught::Again);
            }
            Err(e) => return Err(e),
        }
    }
    bedside.syncing = false;
    Ok(Caught::Up)
}

/// Tells the lingering auctioneer, on this patient's own registration key,
/// that it heard the finish and leaves, so that it does not wait for it.
/// Best effort: an auctioneer already gone (its linger over) answers
/// nothing, and the run is over all the same.
async fn say_farewell(
    session: &Session,
    keys: &Keys,
    patient: PatientId,
    steps: u32,
    drops: &Drops,
) {
    let key = keys.register(patient);
    let Ok(bytes) = net::encode(&Message::Farewell(Farewell { patient, steps })) else {
        return;
    };
    for _ in 0..2 {
        let replies = match net::ask_all(session, &key, bytes.clone(), Duration::from_secs(2)).await
        {
            Ok(r) => r,
            Err(e) => {
                tracing::warn!("{e:#}");
                return;
            }
        };
        while let Some(reply) = net::next_reply(&replies).await {
            match reply {
                Ok(Message::Farewell(f)) if f.patient == patient => return,
                Ok(other) => drops.reject(
                    &key,
                    format!("an unexpected {} message in a reply", other.name()),
                ),
                Err(e) => drops.reject(&key, format!("a reply: {e}")),
            }
        }
    }
    tracing::info!("patient {patient}: no auctioneer answered its farewell: it had left");
}

/// Asks the auctioneer, on this patient's own registration key, to admit
/// it, until it answers or `patience` passes; the answer carries what the
/// log holds of this patient.
async fn register(
    session: &Session,
    keys: &Keys,
    config: &AgentConfig,
    drops: &Drops,
    nonce: u64,
    patience: Duration,
) -> Result<History, AgentError> {
    let claimed = config.card.patient;
    let request = Message::Register(Register {
        claim: claimed,
        nonce,
        run: config.card.ward.check(),
    });
    let bytes = net::encode(&request)?;
    let key = keys.register(claimed);
    let deadline = tokio::time::Instant::now() + patience;
    let mut said_taken = false;
    loop {
        let replies = net::ask_all(session, &key, bytes.clone(), Duration::from_secs(2)).await?;
        while let Some(reply) = net::next_reply(&replies).await {
            match reply {
                Ok(Message::Registration(Registration::Accepted { patient, history })) => {
                    if patient != claimed {
                        return Err(AgentError::WrongPatient {
                            claimed,
                            given: patient,
                        });
                    }
                    return Ok(history);
                }
                Ok(Message::Registration(Registration::Refused { reason, retry })) => {
                    if !retry {
                        return Err(AgentError::Refused(reason));
                    }
                    // Held by an agent whose token is still seen (this
                    // patient's previous process, just killed or cut off):
                    // ask again until patience runs out.
                    if tokio::time::Instant::now() >= deadline {
                        return Err(AgentError::Refused(reason));
                    }
                    if !said_taken {
                        said_taken = true;
                        tracing::warn!("registration: {reason}; asking again");
                    }
                }
                Ok(other) => drops.reject(
                    &key,
                    format!("an unexpected {} message in a reply", other.name()),
                ),
                Err(e) => drops.reject(&key, format!("a reply: {e}")),
            }
        }
        if tokio::time::Instant::now() >= deadline {
            return Err(AgentError::NoAuctioneer {
                key,
                seconds: patience.as_secs(),
            });
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}
