//! The ground-truth simulator (docs/model.md §2.4, §7, §8): one trial of one
//! method on one population, with common random numbers.
//!
//! Every patient's health moves by one uniform per step from its own stream
//! `crate::world::seed::health_rng(seed, point, draw, trial, patient)`, consumed
//! whether or not the patient is still active, so the same trial of every
//! method sees the same health randomness and a patient's own process can
//! replay its stream alone.

use crate::config::method::Method;
use crate::planners::uct::UctConfig;
use crate::world::beliefs::TrialBeliefs;
use crate::world::population::Population;
use crate::world::seed::{health_rng, planner_seed};
use crate::world::step::{collect_bids_with, free_copies};
use agent::{Patient, Policy, StepOutcome};
use auctioneer::{Allocator, MechanismError};
use protocol::market::MarketTotals;
use protocol::{Bid, Grant, PublicAttributes};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// What one trial produced.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialOutcome {
    /// Each patient's total reward over the horizon.
    pub rewards: Vec<f64>,
    /// Every grant, as `(step, grant)`, in step then patient order. Empty
    /// unless the trial was run with `record`.
    pub allocations: Vec<(u32, Grant)>,
    /// Every active patient's step, in step then patient order. Empty unless
    /// the trial was run with `record`.
    pub trace: Vec<PatientStep>,
}

/// One patient's step, as the trace records it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PatientStep {
    pub step: u32,
    pub patient: u32,
    pub granted: bool,
    pub outcome: StepOutcome,
}

impl TrialOutcome {
    /// The figure the paper reports: total reward divided by `N`.
    pub fn average_reward(&self) -> f64 {
        self.rewards.iter().sum::<f64>() / self.rewards.len() as f64
    }
}

/// Runs trials, keeping its buffers between them.
#[derive(Debug, Default)]
pub struct Simulator {
    allocator: Allocator,
    bids: Vec<Bid>,
    attributes: Vec<PublicAttributes>,
    granted: Vec<Option<protocol::ResourceId>>,
    /// This step's free copies per resource (a ward with copies or
    /// durations).
    free: Vec<u32>,
    patients: Vec<Patient>,
    streams: Vec<ChaCha8Rng>,
    uct: UctConfig,
    planned: Vec<Grant>,
    decisions: u64,
    decision_seconds: f64,
    /// What the patients plan with as the trial goes on.
    beliefs: TrialBeliefs,
}

/// Per patient, and per step `t`, health `h` and resource state `s` (at
/// `(t * 3 + h) * (2K + 1) + s`): the bids a patient made in that situation
/// and how many of them won (`scenario::sim::calibrate` counts with it).
pub type ObtentionCounts = Vec<Vec<(u64, u64)>>;

impl Simulator {
    pub fn new() -> Simulator {
        Simulator::default()
    }

    /// The number of allocation decisions the last trial made (one per step
    /// until everyone is discharged) and the seconds they took: forming the
    /// bids (or searching, for UCT) and running the mechanism, without the
    /// health moves.
    pub fn last_decisions(&self) -> (u64, f64) {
        (self.decisions, self.decision_seconds)
    }

    /// A simulator whose `uct` method uses these settings.
    pub fn with_uct(uct: UctConfig) -> Simulator {
        Simulator {
            uct,
            ..Simulator::default()
        }
    }

    /// One trial of `method` on `population`. With `record`, the outcome
    /// lists every allocation.
    pub fn run(
        &mut self,
        population: &Population,
        method: Method,
        trial: u32,
        record: bool,
    ) -> Result<TrialOutcome, MechanismError> {
        self.run_inner(population, method, trial, record, None)
    }

    /// One trial, adding to `counts` every bid each patient made, by its
    /// health and obtention case, and whether it won.
    pub fn run_counting(
        &mut self,
        population: &Population,
        method: Method,
        trial: u32,
        counts: &mut ObtentionCounts,
    ) -> Result<TrialOutcome, MechanismError> {
        self.run_inner(population, method, trial, false, Some(counts))
    }

    /// The prices of every solve of the last trial, in step order
    /// (`beliefs = "priced"` only; empty otherwise).
    pub fn price_solves(&self) -> &[protocol::prices::Prices] {
        self.beliefs.solves()
    }

    /// The market totals the last trial ended with (`beliefs = "learned"`
    /// only; empty otherwise).
    pub fn market_totals(&self) -> &MarketTotals {
        self.beliefs.totals()
    }

    fn run_inner(
        &mut self,
        population: &Population,
        method: Method,
        trial: u32,
        record: bool,
        mut counts: Option<&mut ObtentionCounts>,
    ) -> Result<TrialOutcome, MechanismError> {
        let n = population.n_patients();
        let m = population.n_resources();
        let point = population.point.point;
        self.patients.clear();
        self.patients
            .extend((0..n as u32).map(|i| Patient::admit_at(i, population.arrivals[i as usize])));
        let tau = population.horizon();
        self.streams.clear();
        self.streams.extend(
            (0..n as u32).map(|i| health_rng(population.seed, point, population.draw, trial, i)),
        );
        let mut rewards = vec![0.0; n];
        let mut allocations = Vec::new();
        let mut trace = Vec::new();
        self.decisions = 0;
        self.decision_seconds = 0.0;
        self.beliefs.start(
            population,
            match method {
                Method::Auction(m) => Some(m),
                Method::Uct => None,
            },
        );
        let k = point.pathway_length;
        for t in 0..population.run_steps() {
            // Nothing can change once every patient is discharged or past
            // its own horizon.
            if self
                .patients
                .iter()
                .all(|p| p.discharged || p.has_ended(t, tau))
            {
                break;
            }
            let started = std::time::Instant::now();
            self.beliefs.before_step(population, &self.patients, t);
            let grants: &[Grant] = match method {
                Method::Auction(mechanism) => {
                    let beliefs = &self.beliefs;
                    let policy = |i: usize| -> &Policy { beliefs.policy(population, i) };
                    collect_bids_with(
                        mechanism,
                        t,
                        &self.patients,
                        population,
                        &policy,
                        &mut self.bids,
                        &mut self.attributes,
                    );
                    free_copies(
                        &population.copies,
                        &population.patients,
                        population.horizon(),
                        &self.patients,
                        t,
                        &mut self.free,
                    );
                    let grants = self.allocator.allocate_with(
                        mechanism,
                        n,
                        &self.free,
                        &self.bids,
                        &self.attributes,
                    )?;
                    self.beliefs.after_allocation(
                        m,
                        &self.bids,
                        grants,
                        !mechanism.uses_attributes(),
                    );
                    grants
                }
                Method::Uct => {
                    // The planner's own randomness for this decision: a
                    // stream of its own, never the trial's health uniforms.
                    let seed = planner_seed(population.seed, point, population.draw, trial, t);
                    let (grants, _) = crate::planners::uct::decide_in(
                        &self.uct,
                        &crate::planners::mmdp::Mmdp::of(population),
                        &self.patients,
                        t,
                        seed,
                    );
                    self.planned = grants;
                    &self.planned
                }
            };
            self.decisions += 1;
            self.decision_seconds += started.elapsed().as_secs_f64();
            self.granted.clear();
            self.granted.resize(n, None);
            for g in grants {
                self.granted[g.patient as usize] = Some(g.resource);
                if record {
                    allocations.push((t, *g));
                }
            }
            if let (Some(counts), Method::Auction(_)) = (counts.as_deref_mut(), method) {
                let states = agent::ResourceState::count(k);
                for b in &self.bids {
                    let i = b.patient as usize;
                    let p = &self.patients[i];
                    let cell = (t as usize * 3 + p.health.index()) * states + p.resources.index(k);
                    if let Some(slot) = counts[i].get_mut(cell) {
                        slot.0 += 1;
                        slot.1 += u64::from(self.granted[i].is_some());
                    }
                }
            }
            for (i, (p, model)) in self
                .patients
                .iter_mut()
                .zip(&population.patients)
                .enumerate()
            {
                // One uniform per own step, from arrival to the end of the
                // patient's own horizon, whether or not it is still active.
                if !p.is_due(t, tau) {
                    continue;
                }
                let u: f64 = self.streams[i].random();
                let was_active = p.active();
                let outcome = p.step_in(model, self.granted[i], u);
                rewards[i] += outcome.reward;
                if record && was_active {
                    trace.push(PatientStep {
                        step: t,
                        patient: p.id,
                        granted: self.granted[i].is_some(),
                        outcome,
                    });
                }
            }
        }
        Ok(TrialOutcome {
            rewards,
            allocations,
            trace,
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::config::{Horizon, Scenario};
    use agent::model::{REWARD_MAX, REWARD_MIN};
    use auctioneer::Mechanism;

    pub(crate) fn scenario(patients: Vec<u32>, draws: u32, trials: u32) -> Scenario {
        Scenario {
            name: "t".into(),
            patients,
            resources: vec![4],
            conditions: 4,
            pathway_length: vec![4],
            horizon: Horizon::PerPatient(10),
            draws,
            trials,
            mechanisms: Method::all(),
            seed: 99,
            uct: crate::planners::uct::UctConfig::default(),
            beliefs: vec![agent::belief::BeliefMode::Paper],
            priced: protocol::prices::PriceSettings::default(),
            ward: crate::config::Ward::default(),
        }
    }

    fn population(n: u32, draw: u32) -> Population {
        let s = scenario(vec![n], 1, 1);
        Population::draw(s.seed, s.points()[0], draw).expect("valid")
    }

    /// Common random numbers: wherever two mechanisms make the same
    /// allocations in a trial, every patient's reward is the same to the bit.
    /// With one patient, every auction grants exactly when the regret is
    /// positive, so the three auctions must agree entirely.
    /// A whole simulated run of UCT in a ward is the same twice over, and
    /// its grants respect every resource's copies.
    #[test]
    fn uct_trials_in_wards_are_reproducible() {
        for (name, ward) in crate::planners::uct::tests::wards() {
            let point = crate::SweepPoint::new(4, 4, 4, 4, 8);
            let pop = Population::draw_in(3, point, &ward, 0).expect("valid");
            let mut sim = Simulator::with_uct(crate::planners::uct::tests::config(100, 1));
            let a = sim.run(&pop, Method::Uct, 0, true).expect("runs");
            let b = sim.run(&pop, Method::Uct, 0, true).expect("runs");
            assert_eq!(a, b, "{name}");
            for &(t, g) in &a.allocations {
                let holders = a
                    .allocations
                    .iter()
                    .filter(|&&(u, h)| {
                        // A patient that has left frees its copy.
                        h.resource == g.resource
                            && u <= t
                            && t < u + pop.durations[h.resource as usize]
                            && t < pop.arrivals[h.patient as usize] + pop.horizon()
                    })
                    .count();
                assert!(
                    holders as u32 <= pop.copies[g.resource as usize],
                    "{name} at {t}"
                );
            }
        }
    }

    /// `beliefs = "priced"`: a trial is the same twice over and whatever
    /// the thread count (the prices are summed in patient order), the
    /// prices are solved at every `every`-th step from step 0, every
    /// price is finite and not negative, and the heuristics ignore them.
    #[test]
    fn priced_trials_are_reproducible_and_solve_on_schedule() {
        use protocol::prices::{Plan, PriceSettings};
        for plan in [Plan::Relaxed, Plan::Belief] {
            let settings = PriceSettings {
                every: 3,
                rounds: 8,
                plan,
                ..PriceSettings::default()
            };
            let mut point = crate::SweepPoint::new(4, 4, 4, 4, 12)
                .with_beliefs(agent::belief::BeliefMode::Priced);
            point.priced = settings;
            let pop = Population::draw(7, point, 1).expect("valid");
            let method = Method::Auction(Mechanism::RegretIterative);
            let mut sim = Simulator::new();
            let a = sim.run(&pop, method, 2, true).expect("runs");
            let solves = sim.price_solves().to_vec();
            let b = rayon::ThreadPoolBuilder::new()
                .num_threads(2)
                .build()
                .expect("pool")
                .install(|| Simulator::new().run(&pop, method, 2, true).expect("runs"));
            assert_eq!(a, b, "{plan:?}");
            let froms: Vec<u32> = solves.iter().map(|p| p.from).collect();
            assert!(
                !froms.is_empty() && froms.iter().all(|t| t.is_multiple_of(3)),
                "{froms:?}"
            );
            assert_eq!(froms[0], 0);
            for p in &solves {
                assert!(p.is_valid(), "{p:?}");
                assert_eq!(p.steps(), pop.run_steps() - p.from);
            }
            // The heuristics read no price: the paper's mode's trial.
            let paper =
                Population::draw(7, point.with_beliefs(agent::belief::BeliefMode::Paper), 1)
                    .expect("valid");
            let fcfs = Method::Auction(Mechanism::Fcfs);
            assert_eq!(
                sim.run(&pop, fcfs, 2, true).expect("runs"),
                sim.run(&paper, fcfs, 2, true).expect("runs")
            );
            assert!(sim.price_solves().is_empty());
        }
    }

    #[test]
    fn same_allocations_give_the_same_rewards() {
        let mut sim = Simulator::new();
        for draw in 0..5 {
            let pop = population(1, draw);
            for trial in 0..5 {
                let base = sim
                    .run(
                        &pop,
                        Method::Auction(Mechanism::RegretIterative),
                        trial,
                        true,
                    )
                    .expect("runs");
                for m in [Mechanism::ValueIterative, Mechanism::RegretSingle] {
                    let other = sim
                        .run(&pop, Method::Auction(m), trial, true)
                        .expect("runs");
                    assert_eq!(base, other, "{m} draw {draw} trial {trial}");
                }
            }
        }
        let mut compared = 0;
        for draw in 0..4 {
            let pop = population(3, draw);
            for trial in 0..30 {
                let runs: Vec<_> = Mechanism::ALL
                    .iter()
                    .map(|&m| {
                        sim.run(&pop, Method::Auction(m), trial, true)
                            .expect("runs")
                    })
                    .collect();
                for a in &runs {
                    for b in &runs {
                        if a.allocations == b.allocations {
                            compared += 1;
                            assert_eq!(a.rewards, b.rewards);
                        }
                    }
                }
            }
        }
        assert!(compared > 0);
    }

    #[test]
    fn discharged_patients_earn_nothing_and_take_nothing() {
        let mut sim = Simulator::new();
        let mut discharges = 0;
        for draw in 0..3 {
            let pop = population(4, draw);
            for m in Mechanism::ALL {
                for trial in 0..10 {
                    let out = sim
                        .run(&pop, Method::Auction(m), trial, true)
                        .expect("runs");
                    for i in 0..4 {
                        let steps: Vec<_> = out.trace.iter().filter(|s| s.patient == i).collect();
                        if let Some(pos) = steps.iter().position(|s| s.outcome.discharged) {
                            discharges += 1;
                            // The discharging step is the patient's last.
                            assert_eq!(pos, steps.len() - 1);
                            let when = steps[pos].step;
                            assert!(out
                                .allocations
                                .iter()
                                .all(|(t, g)| g.patient != i || *t <= when));
                            let sum: f64 = steps.iter().map(|s| s.outcome.reward).sum();
                            assert_eq!(sum, out.rewards[i as usize]);
                        }
                    }
                }
            }
        }
        assert!(discharges > 0, "no patient was ever discharged");
    }

    #[test]
    fn rewards_are_bounded_by_the_reward_table() {
        let mut sim = Simulator::new();
        for n in [1, 3, 6] {
            let pop = population(n, 0);
            let tau = f64::from(pop.horizon());
            for m in Mechanism::ALL {
                for trial in 0..10 {
                    let out = sim
                        .run(&pop, Method::Auction(m), trial, false)
                        .expect("runs");
                    for r in out.rewards {
                        assert!((REWARD_MIN * tau..=REWARD_MAX * tau).contains(&r), "{r}");
                    }
                }
            }
        }
    }

    #[test]
    fn allocations_respect_pathways_and_capacity() {
        let mut sim = Simulator::new();
        let pop = population(6, 1);
        for m in Mechanism::ALL {
            let out = sim.run(&pop, Method::Auction(m), 0, true).expect("runs");
            for i in 0..6u32 {
                // A patient receives its pathway in order, each once.
                let got: Vec<u32> = out
                    .allocations
                    .iter()
                    .filter(|(_, g)| g.patient == i)
                    .map(|(_, g)| g.resource)
                    .collect();
                let pathway = &pop.patients[i as usize].pathway;
                assert_eq!(&got[..], &pathway[..got.len()], "{m}");
            }
            for t in 0..pop.horizon() {
                let mut rs: Vec<u32> = out
                    .allocations
                    .iter()
                    .filter(|(s, _)| *s == t)
                    .map(|(_, g)| g.resource)
                    .collect();
                let before = rs.len();
                rs.sort_unstable();
                rs.dedup();
                assert_eq!(rs.len(), before, "{m}: a resource twice at step {t}");
            }
        }
    }

    /// docs/model.md, "Who the heuristics serve": `fcfs` and `sickest-first`
    /// serve every active patient with an eligible resource, even where its
    /// regret is not positive (at the last step it is zero for everyone),
    /// while the auctions only grant positive bids.
    #[test]
    fn heuristics_serve_patients_the_auctions_leave_alone() {
        let mut sim = Simulator::new();
        // A horizon of 3 steps leaves most of 8 pathways of 4 unfinished.
        let mut s = scenario(vec![8], 1, 1);
        s.horizon = Horizon::Steps(3);
        let pop = Population::draw(s.seed, s.points()[0], 0).expect("valid");
        let last = pop.horizon() - 1;
        let mut at_last = |m| {
            let out = sim.run(&pop, Method::Auction(m), 0, true).expect("runs");
            out.allocations.iter().filter(|(t, _)| *t == last).count()
        };
        assert!(
            at_last(Mechanism::Fcfs) > 0,
            "8 patients, 4 resources: someone is still waiting at the end"
        );
        assert!(at_last(Mechanism::SickestFirst) > 0);
        assert_eq!(at_last(Mechanism::RegretIterative), 0);
        assert_eq!(at_last(Mechanism::ValueIterative), 0);
        assert_eq!(at_last(Mechanism::RegretSingle), 0);
    }

    fn auctions() -> Vec<Method> {
        Method::all()
            .into_iter()
            .filter(|m| *m != Method::Uct)
            .collect()
    }

    /// The paper's ward (docs/model.md §1.3) taken through every general
    /// path: chain pathways written
    /// as partial orders (the general solver, `Patient::step_in`), fixed
    /// arrivals all at step 0 and copies counted (`allocate_with`,
    /// `free_copies`). Every trial must be the paper's model's to the bit
    /// (docs/model.md §11.1).
    #[test]
    fn the_general_simulator_is_specs_on_the_papers_ward() {
        let mut sim = Simulator::new();
        for n in [3, 6] {
            for draw in 0..3 {
                let spec = population(n, draw);
                let mut general = spec.clone();
                general.ward.arrivals = crate::config::Arrivals::Fixed(vec![0; n as usize]);
                assert!(!general.ward.is_spec());
                for (model, policy) in general.patients.iter_mut().zip(&mut general.policies) {
                    model.after = (0..model.k())
                        .map(|j| if j == 0 { 0 } else { 1 << (j - 1) })
                        .collect();
                    *policy = Policy::solve(model, spec.horizon());
                }
                for method in auctions() {
                    for trial in 0..3 {
                        let a = sim.run(&spec, method, trial, true).expect("runs");
                        let b = sim.run(&general, method, trial, true).expect("runs");
                        assert_eq!(a.allocations, b.allocations, "{method} N={n} draw {draw}");
                        let bits = |o: &TrialOutcome| {
                            o.rewards.iter().map(|r| r.to_bits()).collect::<Vec<_>>()
                        };
                        assert_eq!(bits(&a), bits(&b), "{method} N={n} draw {draw}");
                        assert_eq!(a.trace, b.trace);
                    }
                }
            }
        }
    }

    fn ward_population(n: u32, ward: crate::config::Ward, draw: u32) -> Population {
        let s = Scenario {
            ward: ward.clone(),
            ..scenario(vec![n], 1, 1)
        };
        Population::draw_in(s.seed, s.points()[0], &ward, draw).expect("valid")
    }

    /// Named conditions of different lengths (1, 2 and 4 positions, one a
    /// partial order) in one ward: every mechanism grants a patient only
    /// resources of its own pathway, each at most once and only when
    /// eligible; a discharged patient has had its whole pathway.
    #[test]
    fn conditions_of_different_lengths_run_together() {
        let s = crate::world::population::tests::named();
        let mut sim = Simulator::new();
        let mut lengths = std::collections::BTreeSet::new();
        for draw in 0..s.draws {
            let pop = Population::draw_in(s.seed, s.points()[0], &s.ward, draw).expect("valid");
            for model in &pop.patients {
                lengths.insert(model.k());
            }
            for method in auctions() {
                for trial in 0..s.trials {
                    let out = sim.run(&pop, method, trial, true).expect("runs");
                    assert!(out.rewards.iter().all(|r| r.is_finite()));
                    for (i, model) in pop.patients.iter().enumerate() {
                        let granted: Vec<u32> = out
                            .allocations
                            .iter()
                            .filter(|(_, g)| g.patient as usize == i)
                            .map(|(_, g)| g.resource)
                            .collect();
                        let mut distinct = granted.clone();
                        distinct.sort_unstable();
                        distinct.dedup();
                        assert_eq!(distinct.len(), granted.len(), "{method}: twice");
                        assert!(
                            granted.iter().all(|r| model.pathway.contains(r)),
                            "{method}"
                        );
                        // Each grant comes after the positions it needs.
                        for (n, &r) in granted.iter().enumerate() {
                            let j = model.position_of(r).expect("on the pathway");
                            for before in agent::model::positions(model.shape().before(j)) {
                                let needed = model.pathway[before as usize];
                                assert!(
                                    granted[..n].contains(&needed),
                                    "{method}: {r} before {needed}"
                                );
                            }
                        }
                    }
                }
            }
        }
        assert_eq!(lengths.into_iter().collect::<Vec<_>>(), vec![1, 2, 4]);
    }

    /// A lone patient arriving at step 3 lives its own time: the same
    /// rewards as arriving at 0 (its uniforms are indexed by its own step),
    /// its steps shifted by 3, and nothing before it arrives.
    #[test]
    fn a_later_arrival_lives_its_own_time() {
        let mut sim = Simulator::new();
        let now = population(1, 0);
        let mut later = now.clone();
        later.arrivals = vec![3];
        later.ward.arrivals = crate::config::Arrivals::Fixed(vec![3]);
        assert_eq!(later.run_steps(), now.horizon() + 3);
        for method in auctions() {
            let a = sim.run(&now, method, 0, true).expect("runs");
            let b = sim.run(&later, method, 0, true).expect("runs");
            assert_eq!(a.rewards[0].to_bits(), b.rewards[0].to_bits(), "{method}");
            let shifted: Vec<_> = a
                .trace
                .iter()
                .map(|s| PatientStep {
                    step: s.step + 3,
                    ..*s
                })
                .collect();
            assert_eq!(b.trace, shifted, "{method}");
            assert!(b.allocations.iter().all(|&(t, _)| t >= 3));
        }
    }

    /// Copies and durations: no resource is ever held by more patients than
    /// it has copies, a patient granted a use of `d` steps is granted
    /// nothing in the `d - 1` steps after; with as many copies as patients
    /// and one step per use every positive bid wins, so the auctions agree.
    #[test]
    fn copies_and_durations_are_respected() {
        let mut sim = Simulator::new();
        let ward = crate::config::Ward {
            copies: crate::config::PerResource::List(vec![2, 1, 1, 2]),
            durations: crate::config::PerResource::List(vec![3, 1, 2, 1]),
            ..crate::config::Ward::default()
        };
        for draw in 0..3 {
            let pop = ward_population(6, ward.clone(), draw);
            for method in auctions() {
                for trial in 0..3 {
                    let out = sim.run(&pop, method, trial, true).expect("runs");
                    let mut uses: Vec<(u32, u32, u32)> = Vec::new(); // (patient, from, to)
                    for &(t, g) in &out.allocations {
                        let d = pop.durations[g.resource as usize];
                        for &(p, from, to) in &uses {
                            assert!(!(p == g.patient && t < to), "{method}: patient {p} granted at {t} while busy until {to} (from {from})");
                        }
                        let holders = out
                            .allocations
                            .iter()
                            .filter(|&&(u, h)| {
                                h.resource == g.resource
                                    && u <= t
                                    && t < u + pop.durations[h.resource as usize]
                            })
                            .count();
                        assert!(
                            holders as u32 <= pop.copies[g.resource as usize],
                            "{method}: resource {} over its copies at {t}",
                            g.resource
                        );
                        uses.push((g.patient, t, t + d));
                    }
                }
            }
        }
        let plenty = crate::config::Ward {
            copies: crate::config::PerResource::All(6),
            ..crate::config::Ward::default()
        };
        for draw in 0..3 {
            let pop = ward_population(6, plenty.clone(), draw);
            let base = sim
                .run(&pop, Method::Auction(Mechanism::RegretIterative), 0, true)
                .expect("runs");
            // Nobody competes: the matching grants what the auction grants.
            let other = sim
                .run(&pop, Method::Auction(Mechanism::RegretMatching), 0, true)
                .expect("runs");
            assert_eq!(other.allocations, base.allocations);
            assert!(!base.allocations.is_empty());
        }
    }

    /// Partial-order pathways give patients several eligible resources,
    /// and then the iterative auction's second rounds and the matching
    /// differ from the paper's chain results: on some draw and trial of a
    /// crowded ward, `regret-matching` grants differently from
    /// `regret-iterative`.
    #[test]
    fn partial_orders_exercise_the_iterative_auction() {
        let mut sim = Simulator::new();
        let ward = crate::config::Ward {
            precedence: 0.0,
            ..crate::config::Ward::default()
        };
        let mut several = 0;
        let mut differ = 0;
        for draw in 0..4 {
            let pop = ward_population(6, ward.clone(), draw);
            assert!(pop.patients.iter().all(|m| m.after.iter().all(|&a| a == 0)));
            let p = Patient::admit(0);
            several += p.eligible_all(&pop.patients[0]).count();
            for trial in 0..4 {
                let mut grants = |m| {
                    sim.run(&pop, Method::Auction(m), trial, true)
                        .expect("runs")
                        .allocations
                };
                let (a, b) = (
                    grants(Mechanism::RegretIterative),
                    grants(Mechanism::RegretMatching),
                );
                differ += usize::from(a != b);
            }
        }
        assert_eq!(several, 4 * 4, "every position eligible at the start");
        assert!(
            differ > 0,
            "the matching never differed from the iterative auction"
        );
    }
}
