//! One patient's process: it rebuilds its own model, MDP and health stream
//! exactly as the in-process simulator does (`population::patient`,
//! `Policy::solve`, `seed::health_rng`), registers with the auctioneer,
//! declares its liveliness token, and then, step after step, answers each
//! round's announcement, applies the step's allocation to itself with
//! `Patient::step` and publishes a report.
//!
//! What leaves the process: its answers (bids or resignations; for `fcfs`
//! and `sickest-first` also its public attributes) and its reports. Its
//! model and policy never do.

use super::rounds::answer_round;
use super::{batched_publisher, decode_sample, put_now, Drops};
use crate::config::SweepPoint;
use crate::population;
use agent::seed::health_rng;
use agent::{Patient, Policy, Request};
use protocol::keys::{Keys, RunId};
use protocol::wire::{
    Allocation, Announce, Answer, Ask, Finish, Message, Register, Registration, Report, RunCheck,
};
use protocol::{Bid, PatientId};
use rand::Rng;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::sample::SampleKind;
use zenoh::Session;

/// What an agent needs to know before it starts.
#[derive(Clone, Debug)]
pub struct AgentConfig {
    pub run: RunId,
    /// The scenario's seed.
    pub seed: u64,
    pub point: SweepPoint,
    pub draw: u32,
    pub trial: u32,
    /// The patient index to claim; `None` asks the auctioneer for one.
    pub patient: Option<PatientId>,
    /// How long to keep asking for registration before giving up.
    pub join_timeout: Duration,
    /// How long to wait for the auctioneer's next message once registered.
    pub idle_timeout: Duration,
    /// A model given in a file (`agent --model`), used instead of the one
    /// the scenario draws for the patient. Needs `patient`.
    pub model: Option<agent::PatientModel>,
}

/// Checks a model given in a file against the run: a pathway of `K`
/// distinct known resources, and probabilities that are probabilities.
pub fn check_model(model: &agent::PatientModel, point: &SweepPoint) -> Result<(), String> {
    let (m, k) = (point.point.resources, point.point.pathway_length);
    if model.pathway.len() != k as usize {
        return Err(format!(
            "field `pathway`: {} resources, but the run's pathway length is {k}",
            model.pathway.len()
        ));
    }
    if let Some(r) = model.pathway.iter().find(|&&r| r >= m) {
        return Err(format!(
            "field `pathway`: resource {r}, but the run has {m} resources (0..{m})"
        ));
    }
    let mut sorted = model.pathway.clone();
    sorted.sort_unstable();
    if sorted.windows(2).any(|w| w[0] == w[1]) {
        return Err("field `pathway`: a resource is listed twice".to_string());
    }
    if !model.criticality.is_finite() {
        return Err(format!("field `criticality`: {}", model.criticality));
    }
    for (c, row) in model.health.weights.iter().enumerate() {
        let sum: f64 = row.iter().sum();
        if row.iter().any(|w| !(0.0..=1.0).contains(w)) || (sum - 1.0).abs() > 1e-9 {
            return Err(format!(
                "field `health.weights[{c}]`: {row:?} is not a probability vector"
            ));
        }
    }
    for (h, row) in model.obtention.p.iter().enumerate() {
        if row.iter().any(|p| !(0.0..=1.0).contains(p)) {
            return Err(format!(
                "field `obtention.p[{h}]`: {row:?} are not probabilities"
            ));
        }
    }
    Ok(())
}

impl AgentConfig {
    /// The run this agent believes it joins, for the auctioneer to check.
    pub fn check(&self) -> RunCheck {
        RunCheck {
            seed: self.seed,
            patients: self.point.point.patients,
            resources: self.point.point.resources,
            pathway_length: self.point.point.pathway_length,
            horizon: self.point.horizon,
            draw: self.draw,
            trial: self.trial,
        }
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
    #[error("the auctioneer gave patient {given} to an agent that claimed patient {claimed}")]
    WrongPatient {
        claimed: PatientId,
        given: PatientId,
    },
    #[error("drawing patient {patient}'s model: {message}")]
    Model { patient: PatientId, message: String },
    #[error("the auctioneer's liveliness token went away before the run finished")]
    AuctioneerLeft,
    #[error("no message from the auctioneer for {0:?}")]
    Idle(Duration),
    #[error("missed the allocation of step {expected}: received a message for step {found}")]
    Missed { expected: u32, found: u32 },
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

/// A patient taking part in a run. The subscribers' callbacks drive it
/// directly, on zenoh's receiving thread: an announcement is answered
/// without a hop to another thread, which is most of a round's latency on a
/// loaded machine. One link delivers announcements and allocations in the
/// order the auctioneer published them, and the lock keeps them in it.
struct Core {
    keys: Keys,
    patient: Patient,
    model: agent::PatientModel,
    policy: Policy,
    stream: rand_chacha::ChaCha8Rng,
    bid_pub: zenoh::pubsub::Publisher<'static>,
    report_pub: zenoh::pubsub::Publisher<'static>,
    /// The step whose allocation comes next; every step's allocation draws
    /// that step's health uniform, as the simulator does for every patient.
    next_step: u32,
    total_reward: f64,
    /// Once set, the run is over for this agent and nothing more is done.
    done: bool,
    last_heard: Instant,
}

impl Core {
    /// Whether a message for `step` is for the current step: a past step is
    /// ignored (and counted), a future one means this agent missed a step.
    fn is_current(
        &self,
        step: u32,
        key: &str,
        what: &str,
        drops: &Drops,
    ) -> Result<bool, AgentError> {
        if step < self.next_step {
            drops.ignore(key, format!("{what} of past step {step}"));
            return Ok(false);
        }
        if step > self.next_step {
            return Err(AgentError::Missed {
                expected: self.next_step,
                found: step,
            });
        }
        Ok(true)
    }

    fn announce(&mut self, a: &Announce, drops: &Drops) -> Result<(), AgentError> {
        let id = self.patient.id;
        if !self.is_current(a.step, &self.keys.announce(), "announcement", drops)? {
            return Ok(());
        }
        if self.patient.discharged || a.granted.iter().any(|g| g.patient == id) {
            return Ok(());
        }
        let answer = answer(&self.patient, &self.model, &self.policy, a);
        put_now(&self.bid_pub, &Message::Answer(answer)).map_err(AgentError::from)
    }

    fn allocation(&mut self, al: &Allocation, drops: &Drops) -> Result<(), AgentError> {
        let id = self.patient.id;
        if !self.is_current(al.step, &self.keys.alloc(), "allocation", drops)? {
            return Ok(());
        }
        let granted = al.grants.iter().any(|g| g.patient == id);
        let u: f64 = self.stream.random();
        let was_discharged = self.patient.discharged;
        let outcome = self.patient.step(&self.model, granted, u);
        self.total_reward += outcome.reward;
        self.next_step += 1;
        if was_discharged {
            return Ok(());
        }
        let report = Report {
            patient: id,
            step: al.step,
            reward: outcome.reward,
            health: outcome.health,
            discharged: outcome.discharged,
        };
        put_now(&self.report_pub, &Message::Report(report)).map_err(AgentError::from)
    }
}

type Shared = Arc<Mutex<Option<Core>>>;

fn lock(core: &Shared) -> MutexGuard<'_, Option<Core>> {
    core.lock().unwrap_or_else(|p| p.into_inner())
}

/// Runs one patient until the auctioneer finishes the run.
pub async fn run(session: &Session, config: &AgentConfig) -> Result<AgentSummary, AgentError> {
    let keys = Keys::new(&config.run);
    let drops = Arc::new(Drops::default());
    let conditions =
        population::conditions(config.seed, config.point, config.draw).map_err(|e| {
            AgentError::Model {
                patient: config.patient.unwrap_or(0),
                message: e.to_string(),
            }
        })?;

    // Subscribers first: the liveliness token, declared last, tells the
    // auctioneer that they are in place. Until the agent is registered there
    // is no core, and nothing of the run can have started.
    let shared: Shared = Arc::new(Mutex::new(None));
    let (tx, mut rx) = mpsc::unbounded_channel::<Event>();
    let announce_key = keys.announce();
    let (c, t, d, k) = (
        shared.clone(),
        tx.clone(),
        drops.clone(),
        announce_key.clone(),
    );
    let _announcements = session
        .declare_subscriber(&announce_key)
        .callback(move |sample| {
            let message = match decode_sample(&sample) {
                Ok(m @ (Message::Announce(_) | Message::Finish(_))) => m,
                Ok(other) => {
                    return d.reject(&k, format!("an unexpected {} message", other.name()))
                }
                Err(e) => return d.reject(&k, e),
            };
            let mut guard = lock(&c);
            let Some(core) = guard.as_mut().filter(|core| !core.done) else {
                return d.ignore(&k, "a message before joining or after the end");
            };
            core.last_heard = Instant::now();
            let result = match message {
                Message::Announce(a) => core.announce(&a, &d),
                Message::Finish(f) => {
                    core.done = true;
                    let _ = t.send(Event::Finished(f));
                    Ok(())
                }
                _ => Ok(()),
            };
            if let Err(e) = result {
                core.done = true;
                let _ = t.send(Event::Failed(e));
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to {announce_key}: {e}"))?;
    let alloc_key = keys.alloc();
    let (c, t, d, k) = (shared.clone(), tx.clone(), drops.clone(), alloc_key.clone());
    let _allocations = session
        .declare_subscriber(&alloc_key)
        .callback(move |sample| {
            let al = match decode_sample(&sample) {
                Ok(Message::Allocation(al)) => al,
                Ok(other) => {
                    return d.reject(&k, format!("an unexpected {} message", other.name()))
                }
                Err(e) => return d.reject(&k, e),
            };
            let mut guard = lock(&c);
            let Some(core) = guard.as_mut().filter(|core| !core.done) else {
                return d.ignore(&k, "a message before joining or after the end");
            };
            core.last_heard = Instant::now();
            if let Err(e) = core.allocation(&al, &d) {
                core.done = true;
                let _ = t.send(Event::Failed(e));
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to {alloc_key}: {e}"))?;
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

    let id = register(session, &keys, config, &drops).await?;
    let model = match &config.model {
        Some(model) => model.clone(),
        None => population::patient(config.seed, config.point, config.draw, &conditions, id)
            .map_err(|e| AgentError::Model {
                patient: id,
                message: e.to_string(),
            })?,
    };
    let policy = Policy::solve(&model, config.point.horizon);
    let stream = health_rng(
        config.seed,
        config.point.point,
        config.draw,
        config.trial,
        id,
    );
    let bid_pub = batched_publisher(session, keys.bid(id)).await?;
    let report_pub = batched_publisher(session, keys.report(id)).await?;
    *lock(&shared) = Some(Core {
        keys: keys.clone(),
        patient: Patient::admit(id),
        model,
        policy,
        stream,
        bid_pub,
        report_pub,
        next_step: 0,
        total_reward: 0.0,
        done: false,
        last_heard: Instant::now(),
    });
    let _token = session
        .liveliness()
        .declare_token(keys.agent_token(id))
        .await
        .map_err(|e| anyhow::anyhow!("declaring {}: {e}", keys.agent_token(id)))?;
    tracing::info!("patient {id} joined run {}", config.run);

    let outcome = loop {
        match tokio::time::timeout(Duration::from_millis(500), rx.recv()).await {
            Ok(Some(Event::Finished(f))) => {
                tracing::info!("patient {id}: run finished after {} steps", f.steps);
                break Ok(());
            }
            Ok(Some(Event::Failed(e))) => break Err(e),
            Ok(Some(Event::AuctioneerGone)) | Ok(None) => break Err(AgentError::AuctioneerLeft),
            Err(_) => {
                let idle = lock(&shared)
                    .as_ref()
                    .map_or(Duration::ZERO, |core| core.last_heard.elapsed());
                if idle > config.idle_timeout {
                    break Err(AgentError::Idle(config.idle_timeout));
                }
            }
        }
    };
    let core = lock(&shared).take();
    outcome?;
    let core = core.ok_or(AgentError::AuctioneerLeft)?;
    Ok(AgentSummary {
        patient: id,
        steps: core.next_step,
        total_reward: core.total_reward,
        discharged: core.patient.discharged,
        dropped: drops.dropped(),
        ignored: drops.ignored(),
    })
}

/// The agent's answer to one announcement (see [`Ask`]): what the patient
/// holds for the round's ask, through the rounds' one answer rule.
fn answer(
    patient: &Patient,
    model: &agent::PatientModel,
    policy: &Policy,
    announce: &Announce,
) -> Answer {
    let t = announce.step;
    let (held, attributes): (Vec<Bid>, _) = match announce.ask {
        Ask::Single(kind) | Ask::Iterative(kind) => (
            patient
                .request(model, policy, Request::Bid(kind), t)
                .into_iter()
                .collect(),
            None,
        ),
        // The heuristics serve every eligible patient: the "bid" only
        // declares the eligible resource, exactly as the simulator does.
        Ask::Attributes => (
            patient
                .request(model, policy, Request::Eligibility, t)
                .into_iter()
                .collect(),
            Some(patient.attributes(model)),
        ),
    };
    answer_round(patient.id, &held, attributes, announce)
}

/// Asks the auctioneer for a patient index until it answers or the join
/// timeout passes.
async fn register(
    session: &Session,
    keys: &Keys,
    config: &AgentConfig,
    drops: &Drops,
) -> Result<PatientId, AgentError> {
    let nonce: u64 = rand::rng().random();
    let request = Message::Register(Register {
        claim: config.patient,
        nonce,
        run: config.check(),
    });
    let bytes = super::encode(&request)?;
    let key = keys.register();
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
                    if let Some(claimed) = config.patient {
                        if claimed != patient {
                            return Err(AgentError::WrongPatient {
                                claimed,
                                given: patient,
                            });
                        }
                    }
                    return Ok(patient);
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
