//! Exact finite-horizon dynamic programming over the joint state of a draw
//! (SPEC section 6): the optimal policy's expected average reward per patient,
//! and the exact expected value of each mechanism's policy by policy
//! evaluation over the same joint state.
//!
//! The joint state at step `t` is every patient's `(h, had, have)` (a
//! discharged patient is the healthy, all-`Had` state, which is absorbing and
//! earns nothing). Values are stored per resource combination (a mixed-radix
//! number over resource-state classes, patient 0 the lowest digit) as a block
//! of `3^N` health combinations (base 3, patient 0 the lowest digit).
//!
//! Four facts make this fast enough for `N = 5`, `K = 4`, `tau = 50`
//! (14,348,907 joint states per step):
//!
//! - which joint actions are feasible depends only on the resource states
//!   (eligibility is a function of the resource state), and health moves by
//!   the resource state *before* the allocation, so the expected immediate
//!   reward does not depend on the action at all, and one max over actions
//!   (listed once per resource combination, [`Successors`]) serves a block;
//! - the health transition is a product over patients, so `E[V_{t+1}]` for
//!   all `3^N` current health combinations at once is a contraction of the
//!   next block with one 3x3 matrix per patient: `N * 3^(N+1)`
//!   multiply-adds instead of `9^N`;
//! - resource states that nothing in the model tells apart have the same
//!   value ([`Classes`]): `(a, Have)` and `(a + 1, Need)` below the last
//!   position are both "partial", make the same position eligible and both
//!   become `a + 1` positions `Had` at the next step. With `K = 4` the nine
//!   resource states fall into six classes, and the recursion runs over
//!   `6^N` blocks instead of `9^N` (7,776 instead of 59,049 at `N = 5`);
//! - blocks no joint state can be in at step `t` (a patient holds at most
//!   one more position per step) are skipped.
//!
//! A mechanism is a deterministic function of the joint state and `t` (its
//! bids are read off the agents' solved MDPs, as in the simulator, through the
//! simulator's own [`collect_bids`]), so its value is computed exactly the same
//! way with the max over actions replaced by the mechanism's action. Its
//! bids are the agents' own: the classes are used for it only when every
//! patient's bids and attributes are the same, bit for bit, across each
//! class at every step (they are whenever the agents' solver treats the
//! states alike, as it does); otherwise it is evaluated over every resource
//! state.
//!
//! Every block is filled from the next step's values alone, by its own
//! arithmetic in a fixed order, so the result does not depend on the thread
//! count.

use crate::mmdp::ActionSpace;
use crate::population::Population;
use crate::simulate::collect_bids;
use agent::model::{is_discharge, REWARD};
use agent::{Patient, ResourceState};
use auctioneer::{Allocator, Mechanism, MechanismError};
use protocol::{Bid, Health, PublicAttributes};
use rayon::prelude::*;

/// The largest joint state space (resource combinations x health
/// combinations, counting every resource state) the exact solver takes on:
/// `N = 5`, `K = 4` is 14,348,907 and `N = 4`, `K = 10` is 15,752,961. Its
/// time grows with this count when the classes do not apply (a mechanism
/// whose bids tell class members apart), and its memory is bounded by it
/// ([`memory_bytes`]).
pub const MAX_JOINT_STATES: u128 = 20_000_000;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptimumError {
    #[error("the joint state space of N = {patients}, K = {k} has {states} states (about {} of values), more than the exact solver's limit of {MAX_JOINT_STATES} states", net::human(*bytes))]
    TooLarge {
        patients: usize,
        k: u32,
        states: u128,
        bytes: u64,
    },
    #[error("patients with pathways of different lengths are not supported by the exact solver")]
    MixedPathways,
    #[error(transparent)]
    Mechanism(#[from] MechanismError),
}

/// The joint states of `N` patients with pathways of length `k`: every
/// resource combination times every health combination.
pub fn joint_states(patients: usize, k: u32) -> u128 {
    let n = patients as u32;
    (ResourceState::count(k) as u128)
        .saturating_pow(n)
        .saturating_mul(3u128.saturating_pow(n))
}

/// The memory the solver needs for `N` patients with pathways of length
/// `k`, at most: two steps of values, 8 bytes per joint state (fewer when
/// the classes apply), and the successor lists of the optimum (at most
/// `2^N` actions per resource combination, 4 bytes each, and an 8-byte
/// offset).
pub fn memory_bytes(patients: usize, k: u32) -> u64 {
    let n = patients as u32;
    let combos = (ResourceState::count(k) as u128).saturating_pow(n);
    let values = joint_states(patients, k).saturating_mul(2 * 8);
    let successors = combos.saturating_mul(2u128.saturating_pow(n).saturating_mul(4) + 8);
    u64::try_from(values.saturating_add(successors)).unwrap_or(u64::MAX)
}

/// Refuses `N` patients with pathways of length `k` when their joint state
/// space is over [`MAX_JOINT_STATES`]; otherwise returns its size.
pub fn check_size(patients: usize, k: u32) -> Result<u128, OptimumError> {
    let states = joint_states(patients, k);
    if states > MAX_JOINT_STATES {
        return Err(OptimumError::TooLarge {
            patients,
            k,
            states,
            bytes: memory_bytes(patients, k),
        });
    }
    Ok(states)
}

/// What to maximise over at each joint state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Objective {
    /// The best joint action: the optimal policy.
    Optimal,
    /// The action `mechanism` takes: its policy's value.
    Policy(Mechanism),
}

/// The resource states of a pathway of length `k`, grouped into classes of
/// states that no part of the model tells apart: the same category (so the
/// same health rows and expected rewards), the same eligible position (so
/// the same eligible resource and obtention case), the same discharge test
/// and the same successor with and without a grant. Two joint states whose
/// resource states are class by class alike therefore have the same value,
/// for the optimum and (when their bids are alike too) for a mechanism.
struct Classes {
    /// Per resource state index: its class.
    of: Vec<usize>,
    /// Per class: its member of lowest index, which stands for it.
    representative: Vec<ResourceState>,
}

/// Per resource state index of a pathway of length `k`: its class (states
/// the model cannot tell apart, [`Classes`]). The calibration pools its
/// counts over a class, so that calibrated beliefs keep the classes alike
/// and the exact evaluation keeps its speed.
pub(crate) fn resource_classes(k: u32) -> Vec<usize> {
    Classes::of_model(k).of
}

impl Classes {
    /// The classes of the model's own structure.
    fn of_model(k: u32) -> Classes {
        let features = |s: ResourceState| {
            let eligible = s.eligible_position(k);
            (
                s.category(k),
                eligible,
                s.complete(k),
                s.advance(false),
                eligible.map(|_| s.advance(true)),
            )
        };
        let mut keys = Vec::new();
        let mut classes = Classes {
            of: Vec::with_capacity(ResourceState::count(k)),
            representative: Vec::new(),
        };
        for s in ResourceState::all(k) {
            let key = features(s);
            let class = match keys.iter().position(|known| *known == key) {
                Some(class) => class,
                None => {
                    keys.push(key);
                    classes.representative.push(s);
                    keys.len() - 1
                }
            };
            classes.of.push(class);
        }
        classes
    }

    /// Every resource state a class of its own.
    fn identity(k: u32) -> Classes {
        Classes {
            of: (0..ResourceState::count(k)).collect(),
            representative: ResourceState::all(k).collect(),
        }
    }

    fn count(&self) -> usize {
        self.representative.len()
    }

    /// Whether some member of each class can occur at step `t`.
    fn reachable_at(&self, t: u32, k: u32) -> Vec<bool> {
        let mut reachable = vec![false; self.count()];
        for s in ResourceState::all(k) {
            if s.reachable_at(t, k) {
                reachable[self.of[s.index(k)]] = true;
            }
        }
        reachable
    }
}

/// Per patient and resource state: the 3x3 health transition (rows current
/// `h`, columns next `h'`) and the expected one-step reward per `h`.
struct PatientTables {
    trans: Vec<[[f64; 3]; 3]>,
    reward: Vec<[f64; 3]>,
}

struct Joint<'a> {
    population: &'a Population,
    n: usize,
    k: u32,
    classes: Classes,
    h_combos: usize,
    /// Resource combinations: `classes.count()^N`.
    s_combos: usize,
    tables: Vec<PatientTables>,
    /// Per patient: the weight of its digit in a resource combination.
    s_weights: Vec<usize>,
}

impl<'a> Joint<'a> {
    fn new(population: &'a Population, objective: Objective) -> Result<Joint<'a>, OptimumError> {
        let n = population.n_patients();
        let k = population.patients.first().map_or(0, |m| m.k());
        if population.patients.iter().any(|m| m.k() != k) {
            return Err(OptimumError::MixedPathways);
        }
        check_size(n, k)?;
        let tables = population
            .patients
            .iter()
            .map(|model| {
                let n_states = ResourceState::count(k);
                let mut trans = Vec::with_capacity(n_states);
                let mut reward = Vec::with_capacity(n_states);
                for s in ResourceState::all(k) {
                    let mut t = [[0.0; 3]; 3];
                    let mut r = [0.0; 3];
                    for h in Health::ALL {
                        if is_discharge(h, s, k) {
                            // Absorbing and earning nothing.
                            t[h.index()] = [1.0, 0.0, 0.0];
                            continue;
                        }
                        let row = model.health.row(h, s.category(k));
                        t[h.index()] = row;
                        r[h.index()] = (0..3).map(|h2| row[h2] * REWARD[h.index()][h2]).sum();
                    }
                    trans.push(t);
                    reward.push(r);
                }
                PatientTables { trans, reward }
            })
            .collect();
        let classes = match objective {
            Objective::Optimal => Classes::of_model(k),
            Objective::Policy(mechanism) => {
                let classes = Classes::of_model(k);
                if bids_respect(&classes, population, mechanism, k) {
                    classes
                } else {
                    Classes::identity(k)
                }
            }
        };
        let n_classes = classes.count();
        let s_weights = (0..n).map(|i| n_classes.pow(i as u32)).collect();
        Ok(Joint {
            population,
            n,
            k,
            h_combos: 3usize.pow(n as u32),
            s_combos: n_classes.pow(n as u32),
            classes,
            tables,
            s_weights,
        })
    }

    /// The digits of resource combination `s_combo`, each class's
    /// representative.
    fn resource_states(&self, s_combo: usize, out: &mut Vec<ResourceState>) {
        out.clear();
        let n_classes = self.classes.count();
        let mut rest = s_combo;
        for _ in 0..self.n {
            out.push(self.classes.representative[rest % n_classes]);
            rest /= n_classes;
        }
    }

    /// Whether every digit of `s_combo` is a class some member of which can
    /// occur at the step `reachable` was computed for.
    fn is_reachable(&self, s_combo: usize, reachable: &[bool]) -> bool {
        let n_classes = self.classes.count();
        let mut rest = s_combo;
        (0..self.n).all(|_| {
            let class = rest % n_classes;
            rest /= n_classes;
            reachable[class]
        })
    }

    /// The resource combination after granting the patients in `granted`
    /// (a bit per patient).
    fn successor(&self, states: &[ResourceState], granted: u64) -> usize {
        states
            .iter()
            .enumerate()
            .map(|(i, s)| {
                self.classes.of[s.advance(granted & (1 << i) != 0).index(self.k)]
                    * self.s_weights[i]
            })
            .sum()
    }

    /// `out[h] = E[V_{t+1}(h', next)]` for every current health combination
    /// `h`, by contracting `next` with each patient's transition matrix.
    fn expectation(&self, states: &[ResourceState], next: &[f64], out: &mut [f64]) {
        out.copy_from_slice(next);
        let mut stride = 1;
        for (i, s) in states.iter().enumerate() {
            let m = &self.tables[i].trans[s.index(self.k)];
            let block = 3 * stride;
            for high in (0..self.h_combos).step_by(block) {
                for low in 0..stride {
                    let base = high + low;
                    let v = [out[base], out[base + stride], out[base + 2 * stride]];
                    for (h, row) in m.iter().enumerate() {
                        out[base + h * stride] = row[0] * v[0] + row[1] * v[1] + row[2] * v[2];
                    }
                }
            }
            stride = block;
        }
    }

    /// `out[h]`: the expected immediate reward of health combination `h`,
    /// summed patient by patient from patient 0 (digit by digit, without
    /// dividing).
    fn immediate_rewards(&self, states: &[ResourceState], out: &mut Vec<f64>) {
        out.clear();
        out.resize(self.h_combos, 0.0);
        let mut stride = 1;
        for (i, s) in states.iter().enumerate() {
            let r = &self.tables[i].reward[s.index(self.k)];
            for_each_digit(out, stride, |v, digit| *v += r[digit]);
            stride *= 3;
        }
    }
}

/// Whether `mechanism`'s inputs cannot tell the members of a class apart:
/// at every step, in every health, every patient's bids and public
/// attributes in each resource state are, bit for bit, those in its class's
/// representative. A patient's bids depend on its own state alone, so one
/// call of [`collect_bids`] with every patient in the same state gives them
/// all.
fn bids_respect(classes: &Classes, population: &Population, mechanism: Mechanism, k: u32) -> bool {
    let everyone_in = |health: Health, s: ResourceState| -> Vec<Patient> {
        (0..population.n_patients())
            .map(|i| Patient {
                id: i as u32,
                health,
                resources: s,
                discharged: is_discharge(health, s, k),
                arrival: 0,
            })
            .collect()
    };
    let inputs = |t: u32, patients: &[Patient]| {
        let (mut bids, mut attributes) = (Vec::new(), Vec::new());
        collect_bids(
            mechanism,
            t,
            patients,
            population,
            &mut bids,
            &mut attributes,
        );
        (bids, attributes)
    };
    let same = |(b1, a1): &(Vec<Bid>, Vec<PublicAttributes>),
                (b2, a2): &(Vec<Bid>, Vec<PublicAttributes>)| {
        b1.len() == b2.len()
            && b1.iter().zip(b2).all(|(x, y)| {
                x.patient == y.patient
                    && x.resource == y.resource
                    && x.amount.to_bits() == y.amount.to_bits()
            })
            && a1.len() == a2.len()
            && a1.iter().zip(a2).all(|(x, y)| {
                x.arrival == y.arrival
                    && x.health == y.health
                    && x.criticality.to_bits() == y.criticality.to_bits()
            })
    };
    (0..population.horizon()).all(|t| {
        Health::ALL.into_iter().all(|health| {
            ResourceState::all(k).all(|s| {
                let representative = classes.representative[classes.of[s.index(k)]];
                s == representative
                    || same(
                        &inputs(t, &everyone_in(health, s)),
                        &inputs(t, &everyone_in(health, representative)),
                    )
            })
        })
    })
}

/// The optimum's feasible joint actions, listed once per resource
/// combination (feasibility depends on the resource states alone) as the
/// resource combinations they lead to, in [`ActionSpace`] order.
struct Successors {
    /// `offsets[s]..offsets[s + 1]` index `next` for combination `s`.
    offsets: Vec<usize>,
    next: Vec<u32>,
}

impl Successors {
    fn new(joint: &Joint<'_>) -> Successors {
        let mut offsets = Vec::with_capacity(joint.s_combos + 1);
        let mut next = Vec::new();
        let (mut states, mut patients, mut grants) = (Vec::new(), Vec::new(), Vec::new());
        offsets.push(0);
        for s_combo in 0..joint.s_combos {
            joint.resource_states(s_combo, &mut states);
            patients.clear();
            patients.extend(states.iter().enumerate().map(|(i, &s)| Patient {
                id: i as u32,
                health: Health::Sick,
                resources: s,
                discharged: false,
                arrival: 0,
            }));
            let space = ActionSpace::new(
                &patients,
                &joint.population.patients,
                joint.population.n_resources(),
            );
            for action in 0..space.count() {
                space.decode(action, &mut grants);
                let mask = grants.iter().fold(0u64, |m, g| m | (1 << g.patient));
                // `s_combos` is at most `MAX_JOINT_STATES`, which fits.
                next.push(joint.successor(&states, mask) as u32);
            }
            offsets.push(next.len());
        }
        Successors { offsets, next }
    }

    fn of(&self, s_combo: usize) -> &[u32] {
        &self.next[self.offsets[s_combo]..self.offsets[s_combo + 1]]
    }
}

/// How a block's action is chosen: the best of the listed feasible
/// actions, or the mechanism's.
enum Rule {
    Optimal(Successors),
    Policy(Mechanism),
}

/// One health's bids and attributes of every patient, from [`collect_bids`]
/// with every patient in that health.
#[derive(Default)]
struct Probe {
    bids: Vec<Bid>,
    attributes: Vec<PublicAttributes>,
    /// Per patient: where its bids are in `bids` (`collect_bids` lists them
    /// patient by patient).
    ranges: Vec<std::ops::Range<usize>>,
}

/// Per-thread scratch space.
#[derive(Default)]
struct Scratch {
    states: Vec<ResourceState>,
    patients: Vec<Patient>,
    expect: Vec<f64>,
    probes: [Probe; 3],
    bids: Vec<Bid>,
    attributes: Vec<PublicAttributes>,
    allocator: Allocator,
    /// Per combination of the patients' inputs ([`Inputs`]): the grants.
    input_masks: Vec<u64>,
    /// Per health combination: its input combination, and the grants.
    inputs: Vec<usize>,
    masks: Vec<u64>,
    rewards: Vec<f64>,
    distinct: Vec<u64>,
}

/// The exact expected total reward of `objective` from the start (everyone
/// sick, every position `Need`), divided by `N`: the expected average reward
/// per patient.
pub fn expected_average_reward(
    population: &Population,
    objective: Objective,
) -> Result<f64, OptimumError> {
    solve(&Joint::new(population, objective)?, objective)
}

fn solve(joint: &Joint<'_>, objective: Objective) -> Result<f64, OptimumError> {
    let population = joint.population;
    let rule = match objective {
        Objective::Optimal => Rule::Optimal(Successors::new(joint)),
        Objective::Policy(mechanism) => Rule::Policy(mechanism),
    };
    let h = joint.h_combos;
    let mut next = vec![0.0; joint.s_combos * h];
    let mut current = vec![0.0; joint.s_combos * h];
    for t in (0..population.horizon()).rev() {
        let reachable = joint.classes.reachable_at(t, joint.k);
        current.par_chunks_mut(h).enumerate().try_for_each_init(
            Scratch::default,
            |scratch, (s_combo, block)| {
                if !joint.is_reachable(s_combo, &reachable) {
                    // Never read: every successor of a block that can occur
                    // at `t - 1` can occur at `t`.
                    block.fill(f64::NAN);
                    return Ok(());
                }
                match &rule {
                    Rule::Optimal(successors) => {
                        fill_optimal(joint, successors, s_combo, &next, block, scratch);
                        Ok(())
                    }
                    Rule::Policy(mechanism) => {
                        fill_policy(joint, *mechanism, t, s_combo, &next, block, scratch)
                    }
                }
            },
        )?;
        std::mem::swap(&mut next, &mut current);
    }
    // Everyone starts sick (health digit 1) in the first resource state,
    // which is class 0.
    let start: usize = (0..joint.n).map(|i| 3usize.pow(i as u32)).sum();
    Ok(next[start] / joint.n as f64)
}

/// The optimum's block: the best action's expected value, plus the
/// immediate reward.
fn fill_optimal(
    joint: &Joint<'_>,
    successors: &Successors,
    s_combo: usize,
    next: &[f64],
    block: &mut [f64],
    scratch: &mut Scratch,
) {
    let h = joint.h_combos;
    joint.resource_states(s_combo, &mut scratch.states);
    scratch.expect.resize(h, 0.0);
    block.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
    for &succ in successors.of(s_combo) {
        let succ = succ as usize;
        joint.expectation(
            &scratch.states,
            &next[succ * h..(succ + 1) * h],
            &mut scratch.expect,
        );
        for (v, e) in block.iter_mut().zip(&scratch.expect) {
            *v = v.max(*e);
        }
    }
    add_immediate_reward(joint, &scratch.states, block, &mut scratch.rewards);
}

/// A mechanism's block: the expected value of the action it takes in each
/// health combination, plus the immediate reward.
fn fill_policy(
    joint: &Joint<'_>,
    mechanism: Mechanism,
    t: u32,
    s_combo: usize,
    next: &[f64],
    block: &mut [f64],
    scratch: &mut Scratch,
) -> Result<(), OptimumError> {
    let h = joint.h_combos;
    joint.resource_states(s_combo, &mut scratch.states);
    scratch.expect.resize(h, 0.0);
    // A patient's bids and attributes depend on its own state alone: three
    // calls of `collect_bids` (everyone healthy, sick, critical) give every
    // patient's for each of its healths, and a health combination's are
    // put together from them in `collect_bids`'s order.
    for (probe, health) in scratch.probes.iter_mut().zip(Health::ALL) {
        scratch.patients.clear();
        scratch
            .patients
            .extend(scratch.states.iter().enumerate().map(|(i, &s)| Patient {
                id: i as u32,
                health,
                resources: s,
                discharged: is_discharge(health, s, joint.k),
                arrival: 0,
            }));
        probe.fill(mechanism, t, &scratch.patients, joint.population);
    }
    // The mechanism's inputs often do not tell a patient's healths apart
    // (no eligible resource, or a resignation in more than one health): it
    // then runs once per combination of what the patients put in, not once
    // per health combination.
    let inputs = Inputs::new(&scratch.probes, mechanism, joint.n);
    scratch.input_masks.clear();
    for input in 0..inputs.count {
        let h_combo = inputs.health_combo(input);
        assemble(
            &scratch.probes,
            joint.n,
            h_combo,
            &mut scratch.bids,
            &mut scratch.attributes,
        );
        let grants = scratch.allocator.allocate(
            mechanism,
            joint.n,
            joint.population.n_resources(),
            &scratch.bids,
            &scratch.attributes,
        )?;
        scratch
            .input_masks
            .push(grants.iter().fold(0u64, |m, g| m | (1 << g.patient)));
    }
    inputs.of_every(&mut scratch.inputs, h);
    scratch.masks.clear();
    scratch.masks.extend(
        scratch
            .inputs
            .iter()
            .map(|&input| scratch.input_masks[input]),
    );
    scratch.distinct.clear();
    scratch.distinct.extend_from_slice(&scratch.masks);
    scratch.distinct.sort_unstable();
    scratch.distinct.dedup();
    for &mask in &scratch.distinct {
        let succ = joint.successor(&scratch.states, mask);
        joint.expectation(
            &scratch.states,
            &next[succ * h..(succ + 1) * h],
            &mut scratch.expect,
        );
        for ((v, e), m) in block.iter_mut().zip(&scratch.expect).zip(&scratch.masks) {
            if *m == mask {
                *v = *e;
            }
        }
    }
    add_immediate_reward(joint, &scratch.states, block, &mut scratch.rewards);
    Ok(())
}

fn add_immediate_reward(
    joint: &Joint<'_>,
    states: &[ResourceState],
    block: &mut [f64],
    rewards: &mut Vec<f64>,
) {
    joint.immediate_rewards(states, rewards);
    for (v, r) in block.iter_mut().zip(rewards.iter()) {
        *v += r;
    }
}

/// Calls `f(&mut values[h], digit)` for every `h`, with `digit` the base-3
/// digit of `h` of weight `stride`.
fn for_each_digit<T>(values: &mut [T], stride: usize, mut f: impl FnMut(&mut T, usize)) {
    for chunk in values.chunks_mut(3 * stride) {
        for (digit, part) in chunk.chunks_mut(stride).enumerate() {
            part.iter_mut().for_each(|v| f(v, digit));
        }
    }
}

impl Probe {
    fn fill(
        &mut self,
        mechanism: Mechanism,
        t: u32,
        patients: &[Patient],
        population: &Population,
    ) {
        collect_bids(
            mechanism,
            t,
            patients,
            population,
            &mut self.bids,
            &mut self.attributes,
        );
        self.ranges.clear();
        let mut start = 0;
        for p in patients {
            let len = self.bids[start..]
                .iter()
                .take_while(|b| b.patient == p.id)
                .count();
            self.ranges.push(start..start + len);
            start += len;
        }
        debug_assert_eq!(
            start,
            self.bids.len(),
            "collect_bids lists bids patient by patient"
        );
    }
}

/// Which of each patient's healths the mechanism can tell apart in one
/// block: two healths are alike when the patient's bids in them are the
/// same bit for bit and, for a mechanism that reads public attributes
/// (which name the health), never. `Allocator::allocate` reads nothing else
/// of a patient, so alike health combinations get the same grants.
struct Inputs {
    /// Per patient and health: the index of its input (its first alike
    /// health), and the weight of the patient's digit in an input
    /// combination.
    digit: Vec<[usize; 3]>,
    weight: Vec<usize>,
    /// Per patient and input: a health with it.
    health: Vec<[usize; 3]>,
    /// Per patient: the number of distinct inputs.
    radix: Vec<usize>,
    /// The number of input combinations.
    count: usize,
}

impl Inputs {
    fn new(probes: &[Probe; 3], mechanism: Mechanism, n: usize) -> Inputs {
        let bids = |c: usize, i: usize| &probes[c].bids[probes[c].ranges[i].clone()];
        let alike = |c: usize, d: usize, i: usize| {
            !mechanism.uses_attributes()
                && bids(c, i).len() == bids(d, i).len()
                && bids(c, i).iter().zip(bids(d, i)).all(|(x, y)| {
                    x.patient == y.patient
                        && x.resource == y.resource
                        && x.amount.to_bits() == y.amount.to_bits()
                })
        };
        let mut inputs = Inputs {
            digit: Vec::with_capacity(n),
            weight: Vec::with_capacity(n),
            health: Vec::with_capacity(n),
            radix: Vec::with_capacity(n),
            count: 1,
        };
        for i in 0..n {
            let mut digit = [0; 3];
            let mut health = [0; 3];
            let mut radix = 0;
            for c in 0..3 {
                match (0..c).find(|&d| alike(c, d, i)) {
                    Some(d) => digit[c] = digit[d],
                    None => {
                        digit[c] = radix;
                        health[radix] = c;
                        radix += 1;
                    }
                }
            }
            inputs.digit.push(digit);
            inputs.health.push(health);
            inputs.radix.push(radix);
            inputs.weight.push(inputs.count);
            inputs.count *= radix;
        }
        inputs
    }

    /// `out[h]`: the input combination of health combination `h`, for the
    /// `h_combos` health combinations.
    fn of_every(&self, out: &mut Vec<usize>, h_combos: usize) {
        out.clear();
        out.resize(h_combos, 0);
        let mut stride = 1;
        for (digit, weight) in self.digit.iter().zip(&self.weight) {
            for_each_digit(out, stride, |input, d| *input += digit[d] * weight);
            stride *= 3;
        }
    }

    /// A health combination with input combination `input`.
    fn health_combo(&self, input: usize) -> usize {
        let mut rest = input;
        let mut h_combo = 0;
        let mut power = 1;
        for (health, radix) in self.health.iter().zip(&self.radix) {
            h_combo += health[rest % radix] * power;
            rest /= radix;
            power *= 3;
        }
        h_combo
    }
}

/// The bids and attributes of health combination `h_combo` (patient `i` in
/// `Health::ALL[digit i]`), patient by patient, as `collect_bids` would
/// list them for that joint state.
fn assemble(
    probes: &[Probe; 3],
    n: usize,
    h_combo: usize,
    bids: &mut Vec<Bid>,
    attributes: &mut Vec<PublicAttributes>,
) {
    bids.clear();
    attributes.clear();
    let mut rest = h_combo;
    for i in 0..n {
        let probe = &probes[rest % 3];
        rest /= 3;
        attributes.push(probe.attributes[i]);
        bids.extend_from_slice(&probe.bids[probe.ranges[i].clone()]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uct::{Budget, UctConfig};
    use crate::{Method, Simulator};

    fn population(n: u32, tau: u32, draw: u32) -> Population {
        let point = crate::SweepPoint::new(n, 4, 4, 4, tau);
        Population::draw(17, point, draw).expect("valid")
    }

    /// Monte Carlo mean and standard error of a method's average reward.
    fn monte_carlo(
        sim: &mut Simulator,
        pop: &Population,
        method: Method,
        trials: u32,
    ) -> (f64, f64) {
        let xs: Vec<f64> = (0..trials)
            .map(|t| {
                sim.run(pop, method, t, false)
                    .expect("runs")
                    .average_reward()
            })
            .collect();
        let (mean, std) = crate::experiment::mean_std(&xs);
        (mean, std / f64::from(trials).sqrt())
    }

    #[test]
    fn the_optimum_is_at_least_every_mechanism() {
        for (n, tau) in [(1, 10), (2, 12), (3, 10)] {
            for draw in 0..3 {
                let pop = population(n, tau, draw);
                let best = expected_average_reward(&pop, Objective::Optimal).expect("solves");
                for m in Mechanism::ALL {
                    let v = expected_average_reward(&pop, Objective::Policy(m)).expect("solves");
                    assert!(
                        v <= best + 1e-9,
                        "N={n} draw {draw}: {m} {v} > optimum {best}"
                    );
                }
            }
        }
    }

    /// The exact policy value agrees with the simulator's Monte Carlo mean
    /// within four standard errors, for every mechanism.
    #[test]
    fn exact_policy_values_match_the_simulator() {
        let mut sim = Simulator::new();
        for (n, tau, draw) in [(2, 12, 0), (3, 9, 1)] {
            let pop = population(n, tau, draw);
            for m in Mechanism::ALL {
                let exact = expected_average_reward(&pop, Objective::Policy(m)).expect("solves");
                let (mean, se) = monte_carlo(&mut sim, &pop, Method::Auction(m), 4000);
                assert!(
                    (exact - mean).abs() <= 4.0 * se + 1e-9,
                    "N={n} {m}: exact {exact}, simulated {mean} ± {se}"
                );
            }
        }
    }

    /// With one patient there is no competition: the optimum bids for every
    /// resource it benefits from, so it is at least what the myopic regret
    /// rule gets, and with nobody to compete with every auction is the same
    /// policy.
    #[test]
    fn one_patient_auctions_are_one_policy() {
        let pop = population(1, 10, 2);
        let a = expected_average_reward(&pop, Objective::Policy(Mechanism::RegretIterative))
            .expect("solves");
        for m in [
            Mechanism::ValueIterative,
            Mechanism::RegretSingle,
            Mechanism::RegretMatching,
        ] {
            let b = expected_average_reward(&pop, Objective::Policy(m)).expect("solves");
            assert_eq!(a.to_bits(), b.to_bits(), "{m}");
        }
    }

    /// UCT with a large rollout budget comes within 5% (of the spread between
    /// the optimum and the worst mechanism, or 0.25 reward per patient,
    /// whichever is larger) of the exact optimum.
    #[test]
    fn uct_with_a_large_budget_approaches_the_optimum() {
        for (n, tau, draw, rollouts, trials) in [(1, 8, 0, 3000, 150), (2, 8, 1, 3000, 150)] {
            let pop = population(n, tau, draw);
            let best = expected_average_reward(&pop, Objective::Optimal).expect("solves");
            let worst = Mechanism::ALL
                .iter()
                .map(|&m| expected_average_reward(&pop, Objective::Policy(m)).expect("solves"))
                .fold(f64::INFINITY, f64::min);
            let mut sim = Simulator::with_uct(UctConfig {
                budget: Budget::Rollouts(rollouts),
                exploration: 1.0,
                threads: 1,
                trials: None,
            });
            let (mean, se) = monte_carlo(&mut sim, &pop, Method::Uct, trials);
            let tolerance = (0.05 * (best - worst)).max(0.25) + 3.0 * se;
            assert!(
                mean >= best - tolerance,
                "N={n}: UCT {mean} ± {se}, optimum {best}, worst mechanism {worst}"
            );
        }
    }

    /// The limit: `N = 5`, `K = 4` (14,348,907 joint states) is taken on,
    /// `N = 6`, `K = 4` and `N = 5`, `K = 5` are refused with their sizes
    /// and the limit named.
    #[test]
    fn too_large_instances_are_refused() {
        assert_eq!(check_size(5, 4), Ok(14_348_907));
        assert_eq!(check_size(4, 10), Ok(15_752_961));
        for (n, k, states) in [(6, 4, "387420489"), (5, 5, "39135393"), (4, 11, "22667121")] {
            let err = check_size(n, k).expect_err("too large");
            let text = err.to_string();
            assert!(
                matches!(err, OptimumError::TooLarge { patients, k: kk, .. } if patients == n && kk == k)
                    && text.contains(&format!("N = {n}, K = {k} has {states} states"))
                    && text.contains("limit of 20000000 states"),
                "{text}"
            );
        }
        let pop = population(6, 5, 0);
        let err = expected_average_reward(&pop, Objective::Optimal).expect_err("too large");
        assert!(
            matches!(
                err,
                OptimumError::TooLarge {
                    patients: 6,
                    k: 4,
                    states: 387_420_489,
                    ..
                }
            ),
            "{err}"
        );
        // Two steps of 8-byte values and the actions: 5.9 GiB at N = 6,
        // 230 MB at N = 5.
        assert!(err.to_string().contains("5.9 GiB"), "{err}");
        let bytes = memory_bytes(5, 4);
        assert!((229_000_000..240_000_000).contains(&bytes), "{bytes}");
    }

    /// `N = 5` is taken on: a short horizon, quick in a test build, where
    /// the optimum is at least every mechanism.
    #[test]
    fn five_patients_are_solved() {
        let pop = population(5, 6, 0);
        let best = expected_average_reward(&pop, Objective::Optimal).expect("solves");
        assert!(best.is_finite(), "{best}");
        for m in Mechanism::ALL {
            let v = expected_average_reward(&pop, Objective::Policy(m)).expect("solves");
            assert!(
                v.is_finite() && v <= best + 1e-9,
                "{m} {v} > optimum {best}"
            );
        }
    }

    /// The straightforward recursion the solver replaces: every resource
    /// state its own class, every joint state's bids from `collect_bids` on
    /// its own patients, the feasible actions listed afresh in every block.
    fn reference(pop: &Population, objective: Objective) -> f64 {
        let mut joint = Joint::new(pop, objective).expect("small");
        joint.classes = Classes::identity(joint.k);
        joint.s_combos = ResourceState::count(joint.k).pow(joint.n as u32);
        joint.s_weights = (0..joint.n)
            .map(|i| ResourceState::count(joint.k).pow(i as u32))
            .collect();
        let h = joint.h_combos;
        let mut next = vec![0.0; joint.s_combos * h];
        let mut current = next.clone();
        let mut s = Scratch::default();
        for t in (0..pop.horizon()).rev() {
            for (s_combo, block) in current.chunks_mut(h).enumerate() {
                joint.resource_states(s_combo, &mut s.states);
                s.expect.resize(h, 0.0);
                for (h_combo, v) in block.iter_mut().enumerate() {
                    s.patients.clear();
                    let mut rest = h_combo;
                    for (i, &r) in s.states.iter().enumerate() {
                        let health = Health::ALL[rest % 3];
                        rest /= 3;
                        s.patients.push(Patient {
                            id: i as u32,
                            health,
                            resources: r,
                            discharged: is_discharge(health, r, joint.k),
                            arrival: 0,
                        });
                    }
                    let masks: Vec<u64> = match objective {
                        Objective::Optimal => {
                            let space = ActionSpace::new(&s.patients, &pop.patients, 4);
                            let mut grants = Vec::new();
                            (0..space.count())
                                .map(|a| {
                                    space.decode(a, &mut grants);
                                    grants.iter().fold(0, |m, g| m | (1 << g.patient))
                                })
                                .collect()
                        }
                        Objective::Policy(m) => {
                            collect_bids(m, t, &s.patients, pop, &mut s.bids, &mut s.attributes);
                            let grants = s
                                .allocator
                                .allocate(m, joint.n, 4, &s.bids, &s.attributes)
                                .expect("valid bids");
                            vec![grants.iter().fold(0, |m, g| m | (1 << g.patient))]
                        }
                    };
                    *v = f64::NEG_INFINITY;
                    for mask in masks {
                        let succ = joint.successor(&s.states, mask);
                        joint.expectation(
                            &s.states,
                            &next[succ * h..(succ + 1) * h],
                            &mut s.expect,
                        );
                        *v = v.max(s.expect[h_combo]);
                    }
                    let mut reward = 0.0;
                    let mut rest = h_combo;
                    for (i, r) in s.states.iter().enumerate() {
                        reward += joint.tables[i].reward[r.index(joint.k)][rest % 3];
                        rest /= 3;
                    }
                    *v += reward;
                }
            }
            std::mem::swap(&mut next, &mut current);
        }
        let start: usize = (0..joint.n).map(|i| 3usize.pow(i as u32)).sum();
        next[start] / joint.n as f64
    }

    /// The classes, the skipped blocks, the bids put together from three
    /// calls of `collect_bids` and the grants shared by alike inputs change
    /// nothing: every objective's value is, bit for bit, the straightforward
    /// recursion's. And the classes are in use for every mechanism (six of
    /// the nine resource states at K = 4), which is what makes N = 5 fast.
    #[test]
    fn the_fast_recursion_is_the_straightforward_one_to_the_bit() {
        let objectives =
            std::iter::once(Objective::Optimal).chain(Mechanism::ALL.map(Objective::Policy));
        let calibrated = |n, tau, draw| {
            let point = crate::SweepPoint::new(n, 4, 4, 4, tau)
                .with_beliefs(agent::belief::BeliefMode::Calibrated);
            Population::draw(17, point, draw).expect("valid")
        };
        let cases = [
            population(1, 7, 0),
            population(2, 9, 1),
            population(3, 8, 2),
            // Calibrated beliefs (per step and resource state) pool their
            // counts over the classes: the classes still apply.
            calibrated(2, 9, 1),
            calibrated(3, 8, 2),
        ];
        for pop in &cases {
            let n = pop.n_patients();
            let pop = pop.clone();
            for objective in objectives.clone() {
                let joint = Joint::new(&pop, objective).expect("small");
                assert_eq!(joint.classes.count(), 6, "N={n} {objective:?}");
                let fast = solve(&joint, objective).expect("solves");
                let slow = reference(&pop, objective);
                assert_eq!(
                    fast.to_bits(),
                    slow.to_bits(),
                    "N={n} {objective:?}: {fast} vs {slow}"
                );
            }
        }
    }
}
