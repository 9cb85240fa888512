//! `scenario replay`: a run recomputed from the auctioneer's log and its
//! deployment's patient cards alone, with no process and no scenario file.
//!
//! Two things come out of it:
//!
//! - the mechanism check: every logged step's rounds are played again with
//!   the auctioneer's own [`StepMachine`], each patient answering by the
//!   agents' own rule ([`agent::answer::answer`]) from the state its card's
//!   dynamics give it, and with the log's faults (who took part, who fell
//!   silent or was withdrawn in which round) applied as the auctioneer
//!   applied them; the grants must be the logged ones;
//! - the run's outcome: every patient moved through the logged steps by
//!   [`Patient::step`] with its card's uniforms, exactly as the simulator
//!   moves it, so that for a run without faults the outcome is
//!   `scenario simulate`'s, bit for bit.
//!
//! Pure: the command reads the files and hands the parsed log, ward and
//! cards to [`replay`].

use crate::config::method::Method;
use crate::sim::simulate::{PatientStep, TrialOutcome};
use agent::belief::BeliefMode;
use agent::card::PatientCard;
use agent::learner::Learner;
use agent::machine::Reply;
use agent::priced::PricedProblem;
use agent::{Patient, Policy};
use auctioneer::journal::{Journal, Standing, StepRecord};
use auctioneer::occupancy::Occupancy;
use auctioneer::rounds::{Next, Offer, StepMachine};
use auctioneer::Mechanism;
use protocol::market::MarketTotals;
use protocol::prices::{Prices, Tatonnement};
use protocol::ward::Ward;
use protocol::wire::{Announce, Answer};
use protocol::{Grant, PatientId, ResourceId};
use std::collections::BTreeSet;
use std::fmt;

/// A run recomputed from its log.
#[derive(Clone, Debug, PartialEq)]
pub struct Replayed {
    pub method: Method,
    pub patients: u32,
    pub draw: u32,
    pub trial: u32,
    /// The number of steps the log holds, all replayed.
    pub steps: u32,
    /// Rewards over the logged steps, the logged allocations, and the trace
    /// of every patient active before each step.
    pub outcome: TrialOutcome,
}

/// Which input an [`ReplayError::Input`] is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Subject {
    /// The auctioneer's log.
    Log,
    /// The deployment's ward.
    Ward,
    /// Patient `p`'s card (the `p`-th card given).
    Card(PatientId),
}

impl fmt::Display for Subject {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Subject::Log => f.write_str("the log"),
            Subject::Ward => f.write_str("the ward"),
            Subject::Card(p) => write!(f, "patient {p}'s card"),
        }
    }
}

/// Why a log cannot be replayed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ReplayError {
    /// The log, the ward and the cards do not belong together: bad input,
    /// naming the input, its field and both values.
    #[error("{subject}: field `{field}`: {message}")]
    Input {
        subject: Subject,
        field: String,
        message: String,
    },
    /// The log disagrees with the mechanism played on the cards' answers.
    #[error("step {step}: {message}")]
    Mismatch { step: u32, message: String },
}

fn input(subject: Subject, field: &str, message: String) -> ReplayError {
    ReplayError::Input {
        subject,
        field: field.to_string(),
        message,
    }
}

/// Checks that the log, the ward and the cards are of one run, and returns
/// the ward's mechanism.
fn check_inputs(
    journal: &Journal,
    ward: &Ward,
    cards: &[PatientCard],
) -> Result<Mechanism, ReplayError> {
    let start = &journal.start;
    let fields: [(&str, String, String); 7] = [
        ("run", start.run.clone(), ward.run.to_string()),
        ("ward", start.ward.clone(), ward.digest.clone()),
        ("mechanism", start.mechanism.clone(), ward.mechanism.clone()),
        (
            "patients",
            start.patients.to_string(),
            ward.patients.to_string(),
        ),
        (
            "resources",
            start.resources.to_string(),
            ward.resources.to_string(),
        ),
        (
            "horizon",
            start.horizon.to_string(),
            ward.horizon.to_string(),
        ),
        (
            "pathway_length",
            start.pathway_length.to_string(),
            ward.pathway_length.to_string(),
        ),
    ];
    if let Some((field, logged, given)) = fields.into_iter().find(|(_, a, b)| a != b) {
        return Err(input(
            Subject::Log,
            field,
            format!(
                "the log's start has {field} {logged}, but the deployment's ward has {field} {given}: the log is of another run"
            ),
        ));
    }
    let mechanism = Mechanism::from_name(&ward.mechanism).ok_or_else(|| {
        input(
            Subject::Ward,
            "mechanism",
            format!(
                "\"{}\" is not a bid mechanism this build knows (known: {})",
                ward.mechanism,
                Mechanism::ALL.map(Mechanism::name).join(", ")
            ),
        )
    })?;
    if cards.len() != ward.patients as usize {
        return Err(input(
            Subject::Ward,
            "patients",
            format!(
                "{} patients, but {} cards were given",
                ward.patients,
                cards.len()
            ),
        ));
    }
    for (i, card) in cards.iter().enumerate() {
        let i = i as PatientId;
        if card.patient != i {
            return Err(input(
                Subject::Card(i),
                "patient",
                format!("{}, but this is the card of patient {i}", card.patient),
            ));
        }
        if card.ward != *ward {
            return Err(input(
                Subject::Card(i),
                "ward.digest",
                format!(
                    "{}, but the deployment's ward has {}: a card of another ward",
                    card.ward.digest, ward.digest
                ),
            ));
        }
    }
    Ok(mechanism)
}

/// One patient as the replay moves it: its card, its solved MDP, its state.
struct Replica<'a> {
    card: &'a PatientCard,
    policy: Policy,
    patient: Patient,
    /// `beliefs = "learned"`: the patient's learner, fed the market totals
    /// the replayed steps give.
    learner: Option<Learner>,
    /// `beliefs = "priced"` on a ward that solves prices: the patient's
    /// priced problem, and the policy of the last solve replayed.
    pricer: Option<PricedProblem>,
    priced: Option<Policy>,
}

impl Replica<'_> {
    /// What the patient's process says to `announce`, as
    /// `agent::machine::AgentMachine::announce` decides: nothing once
    /// discharged or granted earlier in the step, its answer otherwise.
    fn answer(&self, announce: &Announce) -> Reply<Answer> {
        let id = self.patient.id;
        if !self.patient.present(announce.step, self.card.ward.horizon)
            || self.patient.holding(&self.card.model).is_some()
            || announce.granted.iter().any(|g| g.patient == id)
        {
            return Reply::Quiet;
        }
        let policy = match (&self.learner, &self.priced) {
            (Some(l), _) => l.policy(&self.policy),
            (None, Some(priced)) => priced,
            (None, None) => &self.policy,
        };
        Reply::Send(agent::answer::answer(
            &self.patient,
            &self.card.model,
            policy,
            announce,
        ))
    }
}

/// `[patient, resource]` pairs, as the log writes them.
fn pairs(grants: &[Grant]) -> Vec<[u32; 2]> {
    grants.iter().map(|g| [g.patient, g.resource]).collect()
}

/// The log's withdrawals as `(patient, round, answered)`: `answered` when
/// the patient's answer to that round had been accepted before it went.
fn withdrawals(record: &StepRecord) -> Vec<(PatientId, u32, bool)> {
    record
        .withdrawn
        .iter()
        .map(|&[p, r, answered]| (p, r, answered == 1))
        .collect()
}

/// Plays step `record.step`'s rounds again and returns the grants the
/// mechanism makes.
fn replay_step(
    machine: &mut StepMachine,
    mechanism: Mechanism,
    replicas: &[Replica<'_>],
    record: &StepRecord,
    occupancy: &Occupancy,
    free: &[u32],
) -> Result<Vec<Grant>, ReplayError> {
    let t = record.step;
    let mismatch = |message: String| ReplayError::Mismatch { step: t, message };
    if let Some(&p) = record
        .active
        .iter()
        .find(|&&p| !occupancy.is_due(p, t) || occupancy.is_busy(p, t))
    {
        return Err(mismatch(format!(
            "the log has patient {p} taking part, but it is {} at this step",
            if occupancy.is_due(p, t) {
                "busy with a use"
            } else {
                "not in its own horizon (arrival to arrival + horizon)"
            }
        )));
    }
    let withdrawn = withdrawals(record);
    let mut announce = machine.start_with(t, record.active.iter().copied().collect(), free);
    let grants = loop {
        let r = announce.round;
        let waited: BTreeSet<PatientId> = machine.waiting().into_iter().collect();
        for &[p, round] in &record.silent {
            if round == r && !waited.contains(&p) {
                return Err(mismatch(format!(
                    "the log has patient {p} silent in round {r}, but that round does not wait for it"
                )));
            }
        }
        for &p in &waited {
            let withdrawal = withdrawn
                .iter()
                .find(|&&(q, round, _)| q == p && round == r)
                .map(|&(_, _, answered)| answered);
            let silent = record.silent.iter().any(|&[q, round]| q == p && round == r);
            let reply = match withdrawal {
                Some(false) => Reply::Quiet,
                _ if silent => Reply::Quiet,
                _ => replicas[p as usize].answer(&announce),
            };
            match reply {
                Reply::Send(answer) => match machine.offer(p, answer) {
                    Ok(Offer::Accepted) => {}
                    other => {
                        return Err(mismatch(format!(
                            "round {r}: patient {p}'s answer is not taken ({other:?})"
                        )))
                    }
                },
                // A patient that stays quiet is given up at the round's
                // deadline (a withdrawal below takes it out as well).
                Reply::Quiet | Reply::Stale { .. } | Reply::Wait | Reply::Invalid(_) => {
                    machine.give_up(p)
                }
            }
        }
        // Withdrawals, of waited patients and of any other (one granted in
        // an earlier round, or not waited for at all).
        for &(p, round, _) in &withdrawn {
            if round == r {
                machine.depart(p);
            }
        }
        if !machine.is_complete() {
            return Err(mismatch(format!(
                "round {r} still waits for patients {:?}",
                machine.waiting()
            )));
        }
        match machine.advance() {
            Ok(Next::Round(next)) => announce = next,
            Ok(Next::Allocate(allocation)) => break allocation.grants,
            Err(e) => {
                return Err(mismatch(format!(
                    "{mechanism} refused the round's answers: {e}"
                )))
            }
        }
    };
    let seen_rounds = machine.round() + 1;
    let logged: Vec<Grant> = record.grants().collect();
    if logged != grants {
        return Err(mismatch(format!(
            "the log grants {:?}, but {mechanism} on the cards' answers grants {:?} ([patient, resource] pairs)",
            record.grants,
            pairs(&grants)
        )));
    }
    if record.rounds != seen_rounds {
        return Err(mismatch(format!(
            "the log has {} rounds, but {mechanism} took {seen_rounds}",
            record.rounds
        )));
    }
    let late = record
        .silent
        .iter()
        .map(|&[p, r]| ("silent", p, r))
        .chain(withdrawn.iter().map(|&(p, r, _)| ("withdrawn", p, r)))
        .find(|&(_, _, r)| r >= seen_rounds);
    if let Some((what, p, r)) = late {
        return Err(mismatch(format!(
            "the log has patient {p} {what} in round {r}, but the step had {seen_rounds} rounds"
        )));
    }
    Ok(grants)
}

/// Solves step `t`'s prices again, as the auctioneer solved them: every
/// round's demands from the replicas' own problems in patient order, of
/// the patients still in the run (not out for good by `t`) whose own
/// horizon goes on, less those the log names as missing in that round,
/// from the last solve's prices; the result must be the logged one, to
/// the bit.
fn replay_prices(
    journal: &Journal,
    ward: &Ward,
    replicas: &[Replica<'_>],
    departed: &[Option<u32>],
    t: u32,
    previous: Option<&Prices>,
) -> Result<Prices, ReplayError> {
    let mismatch = |message: String| ReplayError::Mismatch { step: t, message };
    let Some(settings) = ward.priced else {
        return Err(mismatch("prices on a ward that solves none".to_string()));
    };
    let Some(record) = journal.solves.iter().find(|s| s.step == t) else {
        return Err(mismatch(
            "the ward solves the prices here, but the log holds no solve of this step".to_string(),
        ));
    };
    if record.rounds != settings.rounds {
        return Err(mismatch(format!(
            "the log's solve took {} rounds, but the ward's settings take {}",
            record.rounds, settings.rounds
        )));
    }
    let copies = ward.all_copies();
    let mut tatonnement =
        Tatonnement::new(settings, t, ward.run_steps().saturating_sub(t), &copies);
    if let Some(previous) = previous {
        tatonnement = tatonnement.starting_from(previous);
    }
    while !tatonnement.done() {
        let round = tatonnement.round();
        for (p, r) in replicas.iter().enumerate() {
            let id = p as PatientId;
            let counted = departed[p].is_none_or(|s| s > t)
                && !r.patient.has_ended(t, ward.horizon)
                && !record.missing.contains(&[id, round]);
            if let (true, Some(problem)) = (counted, &r.pricer) {
                let demand = problem.demand_at(&r.patient, t, tatonnement.prices());
                tatonnement.add(&demand);
            }
        }
        tatonnement.end_round();
    }
    let result = tatonnement.result();
    if result != record.prices {
        return Err(mismatch(format!(
            "the log's prices {:?} are not the replayed solve's {:?}",
            record.prices.prices, result.prices
        )));
    }
    Ok(result)
}

/// Recomputes the run `journal` logs from the deployment's `ward` and
/// `cards` (card `p` is patient `p`'s): checks every logged step's grants
/// against the mechanism and moves every patient through the logged steps.
/// An unfinished log is replayed as far as it goes.
pub fn replay(
    journal: &Journal,
    ward: &Ward,
    cards: &[PatientCard],
) -> Result<Replayed, ReplayError> {
    let mechanism = check_inputs(journal, ward, cards)?;
    let n = cards.len();
    let mut replicas: Vec<Replica<'_>> = cards
        .iter()
        .map(|card| Replica {
            card,
            policy: card.solve(),
            patient: Patient::admit_at(card.patient, ward.arrival_of(card.patient)),
            learner: (card.beliefs == BeliefMode::Learned).then(|| Learner::new(&card.model)),
            pricer: ward
                .priced
                .filter(|_| card.beliefs == BeliefMode::Priced)
                .map(|settings| {
                    PricedProblem::with_plan(
                        &card.model,
                        ward.arrival_of(card.patient),
                        ward.horizon,
                        settings.plan,
                    )
                }),
            priced: None,
        })
        .collect();
    let mut last_solve: Option<Prices> = None;
    let mut machine = StepMachine::new(mechanism, n, ward.resources as usize)
        .declaring(ward.pathway_length as usize);
    let mut occupancy = Occupancy::new(ward);
    let departed: Vec<Option<u32>> = journal
        .standing
        .iter()
        .map(|s| match *s {
            Standing::Departed { step } => Some(step),
            _ => None,
        })
        .collect();
    let mut rewards = vec![0.0; n];
    let mut trace = Vec::new();
    let mut granted: Vec<Option<ResourceId>> = vec![None; n];
    let mut totals = MarketTotals::new(ward.resources);
    for record in &journal.steps {
        let t = record.step;
        // A learning patient's belief for step t: the totals of steps 0..t.
        for r in replicas.iter_mut() {
            if let (Some(l), false) = (&mut r.learner, r.patient.discharged) {
                l.observe(&r.card.model, ward.horizon, &totals);
            }
        }
        // The prices solved before the step's bids, and each priced
        // patient's policy at them, as its process forms it.
        if ward.priced.is_some_and(|s| s.resolves_at(t)) {
            let prices =
                replay_prices(journal, ward, &replicas, &departed, t, last_solve.as_ref())?;
            for r in replicas.iter_mut() {
                if let Some(problem) = &r.pricer {
                    r.priced = Some(problem.policy(&r.card.model, &r.patient, t, &prices));
                }
            }
            last_solve = Some(prices);
        }
        // The free copies as the auctioneer counts them: a patient out for
        // good holds nothing from the step it left.
        let free = occupancy.free(t, |p| {
            departed[p as usize].is_none_or(|s| s > t) && !replicas[p as usize].patient.discharged
        });
        let grants = replay_step(
            &mut machine,
            mechanism,
            &replicas,
            record,
            &occupancy,
            &free,
        )?;
        occupancy.grant(t, grants.iter().copied());
        let market = machine.market();
        if !record.market.resources.is_empty() && record.market != *market {
            return Err(ReplayError::Mismatch {
                step: t,
                message: format!(
                    "the log's market statistics {:?} are not the replayed step's {:?}",
                    record.market.resources, market.resources
                ),
            });
        }
        totals.add(market);
        granted.iter_mut().for_each(|g| *g = None);
        for g in &grants {
            granted[g.patient as usize] = Some(g.resource);
        }
        // Every patient within its own horizon moves, active or not, as
        // the simulator moves it, with its own step's uniform.
        for (i, r) in replicas.iter_mut().enumerate() {
            let Some(own) = r.patient.own_time(t).filter(|&own| own < ward.horizon) else {
                continue;
            };
            let u = r.card.health_uniforms[own as usize];
            let was_active = r.patient.active();
            let outcome = r.patient.step_in(&r.card.model, granted[i], u);
            rewards[i] += outcome.reward;
            if was_active {
                trace.push(PatientStep {
                    step: t,
                    patient: r.patient.id,
                    granted: granted[i].is_some(),
                    outcome,
                });
            }
        }
    }
    Ok(Replayed {
        method: Method::Auction(mechanism),
        patients: ward.patients,
        draw: ward.draw,
        trial: ward.trial,
        steps: journal.logged(),
        outcome: TrialOutcome {
            rewards,
            allocations: journal.allocations(),
            trace,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Scenario;
    use crate::live::deploy::{self, TrustOptions};
    use crate::output::report;
    use crate::sim::simulate::Simulator;
    use crate::world::population::Population;
    use crate::world::trial::{Sizes, Trial};
    use agent::machine::AgentMachine;
    use auctioneer::journal::{FinishRecord, Record, StartRecord, JOURNAL_FORMAT};
    use protocol::keys::RunId;
    use std::path::Path;

    /// Six patients for three resources, two on each pathway: contention
    /// from the first step.
    const SCENARIO: &str = r#"
        name = "replay"
        patients = 6
        resources = 3
        conditions = 3
        pathway_length = 2
        horizon = 16
        draws = 1
        trials = 1
        mechanisms = ["regret-iterative"]
        seed = 11
    "#;

    fn trial() -> Trial {
        let f = Path::new("replay.toml");
        let s = Scenario::parse(SCENARIO, f).expect("a valid scenario");
        let sizes = Sizes {
            patients: 6,
            resources: None,
            pathway_length: None,
            beliefs: None,
            rate: None,
        };
        Trial::resolve(f, s, sizes, 0, 0).expect("a valid trial")
    }

    /// The deployment of the trial under `mechanism`, as run `run`, and
    /// the in-process simulator's outcome of the same trial.
    fn fixture(mechanism: Mechanism, run: &str) -> (Ward, Vec<PatientCard>, TrialOutcome) {
        let trial = trial();
        let run = RunId::new(run).expect("a run id");
        let d =
            deploy::build(&trial, mechanism, run, &[], &TrustOptions::default()).expect("deploys");
        let population =
            Population::draw(trial.scenario.seed, trial.point, trial.draw).expect("draws");
        let simulated = Simulator::new()
            .run(&population, Method::Auction(mechanism), trial.trial, true)
            .expect("simulates");
        (d.ward, d.cards, simulated)
    }

    fn start(ward: &Ward) -> StartRecord {
        StartRecord {
            format: JOURNAL_FORMAT,
            run: ward.run.to_string(),
            mechanism: ward.mechanism.clone(),
            patients: ward.patients,
            resources: ward.resources,
            horizon: ward.horizon,
            pathway_length: ward.pathway_length,
            ward: ward.digest.clone(),
            run_steps: Some(ward.run_steps()).filter(|&s| s != ward.horizon),
            copies: ward.copies.clone(),
        }
    }

    /// A log: the start, one allocation line per step, the finish.
    fn log_text(start: StartRecord, steps: Vec<StepRecord>) -> String {
        let n = steps.len() as u32;
        let mut text = Record::Start(start).to_line() + "\n";
        for s in steps {
            text += &(Record::Allocation(s).to_line() + "\n");
        }
        let finish = Record::Finish(FinishRecord {
            steps: n,
            complete: true,
            ..FinishRecord::default()
        });
        text + &finish.to_line() + "\n"
    }

    fn parse(text: &str) -> Journal {
        Journal::parse(text).expect("a valid log")
    }

    /// The log of the simulator's run: every patient active in every step
    /// the simulator made (a discharged one stays quiet and is given up),
    /// its grants, one round each (a patient holds at most one bid, on its
    /// one eligible resource, so no iterative round has a second), no
    /// silence.
    fn simulated_log(ward: &Ward, simulated: &TrialOutcome) -> String {
        let steps = simulated
            .trace
            .iter()
            .map(|s| s.step + 1)
            .max()
            .unwrap_or(0);
        let records = (0..steps)
            .map(|t| StepRecord {
                step: t,
                rounds: 1,
                grants: simulated
                    .allocations
                    .iter()
                    .filter(|(s, _)| *s == t)
                    .map(|(_, g)| [g.patient, g.resource])
                    .collect(),
                active: (0..ward.patients).collect(),
                ..StepRecord::default()
            })
            .collect();
        log_text(start(ward), records)
    }

    /// What the auctioneer logs when the real agents' machines answer the
    /// rounds of `StepMachine`: a patient is left out of a step where
    /// `absent(step, patient)`, or withdrawn in `(step, patient, round,
    /// answered)` (after its answer was accepted when `answered`). Returns
    /// the log and every agent's total reward.
    fn driven_log(
        ward: &Ward,
        cards: &[PatientCard],
        mechanism: Mechanism,
        absent: &dyn Fn(u32, PatientId) -> bool,
        withdraw: &[(u32, PatientId, u32, bool)],
    ) -> (String, Vec<f64>) {
        let n = cards.len();
        let mut agents: Vec<AgentMachine> = cards.iter().map(AgentMachine::new).collect();
        let mut machine = StepMachine::new(mechanism, n, ward.resources as usize)
            .declaring(ward.pathway_length as usize);
        let mut occupancy = Occupancy::new(ward);
        let mut records = Vec::new();
        for t in 0..ward.run_steps() {
            // As the auctioneer: nobody left now or later ends the run.
            if (0..n as PatientId)
                .all(|p| agents[p as usize].discharged() || occupancy.has_ended(p, t))
            {
                break;
            }
            let active: Vec<PatientId> = (0..n as PatientId)
                .filter(|&p| {
                    !agents[p as usize].discharged()
                        && !absent(t, p)
                        && occupancy.is_due(p, t)
                        && !occupancy.is_busy(p, t)
                })
                .collect();
            let free = occupancy.free(t, |p| !agents[p as usize].discharged());
            let mut announce = machine.start_with(t, active.iter().copied().collect(), &free);
            let (mut silent, mut withdrawn) = (Vec::new(), Vec::new());
            let allocation = loop {
                let r = announce.round;
                for p in machine.waiting() {
                    let w = withdraw
                        .iter()
                        .find(|w| (w.0, w.1, w.2) == (t, p, r))
                        .map(|w| w.3);
                    if w == Some(false) {
                        machine.depart(p);
                        withdrawn.push([p, r, 0]);
                        continue;
                    }
                    match agents[p as usize].announce(&announce).expect("current") {
                        Reply::Send(a) => assert_eq!(machine.offer(p, a), Ok(Offer::Accepted)),
                        _ => {
                            machine.give_up(p);
                            silent.push([p, r]);
                        }
                    }
                    if w == Some(true) {
                        machine.depart(p);
                        withdrawn.push([p, r, 1]);
                    }
                }
                match machine.advance().expect("allocates") {
                    Next::Round(a) => announce = a,
                    Next::Allocate(al) => break al,
                }
            };
            for agent in &mut agents {
                agent.allocation(&allocation).expect("current");
            }
            occupancy.grant(t, allocation.grants.iter().copied());
            records.push(StepRecord {
                step: t,
                rounds: machine.round() + 1,
                grants: pairs(&allocation.grants),
                active,
                silent,
                withdrawn,
                ..StepRecord::default()
            });
        }
        let totals = agents.iter().map(AgentMachine::total_reward).collect();
        (log_text(start(ward), records), totals)
    }

    fn bits(rewards: &[f64]) -> Vec<u64> {
        rewards.iter().map(|r| r.to_bits()).collect()
    }

    fn document(r: &Replayed) -> String {
        report::simulate_json(r.patients, r.method, r.draw, r.trial, &r.outcome).to_string()
    }

    #[test]
    fn replay_of_a_run_without_faults_is_the_simulators_outcome() {
        for mechanism in Mechanism::ALL {
            let (ward, cards, simulated) = fixture(mechanism, "replay");
            assert!(!simulated.allocations.is_empty(), "{mechanism}: grants");
            let replayed = replay(&parse(&simulated_log(&ward, &simulated)), &ward, &cards)
                .unwrap_or_else(|e| panic!("{mechanism}: {e}"));
            assert_eq!(bits(&replayed.outcome.rewards), bits(&simulated.rewards));
            assert_eq!(replayed.outcome, simulated, "{mechanism}");
            let method = Method::Auction(mechanism);
            assert_eq!(
                (
                    replayed.method,
                    replayed.patients,
                    replayed.draw,
                    replayed.trial
                ),
                (method, 6, 0, 0)
            );
            let expected = report::simulate_json(6, method, 0, 0, &simulated).to_string();
            assert_eq!(document(&replayed), expected, "{mechanism}");
            // The real agents' machines on the auctioneer's rounds log the
            // same run, and earn what the replay says.
            let (log, totals) = driven_log(&ward, &cards, mechanism, &|_, _| false, &[]);
            let driven = replay(&parse(&log), &ward, &cards).expect("replays");
            assert_eq!(driven.outcome, simulated, "{mechanism}");
            assert_eq!(bits(&totals), bits(&simulated.rewards), "{mechanism}");
        }
    }

    /// A ward with every feature beyond the paper's, shared with the
    /// network tests (`tests/data/ward-beyond.toml`).
    const WARD_SCENARIO: &str = include_str!("../../../tests/data/ward-beyond.toml");

    /// [`fixture`] of [`WARD_SCENARIO`].
    fn ward_fixture(mechanism: Mechanism) -> (Ward, Vec<PatientCard>, TrialOutcome) {
        let f = Path::new("replay-ward.toml");
        let s = Scenario::parse(WARD_SCENARIO, f).expect("a valid scenario");
        let sizes = Sizes {
            patients: 7,
            resources: None,
            pathway_length: None,
            beliefs: None,
            rate: None,
        };
        let trial = Trial::resolve(f, s, sizes, 0, 0).expect("a valid trial");
        let run = RunId::new("replay-ward").expect("a run id");
        let d =
            deploy::build(&trial, mechanism, run, &[], &TrustOptions::default()).expect("deploys");
        let population = Population::draw_in(
            trial.scenario.seed,
            trial.point,
            &trial.scenario.ward,
            trial.draw,
        )
        .expect("draws");
        let simulated = Simulator::new()
            .run(&population, Method::Auction(mechanism), trial.trial, true)
            .expect("simulates");
        (d.ward, d.cards, simulated)
    }

    /// The real agents' machines on the auctioneer's rounds, with the
    /// auctioneer's count of who is due, who is busy and the free copies
    /// (`Occupancy`), log exactly the simulator's run on a ward beyond the
    /// paper's, for every mechanism; the replay of that log is the
    /// simulator's outcome to the bit.
    #[test]
    fn a_ward_beyond_the_papers_runs_over_the_wire_as_in_process() {
        let mut second_rounds = 0;
        for mechanism in Mechanism::ALL {
            let (ward, cards, simulated) = ward_fixture(mechanism);
            assert!(!ward.is_spec() && ward.run_steps() == 13 + 8);
            assert!(
                cards.iter().any(|c| !c.model.after.is_empty()),
                "partial orders on the cards"
            );
            assert!(!simulated.allocations.is_empty(), "{mechanism}: grants");
            let (log, totals) = driven_log(&ward, &cards, mechanism, &|_, _| false, &[]);
            let journal = parse(&log);
            second_rounds += journal.steps.iter().filter(|s| s.rounds > 1).count();
            // Nobody in the ward at steps 3..10 before patient 3 arrives
            // unless someone stays: still, every step is logged once.
            assert!(journal
                .steps
                .iter()
                .enumerate()
                .all(|(t, s)| s.step == t as u32));
            let driven =
                replay(&journal, &ward, &cards).unwrap_or_else(|e| panic!("{mechanism}: {e}"));
            assert_eq!(driven.outcome, simulated, "{mechanism}");
            assert_eq!(bits(&totals), bits(&simulated.rewards), "{mechanism}");
            assert_eq!(bits(&driven.outcome.rewards), bits(&simulated.rewards));
        }
        assert!(
            second_rounds > 0,
            "the iterative auctions need second rounds here"
        );
    }

    /// A log that has a busy patient, or one not yet arrived, take part is
    /// refused, naming the step and the patient.
    #[test]
    fn replay_refuses_a_busy_or_absent_patient_taking_part() {
        let (ward, cards, _) = ward_fixture(Mechanism::Fcfs);
        let (log, _) = driven_log(&ward, &cards, Mechanism::Fcfs, &|_, _| false, &[]);
        let mut journal = parse(&log);
        journal.steps[0].active.push(6);
        let err = replay(&journal, &ward, &cards).expect_err("patient 6 arrives at 13");
        assert!(
            err.to_string().starts_with(
                "step 0: the log has patient 6 taking part, but it is not in its own horizon"
            ),
            "{err}"
        );
    }

    #[test]
    fn replay_refuses_a_log_whose_grants_the_mechanism_does_not_make() {
        for mechanism in [Mechanism::RegretIterative, Mechanism::Fcfs] {
            let (ward, cards, simulated) = fixture(mechanism, "replay");
            let mut journal = parse(&simulated_log(&ward, &simulated));
            // Move the first grant to a patient granted nothing that step.
            let (t, step) = journal
                .steps
                .iter_mut()
                .enumerate()
                .find(|(_, s)| !s.grants.is_empty())
                .expect("a step with a grant");
            let logged = step.grants.clone();
            let other = (0..ward.patients)
                .find(|&q| step.grants.iter().all(|g| g[0] != q))
                .expect("a patient granted nothing");
            step.grants[0][0] = other;
            step.grants.sort_unstable();
            let tampered = format!("{:?}", step.grants);
            let err = replay(&journal, &ward, &cards).expect_err("tampered");
            let ReplayError::Mismatch { step, message } = &err else {
                panic!("a mismatch: {err}")
            };
            assert_eq!(*step, t as u32);
            let text = err.to_string();
            assert!(text.starts_with(&format!("step {t}: ")), "{text}");
            assert!(message.contains(&tampered), "{message}");
            assert!(message.contains(&format!("grants {logged:?}")), "{message}");
        }
    }

    #[test]
    fn replay_follows_a_patient_left_out_of_some_steps() {
        let mechanism = Mechanism::RegretIterative;
        let (ward, cards, simulated) = fixture(mechanism, "replay");
        // The first patient granted in step 0 is out for steps 0..3.
        let x = simulated
            .allocations
            .iter()
            .find(|(t, _)| *t == 0)
            .expect("a grant in step 0")
            .1
            .patient;
        let absent = |t: u32, p: PatientId| p == x && t < 3;
        let (log, totals) = driven_log(&ward, &cards, mechanism, &absent, &[]);
        let journal = parse(&log);
        assert!(!journal.steps[0].active.contains(&x));
        let replayed = replay(&journal, &ward, &cards).expect("the grants check passes");
        assert_eq!(bits(&replayed.outcome.rewards), bits(&totals));
        assert_eq!(replayed.outcome.allocations, journal.allocations());
        assert!(replayed
            .outcome
            .allocations
            .iter()
            .all(|(t, g)| !(g.patient == x && *t < 3)));
        assert_ne!(replayed.outcome.rewards, simulated.rewards);
        // Had x taken part in step 0 it would have won, as it did without
        // the fault: a log that says so is refused.
        let mut claimed = journal.clone();
        claimed.steps[0].active = (0..ward.patients).collect();
        let err = replay(&claimed, &ward, &cards).expect_err("x bids");
        assert!(
            matches!(err, ReplayError::Mismatch { step: 0, .. }),
            "{err}"
        );
    }

    #[test]
    fn replay_applies_withdrawals_with_or_without_the_answer() {
        let none = |_: u32, _: PatientId| false;
        for mechanism in [Mechanism::RegretIterative, Mechanism::Fcfs] {
            let (ward, cards, simulated) = fixture(mechanism, "replay");
            let mut told_apart = false;
            // Withdraw each patient granted in the fault-free run, in the
            // step it was granted, after or before its answer.
            for &(t, g) in &simulated.allocations {
                let x = g.patient;
                let logs: Vec<Journal> = [true, false]
                    .into_iter()
                    .map(|answered| {
                        let withdraw = [(t, x, 0, answered)];
                        let (log, totals) = driven_log(&ward, &cards, mechanism, &none, &withdraw);
                        let journal = parse(&log);
                        let replayed = replay(&journal, &ward, &cards).expect("replays");
                        assert_eq!(bits(&replayed.outcome.rewards), bits(&totals));
                        assert!(journal.steps[t as usize].grants.iter().all(|g| g[0] != x));
                        journal
                    })
                    .collect();
                // Withdrawn after its answer, x's bid still took its
                // resource in the round's resolution and nobody got it;
                // withdrawn before, the resource may go to another bidder:
                // then the flag is what tells the two logs apart.
                let step = t as usize;
                if logs[0].steps[step].grants == logs[1].steps[step].grants {
                    continue;
                }
                let mut flipped = logs[0].clone();
                flipped.steps[step].withdrawn = vec![[x, 0, 0]];
                let err = replay(&flipped, &ward, &cards).expect_err("another allocation");
                assert!(
                    matches!(err, ReplayError::Mismatch { step, .. } if step == t),
                    "{err}"
                );
                told_apart = true;
                break;
            }
            assert!(
                told_apart,
                "{mechanism}: no withdrawal that frees a resource"
            );
        }
    }

    #[test]
    fn replay_refuses_a_log_cards_or_ward_of_another_run() {
        let (ward, cards, simulated) = fixture(Mechanism::Fcfs, "replay");
        let (_, other_cards, _) = fixture(Mechanism::Fcfs, "other");
        let journal = parse(&simulated_log(&ward, &simulated));
        let field_of = |e: ReplayError| match e {
            ReplayError::Input { subject, field, .. } => (subject, field),
            other => panic!("bad input, not {other}"),
        };
        // A start field that differs is named, with both values.
        type Change = Box<dyn Fn(&mut StartRecord)>;
        let cases: Vec<(Change, &str)> = vec![
            (Box::new(|s| s.run = "other".into()), "run"),
            (Box::new(|s| s.ward = "sha256:00".into()), "ward"),
            (
                Box::new(|s| s.mechanism = "regret-single".into()),
                "mechanism",
            ),
            (Box::new(|s| s.horizon += 1), "horizon"),
            (Box::new(|s| s.resources += 1), "resources"),
        ];
        for (change, field) in cases {
            let mut j = journal.clone();
            change(&mut j.start);
            let err = replay(&j, &ward, &cards).expect_err(field);
            let text = err.to_string();
            assert_eq!(field_of(err), (Subject::Log, field.to_string()), "{text}");
        }
        let mut j = journal.clone();
        j.start.ward = "sha256:00".into();
        let text = replay(&j, &ward, &cards).expect_err("digest").to_string();
        assert!(
            text.contains(&format!(
                "ward sha256:00, but the deployment's ward has ward {}",
                ward.digest
            )),
            "{text}"
        );
        // A card of another run's ward, a card in the wrong place, a card
        // missing.
        let mut mixed = cards.clone();
        mixed[2] = other_cards[2].clone();
        let err = replay(&journal, &ward, &mixed).expect_err("another ward");
        assert_eq!(field_of(err), (Subject::Card(2), "ward.digest".to_string()));
        let mut swapped = cards.clone();
        swapped.swap(0, 1);
        let err = replay(&journal, &ward, &swapped).expect_err("swapped");
        assert_eq!(field_of(err), (Subject::Card(0), "patient".to_string()));
        let err = replay(&journal, &ward, &cards[..5]).expect_err("missing");
        assert_eq!(field_of(err), (Subject::Ward, "patients".to_string()));
    }

    #[test]
    fn replay_of_an_unfinished_log_goes_as_far_as_it_goes() {
        let (ward, cards, simulated) = fixture(Mechanism::RegretIterative, "replay");
        let text = simulated_log(&ward, &simulated);
        // The first three steps, then a torn line.
        let lines: Vec<&str> = text.lines().take(4).collect();
        let cut = lines.join("\n") + "\n{\"event\":\"allocation\",\"st";
        let journal = parse(&cut);
        assert!(journal.torn.is_some() && journal.finish.is_none());
        let replayed = replay(&journal, &ward, &cards).expect("replays");
        assert_eq!(replayed.steps, 3);
        assert!(replayed.outcome.trace.iter().all(|s| s.step < 3));
        let first: Vec<_> = simulated.trace.iter().filter(|s| s.step < 3).collect();
        assert_eq!(replayed.outcome.trace.iter().collect::<Vec<_>>(), first);
    }
}
