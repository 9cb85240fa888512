//! UCT (docs/model.md §6.3): UCB1 tree search over the joint allocations of
//! the full multiagent MDP, with uniformly random feasible rollouts to the
//! horizon, planning with the patients' true health models. It is the
//! paper's centralised baseline: it sees every patient's model and state.
//!
//! One decision builds a fresh tree rooted at the current joint state:
//!
//! - a decision node is a joint state at a step; its edges are joint actions
//!   ([`ActionSpace`] indices), tried one at a time in random order, each new
//!   one expanded before any is revisited;
//! - an edge's outcomes are the joint health draws seen after it, each its own
//!   decision node (the resource part follows from the action);
//! - a new node is valued by one random rollout; returns are backed up along
//!   the path (reward of each step plus what followed);
//! - edges are chosen by `mean + c * spread * sqrt(ln N / n)`, with `c` the
//!   configured exploration constant and `spread` the range of returns seen in
//!   this tree so far, so that `c` does not depend on the reward scale, `N`,
//!   or the horizon;
//! - the decision is the root's most visited action (ties: the higher mean,
//!   then the smaller index).
//!
//! With a rollout budget the search is deterministic: its randomness comes
//! from the seed it is given. With a time budget the number of rollouts, and
//! so the result, depends on the machine. With `threads > 1` it runs that
//! many independent trees on the budget split between them (root
//! parallelism) and sums their root statistics; the result then depends on
//! `threads` but never on scheduling.
//!
//! In a ward beyond the paper's ([`Mmdp`]: copies, durations, partial
//! orders, arrivals) the search is the same over that ward's feasible joint
//! actions, to the end of the run (`max a_i + tau`; docs/model.md §10.8).
//! On the paper's ward the rollouts draw exactly as before (one reservoir draw per candidate);
//! elsewhere each rollout step samples the ward's [`ActionSpace`].

// The `[uct]` table's types live with the scenario file's other settings,
// so that reading a scenario does not depend on the search.
pub use crate::config::{check_patients, Budget, UctConfig, MAX_PATIENTS};
use crate::planners::mmdp::{ActionSpace, Mmdp};
use crate::world::seed::mix64;
use agent::{Patient, PatientModel};
use protocol::{Grant, PatientId};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::{HashMap, HashSet};
use std::time::{Duration, Instant};

/// What one decision did, for benchmarks and logs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SearchStats {
    pub rollouts: u64,
    pub nodes: usize,
    pub root_actions: u128,
}

/// One decision: the joint action UCT picks in `patients`' joint state at step
/// `t` of `horizon`, on the paper's ward (docs/model.md §1.3: one copy of
/// each of `n_resources`
/// resources, everybody from step 0).
pub fn decide(
    config: &UctConfig,
    patients: &[Patient],
    models: &[PatientModel],
    n_resources: usize,
    t: u32,
    horizon: u32,
    seed: u64,
) -> (Vec<Grant>, SearchStats) {
    decide_in(
        config,
        &Mmdp::spec(models, n_resources, horizon),
        patients,
        t,
        seed,
    )
}

/// One decision in any ward: the joint action UCT picks in `patients`'
/// joint state at step `t` of the run `mmdp` describes.
pub fn decide_in(
    config: &UctConfig,
    mmdp: &Mmdp<'_>,
    patients: &[Patient],
    t: u32,
    seed: u64,
) -> (Vec<Grant>, SearchStats) {
    let space = mmdp.actions(patients, t);
    let mut grants = Vec::new();
    if patients.len() > MAX_PATIENTS {
        // Scenario files and the command line refuse such sizes before a run
        // starts (`check_patients`); a caller that skips the check gets no
        // search rather than a tree whose states collide.
        tracing::error!(
            patients = patients.len(),
            "uct supports at most {MAX_PATIENTS} patients; allocating nothing"
        );
        return (grants, SearchStats::default());
    }
    if space.count() <= 1 || t >= mmdp.steps {
        return (
            grants,
            SearchStats {
                root_actions: space.count(),
                ..SearchStats::default()
            },
        );
    }
    let threads = config.threads.max(1) as u64;
    let budgets: Vec<Budget> = (0..threads)
        .map(|i| match config.budget {
            Budget::Rollouts(n) => Budget::Rollouts(n / threads + u64::from(i < n % threads)),
            ms => ms,
        })
        .collect();
    let search = |i: usize| {
        let mut tree = Tree::new(config.exploration, patients, mmdp, t);
        let mut rng = ChaCha8Rng::seed_from_u64(mix64(seed ^ mix64(i as u64)));
        tree.search(budgets[i], &mut rng);
        tree
    };
    let trees: Vec<Tree> = if threads == 1 {
        vec![search(0)]
    } else {
        use rayon::prelude::*;
        (0..threads as usize).into_par_iter().map(search).collect()
    };
    // Sum the root statistics of every tree, by action, in a fixed order.
    let mut totals: HashMap<u128, (u64, f64)> = HashMap::new();
    let mut stats = SearchStats {
        root_actions: space.count(),
        ..SearchStats::default()
    };
    for tree in &trees {
        stats.rollouts += tree.rollouts;
        stats.nodes += tree.nodes.len();
        for &e in &tree.nodes[0].edges {
            let edge = &tree.edges[e];
            let slot = totals.entry(edge.action).or_insert((0, 0.0));
            slot.0 += edge.visits;
            slot.1 += edge.total;
        }
    }
    let best = totals
        .iter()
        .max_by(|(a, (va, ta)), (b, (vb, tb))| {
            va.cmp(vb)
                .then((ta / *va as f64).total_cmp(&(tb / *vb as f64)))
                .then(b.cmp(a))
        })
        .map_or(0, |(a, _)| *a);
    space.decode(best, &mut grants);
    grants.sort_unstable();
    (grants, stats)
}

enum Untried {
    /// Every untried action, when there are few enough to list.
    List(Vec<u128>),
    /// Too many to list: sample and skip the tried ones.
    Sparse {
        tried: HashSet<u128>,
        remaining: u128,
    },
}

struct Node {
    t: u32,
    state: Vec<Patient>,
    space: ActionSpace,
    visits: u64,
    edges: Vec<usize>,
    untried: Untried,
}

struct Edge {
    action: u128,
    visits: u64,
    total: f64,
    /// Health key of each outcome seen, and its node.
    outcomes: Vec<(u128, usize)>,
}

struct Tree<'a> {
    mmdp: &'a Mmdp<'a>,
    models: &'a [PatientModel],
    /// The paper's ward: the rollouts draw as docs/model.md §6.3 says.
    spec: bool,
    horizon: u32,
    exploration: f64,
    nodes: Vec<Node>,
    edges: Vec<Edge>,
    outcome_index: HashMap<(usize, u128), usize>,
    min_return: f64,
    max_return: f64,
    rollouts: u64,
    // Scratch buffers.
    grants: Vec<Grant>,
    scratch: Vec<Patient>,
    chosen: Vec<Option<PatientId>>,
    seen: Vec<u32>,
}

/// Lists actions individually when there are at most this many.
const LIST_LIMIT: u128 = 1024;
/// Outcomes per edge kept in a vector before the hash index takes over.
const OUTCOME_SCAN: usize = 8;

fn health_key(state: &[Patient]) -> u128 {
    state.iter().enumerate().fold(0u128, |k, (i, p)| {
        k | ((p.health.index() as u128) << (2 * i))
    })
}

impl<'a> Tree<'a> {
    fn new(exploration: f64, patients: &[Patient], mmdp: &'a Mmdp<'a>, t: u32) -> Tree<'a> {
        let n_resources = mmdp.n_resources();
        let mut tree = Tree {
            mmdp,
            models: mmdp.models,
            spec: mmdp.is_spec(patients),
            horizon: mmdp.steps,
            exploration,
            nodes: Vec::new(),
            edges: Vec::new(),
            outcome_index: HashMap::new(),
            min_return: f64::INFINITY,
            max_return: f64::NEG_INFINITY,
            rollouts: 0,
            grants: Vec::new(),
            scratch: Vec::new(),
            chosen: vec![None; n_resources],
            seen: vec![0; n_resources],
        };
        tree.add_node(patients.to_vec(), t);
        tree
    }

    fn add_node(&mut self, state: Vec<Patient>, t: u32) -> usize {
        let space = self.mmdp.actions(&state, t);
        let count = space.count();
        let untried = if count <= LIST_LIMIT {
            Untried::List((0..count).collect())
        } else {
            Untried::Sparse {
                tried: HashSet::new(),
                remaining: count,
            }
        };
        self.nodes.push(Node {
            t,
            state,
            space,
            visits: 0,
            edges: Vec::new(),
            untried,
        });
        self.nodes.len() - 1
    }

    fn search(&mut self, budget: Budget, rng: &mut ChaCha8Rng) {
        match budget {
            Budget::Rollouts(n) => {
                for _ in 0..n {
                    self.iterate(rng);
                }
            }
            Budget::Millis(ms) => {
                let deadline = Instant::now() + Duration::from_millis(ms);
                loop {
                    for _ in 0..16 {
                        self.iterate(rng);
                    }
                    if Instant::now() >= deadline {
                        break;
                    }
                }
            }
        }
    }

    fn take_untried(&mut self, node: usize, rng: &mut ChaCha8Rng) -> Option<u128> {
        let count = self.nodes[node].space.count();
        match &mut self.nodes[node].untried {
            Untried::List(list) => {
                if list.is_empty() {
                    return None;
                }
                let i = rng.random_range(0..list.len());
                Some(list.swap_remove(i))
            }
            Untried::Sparse { tried, remaining } => {
                if *remaining == 0 {
                    return None;
                }
                loop {
                    let a = rng.random_range(0..count);
                    if tried.insert(a) {
                        *remaining -= 1;
                        return Some(a);
                    }
                }
            }
        }
    }

    fn select(&self, node: usize) -> usize {
        let n = &self.nodes[node];
        let spread = if self.max_return > self.min_return {
            self.max_return - self.min_return
        } else {
            1.0
        };
        let log_n = (n.visits.max(1) as f64).ln();
        let mut best = n.edges[0];
        let mut best_score = f64::NEG_INFINITY;
        for &e in &n.edges {
            let edge = &self.edges[e];
            let visits = edge.visits as f64;
            let score = edge.total / visits + self.exploration * spread * (log_n / visits).sqrt();
            if score > best_score {
                best_score = score;
                best = e;
            }
        }
        best
    }

    /// Applies `action` to `node`'s state with fresh health draws; returns the
    /// next state and the step's reward.
    fn transition(
        &mut self,
        node: usize,
        action: u128,
        rng: &mut ChaCha8Rng,
    ) -> (Vec<Patient>, f64) {
        let n = &self.nodes[node];
        n.space.decode(action, &mut self.grants);
        let mut next = n.state.clone();
        let reward = self
            .mmdp
            .step(&mut next, n.t, &self.grants, |_| rng.random());
        (next, reward)
    }

    fn find_outcome(&self, edge: usize, key: u128) -> Option<usize> {
        let outcomes = &self.edges[edge].outcomes;
        if outcomes.len() <= OUTCOME_SCAN {
            outcomes.iter().find(|(k, _)| *k == key).map(|(_, n)| *n)
        } else {
            self.outcome_index.get(&(edge, key)).copied()
        }
    }

    fn add_outcome(&mut self, edge: usize, key: u128, node: usize) {
        let outcomes = &mut self.edges[edge].outcomes;
        outcomes.push((key, node));
        if outcomes.len() > OUTCOME_SCAN {
            if outcomes.len() == OUTCOME_SCAN + 1 {
                for &(k, n) in outcomes.iter() {
                    self.outcome_index.insert((edge, k), n);
                }
            } else {
                self.outcome_index.insert((edge, key), node);
            }
        }
    }

    fn iterate(&mut self, rng: &mut ChaCha8Rng) {
        self.rollouts += 1;
        // (node, edge, reward of the edge's step)
        let mut path: Vec<(usize, usize, f64)> = Vec::new();
        let mut node = 0;
        let leaf_value;
        loop {
            let (t, done) = {
                let n = &self.nodes[node];
                (n.t, self.mmdp.finished(&n.state, n.t))
            };
            if done {
                leaf_value = 0.0;
                break;
            }
            if let Some(action) = self.take_untried(node, rng) {
                let (next, reward) = self.transition(node, action, rng);
                let key = health_key(&next);
                let edge = self.edges.len();
                self.edges.push(Edge {
                    action,
                    visits: 0,
                    total: 0.0,
                    outcomes: Vec::new(),
                });
                self.nodes[node].edges.push(edge);
                let value = self.rollout(&next, t + 1, rng);
                let child = self.add_node(next, t + 1);
                self.add_outcome(edge, key, child);
                path.push((node, edge, reward));
                leaf_value = value;
                break;
            }
            let edge = self.select(node);
            let action = self.edges[edge].action;
            let (next, reward) = self.transition(node, action, rng);
            let key = health_key(&next);
            path.push((node, edge, reward));
            match self.find_outcome(edge, key) {
                Some(child) => node = child,
                None => {
                    let value = self.rollout(&next, t + 1, rng);
                    let child = self.add_node(next, t + 1);
                    self.add_outcome(edge, key, child);
                    leaf_value = value;
                    break;
                }
            }
        }
        let mut value = leaf_value;
        for &(n, e, reward) in path.iter().rev() {
            value += reward;
            let edge = &mut self.edges[e];
            edge.visits += 1;
            edge.total += value;
            self.nodes[n].visits += 1;
        }
        self.min_return = self.min_return.min(value);
        self.max_return = self.max_return.max(value);
    }

    /// The return of uniformly random feasible actions from `state` at step
    /// `t` to the horizon.
    fn rollout(&mut self, state: &[Patient], t: u32, rng: &mut ChaCha8Rng) -> f64 {
        self.scratch.clear();
        self.scratch.extend_from_slice(state);
        if !self.spec {
            return self.ward_rollout(t, rng);
        }
        let mut total = 0.0;
        for _ in t..self.horizon {
            if self.scratch.iter().all(|p| p.discharged) {
                break;
            }
            // Uniform over {nobody, candidate 1..n} for each resource, by
            // reservoir sampling: the k-th candidate replaces the choice with
            // probability 1 / (k + 1).
            self.chosen.iter_mut().for_each(|c| *c = None);
            self.seen.iter_mut().for_each(|s| *s = 0);
            for (p, model) in self.scratch.iter().zip(self.models) {
                if let Some(r) = p.eligible(model) {
                    let r = r as usize;
                    self.seen[r] += 1;
                    if rng.random_range(0..=self.seen[r]) == 0 {
                        self.chosen[r] = Some(p.id);
                    }
                }
            }
            for (p, model) in self.scratch.iter_mut().zip(self.models) {
                let granted = p
                    .eligible(model)
                    .is_some_and(|r| self.chosen[r as usize] == Some(p.id));
                let u: f64 = rng.random();
                total += p.step(model, granted, u).reward;
            }
        }
        total
    }

    /// [`Tree::rollout`] in a ward beyond the paper's: at each step a
    /// uniformly random feasible action of the ward's [`ActionSpace`].
    fn ward_rollout(&mut self, t: u32, rng: &mut ChaCha8Rng) -> f64 {
        let mut total = 0.0;
        for s in t..self.horizon {
            if self.mmdp.finished(&self.scratch, s) {
                break;
            }
            self.mmdp
                .actions(&self.scratch, s)
                .sample(rng, &mut self.grants);
            total += self
                .mmdp
                .step(&mut self.scratch, s, &self.grants, |_| rng.random());
        }
        total
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::Population;

    fn population(n: u32) -> Population {
        population_of(n, 4, 4)
    }

    fn population_of(n: u32, resources: u32, conditions: u32) -> Population {
        let point = crate::SweepPoint::new(n, resources, conditions, 4, 5 * n);
        Population::draw(3, point, 0).expect("valid")
    }

    pub(crate) fn config(rollouts: u64, threads: u32) -> UctConfig {
        UctConfig {
            budget: Budget::Rollouts(rollouts),
            exploration: 1.0,
            threads,
            trials: None,
        }
    }

    #[test]
    fn rollout_budgets_are_deterministic_and_spent_exactly() {
        let pop = population(6);
        let patients: Vec<_> = (0..6).map(Patient::admit).collect();
        for threads in [1, 3] {
            let run = |seed| {
                decide(
                    &config(500, threads),
                    &patients,
                    &pop.patients,
                    4,
                    0,
                    pop.horizon(),
                    seed,
                )
            };
            let (a, stats) = run(11);
            let (b, _) = run(11);
            assert_eq!(a, b, "threads = {threads}");
            assert_eq!(stats.rollouts, 500);
            assert!(stats.nodes > 1);
            // The decision is a feasible allocation of eligible patients.
            let mut resources: Vec<_> = a.iter().map(|g| g.resource).collect();
            resources.dedup();
            assert_eq!(resources.len(), a.len());
            for g in &a {
                assert_eq!(
                    patients[g.patient as usize].eligible(&pop.patients[g.patient as usize]),
                    Some(g.resource)
                );
            }
        }
    }

    #[test]
    fn nothing_to_decide_costs_no_search() {
        let pop = population(2);
        let mut patients: Vec<_> = (0..2).map(Patient::admit).collect();
        for p in &mut patients {
            p.discharged = true;
        }
        let (grants, stats) = decide(
            &config(100, 1),
            &patients,
            &pop.patients,
            4,
            0,
            pop.horizon(),
            1,
        );
        assert!(grants.is_empty());
        assert_eq!(stats.rollouts, 0);
    }

    /// The joint action space at N = 30 is far too large to list; UCT samples
    /// untried actions from it lazily and still returns a feasible action.
    #[test]
    fn huge_action_spaces_are_sampled_lazily() {
        let pop = population_of(30, 20, 20);
        let patients: Vec<_> = (0..30).map(Patient::admit).collect();
        let space = ActionSpace::new(&patients, &pop.patients, 20);
        assert!(space.count() > LIST_LIMIT, "{}", space.count());
        let (grants, stats) = decide(&config(200, 1), &patients, &pop.patients, 20, 0, 20, 5);
        assert_eq!(stats.rollouts, 200);
        assert!(grants.len() <= 20);
    }

    use crate::config::{Arrivals, PerResource, Ward};

    pub(crate) fn wards() -> Vec<(&'static str, Ward)> {
        let list = |v: &[u32]| PerResource::List(v.to_vec());
        vec![
            (
                "copies",
                Ward {
                    copies: list(&[2, 1, 3, 1]),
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
                "fixed arrivals",
                Ward {
                    arrivals: Arrivals::Fixed(vec![0, 0, 2, 3, 3, 6]),
                    ..Ward::default()
                },
            ),
            (
                "poisson arrivals",
                Ward {
                    arrivals: Arrivals::Poisson(vec![0.7]),
                    ..Ward::default()
                },
            ),
            (
                "all together",
                Ward {
                    copies: list(&[2, 1, 1, 2]),
                    durations: list(&[1, 2, 3, 1]),
                    precedence: 0.3,
                    arrivals: Arrivals::Fixed(vec![0, 1, 1, 3, 4, 4]),
                    ..Ward::default()
                },
            ),
        ]
    }

    /// Whether `grants` is a feasible allocation at step `t`: each to a
    /// patient taking part, of one of its eligible resources, at most one
    /// per patient, each resource at most its free copies.
    fn feasible(mmdp: &Mmdp, patients: &[Patient], t: u32, grants: &[Grant]) -> bool {
        let mut free = Vec::new();
        mmdp.free(patients, t, &mut free);
        let mut once = HashSet::new();
        grants.iter().all(|g| {
            let p = &patients[g.patient as usize];
            let model = &mmdp.models[g.patient as usize];
            let ok = once.insert(g.patient)
                && p.present(t, mmdp.horizon)
                && p.eligible_all(model).any(|r| r == g.resource)
                && free[g.resource as usize] > 0;
            if ok {
                free[g.resource as usize] -= 1;
            }
            ok
        })
    }

    /// On wards with copies, durations, partial orders, fixed and Poisson
    /// arrivals and all of them together, UCT never makes an infeasible
    /// allocation at any step of a run, and the same seed gives the same
    /// decision whatever the size of the thread pool it runs in (for one
    /// and two trees).
    #[test]
    fn uct_in_wards_is_feasible_and_deterministic() {
        let pool = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool")
        };
        let (one, three) = (pool(1), pool(3));
        let mut decisions = 0;
        let mut granted = 0;
        for (name, ward) in wards() {
            for draw in 0..2 {
                let point = crate::SweepPoint::new(6, 4, 4, 4, 10);
                let pop = Population::draw_in(3, point, &ward, draw).expect("valid");
                let mmdp = Mmdp::of(&pop);
                let mut patients: Vec<_> = (0..6)
                    .map(|i| Patient::admit_at(i, pop.arrivals[i as usize]))
                    .collect();
                let mut rng = ChaCha8Rng::seed_from_u64(u64::from(draw));
                for t in 0..mmdp.steps {
                    if mmdp.finished(&patients, t) {
                        break;
                    }
                    for threads in [1, 2] {
                        let c = config(150, threads);
                        let seed = 7 + u64::from(t);
                        let (a, stats) = one.install(|| decide_in(&c, &mmdp, &patients, t, seed));
                        let (b, _) = three.install(|| decide_in(&c, &mmdp, &patients, t, seed));
                        assert_eq!(a, b, "{name} draw {draw} t {t} threads {threads}");
                        assert!(
                            feasible(&mmdp, &patients, t, &a),
                            "{name} draw {draw} t {t}: {a:?} in {patients:?}"
                        );
                        if stats.root_actions > 1 {
                            assert_eq!(stats.rollouts, 150);
                        }
                        decisions += 1;
                    }
                    let (grants, _) = decide_in(&config(150, 1), &mmdp, &patients, t, 7);
                    granted += grants.len();
                    mmdp.step(&mut patients, t, &grants, |_| rng.random());
                }
            }
        }
        assert!(
            decisions > 100 && granted > 20,
            "{decisions} decisions, {granted} grants"
        );
    }
}
