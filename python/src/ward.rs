//! One trial of a ward, step by step, with the bids given from outside:
//! the simulator's loop (`scenario::sim::simulate::Simulator::run`) cut at the
//! point where it forms the bids, so that other bidders can play the
//! patients. Everything else is the simulator's own: the patients
//! (`agent::Patient`), their health streams
//! (`scenario::world::seed::health_rng`, one uniform per own step whether or not
//! the patient is still active), the free copies and the mechanism
//! (`auctioneer::Allocator::allocate_with`), and what the patients plan
//! with as the trial goes on (`scenario::world::beliefs`). Given the bids
//! `scenario::world::step::collect_bids` forms, a trial is the simulator's to
//! the bit.

use agent::{Patient, Policy, ResourceState};
use auctioneer::{Allocator, Mechanism, MechanismError};
use protocol::prices::Prices;
use protocol::{Bid, Grant, PublicAttributes, ResourceId};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use scenario::world::beliefs::TrialBeliefs;
use scenario::Population;
use std::sync::Arc;

/// The flat observation's fields, in order, for a ward of `k` positions
/// and `m` resources: its own step (since its arrival), its health (the
/// index in `protocol::Health::ALL`), one flag per pathway position `Had`,
/// the position it holds (-1 for none) and the steps of that use left
/// after this one, one flag per resource it is eligible for; with the
/// model, also its pathway (a resource per position, -1 past its length),
/// its health model (4 categories x 3 levels), its obtention beliefs (3
/// levels x first, next) and its criticality.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    pub k: usize,
    pub m: usize,
    pub model: bool,
}

impl Layout {
    pub const STEP: usize = 0;
    pub const HEALTH: usize = 1;
    pub const HAD: usize = 2;

    pub fn holding(&self) -> usize {
        Self::HAD + self.k
    }
    pub fn left(&self) -> usize {
        self.holding() + 1
    }
    pub fn eligible(&self) -> usize {
        self.left() + 1
    }
    pub fn pathway(&self) -> usize {
        self.eligible() + self.m
    }
    pub fn health_model(&self) -> usize {
        self.pathway() + self.k
    }
    pub fn obtention(&self) -> usize {
        self.health_model() + 12
    }
    pub fn criticality(&self) -> usize {
        self.obtention() + 6
    }
    pub fn len(&self) -> usize {
        if self.model {
            self.criticality() + 1
        } else {
            self.pathway()
        }
    }
}

/// Why a step could not be taken.
#[derive(Debug, Clone, PartialEq)]
pub enum StepError {
    /// A bid of a patient that is not in the ward this step.
    Absent {
        patient: u32,
        step: u32,
    },
    /// The trial is over.
    Finished,
    Mechanism(MechanismError),
}

impl std::fmt::Display for StepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StepError::Absent { patient, step } => write!(
                f,
                "patient {patient} is not in the ward at step {step}: only the agents present bid"
            ),
            StepError::Finished => {
                f.write_str("the trial is over: reset the ward before stepping again")
            }
            StepError::Mechanism(e) => write!(f, "{e}"),
        }
    }
}

/// A trial of one population under one bid mechanism, driven a step at a
/// time.
#[derive(Debug)]
pub struct Ward {
    population: Arc<Population>,
    mechanism: Mechanism,
    layout: Layout,
    trial: u32,
    /// The step the ward is at: the next one to be allocated.
    t: u32,
    patients: Vec<Patient>,
    streams: Vec<ChaCha8Rng>,
    allocator: Allocator,
    bids: Vec<Bid>,
    attributes: Vec<PublicAttributes>,
    free: Vec<u32>,
    granted: Vec<Option<ResourceId>>,
    /// Each patient's reward in the last step (0 where it took no part).
    reward: Vec<f64>,
    /// Each patient's total reward, summed in step order as the simulator
    /// sums it.
    totals: Vec<f64>,
    /// Each patient's step after its last: its own horizon's end, or the
    /// step after the one it was discharged in. Its observation is of
    /// that step once it has passed, though the ward may have moved on
    /// past steps nobody takes part in.
    ends: Vec<u32>,
    /// Every grant, as `(step, grant)`, in step then patient order.
    allocations: Vec<(u32, Grant)>,
    finished: bool,
    /// What the patients plan with as the trial goes on.
    beliefs: TrialBeliefs,
}

impl Ward {
    /// A ward of `population` under `mechanism`, with `model` in the
    /// observations or not, at trial 0. Under `beliefs = "learned"` and
    /// `"priced"` the patients' policies move as the simulator's do
    /// ([`TrialBeliefs`]), from the bids the ward is given.
    pub fn new(population: Arc<Population>, mechanism: Mechanism, model: bool) -> Ward {
        let layout = Layout {
            k: population.point.point.pathway_length as usize,
            m: population.n_resources(),
            model,
        };
        let mut ward = Ward {
            population,
            mechanism,
            layout,
            trial: 0,
            t: 0,
            patients: Vec::new(),
            streams: Vec::new(),
            allocator: Allocator::new(),
            bids: Vec::new(),
            attributes: Vec::new(),
            free: Vec::new(),
            granted: Vec::new(),
            reward: Vec::new(),
            totals: Vec::new(),
            ends: Vec::new(),
            allocations: Vec::new(),
            finished: false,
            beliefs: TrialBeliefs::default(),
        };
        ward.reset(0);
        ward
    }

    pub fn population(&self) -> &Arc<Population> {
        &self.population
    }

    pub fn mechanism(&self) -> Mechanism {
        self.mechanism
    }

    pub fn layout(&self) -> Layout {
        self.layout
    }

    pub fn trial(&self) -> u32 {
        self.trial
    }

    pub fn step_index(&self) -> u32 {
        self.t
    }

    pub fn finished(&self) -> bool {
        self.finished
    }

    pub fn n_patients(&self) -> usize {
        self.patients.len()
    }

    /// Back to step 0 of `trial`: every patient admitted at its arrival,
    /// every health stream at its start.
    pub fn reset(&mut self, trial: u32) {
        let pop = Arc::clone(&self.population);
        let n = pop.n_patients();
        let point = pop.point.point;
        self.trial = trial;
        self.t = 0;
        self.patients.clear();
        self.patients
            .extend((0..n as u32).map(|i| Patient::admit_at(i, pop.arrivals[i as usize])));
        self.streams.clear();
        self.streams.extend(
            (0..n as u32)
                .map(|i| scenario::world::seed::health_rng(pop.seed, point, pop.draw, trial, i)),
        );
        self.reward.clear();
        self.reward.resize(n, 0.0);
        self.totals.clear();
        self.totals.resize(n, 0.0);
        self.ends.clear();
        let tau = pop.horizon();
        self.ends
            .extend(pop.arrivals.iter().map(|&a| a.saturating_add(tau)));
        self.allocations.clear();
        self.finished = false;
        self.beliefs.start(&pop, Some(self.mechanism));
        self.settle();
    }

    /// Whether patient `i` takes part in the step under way: arrived,
    /// within its own horizon, not discharged.
    pub fn present(&self, i: usize) -> bool {
        !self.finished && self.patients[i].present(self.t, self.population.horizon())
    }

    /// Whether the simulator's loop stops before step `t`: every patient
    /// discharged or past its own horizon, or the run's steps over.
    fn over_at(&self, t: u32) -> bool {
        let tau = self.population.horizon();
        t >= self.population.run_steps()
            || self
                .patients
                .iter()
                .all(|p| p.discharged || p.has_ended(t, tau))
    }

    /// Moves on through steps in which nobody takes part (no bids, so no
    /// grants; the streams of patients discharged but within their horizon
    /// still move, as the simulator's do), until someone does or the trial
    /// is over. Every step it visits is one the simulator visits: the
    /// beliefs see each as the simulator's do.
    fn settle(&mut self) {
        loop {
            if self.over_at(self.t) {
                self.finished = true;
                return;
            }
            let pop = Arc::clone(&self.population);
            self.beliefs.before_step(&pop, &self.patients, self.t);
            let tau = pop.horizon();
            if self.patients.iter().any(|p| p.present(self.t, tau)) {
                return;
            }
            self.granted.clear();
            self.granted.resize(self.patients.len(), None);
            self.beliefs.after_allocation(
                pop.n_resources(),
                &[],
                &[],
                !self.mechanism.uses_attributes(),
            );
            // Only discharged patients draw here, and they earn nothing:
            // the rewards of the step the agents last took are kept.
            self.move_patients(false);
        }
    }

    /// The step's health moves and rewards, with `self.granted`: one
    /// uniform per patient within its own horizon, in patient order. With
    /// `record`, `reward` becomes this step's.
    fn move_patients(&mut self, record: bool) {
        let pop = Arc::clone(&self.population);
        let tau = pop.horizon();
        let t = self.t;
        for (i, (p, model)) in self.patients.iter_mut().zip(&pop.patients).enumerate() {
            if record {
                self.reward[i] = 0.0;
            }
            if !p.is_due(t, tau) {
                continue;
            }
            let u: f64 = self.streams[i].random();
            let was = p.discharged;
            let outcome = p.step_in(model, self.granted[i], u);
            if outcome.discharged && !was {
                self.ends[i] = t + 1;
            }
            if record {
                self.reward[i] = outcome.reward;
            }
            self.totals[i] += outcome.reward;
        }
        self.t += 1;
    }

    /// One step with `bids` (of patients present in it): the mechanism
    /// allocates, every patient moves by its own uniform, and the ward
    /// moves on to the next step anyone takes part in. Bids are put in the
    /// simulator's order first (by patient, then by pathway position), so
    /// that the mechanism sees what it sees in the simulator.
    pub fn step(&mut self, bids: &[Bid]) -> Result<(), StepError> {
        if self.finished {
            return Err(StepError::Finished);
        }
        let pop = Arc::clone(&self.population);
        let tau = pop.horizon();
        let n = pop.n_patients();
        self.bids.clear();
        for b in bids {
            let present = self
                .patients
                .get(b.patient as usize)
                .is_some_and(|p| p.present(self.t, tau));
            if !present {
                return Err(StepError::Absent {
                    patient: b.patient,
                    step: self.t,
                });
            }
            self.bids.push(*b);
        }
        let order = |b: &Bid| {
            let model = &pop.patients[b.patient as usize];
            let position = model
                .position_of(b.resource)
                .map_or(u64::from(b.resource) + 64, u64::from);
            (b.patient, position)
        };
        self.bids.sort_by_key(order);
        self.attributes.clear();
        self.attributes.extend(
            self.patients
                .iter()
                .zip(&pop.patients)
                .map(|(p, model)| p.attributes(model)),
        );
        scenario::world::step::free_copies(
            &pop.copies,
            &pop.patients,
            pop.horizon(),
            &self.patients,
            self.t,
            &mut self.free,
        );
        let grants = self
            .allocator
            .allocate_with(self.mechanism, n, &self.free, &self.bids, &self.attributes)
            .map_err(StepError::Mechanism)?;
        self.beliefs.after_allocation(
            pop.n_resources(),
            &self.bids,
            grants,
            !self.mechanism.uses_attributes(),
        );
        self.granted.clear();
        self.granted.resize(n, None);
        for g in grants {
            self.granted[g.patient as usize] = Some(g.resource);
            self.allocations.push((self.t, *g));
        }
        self.move_patients(true);
        self.settle();
        Ok(())
    }

    /// The resource patient `i` was granted in the last step, if any.
    pub fn granted(&self, i: usize) -> Option<ResourceId> {
        self.granted.get(i).copied().flatten()
    }

    /// Patient `i`'s reward in the last step.
    pub fn reward(&self, i: usize) -> f64 {
        self.reward[i]
    }

    pub fn totals(&self) -> &[f64] {
        &self.totals
    }

    pub fn allocations(&self) -> &[(u32, Grant)] {
        &self.allocations
    }

    /// Whether patient `i` is discharged.
    pub fn discharged(&self, i: usize) -> bool {
        self.patients[i].discharged
    }

    /// Whether patient `i` is past its own horizon at the step under way
    /// (or the trial is over).
    pub fn ended(&self, i: usize) -> bool {
        let p = &self.patients[i];
        self.finished || p.has_ended(self.t, self.population.horizon())
    }

    pub fn patient(&self, i: usize) -> &Patient {
        &self.patients[i]
    }

    /// The policy patient `i` plans with now: the draw's own, or under
    /// `learned` and `priced` the one the trial so far has given it.
    pub fn policy(&self, i: usize) -> &Policy {
        self.beliefs.policy(&self.population, i)
    }

    /// How many times patient `i`'s policy has changed since the reset: a
    /// new count means a new [`Ward::policy`].
    pub fn policy_changes(&self, i: usize) -> u32 {
        self.beliefs.changes(i)
    }

    /// The prices of the last solve (`priced` only): public numbers, a
    /// price per step from that solve's step on and per resource.
    pub fn prices(&self) -> Option<&Prices> {
        self.beliefs.solves().last()
    }

    /// Patient `i`'s observation at the step under way, into `out`
    /// (`layout().len()` numbers; see [`Layout`]).
    pub fn observe(&self, i: usize, out: &mut [f64]) {
        let l = self.layout;
        let p = &self.patients[i];
        let model = &self.population.patients[i];
        out.fill(0.0);
        let at = self.t.min(self.ends[i]);
        out[Layout::STEP] = f64::from(p.own_time(at).unwrap_or(0));
        out[Layout::HEALTH] = p.health.index() as f64;
        observe_state(p.resources, l, out);
        for r in p.eligible_all(model) {
            if let Some(slot) = out.get_mut(l.eligible() + r as usize) {
                *slot = 1.0;
            }
        }
        if l.model {
            for j in 0..l.k {
                out[l.pathway() + j] = model.pathway.get(j).map_or(-1.0, |&r| f64::from(r));
            }
            for (c, row) in model.health.weights.iter().enumerate() {
                out[l.health_model() + 3 * c..l.health_model() + 3 * c + 3].copy_from_slice(row);
            }
            for (h, row) in model.obtention.p.iter().enumerate() {
                out[l.obtention() + 2 * h..l.obtention() + 2 * h + 2].copy_from_slice(row);
            }
            out[l.criticality()] = model.criticality;
        }
    }
}

/// A resource state's fields of the observation.
fn observe_state(s: ResourceState, l: Layout, out: &mut [f64]) {
    for j in 0..l.k {
        out[Layout::HAD + j] = f64::from(u8::from(s.had & (1 << j) != 0));
    }
    match s.have {
        Some(h) => {
            out[l.holding()] = f64::from(h.position);
            out[l.left()] = f64::from(h.left);
        }
        None => {
            out[l.holding()] = -1.0;
            out[l.left()] = 0.0;
        }
    }
}

/// The resource state an observation shows: its `Had` flags, the held
/// position (negative for none) and the steps left of that use.
pub fn state_of(had: &[f64], holding: f64, left: f64) -> ResourceState {
    let mut bits = 0u64;
    for (j, &h) in had.iter().enumerate().take(64) {
        if h > 0.5 {
            bits |= 1 << j;
        }
    }
    ResourceState {
        had: bits,
        have: (holding >= 0.0).then(|| agent::model::Hold {
            position: holding as u8,
            left: left.max(0.0) as u16,
        }),
    }
}
