//! One patient's side of a run as a sans-I/O state machine: an announcement
//! in, an answer out; an allocation in, a report out. No zenoh, no clock, no
//! files: the agent's process (`service`) feeds it the messages it hears and
//! publishes what it returns, and the tests drive it directly.

use crate::answer::answer;
use crate::belief::BeliefMode;
use crate::card::PatientCard;
use crate::learner::Learner;
use crate::model::PatientModel;
use crate::patient::Patient;
use crate::priced::PricedProblem;
use crate::solver::Policy;
use protocol::market::MarketTotals;
use protocol::prices::{PriceSettings, Prices};
use protocol::wire::{Allocation, Announce, Answer, Demand, History, Market, PriceRound, Report};
use protocol::{PatientId, ResourceId};

/// What a message asks the process to do.
#[derive(Clone, Debug, PartialEq)]
pub enum Reply<T> {
    /// Publish this.
    Send(T),
    /// Nothing to say: the patient is discharged, or was granted a
    /// resource earlier in this step.
    Quiet,
    /// A message of a step already done (a repeat, or a late copy): to be
    /// counted and ignored.
    Stale { step: u32 },
    /// A learning patient holds the announcement until the market
    /// statistics of the step before it come (they are published before
    /// that step's allocation, so this is a reordering, or a loss that the
    /// next step's statistics mend).
    Wait,
    /// A message that cannot be of this run (market statistics of another
    /// ward's size): to be counted and dropped.
    Invalid(String),
}

/// What a patient says to a [`PriceRound`]: its demand for a round, or,
/// once the solve's result frees an announcement it held, its answer.
#[derive(Clone, Debug, PartialEq)]
pub enum Priced {
    Demand(Demand),
    Answer(Answer),
}

/// `beliefs = "priced"` on a ward that solves prices: the patient's
/// priced problem, and the policy of the last solve it heard.
#[derive(Clone, Debug)]
struct Pricing {
    settings: PriceSettings,
    problem: PricedProblem,
    /// The last solve's step and the policy its prices give.
    solved: Option<(u32, Policy)>,
}

/// Why the patient cannot go on with the run.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum MachineError {
    #[error("missed the allocation of step {expected}: received a message for step {found}")]
    Missed { expected: u32, found: u32 },
    #[error("an allocation for step {step}, past the ward's run of {horizon} steps")]
    PastHorizon { step: u32, horizon: u32 },
    #[error("the auctioneer's log holds {logged} steps, but this patient has applied {applied}: the auctioneer lost its log (restarted without it, or with another file); refusing to go on with a run whose record is gone")]
    LogBehind { logged: u32, applied: u32 },
}

/// A patient taking part in a run.
#[derive(Clone, Debug)]
pub struct AgentMachine {
    patient: Patient,
    model: PatientModel,
    policy: Policy,
    uniforms: Vec<f64>,
    /// The step whose allocation comes next.
    next_step: u32,
    total_reward: f64,
    /// Whether any announcement of the run has come yet.
    heard: bool,
    /// `beliefs = "learned"`: the patient's learner, the newest market
    /// totals heard, and an announcement held until they cover the steps
    /// before it.
    learner: Option<Learner>,
    totals: MarketTotals,
    held: Option<Announce>,
    /// The patient's own horizon, and the steps of the whole run (its
    /// last arrival plus the horizon: the horizon on the paper's ward,
    /// docs/model.md §10.6).
    horizon: u32,
    run_steps: u32,
    /// `beliefs = "priced"`, where the ward solves prices.
    pricing: Option<Pricing>,
    resources: usize,
}

impl AgentMachine {
    /// The patient at the start of the run (it arrives at the ward's
    /// arrival step for it), its MDP solved for the ward's horizon.
    pub fn new(card: &PatientCard) -> AgentMachine {
        AgentMachine {
            patient: Patient::admit_at(card.patient, card.ward.arrival_of(card.patient)),
            policy: card.solve(),
            model: card.model.clone(),
            uniforms: card.health_uniforms.clone(),
            next_step: 0,
            total_reward: 0.0,
            heard: false,
            learner: (card.beliefs == BeliefMode::Learned).then(|| Learner::new(&card.model)),
            totals: MarketTotals::new(card.ward.resources),
            held: None,
            horizon: card.ward.horizon,
            run_steps: card.ward.run_steps(),
            pricing: card
                .ward
                .priced
                .filter(|_| card.beliefs == BeliefMode::Priced)
                .map(|settings| Pricing {
                    settings,
                    problem: PricedProblem::with_plan(
                        &card.model,
                        card.ward.arrival_of(card.patient),
                        card.ward.horizon,
                        settings.plan,
                    ),
                    solved: None,
                }),
            resources: card.ward.resources as usize,
        }
    }

    /// How many times a learning patient solved its MDP again (0 for the
    /// other modes).
    pub fn solves(&self) -> u32 {
        self.learner.as_ref().map_or(0, Learner::solves)
    }

    /// Whether the run has started for this patient: an announcement came.
    pub fn heard_any(&self) -> bool {
        self.heard
    }

    pub fn patient(&self) -> PatientId {
        self.patient.id
    }

    /// The number of allocations applied so far.
    pub fn steps(&self) -> u32 {
        self.next_step
    }

    pub fn total_reward(&self) -> f64 {
        self.total_reward
    }

    pub fn discharged(&self) -> bool {
        self.patient.discharged
    }

    /// Whether a message of `step` is for the step under way.
    fn current(&self, step: u32) -> Result<bool, MachineError> {
        match step.cmp(&self.next_step) {
            std::cmp::Ordering::Less => Ok(false),
            std::cmp::Ordering::Equal => Ok(true),
            std::cmp::Ordering::Greater => Err(MachineError::Missed {
                expected: self.next_step,
                found: step,
            }),
        }
    }

    /// The answer to a round's announcement.
    pub fn announce(&mut self, a: &Announce) -> Result<Reply<Answer>, MachineError> {
        self.heard = true;
        if !self.current(a.step)? {
            return Ok(Reply::Stale { step: a.step });
        }
        if !self.takes_part(a) {
            return Ok(Reply::Quiet);
        }
        if let Some(pricing) = &self.pricing {
            // A step the prices are solved at is bid from that solve's
            // prices: its result may come after the announcement (another
            // key), and the announcement waits for it.
            let solved = pricing.solved.as_ref().map(|(t, _)| *t);
            if pricing.settings.resolves_at(a.step) && solved != Some(a.step) {
                self.held = Some(a.clone());
                return Ok(Reply::Wait);
            }
            let policy = pricing.solved.as_ref().map_or(&self.policy, |(_, p)| p);
            return Ok(Reply::Send(answer(&self.patient, &self.model, policy, a)));
        }
        let policy = match &mut self.learner {
            None => &self.policy,
            Some(learner) => {
                if self.totals.steps < a.step {
                    self.held = Some(a.clone());
                    return Ok(Reply::Wait);
                }
                // The belief for step `t` is the totals of steps
                // `0..t`, exactly as the simulator forms it. (Totals
                // further on mean the step is already allocated: the
                // answer is late whatever it says.)
                if self.totals.steps == a.step {
                    learner.observe(&self.model, self.horizon, &self.totals);
                }
                learner.policy(&self.policy)
            }
        };
        Ok(Reply::Send(answer(&self.patient, &self.model, policy, a)))
    }

    /// Whether the patient answers `a`: it has arrived, its own horizon
    /// goes on, it is not discharged, not busy with a use of several steps
    /// (docs/model.md "Wards beyond the paper": no round waits for it), and
    /// was not granted a resource earlier in the step.
    fn takes_part(&self, a: &Announce) -> bool {
        let id = self.patient.id;
        self.patient.present(a.step, self.horizon)
            && self.patient.holding(&self.model).is_none()
            && !a.granted.iter().any(|g| g.patient == id)
    }

    /// Takes in a step's market statistics. A learning patient keeps the
    /// newest totals and answers the announcement it held for them; the
    /// other modes ignore them.
    pub fn market(&mut self, m: &Market) -> Result<Reply<Answer>, MachineError> {
        if self.learner.is_none() {
            return Ok(Reply::Quiet);
        }
        if m.totals.check(self.resources as u32).is_err() {
            return Ok(Reply::Invalid(format!(
                "market statistics of {} resources, but the ward has {}",
                m.totals.bids.len(),
                self.resources
            )));
        }
        if m.step >= self.run_steps {
            return Ok(Reply::Invalid(format!(
                "market statistics of step {}, past the ward's horizon of {} steps",
                m.step, self.run_steps
            )));
        }
        // The statistics of step `t` come before its allocation: a later
        // step's means allocations were missed (catch up from the log).
        if m.step > self.next_step {
            return Err(MachineError::Missed {
                expected: self.next_step,
                found: m.step,
            });
        }
        if m.totals.steps <= self.totals.steps {
            return Ok(Reply::Stale { step: m.step });
        }
        self.totals = m.totals.clone();
        match self.held.take() {
            Some(a) if a.step == self.next_step => self.announce(&a),
            _ => Ok(Reply::Quiet),
        }
    }

    /// Takes in a round of a solve of the prices: a round is answered with
    /// the patient's expected uses from its state now (all zero once it is
    /// discharged or its horizon is over: the auctioneer counts such a
    /// patient as zero without waiting, and the answer is the same); the
    /// result becomes the policy it bids from until the next solve, and
    /// frees the announcement it held for it.
    pub fn prices(&mut self, round: &PriceRound) -> Result<Reply<Priced>, MachineError> {
        let Some(pricing) = &self.pricing else {
            return Ok(Reply::Invalid(
                "prices on a run whose patient plans without them".to_string(),
            ));
        };
        let window = &round.prices;
        let cells = self.run_steps.saturating_sub(round.step) as usize * self.resources;
        if window.m as usize != self.resources || window.prices.len() != cells {
            return Ok(Reply::Invalid(format!(
                "prices of step {} over {} values of {} resources, but the ward's window from there is {cells} values of {} resources",
                round.step,
                window.prices.len(),
                window.m,
                self.resources
            )));
        }
        let rounds = pricing.settings.rounds;
        let beyond = if round.last {
            round.round != rounds
        } else {
            round.round >= rounds
        };
        if !pricing.settings.resolves_at(round.step) || beyond {
            return Ok(Reply::Invalid(format!(
                "prices of step {} round {}, where the ward's settings solve none",
                round.step, round.round
            )));
        }
        if !self.current(round.step)? {
            return Ok(Reply::Stale { step: round.step });
        }
        if !round.last {
            let uses = pricing.problem.demand_at(&self.patient, round.step, window);
            return Ok(Reply::Send(Priced::Demand(Demand {
                step: round.step,
                round: round.round,
                patient: self.patient.id,
                uses,
            })));
        }
        if pricing
            .solved
            .as_ref()
            .is_some_and(|(t, _)| *t == round.step)
        {
            return Ok(Reply::Stale { step: round.step });
        }
        self.solve_at(window);
        match self.held.take() {
            Some(a) if a.step == self.next_step => Ok(match self.announce(&a)? {
                Reply::Send(answer) => Reply::Send(Priced::Answer(answer)),
                Reply::Quiet => Reply::Quiet,
                Reply::Stale { step } => Reply::Stale { step },
                Reply::Wait => Reply::Wait,
                Reply::Invalid(why) => Reply::Invalid(why),
            }),
            _ => Ok(Reply::Quiet),
        }
    }

    /// The policy of a solve whose result is `prices`, made at its first
    /// step (`PricedProblem::policy` reads only the patient's own time
    /// there, so a patient that rejoins later gets the same policy).
    fn solve_at(&mut self, prices: &Prices) {
        if let Some(pricing) = &mut self.pricing {
            let policy = pricing
                .problem
                .policy(&self.model, &self.patient, prices.from, prices);
            pricing.solved = Some((prices.from, policy));
        }
    }

    /// Applies a step's allocation: the patient's health moves by the
    /// step's uniform, as the simulator moves it, and the step's report
    /// goes out (none once discharged).
    pub fn allocation(&mut self, al: &Allocation) -> Result<Reply<Report>, MachineError> {
        if !self.current(al.step)? {
            return Ok(Reply::Stale { step: al.step });
        }
        let id = self.patient.id;
        let granted = al
            .grants
            .iter()
            .find(|g| g.patient == id)
            .map(|g| g.resource);
        Ok(match self.apply(granted)? {
            Some(report) => Reply::Send(report),
            None => Reply::Quiet,
        })
    }

    /// Moves the patient through step `next_step` with the resource it
    /// was granted, if any; its report, unless it was already discharged.
    /// Before its arrival and after its own horizon the patient does not
    /// move and reports nothing; in between, its own step `t - arrival`
    /// takes the card's uniform of that index, as the simulator's stream
    /// gives it.
    fn apply(&mut self, granted: Option<ResourceId>) -> Result<Option<Report>, MachineError> {
        let step = self.next_step;
        if step >= self.run_steps {
            return Err(MachineError::PastHorizon {
                step,
                horizon: self.run_steps,
            });
        }
        self.held = None;
        let own = self.patient.own_time(step);
        let Some(&u) = own.and_then(|own| self.uniforms.get(own as usize)) else {
            self.next_step += 1;
            return Ok(None);
        };
        let was_discharged = self.patient.discharged;
        let outcome = self.patient.step_in(&self.model, granted, u);
        self.total_reward += outcome.reward;
        self.next_step += 1;
        Ok((!was_discharged).then_some(Report {
            patient: self.patient.id,
            step,
            reward: outcome.reward,
            health: outcome.health,
            discharged: outcome.discharged,
        }))
    }

    /// The announcement held for what it is bid from, answered once that
    /// came some other way than its own message: a catch-up's history
    /// carries the last solve's prices and the market's totals, and an
    /// agent whose link was down when the solve's result or the
    /// statistics went out hears them only so. Still waiting, it stays
    /// held (and is no reply).
    pub fn release_held(&mut self) -> Result<Reply<Answer>, MachineError> {
        match self.held.take() {
            Some(a) if a.step == self.next_step => match self.announce(&a)? {
                Reply::Wait => Ok(Reply::Quiet),
                reply => Ok(reply),
            },
            _ => Ok(Reply::Quiet),
        }
    }

    /// Brings the patient to where the auctioneer's log stands: the steps
    /// it did not hear (it was away, or restarted, or the auctioneer was)
    /// are applied with the grants the log holds, exactly as the simulator
    /// applies them (the health stream is the card's, step by step).
    /// Returns the reports of the steps applied here, for the statistics.
    /// A log behind the patient is an error: the write-ahead order means
    /// that every step an agent heard is in the log, so the log it is
    /// shown is not the run's (its auctioneer lost it).
    pub fn sync(&mut self, history: &History) -> Result<Vec<Report>, MachineError> {
        if history.logged < self.next_step {
            return Err(MachineError::LogBehind {
                logged: history.logged,
                applied: self.next_step,
            });
        }
        let market = &history.market;
        if self.learner.is_some()
            && market.steps == history.logged
            && market.steps > self.totals.steps
            && market.check(self.resources as u32).is_ok()
        {
            self.totals = market.clone();
        }
        let newer = |solved: &Option<(u32, Policy)>, p: &Prices| {
            solved.as_ref().is_none_or(|(t, _)| p.from > *t)
        };
        if let (Some(pricing), Some(prices)) = (&self.pricing, history.prices.as_deref()) {
            if prices.m as usize == self.resources && newer(&pricing.solved, prices) {
                self.solve_at(prices);
            }
        }
        let mut reports = Vec::new();
        while self.next_step < history.logged {
            let granted = history.grant(self.next_step);
            reports.extend(self.apply(granted)?);
        }
        Ok(reports)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{HealthModel, ObtentionModel};
    use protocol::keys::RunId;
    use protocol::ward::Ward;
    use protocol::wire::Ask;
    use protocol::{BidKind, Grant, Health};
    use std::path::Path;

    /// One resource, a pathway of one; from `Sick` health moves to
    /// `Healthy` when the uniform is below 0.5 and to `Critical` otherwise,
    /// from `Healthy` to `Healthy` or `Sick`.
    fn machine() -> AgentMachine {
        let ward = Ward::new(
            RunId::new("r").expect("run"),
            2,
            1,
            1,
            3,
            "regret-iterative",
        )
        .expect("ward");
        let model = PatientModel {
            condition: 0,
            criticality: 1.0,
            pathway: vec![0],
            health: HealthModel {
                weights: [[0.5, 0.0, 0.5]; 4],
            },
            obtention: ObtentionModel { p: [[0.5; 2]; 3] },
            after: Vec::new(),
            durations: Vec::new(),
            copies: Vec::new(),
        };
        let card =
            PatientCard::new(ward, 1, model, vec![0.1, 0.9, 0.2], Path::new("c")).expect("card");
        AgentMachine::new(&card)
    }

    /// The machine of [`machine`], learning from the market.
    fn learning() -> AgentMachine {
        let mut m = machine();
        m.learner = Some(Learner::new(&m.model));
        m
    }

    fn market(step: u32, bids: u64, grants: u64) -> Market {
        Market {
            step,
            resources: protocol::market::MarketStep::default(),
            totals: MarketTotals {
                steps: step + 1,
                bids: vec![bids],
                grants: vec![grants],
            },
        }
    }

    #[test]
    fn a_learning_patient_holds_an_announcement_until_the_market_covers_the_step_before() {
        let mut m = learning();
        // Step 0 needs no statistics.
        assert!(matches!(
            m.announce(&announce(0, vec![])),
            Ok(Reply::Send(_))
        ));
        let al = Allocation {
            step: 0,
            grants: vec![],
        };
        assert!(matches!(m.allocation(&al), Ok(Reply::Send(_))));
        // Step 1's announcement before step 0's statistics: held.
        assert_eq!(m.announce(&announce(1, vec![])), Ok(Reply::Wait));
        // They come: the held announcement is answered, with the belief
        // they give ((10 * 0.5 + 0) / (10 + 40) = 0.1, on the grid 6/64).
        let Reply::Send(answer) = m.market(&market(0, 40, 0)).expect("market") else {
            panic!("the held announcement's answer")
        };
        assert_eq!((answer.step, answer.round), (1, 0));
        assert_eq!(m.solves(), 1);
        let learned = m.learner.as_ref().expect("learner").table().clone();
        assert_eq!(learned.p[0], [6.0 / 64.0; 3]);
        // The same statistics again are stale; another ward's size is
        // invalid; nothing is held any more.
        assert_eq!(m.market(&market(0, 40, 0)), Ok(Reply::Stale { step: 0 }));
        let mut wide = market(1, 40, 0);
        wide.totals.bids.push(0);
        wide.totals.grants.push(0);
        assert!(matches!(m.market(&wide), Ok(Reply::Invalid(_))));
        assert_eq!(m.market(&market(1, 41, 0)), Ok(Reply::Quiet));
        // A step past the horizon is invalid; one ahead of the allocations
        // heard means some were missed: the agent catches up from the log.
        assert!(matches!(m.market(&market(3, 50, 0)), Ok(Reply::Invalid(_))));
        assert_eq!(
            m.market(&market(2, 50, 0)),
            Err(MachineError::Missed {
                expected: 1,
                found: 2
            })
        );
    }

    #[test]
    fn a_patient_of_the_papers_beliefs_ignores_the_market() {
        let mut m = machine();
        assert_eq!(m.market(&market(0, 40, 0)), Ok(Reply::Quiet));
        let al = Allocation {
            step: 0,
            grants: vec![],
        };
        assert!(matches!(m.allocation(&al), Ok(Reply::Send(_))));
        assert!(matches!(
            m.announce(&announce(1, vec![])),
            Ok(Reply::Send(_))
        ));
        assert_eq!(m.solves(), 0);
    }

    #[test]
    fn a_learning_patient_takes_the_market_totals_of_its_history() {
        let mut m = learning();
        let history = History::new(2, []).with_market(MarketTotals {
            steps: 2,
            bids: vec![40],
            grants: vec![0],
        });
        m.sync(&history).expect("sync");
        // Step 2 is answered at once, with the history's belief.
        assert!(matches!(
            m.announce(&announce(2, vec![])),
            Ok(Reply::Send(_))
        ));
        assert_eq!(m.solves(), 1);
    }

    /// The machine of [`machine`] on a ward that solves prices every 2
    /// steps in 3 rounds, with `beliefs = "priced"`.
    fn pricing() -> AgentMachine {
        let m = machine();
        let settings = PriceSettings {
            every: 2,
            rounds: 3,
            step: 1.0,
            plan: protocol::prices::Plan::Relaxed,
        };
        let ward = Ward::new(
            RunId::new("r").expect("run"),
            2,
            1,
            1,
            3,
            "regret-iterative",
        )
        .and_then(|w| w.with_prices(Some(settings)))
        .expect("ward");
        let card = PatientCard::new(ward, 1, m.model, m.uniforms, Path::new("c"))
            .and_then(|c| c.with_beliefs(BeliefMode::Priced, Vec::new(), Path::new("c")))
            .expect("card");
        AgentMachine::new(&card)
    }

    fn round(step: u32, round: u32, prices: Vec<f64>, last: bool) -> PriceRound {
        PriceRound {
            step,
            round,
            prices: Prices {
                from: step,
                m: 1,
                prices,
            },
            last,
        }
    }

    #[test]
    fn a_priced_patient_answers_its_demand_and_bids_from_the_solves_result() {
        let mut m = pricing();
        // Step 0 is solved: its announcement waits for the result.
        assert_eq!(m.announce(&announce(0, vec![])), Ok(Reply::Wait));
        // A round is answered with the demand of the patient's own
        // problem, from its state now, laid out as the prices are.
        let zero = round(0, 0, vec![0.0; 3], false);
        let Ok(Reply::Send(Priced::Demand(d))) = m.prices(&zero) else {
            panic!("a demand")
        };
        let problem = &m.pricing.as_ref().expect("pricing").problem;
        assert_eq!(d.uses, problem.demand_at(&m.patient, 0, &zero.prices));
        assert_eq!((d.step, d.round, d.patient), (0, 0, 1));
        // Prices of another shape, of a step that solves nothing, or a
        // round past the ward's are refused by name.
        let bad = [
            round(0, 1, vec![0.0; 2], false),
            round(1, 0, vec![0.0; 2], false),
            round(0, 3, vec![0.0; 3], false),
            round(0, 2, vec![0.0; 3], true),
        ];
        for r in &bad {
            assert!(matches!(m.prices(r), Ok(Reply::Invalid(_))), "{r:?}");
        }
        // The result frees the held announcement, answered from the
        // priced policy.
        let result = round(0, 3, vec![0.5, 0.0, 0.0], true);
        let Ok(Reply::Send(Priced::Answer(a))) = m.prices(&result) else {
            panic!("the held announcement's answer")
        };
        let pricing = m.pricing.as_ref().expect("pricing");
        let policy = pricing
            .problem
            .policy(&m.model, &m.patient, 0, &result.prices);
        assert_eq!(
            a,
            answer(&m.patient, &m.model, &policy, &announce(0, vec![]))
        );
        // The same result again is stale; step 1 solves nothing and is
        // answered at once.
        assert_eq!(m.prices(&result), Ok(Reply::Stale { step: 0 }));
        let al = Allocation {
            step: 0,
            grants: vec![],
        };
        assert!(matches!(m.allocation(&al), Ok(Reply::Send(_))));
        assert!(matches!(m.prices(&result), Ok(Reply::Stale { step: 0 })));
        assert!(matches!(
            m.announce(&announce(1, vec![])),
            Ok(Reply::Send(_)) | Ok(Reply::Quiet)
        ));
    }

    /// A patient that rejoins takes the last solve's prices from the log's
    /// history: it bids from the policy it would have had.
    #[test]
    fn a_rejoining_priced_patient_takes_the_last_solve_from_the_history() {
        let mut heard = pricing();
        let result = round(0, 3, vec![0.5, 0.25, 0.0], true);
        assert_eq!(heard.prices(&result), Ok(Reply::Quiet));
        let mut rejoined = pricing();
        let history = History::new(1, []).with_prices(Some(result.prices.clone()));
        rejoined.sync(&history).expect("sync");
        heard.sync(&History::new(1, [])).expect("sync");
        let a = announce(1, vec![]);
        assert_eq!(heard.announce(&a), rejoined.announce(&a));
    }

    /// An announcement held for a solve's result whose message was lost
    /// is answered once a catch-up brings the result in the history,
    /// exactly as the result's own message would have answered it; a
    /// history without it leaves the announcement held.
    #[test]
    fn a_held_announcement_is_answered_from_the_historys_prices() {
        let result = round(0, 3, vec![0.5, 0.25, 0.0], true);
        let a = announce(0, vec![]);
        let mut heard = pricing();
        assert_eq!(heard.announce(&a), Ok(Reply::Wait));
        let Ok(Reply::Send(Priced::Answer(expected))) = heard.prices(&result) else {
            panic!("the held announcement's answer")
        };
        let mut missed = pricing();
        assert_eq!(missed.announce(&a), Ok(Reply::Wait));
        missed.sync(&History::new(0, [])).expect("sync");
        assert_eq!(missed.release_held(), Ok(Reply::Quiet));
        // Still held: the result's own message answers it.
        let mut late = missed.clone();
        assert_eq!(
            late.prices(&result),
            Ok(Reply::Send(Priced::Answer(expected.clone())))
        );
        let history = History::new(0, []).with_prices(Some(result.prices.clone()));
        missed.sync(&history).expect("sync");
        assert_eq!(missed.release_held(), Ok(Reply::Send(expected)));
        // Released once: nothing is held any more.
        assert_eq!(missed.release_held(), Ok(Reply::Quiet));
    }

    fn announce(step: u32, granted: Vec<Grant>) -> Announce {
        Announce {
            step,
            round: 0,
            ask: Ask::Iterative(BidKind::Regret),
            free: vec![0],
            granted,
        }
    }

    /// Patient 1 of a ward where it arrives at step 2 and resource 0's use
    /// takes 2 steps: quiet and unmoved before its arrival, its own step 0
    /// at step 2 (the card's first uniform), busy (quiet) the step after
    /// its grant, and nothing once its own horizon of 3 steps is over.
    #[test]
    fn a_late_arrival_lives_its_own_time_and_is_quiet_while_busy() {
        let ward = Ward::new(
            RunId::new("r").expect("run"),
            2,
            1,
            1,
            3,
            "regret-iterative",
        )
        .and_then(|w| w.with_ward(vec![], vec![2], vec![0, 2]))
        .expect("ward");
        let mut model = machine().model;
        model.durations = vec![2];
        let card =
            PatientCard::new(ward, 1, model, vec![0.1, 0.9, 0.2], Path::new("c")).expect("card");
        let mut m = AgentMachine::new(&card);
        let al = |step, grants: Vec<Grant>| Allocation { step, grants };
        for t in 0..2 {
            assert_eq!(
                m.announce(&announce(t, vec![])),
                Ok(Reply::Quiet),
                "step {t}"
            );
            assert_eq!(m.allocation(&al(t, vec![])), Ok(Reply::Quiet), "step {t}");
        }
        let Ok(Reply::Send(answer)) = m.announce(&announce(2, vec![])) else {
            panic!("it answers at its arrival")
        };
        // (Its health moves alike in every category: it has no regret.)
        assert_eq!((answer.step, answer.patient, answer.bids.len()), (2, 1, 0));
        let grant = Grant {
            patient: 1,
            resource: 0,
        };
        // Its own step 0: uniform 0.1 takes Sick to Healthy.
        let Ok(Reply::Send(r)) = m.allocation(&al(2, vec![grant])) else {
            panic!("a report")
        };
        assert_eq!(
            (r.step, r.health, r.discharged),
            (2, Health::Healthy, false)
        );
        // Busy with the second step of its use: quiet, but it moves.
        assert_eq!(m.announce(&announce(3, vec![])), Ok(Reply::Quiet));
        assert!(matches!(m.allocation(&al(3, vec![])), Ok(Reply::Send(_))));
        assert!(matches!(m.allocation(&al(4, vec![])), Ok(Reply::Send(_))));
        // Its horizon is over (steps 2, 3, 4): nothing more, and the run's
        // steps end at the last arrival plus the horizon.
        assert_eq!(m.steps(), 5);
        assert_eq!(
            m.allocation(&al(5, vec![])),
            Err(MachineError::PastHorizon {
                step: 5,
                horizon: 5
            })
        );
        // The same patient caught up from the log applies the same steps.
        let mut late = AgentMachine::new(&card);
        let reports = late
            .sync(&History::new(5, [(2, 0)]))
            .expect("within the run");
        assert_eq!(reports.len(), 3);
        assert_eq!(late.total_reward().to_bits(), m.total_reward().to_bits());
    }

    #[test]
    fn an_announcement_gets_an_answer_and_an_allocation_a_report() {
        let mut m = machine();
        let Reply::Send(a) = m.announce(&announce(0, vec![])).expect("current") else {
            panic!("an answer")
        };
        assert_eq!((a.step, a.round, a.patient), (0, 0, 1));
        assert!(a.bids.iter().all(|b| b.patient == 1 && b.resource == 0));
        // Granted earlier in the step: nothing to say.
        let g = Grant {
            patient: 1,
            resource: 0,
        };
        assert_eq!(m.announce(&announce(0, vec![g])), Ok(Reply::Quiet));
        let al = Allocation {
            step: 0,
            grants: vec![g],
        };
        let Reply::Send(r) = m.allocation(&al).expect("current") else {
            panic!("a report")
        };
        // Sick -> Healthy with u = 0.1: Phi(sick, healthy) = 15.
        assert_eq!(
            (r.patient, r.step, r.health, r.reward),
            (1, 0, Health::Healthy, 15.0)
        );
        assert_eq!(m.steps(), 1);
        // A repeat of the allocation, or of an announcement, is stale.
        assert_eq!(m.allocation(&al), Ok(Reply::Stale { step: 0 }));
        assert_eq!(
            m.announce(&announce(0, vec![])),
            Ok(Reply::Stale { step: 0 })
        );
        // A message of a later step means this patient missed one.
        assert_eq!(
            m.announce(&announce(2, vec![])),
            Err(MachineError::Missed {
                expected: 1,
                found: 2
            })
        );
    }

    #[test]
    fn the_patient_moves_with_its_cards_uniforms_up_to_the_horizon() {
        let mut m = machine();
        let step = |m: &mut AgentMachine, t, granted: bool| {
            let grants = if granted {
                vec![Grant {
                    patient: 1,
                    resource: 0,
                }]
            } else {
                vec![]
            };
            m.allocation(&Allocation { step: t, grants })
        };
        let Ok(Reply::Send(r0)) = step(&mut m, 0, true) else {
            panic!("step 0")
        };
        assert_eq!(r0.health, Health::Healthy);
        // u = 0.9: Healthy -> Sick, -5.
        let Ok(Reply::Send(r1)) = step(&mut m, 1, false) else {
            panic!("step 1")
        };
        assert_eq!(
            (r1.health, r1.reward, r1.discharged),
            (Health::Sick, -5.0, false)
        );
        let Ok(Reply::Send(r2)) = step(&mut m, 2, false) else {
            panic!("step 2")
        };
        assert_eq!(r2.step, 2);
        // u = 0.2: Sick -> Healthy, +15.
        assert_eq!((r2.health, r2.reward), (Health::Healthy, 15.0));
        assert_eq!(m.total_reward(), 15.0 - 5.0 + 15.0);
        assert_eq!(
            step(&mut m, 3, false),
            Err(MachineError::PastHorizon {
                step: 3,
                horizon: 3
            })
        );
    }

    #[test]
    fn a_patient_that_missed_steps_catches_up_from_the_log_as_if_it_had_heard_them() {
        let grants = |granted: bool| {
            if granted {
                vec![Grant {
                    patient: 1,
                    resource: 0,
                }]
            } else {
                vec![]
            }
        };
        // Heard every step: granted in step 0 only.
        let mut heard = machine();
        let mut reports = Vec::new();
        for (t, g) in [(0, true), (1, false), (2, false)] {
            if let Ok(Reply::Send(r)) = heard.allocation(&Allocation {
                step: t,
                grants: grants(g),
            }) {
                reports.push(r);
            }
        }
        // Heard step 0, then was away: the log gives steps 1 and 2.
        let history = History::new(3, [(0, 0)]);
        let mut away = machine();
        let _ = away.allocation(&Allocation {
            step: 0,
            grants: grants(true),
        });
        let caught_up = away.sync(&history).expect("within the horizon");
        assert_eq!(caught_up, reports[1..].to_vec());
        assert_eq!(away.steps(), 3);
        assert_eq!(away.total_reward(), heard.total_reward());
        // A restarted process (from its card) replays all three steps.
        let mut restarted = machine();
        assert_eq!(restarted.sync(&history), Ok(reports.clone()));
        assert_eq!(restarted.total_reward(), heard.total_reward());
        // A log behind the patient is not the run's: refused.
        let mut ahead = machine();
        let _ = ahead.sync(&History::new(3, []));
        assert_eq!(
            ahead.sync(&History::new(1, [(0, 0)])),
            Err(MachineError::LogBehind {
                logged: 1,
                applied: 3
            })
        );
        // A history is a bitmap of exactly its steps.
        assert!(history.granted(0) && !history.granted(1) && !history.granted(7));
        assert!(history.is_well_formed());
    }
}
