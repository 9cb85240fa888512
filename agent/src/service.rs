//! One patient's process on the wire: it registers with the auctioneer on
//! its own registration key, declares its liveliness token, and then feeds
//! every announcement and allocation it hears to its [`AgentMachine`],
//! publishing the answers and reports the machine returns.
//!
//! What leaves the process: its answers (bids or resignations; for `fcfs`
//! and `sickest-first` also its public attributes) and its reports. Its
//! card, model and policy never do.

use crate::card::PatientCard;
use crate::machine::{AgentMachine, MachineError, Reply};
use net::{batched_publisher, decode_sample, put_now, Drops};
use protocol::keys::{Keys, RunId};
use protocol::wire::{Allocation, Announce, Finish, Message, Register, Registration};
use protocol::PatientId;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use zenoh::query::{ConsolidationMode, QueryTarget};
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
    #[error("the auctioneer's liveliness token went away before the run finished")]
    AuctioneerLeft,
    #[error("no message from the auctioneer for {0:?}")]
    Idle(Duration),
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
    AuctioneerGone,
}

/// A message from the auctioneer's keys that the agent acts on.
enum Heard {
    Announce(Announce),
    Allocation(Allocation),
    Finish(Finish),
}

/// What `aucmdp/<run>/announce` carries.
fn on_announce_key(m: Message) -> Result<Heard, Message> {
    match m {
        Message::Announce(a) => Ok(Heard::Announce(a)),
        Message::Finish(f) => Ok(Heard::Finish(f)),
        other => Err(other),
    }
}

/// What `aucmdp/<run>/alloc` carries.
fn on_alloc_key(m: Message) -> Result<Heard, Message> {
    match m {
        Message::Allocation(al) => Ok(Heard::Allocation(al)),
        other => Err(other),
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
    report_pub: zenoh::pubsub::Publisher<'static>,
    /// Until set, nothing of the run has started for this agent; once
    /// `done`, it is over and nothing more is done.
    joined: bool,
    done: bool,
    last_heard: Instant,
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
                Reply::Stale { step } => drops.ignore(
                    &self.keys.announce(),
                    format!("announcement of past step {step}"),
                ),
            },
            Heard::Allocation(al) => match self.machine.allocation(&al)? {
                Reply::Send(report) => put_now(&self.report_pub, &Message::Report(report))?,
                Reply::Quiet => {}
                Reply::Stale { step } => drops.ignore(
                    &self.keys.alloc(),
                    format!("allocation of past step {step}"),
                ),
            },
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
    accept: fn(Message) -> Result<Heard, Message>,
) -> Result<zenoh::pubsub::Subscriber<()>, AgentError> {
    let (b, t, d, k) = (shared.clone(), tx.clone(), drops.clone(), key.clone());
    session
        .declare_subscriber(&key)
        .callback(move |sample| {
            let message = match decode_sample(&sample).map(accept) {
                Ok(Ok(m)) => m,
                Ok(Err(other)) => {
                    return d.reject(&k, format!("an unexpected {} message", other.name()))
                }
                Err(e) => return d.reject(&k, e),
            };
            let mut bedside = lock(&b);
            if !bedside.joined || bedside.done {
                return d.ignore(&k, "a message before joining or after the end");
            }
            let event = match bedside.hear(message, &d) {
                Ok(None) => return,
                Ok(Some(f)) => Event::Finished(f),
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
        report_pub: batched_publisher(session, keys.report(id)).await?,
        joined: false,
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
    let t = tx.clone();
    let _auctioneer_watch = session
        .liveliness()
        .declare_subscriber(keys.auctioneer_token())
        .callback(move |sample| {
            if sample.kind() == SampleKind::Delete {
                let _ = t.send(Event::AuctioneerGone);
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("watching {}: {e}", keys.auctioneer_token()))?;
    drop(tx);

    register(session, &keys, config, &drops).await?;
    {
        let mut bedside = lock(&shared);
        bedside.joined = true;
        bedside.last_heard = Instant::now();
    }
    let _token = session
        .liveliness()
        .declare_token(keys.agent_token(id))
        .await
        .map_err(|e| anyhow::anyhow!("declaring {}: {e}", keys.agent_token(id)))?;
    tracing::info!("patient {id} joined run {}", config.run());

    let outcome = loop {
        match tokio::time::timeout(Duration::from_millis(500), rx.recv()).await {
            Ok(Some(Event::Finished(f))) => {
                tracing::info!("patient {id}: run finished after {} steps", f.steps);
                break Ok(());
            }
            Ok(Some(Event::Failed(e))) => break Err(e),
            Ok(Some(Event::AuctioneerGone)) | Ok(None) => break Err(AgentError::AuctioneerLeft),
            Err(_) => {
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
                if elapsed > limit {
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

/// Asks the auctioneer, on this patient's own registration key, to admit
/// it, until it answers or the join timeout passes.
async fn register(
    session: &Session,
    keys: &Keys,
    config: &AgentConfig,
    drops: &Drops,
) -> Result<(), AgentError> {
    let claimed = config.card.patient;
    let nonce: u64 = rand::random();
    let request = Message::Register(Register {
        claim: claimed,
        nonce,
        run: config.card.ward.check(),
    });
    let bytes = net::encode(&request)?;
    let key = keys.register(claimed);
    let deadline = tokio::time::Instant::now() + config.join_timeout;
    loop {
        let replies = session
            .get(&key)
            .payload(bytes.clone())
            // Every queryable, every reply: a bogus answerer on the key can
            // neither hide the auctioneer nor shadow its reply.
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(Duration::from_secs(2))
            .await
            .map_err(|e| anyhow::anyhow!("querying {key}: {e}"))?;
        while let Ok(reply) = replies.recv_async().await {
            let Ok(sample) = reply.result() else {
                continue;
            };
            match decode_sample(sample) {
                Ok(Message::Registration(Registration::Accepted { patient })) => {
                    if patient != claimed {
                        return Err(AgentError::WrongPatient {
                            claimed,
                            given: patient,
                        });
                    }
                    return Ok(());
                }
                Ok(Message::Registration(Registration::Refused { reason })) => {
                    return Err(AgentError::Refused(reason));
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
                seconds: config.join_timeout.as_secs(),
            });
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}
