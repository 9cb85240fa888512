//! Exact finite-horizon dynamic programming over the joint state of a draw
//! (docs/model.md §6.4): the optimal policy's expected average reward per patient,
//! and the exact expected value of each mechanism's policy by policy
//! evaluation over the same joint state.
//!
//! The joint state at step `t` is every patient's `(h, resource state)` (a
//! discharged patient is the healthy, all-`Had` state, which is absorbing and
//! earns nothing). A patient's resource states are its pathway's
//! (`agent::model::Space`: the `2K + 1` of docs/model.md §2.2 on a chain,
//! more with partial
//! orders or uses of several steps). Values are stored per resource
//! combination (a mixed-radix number over each patient's resource-state
//! classes, patient 0 the lowest digit) as a block of `3^N` health
//! combinations (base 3, patient 0 the lowest digit).
//!
//! In a ward beyond the paper's (docs/model.md "The full MMDP, UCT and the
//! exact optimum") the recursion runs over the run's `max a_i + tau` steps. At step
//! `t` a patient takes part when `0 <= t - a_i < tau`: its health moves by
//! its own row and it earns its reward; otherwise (not arrived yet, or gone)
//! its state stays as it is and it earns nothing, is granted nothing and
//! holds no copy. The feasible joint actions are the full MMDP's
//! ([`Mmdp::actions`]: at most one eligible resource per patient taking
//! part, resource `r` at most its free copies), so they depend on the
//! resource states and on who takes part at `t`, and are listed again
//! whenever that changes. On the paper's ward (docs/model.md §1.3)
//! everybody takes part throughout and every step is docs/model.md §6.1's.
//!
//! Four facts make this fast enough for `N = 5`, `K = 4`, `tau = 50`
//! (14,348,907 joint states per step):
//!
//! - which joint actions are feasible depends only on the resource states
//!   (eligibility and busy copies are functions of the resource state) and
//!   on who takes part, and health moves by the resource state *before* the
//!   allocation, so the expected immediate reward does not depend on the
//!   action at all, and one max over actions (listed once per resource
//!   combination, [`Successors`]) serves a block;
//! - the health transition is a product over patients, so `E[V_{t+1}]` for
//!   all `3^N` current health combinations at once is a contraction of the
//!   next block with one 3x3 matrix per patient: `N * 3^(N+1)`
//!   multiply-adds instead of `9^N`;
//! - resource states that nothing in the model tells apart have the same
//!   value ([`Classes`]): on a chain `(a, Have)` and `(a + 1, Need)` below
//!   the last position are both "partial", make the same position eligible
//!   and both become `a + 1` positions `Had` at the next step. With `K = 4`
//!   the nine resource states fall into six classes, and the recursion runs
//!   over `6^N` blocks instead of `9^N` (7,776 instead of 59,049 at
//!   `N = 5`). The same test groups a ward's states: a position held for its
//!   last step and the same position `Had` are alike below the last;
//! - blocks no joint state can be in at step `t` (a patient's state needs
//!   its uses one after the other since its arrival,
//!   `ResourceState::earliest`) are skipped.
//!
//! A mechanism is a deterministic function of the joint state and `t` (its
//! bids are read off the agents' solved MDPs, as in the simulator, through the
//! simulator's own [`collect_bids`], and it is given the free copies), so its
//! value is computed exactly the same way with the max over actions replaced
//! by the mechanism's action. Its bids are the agents' own: the classes are
//! used for it only when every patient's bids and attributes are the same,
//! bit for bit, across each class at every step (they are whenever the
//! agents' solver treats the states alike, as it does); otherwise it is
//! evaluated over every resource state.
//!
//! Every block is filled from the next step's values alone, by its own
//! arithmetic in a fixed order, so the result does not depend on the thread
//! count.

use crate::planners::mmdp::Mmdp;
use crate::world::classes::Classes;
use crate::world::population::Population;
use crate::world::step::collect_bids;
use agent::model::{is_discharge, Shape, Space, REWARD};
use agent::{Patient, PatientModel, ResourceState};
use auctioneer::{Allocator, Mechanism, MechanismError};
use protocol::{Bid, Grant, Health, PublicAttributes};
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
    /// A ward beyond the paper's: the draw's own resource states (`k` its
    /// longest pathway; each patient's count is in `spaces`).
    #[error("the joint state space of N = {patients}, K = {k}, draw {draw} (resource states per patient: {spaces}) has {states} states (about {} of values), more than the exact solver's limit of {MAX_JOINT_STATES} states", net::human(*bytes))]
    WardTooLarge {
        patients: usize,
        k: u32,
        draw: u32,
        /// Each patient's resource states, comma-separated.
        spaces: String,
        states: u128,
        bytes: u64,
    },
    /// A ward of named conditions, whatever its draws.
    #[error("the joint state space of N = {patients} has at least {states} states in this ward (its shortest pathway, K = {shortest}, has at least 2K + 1 resource states; times 3^N health combinations), more than the exact solver's limit of {MAX_JOINT_STATES} states")]
    WardTooLargeAnyway {
        patients: usize,
        shortest: u32,
        states: u128,
    },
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
/// space is over [`MAX_JOINT_STATES`]; otherwise returns its size. In any
/// ward a pathway has at least the chain's `2K + 1` states, so this refuses
/// nothing a ward could take.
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

/// A draw's joint states in its own ward: every patient's resource states
/// ([`Space::of`] its pathway) multiplied, times `3^N`; and each patient's
/// count.
pub fn population_states(population: &Population) -> (u128, Vec<usize>) {
    let spaces: Vec<usize> = population
        .patients
        .iter()
        .map(|m| Space::of(m.shape()).len())
        .collect();
    let states = spaces
        .iter()
        .fold(1u128, |acc, &s| acc.saturating_mul(s as u128))
        .saturating_mul(3u128.saturating_pow(spaces.len() as u32));
    (states, spaces)
}

/// The memory of [`population_states`]' joint states, at most: two steps
/// of 8-byte values, and the optimum's successor lists (at most the product
/// of every patient's `1 + K` actions per resource combination, a patient
/// getting nothing or one of its positions; 4 bytes each and an 8-byte
/// offset).
fn population_bytes(states: u128, spaces: &[usize], ks: &[u32]) -> u64 {
    let combos = spaces
        .iter()
        .fold(1u128, |acc, &s| acc.saturating_mul(s as u128));
    let actions = ks
        .iter()
        .fold(1u128, |acc, &k| acc.saturating_mul(1 + u128::from(k)));
    let successors = combos.saturating_mul(actions.saturating_mul(4).saturating_add(8));
    u64::try_from(states.saturating_mul(16).saturating_add(successors)).unwrap_or(u64::MAX)
}

/// The memory of a ward's joint states whose patients have `spaces`
/// resource states and pathways of lengths `ks`, at most (as
/// [`memory_bytes`] on the paper's ward): two steps of values and the optimum's
/// successor lists. Returns the joint states and the bytes.
pub fn ward_memory(spaces: &[usize], ks: &[u32]) -> (u128, u64) {
    let states = spaces
        .iter()
        .fold(1u128, |acc, &s| acc.saturating_mul(s as u128))
        .saturating_mul(3u128.saturating_pow(spaces.len() as u32));
    (states, population_bytes(states, spaces, ks))
}

/// The fewest joint states `N` patients can have in a ward whose shortest
/// pathway has `shortest` positions: any pathway of `K` positions reaches
/// at least the `2K + 1` states of the chain of one of its linear
/// extensions (durations and arrivals only add states), and `3^N` health
/// combinations.
pub fn least_ward_states(patients: usize, shortest: u32) -> u128 {
    let n = patients.min(u32::MAX as usize) as u32;
    (ResourceState::count(shortest.max(1)) as u128)
        .saturating_pow(n)
        .saturating_mul(3u128.saturating_pow(n))
}

/// Refuses `N` patients in a ward of named conditions whose shortest
/// pathway has `shortest` positions when no draw could bring them under
/// [`MAX_JOINT_STATES`] ([`least_ward_states`]), before any is drawn (a
/// ward without named conditions is [`check_size`]'s: every pathway has
/// `K` positions); each draw's own states are [`check_spaces`]'.
pub fn check_ward_size(patients: usize, shortest: u32) -> Result<u128, OptimumError> {
    let states = least_ward_states(patients, shortest);
    if states > MAX_JOINT_STATES {
        return Err(OptimumError::WardTooLargeAnyway {
            patients,
            shortest,
            states,
        });
    }
    Ok(states)
}

/// Refuses draw `draw` of a ward beyond the paper's whose patients have
/// `spaces` resource states and pathways of lengths `ks` when its joint
/// states are over [`MAX_JOINT_STATES`] (what [`check_population`] checks
/// of a drawn population, here counted before anything is solved).
pub fn check_spaces(draw: u32, spaces: &[usize], ks: &[u32]) -> Result<u128, OptimumError> {
    let (states, bytes) = ward_memory(spaces, ks);
    if states > MAX_JOINT_STATES {
        return Err(OptimumError::WardTooLarge {
            patients: spaces.len(),
            k: ks.iter().copied().max().unwrap_or(0),
            draw,
            spaces: spaces
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", "),
            states,
            bytes,
        });
    }
    Ok(states)
}

/// Refuses a draw whose joint state space is over [`MAX_JOINT_STATES`]: on
/// the paper's ward (docs/model.md §6.4) [`check_size`], elsewhere the
/// draw's own resource states
/// ([`population_states`]). Returns the number of joint states.
pub fn check_population(population: &Population) -> Result<u128, OptimumError> {
    let n = population.n_patients();
    let k = population.patients.first().map_or(0, PatientModel::k);
    if population.ward.is_spec() {
        return check_size(n, k);
    }
    let (states, spaces) = population_states(population);
    if states > MAX_JOINT_STATES {
        let ks: Vec<u32> = population.patients.iter().map(PatientModel::k).collect();
        // Named conditions' pathways may differ in length: the longest.
        let k = ks.iter().copied().max().unwrap_or(0);
        return Err(OptimumError::WardTooLarge {
            patients: n,
            k,
            draw: population.draw,
            spaces: spaces
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", "),
            states,
            bytes: population_bytes(states, &spaces, &ks),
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

/// One patient as the joint recursion sees it: its resource states and
/// their classes, and per resource state the 3x3 health transition (rows
/// current `h`, columns next `h'`) and the expected one-step reward per `h`.
struct Member {
    /// Its pathway's length (patients' pathways may differ in length).
    k: u32,
    space: Space,
    classes: Classes,
    trans: Vec<[[f64; 3]; 3]>,
    reward: Vec<[f64; 3]>,
    arrival: u32,
}

impl Member {
    fn new(model: &PatientModel, arrival: u32) -> Member {
        let k = model.k();
        let space = Space::of(model.shape());
        let mut trans = Vec::with_capacity(space.len());
        let mut reward = Vec::with_capacity(space.len());
        for &s in space.states() {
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
        let classes = Classes::of_model(&space, model.shape());
        Member {
            k,
            space,
            classes,
            trans,
            reward,
            arrival,
        }
    }

    /// Whether some member of each class can occur at step `t`: before its
    /// arrival only the start, from then on every state its uses can have
    /// reached in its own time.
    fn reachable_at(&self, t: u32, shape: Shape) -> Vec<bool> {
        let mut reachable = vec![false; self.classes.count()];
        for (i, &s) in self.space.states().iter().enumerate() {
            let ok = match t.checked_sub(self.arrival) {
                None => s == ResourceState::START,
                Some(own) => s.earliest(shape) <= own,
            };
            if ok {
                reachable[self.classes.of[i]] = true;
            }
        }
        reachable
    }
}

struct Joint<'a> {
    population: &'a Population,
    mmdp: Mmdp<'a>,
    n: usize,
    members: Vec<Member>,
    h_combos: usize,
    /// Resource combinations: the product of the members' class counts.
    s_combos: usize,
    /// Per patient: the weight of its digit in a resource combination.
    s_weights: Vec<usize>,
}

impl<'a> Joint<'a> {
    fn new(population: &'a Population, objective: Objective) -> Result<Joint<'a>, OptimumError> {
        let n = population.n_patients();
        check_population(population)?;
        let mut members: Vec<Member> = population
            .patients
            .iter()
            .zip(&population.arrivals)
            .map(|(model, &arrival)| Member::new(model, arrival))
            .collect();
        let mmdp = Mmdp::of(population);
        if let Objective::Policy(mechanism) = objective {
            if !bids_respect(&members, population, &mmdp, mechanism) {
                for m in &mut members {
                    m.classes = Classes::identity(m.space.len());
                }
            }
        }
        let mut joint = Joint {
            population,
            mmdp,
            n,
            members,
            h_combos: 3usize.pow(n as u32),
            s_combos: 0,
            s_weights: Vec::new(),
        };
        joint.weigh();
        Ok(joint)
    }

    /// `s_weights` and `s_combos` from the members' classes.
    fn weigh(&mut self) {
        self.s_weights.clear();
        let mut weight = 1;
        for m in &self.members {
            self.s_weights.push(weight);
            weight *= m.classes.count();
        }
        self.s_combos = weight;
    }

    /// Whether patient `i` takes part at step `t` (arrived, within its own
    /// horizon; a discharged patient is absorbing in its tables).
    fn present(&self, i: usize, t: u32) -> bool {
        protocol::ward::is_due_at(self.members[i].arrival, self.mmdp.horizon, t)
    }

    /// Who takes part at step `t`.
    fn presence(&self, t: u32) -> Vec<bool> {
        (0..self.n).map(|i| self.present(i, t)).collect()
    }

    /// The resource state index (in its member's space) of each digit of
    /// resource combination `s_combo`: each class's representative.
    fn resource_states(&self, s_combo: usize, out: &mut Vec<usize>) {
        out.clear();
        let mut rest = s_combo;
        for m in &self.members {
            let count = m.classes.count();
            out.push(m.classes.representative[rest % count]);
            rest /= count;
        }
    }

    /// The patients of resource combination `states` (space indices) in
    /// `health`, as the simulator holds them.
    fn patients(&self, states: &[usize], health: Health, out: &mut Vec<Patient>) {
        out.clear();
        out.extend(
            states
                .iter()
                .zip(&self.members)
                .enumerate()
                .map(|(i, (&s, m))| {
                    let resources = m.space.state(s);
                    Patient {
                        id: i as u32,
                        health,
                        resources,
                        discharged: is_discharge(health, resources, m.k),
                        arrival: m.arrival,
                    }
                }),
        );
    }

    /// Whether every digit of `s_combo` is a class some member of which can
    /// occur at the step `reachable` was computed for.
    fn is_reachable(&self, s_combo: usize, reachable: &[Vec<bool>]) -> bool {
        let mut rest = s_combo;
        self.members.iter().zip(reachable).all(|(m, r)| {
            let count = m.classes.count();
            let class = rest % count;
            rest /= count;
            r[class]
        })
    }

    /// The resource combination at `t + 1` after `grants` at step `t`: a
    /// patient taking part advances by the simulator's rule (a grant of a
    /// resource it is not eligible for is ignored), any other stays.
    fn successor(&self, states: &[usize], grants: &[Grant], t: u32) -> usize {
        let mut combo = 0;
        for (i, (&s, m)) in states.iter().zip(&self.members).enumerate() {
            let next = if self.present(i, t) {
                let model = &self.population.patients[i];
                let grant = grants
                    .iter()
                    .find(|g| g.patient as usize == i)
                    .map(|g| g.resource);
                m.space
                    .index(model.advance(m.space.state(s), grant))
                    .expect("a successor is reachable")
            } else {
                s
            };
            combo += m.classes.of[next] * self.s_weights[i];
        }
        combo
    }

    /// `out[h] = E[V_{t+1}(h', next)]` for every current health combination
    /// `h`, by contracting `next` with each patient's transition matrix (the
    /// identity for a patient not taking part at `t`).
    fn expectation(&self, states: &[usize], t: u32, next: &[f64], out: &mut [f64]) {
        out.copy_from_slice(next);
        let mut stride = 1;
        for (i, &s) in states.iter().enumerate() {
            let block = 3 * stride;
            if !self.present(i, t) {
                stride = block;
                continue;
            }
            let m = &self.members[i].trans[s];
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

    /// `out[h]`: the expected immediate reward of health combination `h` at
    /// step `t`, summed patient by patient from patient 0 (digit by digit,
    /// without dividing) over the patients taking part.
    fn immediate_rewards(&self, states: &[usize], t: u32, out: &mut Vec<f64>) {
        out.clear();
        out.resize(self.h_combos, 0.0);
        let mut stride = 1;
        for (i, &s) in states.iter().enumerate() {
            if self.present(i, t) {
                let r = &self.members[i].reward[s];
                for_each_digit(out, stride, |v, digit| *v += r[digit]);
            }
            stride *= 3;
        }
    }
}

/// Whether `mechanism`'s inputs cannot tell the members of a class apart:
/// at every step, in every health, every patient's bids and public
/// attributes in each resource state are, bit for bit, those in its class's
/// representative. A patient's bids depend on its own state alone, so one
/// call of [`collect_bids`] with every patient in its `j`-th state gives
/// every patient's at once.
fn bids_respect(
    members: &[Member],
    population: &Population,
    mmdp: &Mmdp<'_>,
    mechanism: Mechanism,
) -> bool {
    let longest = members.iter().map(|m| m.space.len()).max().unwrap_or(0);
    let patients = |health: Health, j: usize, representative: bool| -> Vec<Patient> {
        members
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let s = if j >= m.space.len() {
                    0
                } else if representative {
                    m.classes.representative[m.classes.of[j]]
                } else {
                    j
                };
                let resources = m.space.state(s);
                Patient {
                    id: i as u32,
                    health,
                    resources,
                    discharged: is_discharge(health, resources, m.k),
                    arrival: m.arrival,
                }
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
    let same_bids = |b1: &[Bid], b2: &[Bid], i: u32| {
        let mine = |b: &[Bid]| -> Vec<(u32, u64)> {
            b.iter()
                .filter(|x| x.patient == i)
                .map(|x| (x.resource, x.amount.to_bits()))
                .collect()
        };
        mine(b1) == mine(b2)
    };
    let same_attributes = |x: &PublicAttributes, y: &PublicAttributes| {
        x.arrival == y.arrival
            && x.health == y.health
            && x.criticality.to_bits() == y.criticality.to_bits()
    };
    (0..mmdp.steps).all(|t| {
        Health::ALL.into_iter().all(|health| {
            (0..longest).all(|j| {
                let differs = |m: &Member| {
                    j < m.space.len() && m.classes.representative[m.classes.of[j]] != j
                };
                if !members.iter().any(differs) {
                    return true;
                }
                let (b1, a1) = inputs(t, &patients(health, j, false));
                let (b2, a2) = inputs(t, &patients(health, j, true));
                members.iter().enumerate().all(|(i, m)| {
                    !differs(m)
                        || (same_bids(&b1, &b2, i as u32) && same_attributes(&a1[i], &a2[i]))
                })
            })
        })
    })
}

/// The optimum's feasible joint actions at the steps with one set of
/// patients taking part, listed once per resource combination
/// (feasibility depends on the resource states and who takes part alone) as
/// the resource combinations they lead to, in [`crate::planners::mmdp::ActionSpace`]
/// order.
struct Successors {
    /// `offsets[s]..offsets[s + 1]` index `next` for combination `s`.
    offsets: Vec<usize>,
    next: Vec<u32>,
}

impl Successors {
    fn new(joint: &Joint<'_>, t: u32) -> Successors {
        let mut offsets = Vec::with_capacity(joint.s_combos + 1);
        let mut next = Vec::new();
        let (mut states, mut patients, mut grants) = (Vec::new(), Vec::new(), Vec::new());
        offsets.push(0);
        for s_combo in 0..joint.s_combos {
            joint.resource_states(s_combo, &mut states);
            // Feasibility does not read the health (a discharged patient
            // has every position `Had`, so nothing eligible and no copy).
            joint.patients(&states, Health::Sick, &mut patients);
            let space = joint.mmdp.actions(&patients, t);
            for action in 0..space.count() {
                space.decode(action, &mut grants);
                // `s_combos` is at most `MAX_JOINT_STATES`, which fits.
                next.push(joint.successor(&states, &grants, t) as u32);
            }
            offsets.push(next.len());
        }
        Successors { offsets, next }
    }

    fn of(&self, s_combo: usize) -> &[u32] {
        &self.next[self.offsets[s_combo]..self.offsets[s_combo + 1]]
    }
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
    states: Vec<usize>,
    patients: Vec<Patient>,
    expect: Vec<f64>,
    probes: [Probe; 3],
    bids: Vec<Bid>,
    attributes: Vec<PublicAttributes>,
    free: Vec<u32>,
    allocator: Allocator,
    /// Per combination of the patients' inputs ([`Inputs`]): the resource
    /// combination the grants lead to.
    input_next: Vec<usize>,
    /// Per health combination: its input combination, and its successor.
    inputs: Vec<usize>,
    next: Vec<usize>,
    rewards: Vec<f64>,
    distinct: Vec<usize>,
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
    let h = joint.h_combos;
    let mut next = vec![0.0; joint.s_combos * h];
    let mut current = vec![0.0; joint.s_combos * h];
    // The optimum's actions, listed again whenever who takes part changes.
    let mut listed: Option<(Vec<bool>, Successors)> = None;
    for t in (0..joint.mmdp.steps).rev() {
        if objective == Objective::Optimal {
            let presence = joint.presence(t);
            if listed.as_ref().is_none_or(|(p, _)| *p != presence) {
                listed = Some((presence, Successors::new(joint, t)));
            }
        }
        let successors = listed.as_ref().map(|(_, s)| s);
        let reachable: Vec<Vec<bool>> = joint
            .members
            .iter()
            .zip(&joint.population.patients)
            .map(|(m, model)| m.reachable_at(t, model.shape()))
            .collect();
        current.par_chunks_mut(h).enumerate().try_for_each_init(
            Scratch::default,
            |scratch, (s_combo, block)| {
                if !joint.is_reachable(s_combo, &reachable) {
                    // Never read: every successor of a block that can occur
                    // at `t - 1` can occur at `t`.
                    block.fill(f64::NAN);
                    return Ok(());
                }
                match (objective, successors) {
                    (Objective::Optimal, Some(successors)) => {
                        fill_optimal(joint, successors, t, s_combo, &next, block, scratch);
                        Ok(())
                    }
                    (Objective::Policy(mechanism), _) => {
                        fill_policy(joint, mechanism, t, s_combo, &next, block, scratch)
                    }
                    (Objective::Optimal, None) => unreachable!("listed above"),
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
    t: u32,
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
            t,
            &next[succ * h..(succ + 1) * h],
            &mut scratch.expect,
        );
        for (v, e) in block.iter_mut().zip(&scratch.expect) {
            *v = v.max(*e);
        }
    }
    add_immediate_reward(joint, &scratch.states, t, block, &mut scratch.rewards);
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
        joint.patients(&scratch.states, health, &mut scratch.patients);
        probe.fill(mechanism, t, &scratch.patients, joint.population);
    }
    // The free copies do not depend on the health (a discharged patient
    // holds none).
    joint.patients(&scratch.states, Health::Sick, &mut scratch.patients);
    joint.mmdp.free(&scratch.patients, t, &mut scratch.free);
    // The mechanism's inputs often do not tell a patient's healths apart
    // (no eligible resource, or a resignation in more than one health): it
    // then runs once per combination of what the patients put in, not once
    // per health combination.
    let inputs = Inputs::new(&scratch.probes, mechanism, joint.n);
    scratch.input_next.clear();
    for input in 0..inputs.count {
        let h_combo = inputs.health_combo(input);
        assemble(
            &scratch.probes,
            joint.n,
            h_combo,
            &mut scratch.bids,
            &mut scratch.attributes,
        );
        let grants = scratch.allocator.allocate_with(
            mechanism,
            joint.n,
            &scratch.free,
            &scratch.bids,
            &scratch.attributes,
        )?;
        scratch
            .input_next
            .push(joint.successor(&scratch.states, grants, t));
    }
    inputs.of_every(&mut scratch.inputs, h);
    scratch.next.clear();
    scratch.next.extend(
        scratch
            .inputs
            .iter()
            .map(|&input| scratch.input_next[input]),
    );
    scratch.distinct.clear();
    scratch.distinct.extend_from_slice(&scratch.next);
    scratch.distinct.sort_unstable();
    scratch.distinct.dedup();
    for &succ in &scratch.distinct {
        joint.expectation(
            &scratch.states,
            t,
            &next[succ * h..(succ + 1) * h],
            &mut scratch.expect,
        );
        for ((v, e), n) in block.iter_mut().zip(&scratch.expect).zip(&scratch.next) {
            if *n == succ {
                *v = *e;
            }
        }
    }
    add_immediate_reward(joint, &scratch.states, t, block, &mut scratch.rewards);
    Ok(())
}

fn add_immediate_reward(
    joint: &Joint<'_>,
    states: &[usize],
    t: u32,
    block: &mut [f64],
    rewards: &mut Vec<f64>,
) {
    joint.immediate_rewards(states, t, rewards);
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
pub(crate) mod tests {
    use super::*;

    pub(crate) fn population(n: u32, tau: u32, draw: u32) -> Population {
        let point = crate::SweepPoint::new(n, 4, 4, 4, tau);
        Population::draw(17, point, draw).expect("valid")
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
        for m in &mut joint.members {
            m.classes = Classes::identity(m.space.len());
        }
        joint.weigh();
        let h = joint.h_combos;
        let mut next = vec![0.0; joint.s_combos * h];
        let mut current = next.clone();
        let mut s = Scratch::default();
        for t in (0..joint.mmdp.steps).rev() {
            for (s_combo, block) in current.chunks_mut(h).enumerate() {
                joint.resource_states(s_combo, &mut s.states);
                s.expect.resize(h, 0.0);
                for (h_combo, v) in block.iter_mut().enumerate() {
                    joint.patients(&s.states, Health::Sick, &mut s.patients);
                    let mut rest = h_combo;
                    for (p, m) in s.patients.iter_mut().zip(&joint.members) {
                        p.health = Health::ALL[rest % 3];
                        rest /= 3;
                        p.discharged = is_discharge(p.health, p.resources, m.k);
                    }
                    let actions: Vec<Vec<Grant>> = match objective {
                        Objective::Optimal => {
                            let space = joint.mmdp.actions(&s.patients, t);
                            let mut grants = Vec::new();
                            (0..space.count())
                                .map(|a| {
                                    space.decode(a, &mut grants);
                                    grants.clone()
                                })
                                .collect()
                        }
                        Objective::Policy(m) => {
                            collect_bids(m, t, &s.patients, pop, &mut s.bids, &mut s.attributes);
                            crate::world::step::free_copies(
                                &pop.copies,
                                &pop.patients,
                                pop.horizon(),
                                &s.patients,
                                t,
                                &mut s.free,
                            );
                            let grants = s
                                .allocator
                                .allocate_with(m, joint.n, &s.free, &s.bids, &s.attributes)
                                .expect("valid bids");
                            vec![grants.to_vec()]
                        }
                    };
                    *v = f64::NEG_INFINITY;
                    for grants in actions {
                        let succ = joint.successor(&s.states, &grants, t);
                        joint.expectation(
                            &s.states,
                            t,
                            &next[succ * h..(succ + 1) * h],
                            &mut s.expect,
                        );
                        *v = v.max(s.expect[h_combo]);
                    }
                    let mut reward = 0.0;
                    let mut rest = h_combo;
                    for (i, &r) in s.states.iter().enumerate() {
                        if joint.present(i, t) {
                            reward += joint.members[i].reward[r][rest % 3];
                        }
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
        // Beliefs per step and resource state, as calibration leaves them:
        // equal over each class of states the model cannot tell apart, and
        // different from step to step.
        let calibrated = |n, tau, draw| {
            let mut pop = population(n, tau, draw);
            let k = pop.point.point.pathway_length;
            let classes = crate::world::classes::resource_classes(k);
            let horizon = pop.horizon();
            pop.tables = pop
                .patients
                .iter()
                .map(|m| {
                    let mut table = agent::belief::ObtentionTable::of_model(m);
                    table.by_step = (0..horizon as usize)
                        .map(|t| {
                            let mut step = table.p.clone();
                            for (s, row) in step.iter_mut().enumerate() {
                                for (h, p) in row.iter_mut().enumerate() {
                                    let shift = ((t + 2 * h + 3 * classes[s]) % 5) as f64;
                                    *p *= 0.6 + 0.1 * shift;
                                }
                            }
                            step
                        })
                        .collect();
                    table
                })
                .collect();
            pop.policies = pop
                .patients
                .iter()
                .zip(&pop.tables)
                .map(|(m, t)| agent::Policy::solve_with(m, horizon, t))
                .collect();
            pop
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
                assert!(
                    joint.members.iter().all(|m| m.classes.count() == 6),
                    "N={n} {objective:?}"
                );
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

    use crate::config::{Arrivals, PerResource, Ward};
    use std::collections::HashMap;

    pub(crate) fn ward_population(n: u32, tau: u32, ward: &Ward, draw: u32) -> Population {
        let point = crate::SweepPoint::new(n, 4, 4, 4, tau);
        Population::draw_in(17, point, ward, draw).expect("valid")
    }

    /// Small wards with each feature alone, then all of them together.
    pub(crate) fn wards() -> Vec<(&'static str, Ward)> {
        let list = |v: &[u32]| PerResource::List(v.to_vec());
        vec![
            (
                "copies",
                Ward {
                    copies: list(&[2, 1, 2, 1]),
                    ..Ward::default()
                },
            ),
            (
                "durations",
                Ward {
                    durations: list(&[1, 3, 2, 1]),
                    ..Ward::default()
                },
            ),
            (
                "precedence 0.5",
                Ward {
                    precedence: 0.5,
                    ..Ward::default()
                },
            ),
            (
                "precedence 0",
                Ward {
                    precedence: 0.0,
                    ..Ward::default()
                },
            ),
            (
                "fixed arrivals",
                Ward {
                    arrivals: Arrivals::Fixed(vec![0, 2, 3]),
                    ..Ward::default()
                },
            ),
            (
                "poisson arrivals",
                Ward {
                    arrivals: Arrivals::Poisson(vec![0.5]),
                    ..Ward::default()
                },
            ),
            (
                "all together",
                Ward {
                    copies: list(&[2, 1, 1, 2]),
                    durations: list(&[1, 2, 2, 1]),
                    precedence: 0.5,
                    arrivals: Arrivals::Fixed(vec![0, 1, 3]),
                    ..Ward::default()
                },
            ),
        ]
    }

    type Key = (u32, Vec<(Health, ResourceState, bool)>);

    /// The exact value by enumeration, with the simulator's own code and
    /// nothing of the solver's: from each joint state (a vector of
    /// `Patient`s) at step `t`, the grants of `collect_bids`, `free_copies`
    /// and `Allocator::allocate_with` (or, for the optimum, the best of
    /// every allocation the brute force of `ActionSpace` lists), then every
    /// combination of the next healths of the patients that draw a uniform
    /// at `t`, each one's by `Patient::step_in` with a uniform inside the
    /// outcome's interval of the inverse CDF, weighted by its probability.
    fn enumerate(pop: &Population, objective: Objective) -> f64 {
        struct Walk<'a> {
            pop: &'a Population,
            mmdp: Mmdp<'a>,
            objective: Objective,
            memo: HashMap<Key, f64>,
            allocator: Allocator,
        }
        impl Walk<'_> {
            fn value(&mut self, t: u32, patients: &[Patient]) -> f64 {
                if t >= self.mmdp.steps {
                    return 0.0;
                }
                let key: Key = (
                    t,
                    patients
                        .iter()
                        .map(|p| (p.health, p.resources, p.discharged))
                        .collect(),
                );
                if let Some(&v) = self.memo.get(&key) {
                    return v;
                }
                let n = patients.len();
                let actions: Vec<Vec<Grant>> = match self.objective {
                    Objective::Optimal => {
                        let space = self.mmdp.actions(patients, t);
                        let mut g = Vec::new();
                        (0..space.count())
                            .map(|a| {
                                space.decode(a, &mut g);
                                g.clone()
                            })
                            .collect()
                    }
                    Objective::Policy(m) => {
                        let (mut bids, mut attributes, mut free) =
                            (Vec::new(), Vec::new(), Vec::new());
                        collect_bids(m, t, patients, self.pop, &mut bids, &mut attributes);
                        crate::world::step::free_copies(
                            &self.pop.copies,
                            &self.pop.patients,
                            self.pop.horizon(),
                            patients,
                            t,
                            &mut free,
                        );
                        vec![self
                            .allocator
                            .allocate_with(m, n, &free, &bids, &attributes)
                            .expect("valid")
                            .to_vec()]
                    }
                };
                let mut best = f64::NEG_INFINITY;
                for grants in actions {
                    // Each patient's outcomes: (probability, uniform).
                    let outcomes: Vec<Vec<(f64, f64)>> = patients
                        .iter()
                        .zip(&self.pop.patients)
                        .map(|(p, model)| {
                            if !self.mmdp.steps_at(p, t) || p.discharged {
                                return vec![(1.0, 0.5)];
                            }
                            let row = model.health.row(p.health, p.resources.category(model.k()));
                            let mids = [
                                row[0] / 2.0,
                                row[0] + row[1] / 2.0,
                                (row[0] + row[1] + 1.0) / 2.0,
                            ];
                            (0..3)
                                .filter(|&h| row[h] > 0.0)
                                .map(|h| (row[h], mids[h]))
                                .collect()
                        })
                        .collect();
                    let combos: usize = outcomes.iter().map(Vec::len).product();
                    let mut total = 0.0;
                    for c in 0..combos {
                        let mut rest = c;
                        let mut next = patients.to_vec();
                        let mut prob = 1.0;
                        let mut reward = 0.0;
                        for (i, p) in next.iter_mut().enumerate() {
                            let (q, u) = outcomes[i][rest % outcomes[i].len()];
                            rest /= outcomes[i].len();
                            if !self.mmdp.steps_at(p, t) {
                                continue;
                            }
                            prob *= q;
                            let grant = grants
                                .iter()
                                .find(|g| g.patient == p.id)
                                .map(|g| g.resource);
                            reward += p.step_in(&self.pop.patients[i], grant, u).reward;
                        }
                        total += prob * (reward + self.value(t + 1, &next));
                    }
                    best = best.max(total);
                }
                self.memo.insert(key, best);
                best
            }
        }
        let patients: Vec<Patient> = (0..pop.n_patients() as u32)
            .map(|i| Patient::admit_at(i, pop.arrivals[i as usize]))
            .collect();
        let mut walk = Walk {
            pop,
            mmdp: Mmdp::of(pop),
            objective,
            memo: HashMap::new(),
            allocator: Allocator::new(),
        };
        walk.value(0, &patients) / pop.n_patients() as f64
    }

    /// On small wards with each feature (copies, durations, partial orders,
    /// fixed and Poisson arrivals, all together), the solver's exact value
    /// of the optimum and of every mechanism is the enumeration's over every
    /// health outcome with the simulator's own code (to 1e-9, the sums'
    /// order differs), and the optimum is at least every mechanism.
    #[test]
    fn ward_values_are_the_enumeration_over_every_outcome() {
        let wards = wards();
        let last = wards.len() - 1;
        for (i, (name, ward)) in wards.into_iter().enumerate() {
            // Three patients (27 outcomes a step) only for the ward with
            // every feature: the enumeration grows as 27^tau.
            let sizes: &[(u32, u32, u32)] = if i == last {
                &[(1, 8, 0), (2, 6, 1), (3, 4, 2)]
            } else {
                &[(1, 8, 0), (2, 6, 1)]
            };
            for &(n, tau, draw) in sizes {
                let pop = ward_population(n, tau, &ward, draw);
                assert_enumerated(&pop, &format!("{name} N={n}"));
            }
        }
    }

    /// The solver's optimum and every mechanism's exact value are the
    /// enumeration's (to 1e-9, the sums' order differs), and the optimum is
    /// at least every mechanism.
    fn assert_enumerated(pop: &Population, label: &str) {
        let best = expected_average_reward(pop, Objective::Optimal).expect("solves");
        let exact = enumerate(pop, Objective::Optimal);
        assert!(
            (best - exact).abs() <= 1e-9 * (1.0 + exact.abs()),
            "{label}: optimum {best}, enumeration {exact}"
        );
        for m in Mechanism::ALL {
            let v = expected_average_reward(pop, Objective::Policy(m)).expect("solves");
            let e = enumerate(pop, Objective::Policy(m));
            assert!(
                (v - e).abs() <= 1e-9 * (1.0 + e.abs()),
                "{label} {m}: solver {v}, enumeration {e}"
            );
            assert!(v <= best + 1e-9, "{label}: {m} {v} > optimum {best}");
        }
    }

    /// Named conditions whose pathways differ in length (two positions, and
    /// three in a partial order), with copies, durations and arrivals: the
    /// solver's optimum and every mechanism's value are the enumeration's,
    /// on draws where the patients' lengths differ.
    #[test]
    fn pathways_of_different_lengths_are_solved_exactly() {
        use crate::config::NamedCondition;
        let ward = Ward {
            copies: PerResource::List(vec![1, 2, 1, 1]),
            durations: PerResource::List(vec![1, 2, 1, 1]),
            arrivals: Arrivals::Fixed(vec![0, 1, 1]),
            names: ["a", "b", "c", "d"].map(String::from).to_vec(),
            conditions: vec![
                NamedCondition {
                    name: "short".into(),
                    pathway: vec![0, 3],
                    after: Vec::new(),
                    criticality: None,
                    share: Some(0.5),
                },
                NamedCondition {
                    name: "branching".into(),
                    pathway: vec![0, 1, 2],
                    after: vec![0, 0b1, 0b1],
                    criticality: Some(1.5),
                    share: Some(0.5),
                },
            ],
            ..Ward::default()
        };
        let mut mixed = 0;
        for (n, tau) in [(2, 6), (3, 4)] {
            for draw in 0..4 {
                let point = crate::SweepPoint::new(n, 4, 2, 3, tau);
                let pop = Population::draw_in(17, point, &ward, draw).expect("valid");
                let lengths: std::collections::BTreeSet<u32> =
                    pop.patients.iter().map(PatientModel::k).collect();
                if lengths.len() < 2 {
                    continue;
                }
                mixed += 1;
                assert_enumerated(&pop, &format!("N={n} draw {draw}"));
            }
        }
        assert!(
            mixed >= 3,
            "{mixed} draws with pathways of different lengths"
        );
    }

    /// A ward of named conditions is refused before any draw only when no
    /// draw could fit (`2K + 1` resource states per patient at the least,
    /// `K` its shortest pathway), naming N and the bound; each draw is then
    /// counted as it is, naming the draw and every patient's states.
    #[test]
    fn a_ward_is_refused_by_its_own_states() {
        assert_eq!(check_ward_size(7, 1), Ok(4_782_969));
        let err = check_ward_size(8, 1).expect_err("9^8 is over the limit");
        assert!(
            err.to_string().contains(
                "N = 8 has at least 43046721 states in this ward (its shortest pathway, K = 1,"
            ),
            "{err}"
        );
        // Pathways of two positions: 5 states each at the least.
        assert_eq!(check_ward_size(6, 2), Ok(11_390_625));
        assert!(check_ward_size(7, 2).is_err());
        // A drawn ward's own count, naming the draw and each patient's.
        assert_eq!(check_spaces(3, &[5, 9], &[2, 4]), Ok(405));
        let err = check_spaces(3, &[12; 6], &[4; 6]).expect_err("over");
        assert!(
            err.to_string().contains(
                "N = 6, K = 4, draw 3 (resource states per patient: 12, 12, 12, 12, 12, 12) has 2176782336 states"
            ),
            "{err}"
        );
    }

    /// On the wards the classes, skipped blocks and shared grants change
    /// nothing either: the fast recursion is the straightforward one to the
    /// bit, for the optimum and every mechanism; and the classes are in use.
    #[test]
    fn the_fast_recursion_is_the_straightforward_one_on_the_wards() {
        let wards = wards();
        let last = wards.len() - 1;
        for (i, (name, ward)) in wards.into_iter().enumerate() {
            let sizes: &[(u32, u32, u32)] = if i == last {
                &[(2, 7, 0), (3, 5, 1)]
            } else {
                &[(2, 7, 0)]
            };
            for &(n, tau, draw) in sizes {
                let pop = ward_population(n, tau, &ward, draw);
                for objective in
                    std::iter::once(Objective::Optimal).chain(Mechanism::ALL.map(Objective::Policy))
                {
                    let joint = Joint::new(&pop, objective).expect("small");
                    if objective == Objective::Optimal {
                        assert!(
                            joint
                                .members
                                .iter()
                                .all(|m| m.classes.count() < m.space.len()),
                            "{name}: the classes merge states"
                        );
                    }
                    let fast = solve(&joint, objective).expect("solves");
                    let slow = reference(&pop, objective);
                    assert_eq!(
                        fast.to_bits(),
                        slow.to_bits(),
                        "{name} N={n} {objective:?}: {fast} vs {slow}"
                    );
                }
            }
        }
    }

    /// The values do not depend on the thread count, on a ward too.
    #[test]
    fn ward_values_do_not_depend_on_the_thread_count() {
        let (_, ward) = wards().pop().expect("all together");
        let pop = ward_population(3, 8, &ward, 0);
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool")
                .install(|| {
                    std::iter::once(Objective::Optimal)
                        .chain(Mechanism::ALL.map(Objective::Policy))
                        .map(|o| expected_average_reward(&pop, o).expect("solves").to_bits())
                        .collect::<Vec<_>>()
                })
        };
        assert_eq!(run(1), run(3));
    }

    /// A ward draw too large is refused naming its resource states, the
    /// joint count and the limit; the paper's ward keeps its message
    /// (docs/model.md §10.9).
    #[test]
    fn too_large_ward_draws_are_refused_naming_their_states() {
        let ward = Ward {
            durations: PerResource::List(vec![1, 3, 2, 1]),
            ..Ward::default()
        };
        let pop = ward_population(5, 5, &ward, 0);
        let err = expected_average_reward(&pop, Objective::Optimal).expect_err("too large");
        let text = err.to_string();
        // 12 states per patient (5 + 1 + 3 + 2 + 1): 12^5 * 3^5.
        assert!(
            matches!(
                err,
                OptimumError::WardTooLarge {
                    patients: 5,
                    states: 60_466_176,
                    ..
                }
            ) && text.contains("N = 5, K = 4, draw 0")
                && text.contains("12, 12, 12, 12, 12")
                && text.contains("60466176 states")
                && text.contains("limit of 20000000 states"),
            "{text}"
        );
        let pop = ward_population(4, 5, &ward, 0);
        assert_eq!(check_population(&pop), Ok(12u128.pow(4) * 81));
    }

    /// The recursion as it was written for the paper's chain alone
    /// (docs/model.md §6.4), before the
    /// wards: chain states by `ResourceState::index`, `advance(granted)`,
    /// the mechanism's grants from `Allocator::allocate` with one copy
    /// each, the feasible actions a bit per patient, every resource state
    /// its own class.
    fn chain_reference(pop: &Population, objective: Objective) -> f64 {
        let n = pop.n_patients();
        let k = pop.patients[0].k();
        let states = ResourceState::count(k);
        type Tables = (Vec<[[f64; 3]; 3]>, Vec<[f64; 3]>);
        let tables: Vec<Tables> = pop
            .patients
            .iter()
            .map(|model| {
                ResourceState::all(k)
                    .map(|s| {
                        let mut t = [[0.0; 3]; 3];
                        let mut r = [0.0; 3];
                        for h in Health::ALL {
                            if is_discharge(h, s, k) {
                                t[h.index()] = [1.0, 0.0, 0.0];
                                continue;
                            }
                            let row = model.health.row(h, s.category(k));
                            t[h.index()] = row;
                            r[h.index()] = (0..3).map(|h2| row[h2] * REWARD[h.index()][h2]).sum();
                        }
                        (t, r)
                    })
                    .unzip()
            })
            .collect();
        let h = 3usize.pow(n as u32);
        let s_combos = states.pow(n as u32);
        let weight = |i: usize| states.pow(i as u32);
        let expectation = |rs: &[ResourceState], next: &[f64], out: &mut [f64]| {
            out.copy_from_slice(next);
            let mut stride = 1;
            for (i, s) in rs.iter().enumerate() {
                let m = &tables[i].0[s.index(k)];
                let block = 3 * stride;
                for high in (0..h).step_by(block) {
                    for low in 0..stride {
                        let base = high + low;
                        let v = [out[base], out[base + stride], out[base + 2 * stride]];
                        for (hh, row) in m.iter().enumerate() {
                            out[base + hh * stride] = row[0] * v[0] + row[1] * v[1] + row[2] * v[2];
                        }
                    }
                }
                stride = block;
            }
        };
        let mut next = vec![0.0; s_combos * h];
        let mut current = next.clone();
        let mut expect = vec![0.0; h];
        let (mut bids, mut attributes) = (Vec::new(), Vec::new());
        let mut allocator = Allocator::new();
        for t in (0..pop.horizon()).rev() {
            for (s_combo, block) in current.chunks_mut(h).enumerate() {
                let rs: Vec<ResourceState> = (0..n)
                    .map(|i| ResourceState::from_index(s_combo / weight(i) % states, k))
                    .collect();
                for (h_combo, v) in block.iter_mut().enumerate() {
                    let patients: Vec<Patient> = rs
                        .iter()
                        .enumerate()
                        .map(|(i, &r)| {
                            let health = Health::ALL[h_combo / 3usize.pow(i as u32) % 3];
                            Patient {
                                id: i as u32,
                                health,
                                resources: r,
                                discharged: is_discharge(health, r, k),
                                arrival: 0,
                            }
                        })
                        .collect();
                    let masks: Vec<u64> = match objective {
                        Objective::Optimal => {
                            let space = crate::planners::mmdp::ActionSpace::new(
                                &patients,
                                &pop.patients,
                                4,
                            );
                            let mut grants = Vec::new();
                            (0..space.count())
                                .map(|a| {
                                    space.decode(a, &mut grants);
                                    grants.iter().fold(0, |m, g| m | (1 << g.patient))
                                })
                                .collect()
                        }
                        Objective::Policy(m) => {
                            collect_bids(m, t, &patients, pop, &mut bids, &mut attributes);
                            let grants = allocator
                                .allocate(m, n, 4, &bids, &attributes)
                                .expect("valid bids");
                            vec![grants.iter().fold(0, |m, g| m | (1 << g.patient))]
                        }
                    };
                    *v = f64::NEG_INFINITY;
                    for mask in masks {
                        let succ: usize = rs
                            .iter()
                            .enumerate()
                            .map(|(i, r)| r.advance(mask & (1 << i) != 0).index(k) * weight(i))
                            .sum();
                        expectation(&rs, &next[succ * h..(succ + 1) * h], &mut expect);
                        *v = v.max(expect[h_combo]);
                    }
                    let mut reward = 0.0;
                    for (i, r) in rs.iter().enumerate() {
                        reward += tables[i].1[r.index(k)][h_combo / 3usize.pow(i as u32) % 3];
                    }
                    *v += reward;
                }
            }
            std::mem::swap(&mut next, &mut current);
        }
        let start: usize = (0..n).map(|i| 3usize.pow(i as u32)).sum();
        next[start] / n as f64
    }

    /// On the paper's ward (docs/model.md §11.1) the general solver (each
    /// patient's `Space`, the
    /// general classes, `Mmdp`'s actions and free copies, the presence
    /// test) gives, bit for bit, the chain-only recursion it replaced, for
    /// the optimum and every mechanism.
    #[test]
    fn the_general_solver_is_the_chain_recursion_on_the_papers_ward() {
        for pop in [
            population(1, 7, 0),
            population(2, 9, 1),
            population(3, 8, 2),
        ] {
            let n = pop.n_patients();
            for objective in
                std::iter::once(Objective::Optimal).chain(Mechanism::ALL.map(Objective::Policy))
            {
                let general = expected_average_reward(&pop, objective).expect("solves");
                let chain = chain_reference(&pop, objective);
                assert_eq!(
                    general.to_bits(),
                    chain.to_bits(),
                    "N={n} {objective:?}: {general} vs {chain}"
                );
            }
        }
    }
}
