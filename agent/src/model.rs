//! A patient's private model and its true dynamics (docs/model.md §2, §3).
//!
//! Everything here is shared by the patient's own planner (the solver), the
//! ground-truth simulator and the full multiagent MDP, so that the dynamics
//! exist exactly once.

use protocol::{Health, ResourceId};
use serde::{Deserialize, Serialize};

/// The reward `Phi(h, h')`, indexed `[h][h']` in [`Health::ALL`] order.
pub const REWARD: [[f64; 3]; 3] = [
    [10.0, -5.0, -10.0], // from Healthy
    [15.0, 0.0, -5.0],   // from Sick
    [5.0, 0.0, -5.0],    // from Critical
];

/// The smallest and largest one-step reward, for bounds checks.
pub const REWARD_MIN: f64 = -10.0;
pub const REWARD_MAX: f64 = 15.0;

/// `Phi(h, h')`.
pub fn reward(from: Health, to: Health) -> f64 {
    REWARD[from.index()][to.index()]
}

/// A pathway position being used: its index and the steps of use it has
/// left after the current one (`Have(left)`, docs/model.md "Wards beyond the
/// paper", §10.1). With the paper's durations of one step, `left` is
/// always 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Hold {
    pub position: u8,
    pub left: u16,
}

/// A patient's resource state: which pathway positions are `Had` (one bit
/// each, bit `j` for position `j`) and the position it holds (`Have`), if
/// any. On the paper's linear pathway (docs/model.md §2.2) the `Had`
/// positions are a prefix and the
/// held one comes next, so the reachable states are the `2K + 1` pairs
/// `(had, have)` of [`ResourceState::chain`], indexed by
/// [`ResourceState::index`]; a partial-order pathway or a use of several
/// steps reaches more, which [`Space`] enumerates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ResourceState {
    pub had: u64,
    pub have: Option<Hold>,
}

/// The structure of a patient's pathway that its resource states move
/// through: its length, which positions must precede which, and how long a
/// use of each position's resource takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape<'a> {
    pub k: u32,
    /// `after[j]`: the positions (a bit set) that must be `Had` or `Have`
    /// before position `j` is eligible. Empty: the paper's chain (position
    /// `j - 1` before `j`).
    pub after: &'a [u64],
    /// The steps a use of each position takes. Empty: one each.
    pub durations: &'a [u32],
}

impl<'a> Shape<'a> {
    /// The paper's linear pathway of `k` positions, one step per use
    /// (docs/model.md §2.2).
    pub fn chain(k: u32) -> Shape<'static> {
        Shape {
            k,
            after: &[],
            durations: &[],
        }
    }

    /// True for the paper's pathway (docs/model.md §1.3): a chain whose
    /// every use takes one step.
    pub fn is_spec(&self) -> bool {
        self.after.is_empty() && self.durations.iter().all(|&d| d == 1)
    }

    /// The positions that must be started before position `j`.
    pub fn before(&self, j: u32) -> u64 {
        match self.after.get(j as usize) {
            Some(&mask) => mask,
            None if j == 0 => 0,
            None => 1 << (j - 1),
        }
    }

    /// The steps a use of position `j` takes.
    pub fn duration(&self, j: u32) -> u32 {
        self.durations.get(j as usize).copied().unwrap_or(1)
    }

    /// Every position, as a bit set.
    pub fn all(&self) -> u64 {
        mask(self.k)
    }
}

/// The bit set of positions `0..n`.
fn mask(n: u32) -> u64 {
    if n >= 64 {
        u64::MAX
    } else {
        (1u64 << n) - 1
    }
}

/// The positions of a bit set, in increasing order.
pub fn positions(mut set: u64) -> impl Iterator<Item = u32> {
    std::iter::from_fn(move || {
        (set != 0).then(|| {
            let j = set.trailing_zeros();
            set &= set - 1;
            j
        })
    })
}

/// The four resource categories the health model distinguishes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Category {
    /// Every position `Had` (`had = K`).
    AllHad,
    /// The last position `Have`, every other `Had`.
    AllHadOrHave,
    /// Every position `Need` (`had = 0`, not `have`).
    AllNeed,
    /// Anything else.
    Partial,
}

impl Category {
    /// All categories, in the order of [`HealthModel::weights`].
    pub const ALL: [Category; 4] = [
        Category::AllHad,
        Category::AllHadOrHave,
        Category::AllNeed,
        Category::Partial,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    /// The snake-case name used in JSON (`all_had`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Category::AllHad => "all_had",
            Category::AllHadOrHave => "all_had_or_have",
            Category::AllNeed => "all_need",
            Category::Partial => "partial",
        }
    }
}

/// Which obtention belief applies to the eligible resource.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObtentionCase {
    /// The eligible resource is pathway position 0 (all `Need`).
    First,
    /// Every earlier position is `Had` or `Have`.
    Next,
}

impl ObtentionCase {
    pub const ALL: [ObtentionCase; 2] = [ObtentionCase::First, ObtentionCase::Next];

    pub fn index(self) -> usize {
        self as usize
    }
}

impl ResourceState {
    /// Every patient starts with every position `Need`.
    pub const START: ResourceState = ResourceState { had: 0, have: None };

    /// The chain state with the first `had` positions `Had` and, when
    /// `have`, position `had` held.
    pub const fn chain(had: u32, have: bool) -> ResourceState {
        ResourceState {
            had: if had >= 64 {
                u64::MAX
            } else {
                (1u64 << had) - 1
            },
            have: if have {
                Some(Hold {
                    position: had as u8,
                    left: 0,
                })
            } else {
                None
            },
        }
    }

    /// A chain state's `(had, have)`: the number of `Had` positions and
    /// whether one is held.
    pub fn chain_parts(self) -> (u32, bool) {
        (self.had.count_ones(), self.have.is_some())
    }

    /// The number of resource states of a chain of length `k`: `2k + 1`.
    pub fn count(k: u32) -> usize {
        2 * k as usize + 1
    }

    /// A chain state's dense index in `0..count(k)`: `had` for
    /// `have = false`, `k + 1 + had` for `have = true`.
    pub fn index(self, k: u32) -> usize {
        let (had, have) = self.chain_parts();
        if have {
            (k + 1 + had) as usize
        } else {
            had as usize
        }
    }

    /// The inverse of [`ResourceState::index`].
    pub fn from_index(index: usize, k: u32) -> ResourceState {
        let k = k as usize;
        if index <= k {
            ResourceState::chain(index as u32, false)
        } else {
            ResourceState::chain((index - k - 1) as u32, true)
        }
    }

    /// Every resource state of a chain of length `k`, in index order.
    pub fn all(k: u32) -> impl Iterator<Item = ResourceState> {
        (0..ResourceState::count(k)).map(move |i| ResourceState::from_index(i, k))
    }

    /// The held position, as a bit set (empty when nothing is held).
    pub fn held(self) -> u64 {
        self.have.map_or(0, |h| 1 << h.position)
    }

    /// True while a use goes on past this step: the patient takes part in
    /// nothing ([`Hold::left`] above zero).
    pub fn busy(self) -> bool {
        self.have.is_some_and(|h| h.left > 0)
    }

    /// The positions that can be allocated now (a bit set): `Need`
    /// positions whose every predecessor is `Had` or `Have`, none while
    /// busy.
    pub fn eligible(self, shape: Shape) -> u64 {
        if self.busy() {
            return 0;
        }
        let started = self.had | self.held();
        let mut out = 0;
        for j in 0..shape.k {
            if started & (1 << j) == 0 && shape.before(j) & !started == 0 {
                out |= 1 << j;
            }
        }
        out
    }

    /// On a chain, the pathway position that can be allocated next, if any.
    pub fn eligible_position(self, k: u32) -> Option<u32> {
        let (had, have) = self.chain_parts();
        let pos = had + u32::from(have);
        (pos < k).then_some(pos)
    }

    /// The category the health model reads, of this state: by counts of
    /// `Had`, `Have` and `Need` positions.
    pub fn category(self, k: u32) -> Category {
        let all = mask(k);
        if self.had == all {
            Category::AllHad
        } else if self.have.is_some() && self.had | self.held() == all {
            Category::AllHadOrHave
        } else if self.had == 0 && self.have.is_none() {
            Category::AllNeed
        } else {
            Category::Partial
        }
    }

    /// The obtention case of the eligible resources on a chain, if one is
    /// eligible: `First` while every position is `Need`, else `Next`.
    pub fn obtention_case(self, k: u32) -> Option<ObtentionCase> {
        self.eligible_position(k).map(|_| self.case())
    }

    /// The obtention case of any eligible position: `First` while every
    /// position is `Need`, else `Next`.
    pub fn case(self) -> ObtentionCase {
        if self.had == 0 && self.have.is_none() {
            ObtentionCase::First
        } else {
            ObtentionCase::Next
        }
    }

    /// On a chain, the state after one step: a held resource becomes `Had`
    /// and an allocated one becomes `Have`. `allocated` must only be true
    /// when a resource is eligible.
    pub fn advance(self, allocated: bool) -> ResourceState {
        let (had, have) = self.chain_parts();
        ResourceState::chain(had + u32::from(have), allocated)
    }

    /// The state after one step on any pathway: a use with steps left goes
    /// on, a finished one becomes `Had`, and the position `grant` (which
    /// must be eligible) becomes `Have` for its duration.
    pub fn advance_in(self, shape: Shape, grant: Option<u32>) -> ResourceState {
        let mut next = ResourceState {
            had: self.had,
            have: None,
        };
        match self.have {
            Some(h) if h.left > 0 => {
                next.have = Some(Hold {
                    position: h.position,
                    left: h.left - 1,
                })
            }
            Some(h) => next.had |= 1 << h.position,
            None => {}
        }
        if let Some(j) = grant {
            next.have = Some(Hold {
                position: j as u8,
                left: (shape.duration(j).max(1) - 1).min(u32::from(u16::MAX)) as u16,
            });
        }
        next
    }

    /// True when every position is `Had`: with `Healthy`, the discharge state.
    pub fn complete(self, k: u32) -> bool {
        self.had == mask(k) && self.have.is_none()
    }

    /// Whether the chain state can occur at time `t` (everyone starts at
    /// [`ResourceState::START`] at `t = 0`, and at most one resource is
    /// allocated per step): `(0, 0)` always, otherwise `had + 1 <= t`.
    pub fn reachable_at(self, t: u32, k: u32) -> bool {
        let (had, have) = self.chain_parts();
        if had > k || (have && had >= k) {
            return false;
        }
        (had == 0 && !have) || had < t
    }

    /// The first own step at which this state can occur on `shape`: uses
    /// follow one another, each taking its duration, and a position is
    /// `Had` one step after its use's last.
    pub fn earliest(self, shape: Shape) -> u32 {
        let used: u32 = positions(self.had).map(|j| shape.duration(j)).sum();
        match self.have {
            Some(h) => used + shape.duration(u32::from(h.position)) - u32::from(h.left),
            None if self.had == 0 => 0,
            None => used + 1,
        }
    }
}

/// The resource states a pathway can reach from [`ResourceState::START`],
/// densely indexed. On the paper's pathway ([`Shape::is_spec`],
/// docs/model.md §2.2) they are the
/// chain's `2K + 1` states in [`ResourceState::index`] order; otherwise
/// every state reachable by [`ResourceState::advance_in`], sorted.
#[derive(Clone, Debug, PartialEq)]
pub struct Space {
    states: Vec<ResourceState>,
    /// `Some(k)` for the paper's chain, whose index is arithmetic.
    chain: Option<u32>,
}

impl Space {
    /// The states of `shape`.
    pub fn of(shape: Shape) -> Space {
        if shape.is_spec() {
            return Space {
                states: ResourceState::all(shape.k).collect(),
                chain: Some(shape.k),
            };
        }
        Space::reachable(shape, &Twins::none())
    }

    /// The canonical states of `shape` under `twins`
    /// ([`Twins::canonical`]): one per class of reachable states, sorted.
    /// [`Space::of`] when there are no twins.
    pub fn of_twins(shape: Shape, twins: &Twins) -> Space {
        if twins.is_empty() {
            return Space::of(shape);
        }
        Space::reachable(shape, twins)
    }

    /// Every state reachable from [`ResourceState::START`] by
    /// [`ResourceState::advance_in`], each taken to its canonical state
    /// under `twins` (itself without twins), sorted.
    fn reachable(shape: Shape, twins: &Twins) -> Space {
        let mut seen = std::collections::BTreeSet::new();
        let mut stack = vec![ResourceState::START];
        seen.insert(ResourceState::START);
        while let Some(s) = stack.pop() {
            let grants = positions(s.eligible(shape)).map(Some);
            for grant in std::iter::once(None).chain(grants) {
                let next = twins.canonical(s.advance_in(shape, grant));
                if seen.insert(next) {
                    stack.push(next);
                }
            }
        }
        Space {
            states: seen.into_iter().collect(),
            chain: None,
        }
    }

    /// An upper bound on the states of a pathway of `k` positions whose
    /// longest use takes `longest` steps: `2^k (1 + k longest)`, or the
    /// chain's `2k + 1` on the paper's pathway (docs/model.md §2.2).
    pub fn bound(k: u32, longest: u32, spec: bool) -> u128 {
        if spec {
            return ResourceState::count(k) as u128;
        }
        (1u128 << k.min(100)) * (1 + u128::from(k) * u128::from(longest.max(1)))
    }

    pub fn len(&self) -> usize {
        self.states.len()
    }

    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// The state of index `i`.
    pub fn state(&self, i: usize) -> ResourceState {
        self.states[i]
    }

    /// Every state, in index order.
    pub fn states(&self) -> &[ResourceState] {
        &self.states
    }

    /// The index of `s`, or `None` when the pathway cannot reach it.
    pub fn index(&self, s: ResourceState) -> Option<usize> {
        match self.chain {
            Some(k) => {
                let i = s.index(k);
                (self.states.get(i) == Some(&s)).then_some(i)
            }
            None => self.states.binary_search(&s).ok(),
        }
    }
}

/// Positions of a pathway that the patient's MDP cannot tell apart
/// (docs/model.md "Twin positions"): two positions are twins when they have
/// the same predecessors and the same successors (so neither precedes the
/// other), the same duration and the same copies, and no position with
/// other copies lies between them in the iterative auction's order of ties
/// (resource id, then position). Exchanging twins maps the pathway onto
/// itself and leaves every number the backward induction computes
/// unchanged, to the bit; so the solver solves one state per class of
/// states that differ only by a permutation of twins
/// ([`Twins::canonical`]), and a policy answers for any state through its
/// class. A chain has no twins.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Twins {
    /// Each class of two or more positions, as a bit set.
    classes: Vec<u64>,
    /// Per position, its class (0: a position without a twin).
    class_of: Vec<u64>,
}

impl Twins {
    /// No twins: every state is its own class.
    pub fn none() -> Twins {
        Twins::default()
    }

    /// The twins of a pathway of `shape` whose position `j` holds resource
    /// `resources[j]` with `copies[j]` copies (empty: one each).
    pub fn of(shape: Shape, resources: &[ResourceId], copies: &[u32]) -> Twins {
        let k = shape.k.min(64) as usize;
        if shape.after.is_empty() || k < 2 || resources.len() < k {
            // The paper's chain: every position has its own predecessor.
            return Twins::none();
        }
        let copies_of = |j: usize| copies.get(j).copied().unwrap_or(1);
        let succ: Vec<u64> = (0..k)
            .map(|j| {
                (0..k)
                    .filter(|&m| shape.before(m as u32) >> j & 1 == 1)
                    .fold(0, |acc, m| acc | 1 << m)
            })
            .collect();
        let mut groups: std::collections::BTreeMap<(u64, u64, u32, u32), Vec<usize>> =
            std::collections::BTreeMap::new();
        for (j, &succ) in succ.iter().enumerate() {
            let key = (
                shape.before(j as u32),
                succ,
                shape.duration(j as u32),
                copies_of(j),
            );
            groups.entry(key).or_default().push(j);
        }
        // The order in which the auction breaks ties between equal regrets.
        let order = |j: usize| (resources[j], j);
        let mut twins = Twins {
            classes: Vec::new(),
            class_of: vec![0; k],
        };
        for mut members in groups.into_values() {
            if members.len() < 2 {
                continue;
            }
            members.sort_by_key(|&j| order(j));
            let c = copies_of(members[0]);
            // Split the group where a position with other copies (another
            // belief of winning) comes between two members in the order.
            let mut runs: Vec<Vec<usize>> = vec![vec![members[0]]];
            for pair in members.windows(2) {
                let between = (0..k).any(|m| {
                    copies_of(m) != c && order(pair[0]) < order(m) && order(m) < order(pair[1])
                });
                if between {
                    runs.push(Vec::new());
                }
                runs.last_mut().expect("a run").push(pair[1]);
            }
            for run in runs.into_iter().filter(|r| r.len() >= 2) {
                let class = run.iter().fold(0u64, |acc, &j| acc | 1 << j);
                for &j in &run {
                    twins.class_of[j] = class;
                }
                twins.classes.push(class);
            }
        }
        if twins.classes.is_empty() {
            return Twins::none();
        }
        twins.classes.sort_unstable();
        twins
    }

    /// The twins of a patient's pathway.
    pub fn of_model(model: &PatientModel) -> Twins {
        Twins::of(model.shape(), &model.pathway, &model.copies)
    }

    /// True when no two positions are twins.
    pub fn is_empty(&self) -> bool {
        self.classes.is_empty()
    }

    /// The classes of twins, each a bit set of two or more positions.
    pub fn classes(&self) -> &[u64] {
        &self.classes
    }

    /// Position `j`'s class (a bit set), or 0 when it has no twin.
    pub fn class_of(&self, j: u32) -> u64 {
        self.class_of.get(j as usize).copied().unwrap_or(0)
    }

    /// The state of `s`'s class that the solver solves: in each class of
    /// twins, the `Had` positions first (lowest positions), then the held
    /// one, then the `Need` ones. Reachable whenever `s` is.
    pub fn canonical(&self, s: ResourceState) -> ResourceState {
        let mut out = s;
        for &class in &self.classes {
            let mut rest = class;
            let mut had = 0;
            for _ in 0..(s.had & class).count_ones() {
                let low = rest & rest.wrapping_neg();
                had |= low;
                rest &= rest - 1;
            }
            out.had = (out.had & !class) | had;
            if let Some(hold) = s.have.filter(|h| class >> h.position & 1 == 1) {
                out.have = Some(Hold {
                    position: rest.trailing_zeros() as u8,
                    left: hold.left,
                });
            }
        }
        out
    }

    /// The positions eligible in `s`, from those of its class's canonical
    /// state `eligible` (whose `Need` twins are eligible together): the
    /// same outside the classes, and in a class with an eligible position
    /// every `Need` one of `s`.
    pub fn eligible_from(&self, s: ResourceState, eligible: u64) -> u64 {
        if self.classes.is_empty() {
            return eligible;
        }
        let started = s.had | s.held();
        let mut out = eligible;
        for &class in &self.classes {
            out &= !class;
            if eligible & class != 0 {
                out |= class & !started;
            }
        }
        out
    }
}

/// Whether a patient in `health` with resources `resources` is discharged:
/// healthy with every pathway position `Had`.
pub fn is_discharge(health: Health, resources: ResourceState, k: u32) -> bool {
    health == Health::Healthy && resources.complete(k)
}

/// A patient's health progression `Omega_H`: one Dirichlet draw
/// `(w1, w2, w3)` per resource category. The transition rows are the
/// paper's literal permutations of it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HealthModel {
    /// `weights[c]` is the draw for category `Category::ALL[c]`.
    pub weights: [[f64; 3]; 4],
}

impl HealthModel {
    /// `P(. | h, category)` over `(Healthy, Sick, Critical)`: from `Sick`
    /// `(w1, w2, w3)`, from `Healthy` `(w1, w3, w2)`, from `Critical`
    /// `(w2, w1, w3)`.
    pub fn row(&self, health: Health, category: Category) -> [f64; 3] {
        let [w1, w2, w3] = self.weights[category.index()];
        match health {
            Health::Sick => [w1, w2, w3],
            Health::Healthy => [w1, w3, w2],
            Health::Critical => [w2, w1, w3],
        }
    }
}

/// A patient's belief `Lambda_R` that a bid wins: `p[h][case]` is the
/// `have` component of its Dirichlet draw for health `h` and case `case`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObtentionModel {
    pub p: [[f64; 2]; 3],
}

impl ObtentionModel {
    pub fn p(&self, health: Health, case: ObtentionCase) -> f64 {
        self.p[health.index()][case.index()]
    }
}

/// Everything private to one patient: what its agent plans with and what the
/// simulator uses as ground truth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatientModel {
    /// Index of the patient's condition profile in the draw.
    pub condition: usize,
    /// The condition's criticality `c_d`.
    pub criticality: f64,
    /// The resources needed, in order. Its length is `K`.
    pub pathway: Vec<ResourceId>,
    pub health: HealthModel,
    pub obtention: ObtentionModel,
    /// Per pathway position, the positions that must be `Had` or `Have`
    /// before it (a bit set). Empty: the paper's chain (docs/model.md
    /// §10.2).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub after: Vec<u64>,
    /// Per pathway position, the steps a use of its resource takes. Empty:
    /// one each.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub durations: Vec<u32>,
    /// Per pathway position, the copies of its resource in the ward. Empty:
    /// one each.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub copies: Vec<u32>,
}

impl PatientModel {
    /// The pathway length `K`.
    pub fn k(&self) -> u32 {
        self.pathway.len() as u32
    }

    /// The structure of the pathway its resource states move through.
    pub fn shape(&self) -> Shape<'_> {
        Shape {
            k: self.k(),
            after: &self.after,
            durations: &self.durations,
        }
    }

    /// True when the pathway is the paper's (docs/model.md §1.3): a chain,
    /// one step per use, one copy of every resource.
    pub fn is_spec(&self) -> bool {
        self.shape().is_spec() && self.copies.iter().all(|&c| c == 1)
    }

    /// The copies in the ward of position `j`'s resource.
    pub fn copies(&self, j: u32) -> u32 {
        self.copies.get(j as usize).copied().unwrap_or(1)
    }

    /// The resource state after one step from `state` with `grant` (the
    /// resource granted this step, if any): a grant of a resource the
    /// patient is not eligible for now is ignored. The one statement of
    /// which grant takes effect: the simulator's patients and the exact
    /// solver both step by it.
    pub fn advance(&self, state: ResourceState, grant: Option<ResourceId>) -> ResourceState {
        let shape = self.shape();
        let position = grant
            .and_then(|r| self.position_of(r))
            .filter(|&j| state.eligible(shape) & (1 << j) != 0);
        state.advance_in(shape, position)
    }

    /// The resource a patient in `state` holds a copy of through this step:
    /// a use with steps left.
    pub fn held(&self, state: ResourceState) -> Option<ResourceId> {
        let hold = state.have.filter(|h| h.left > 0)?;
        self.pathway.get(usize::from(hold.position)).copied()
    }

    /// The position of `resource` on the pathway, if it is on it.
    pub fn position_of(&self, resource: ResourceId) -> Option<u32> {
        self.pathway
            .iter()
            .position(|&r| r == resource)
            .map(|j| j as u32)
    }

    /// The first resource (by position) a patient in `state` can receive,
    /// if any: on a chain, the only one.
    pub fn eligible_resource(&self, state: ResourceState) -> Option<ResourceId> {
        self.eligible_resources(state).next()
    }

    /// Every resource a patient in `state` can receive, by position.
    pub fn eligible_resources(
        &self,
        state: ResourceState,
    ) -> impl Iterator<Item = ResourceId> + '_ {
        let set = if self.shape().is_spec() {
            state.eligible_position(self.k()).map_or(0, |j| 1u64 << j)
        } else {
            state.eligible(self.shape())
        };
        positions(set).map(|j| self.pathway[j as usize])
    }

    /// The true health transition: `h' ~ P(. | h, category(state))`, by
    /// inverse CDF of the uniform `u` in `[0, 1)`.
    pub fn next_health(&self, health: Health, state: ResourceState, u: f64) -> Health {
        sample_row(self.health.row(health, state.category(self.k())), u)
    }
}

/// Inverse CDF over `(Healthy, Sick, Critical)`: the first level whose
/// cumulative probability exceeds `u`. A `u` past the rounding error of the
/// row's sum falls to `Critical`.
pub fn sample_row(row: [f64; 3], u: f64) -> Health {
    if u < row[0] {
        Health::Healthy
    } else if u < row[0] + row[1] {
        Health::Sick
    } else {
        Health::Critical
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resource_state_index_is_a_bijection() {
        for k in 1..6 {
            let all: Vec<_> = ResourceState::all(k).collect();
            assert_eq!(all.len(), ResourceState::count(k));
            for (i, s) in all.iter().enumerate() {
                assert_eq!(s.index(k), i);
            }
        }
    }

    #[test]
    fn categories_and_cases_follow_the_spec() {
        // (k, had, have, category, case)
        let cases = [
            (1, 0, false, Category::AllNeed, Some(ObtentionCase::First)),
            (1, 0, true, Category::AllHadOrHave, None),
            (1, 1, false, Category::AllHad, None),
            (3, 0, false, Category::AllNeed, Some(ObtentionCase::First)),
            (3, 0, true, Category::Partial, Some(ObtentionCase::Next)),
            (3, 1, false, Category::Partial, Some(ObtentionCase::Next)),
            (3, 2, true, Category::AllHadOrHave, None),
            (3, 3, false, Category::AllHad, None),
        ];
        for (k, had, have, category, case) in cases {
            let s = ResourceState::chain(had, have);
            assert_eq!(s.category(k), category, "{s:?} k={k}");
            assert_eq!(s.obtention_case(k), case, "{s:?} k={k}");
        }
    }

    #[test]
    fn advance_moves_have_to_had() {
        let s = ResourceState::chain(1, true);
        assert_eq!(s.advance(false), ResourceState::chain(2, false));
        assert_eq!(s.advance(true), ResourceState::chain(2, true));
        // The general step is the chain's on the paper's pathway
        // (docs/model.md §10.1).
        let chain = Shape::chain(3);
        for s in ResourceState::all(3) {
            let grant = s.eligible_position(3);
            assert_eq!(s.advance_in(chain, None), s.advance(false), "{s:?}");
            if grant.is_some() {
                assert_eq!(s.advance_in(chain, grant), s.advance(true), "{s:?}");
            }
            let set = grant.map_or(0, |j| 1u64 << j);
            assert_eq!(s.eligible(chain), set, "{s:?}");
        }
    }

    #[test]
    fn reachable_states_grow_one_position_per_step() {
        let k = 3;
        let count = |t| {
            ResourceState::all(k)
                .filter(|s| s.reachable_at(t, k))
                .count()
        };
        assert_eq!(count(0), 1);
        assert_eq!(count(1), 2); // (0,0), (0,1)
        assert_eq!(count(2), 4); // + (1,0), (1,1)
        assert_eq!(count(10), ResourceState::count(k));
    }

    #[test]
    fn rows_are_the_papers_permutations() {
        let m = HealthModel {
            weights: [[0.5, 0.3, 0.2]; 4],
        };
        assert_eq!(m.row(Health::Sick, Category::AllHad), [0.5, 0.3, 0.2]);
        assert_eq!(m.row(Health::Healthy, Category::AllHad), [0.5, 0.2, 0.3]);
        assert_eq!(m.row(Health::Critical, Category::AllHad), [0.3, 0.5, 0.2]);
    }

    #[test]
    fn inverse_cdf_picks_levels_by_cumulative_mass() {
        let row = [0.2, 0.5, 0.3];
        assert_eq!(sample_row(row, 0.0), Health::Healthy);
        assert_eq!(sample_row(row, 0.199), Health::Healthy);
        assert_eq!(sample_row(row, 0.2), Health::Sick);
        assert_eq!(sample_row(row, 0.69), Health::Sick);
        assert_eq!(sample_row(row, 0.7), Health::Critical);
        assert_eq!(sample_row(row, 0.999_999), Health::Critical);
    }

    /// A diamond: position 0 first, then 1 and 2 in either order, then 3.
    const DIAMOND: [u64; 4] = [0, 0b1, 0b1, 0b110];

    #[test]
    fn a_partial_order_makes_several_positions_eligible() {
        let shape = Shape {
            k: 4,
            after: &DIAMOND,
            durations: &[],
        };
        let s = ResourceState::START;
        assert_eq!(s.eligible(shape), 0b1);
        // Holding 0: 1 and 2 are eligible at once.
        let s = s.advance_in(shape, Some(0));
        assert_eq!(s.eligible(shape), 0b110);
        assert_eq!(s.category(4), Category::Partial);
        assert_eq!(s.case(), ObtentionCase::Next);
        let s = s.advance_in(shape, Some(2));
        assert_eq!(s.had, 0b1);
        assert_eq!(s.eligible(shape), 0b10, "3 still needs 1");
        let s = s.advance_in(shape, Some(1));
        assert_eq!(s.eligible(shape), 0b1000);
        let s = s.advance_in(shape, Some(3));
        assert_eq!(s.category(4), Category::AllHadOrHave);
        let s = s.advance_in(shape, None);
        assert!(s.complete(4));
        assert_eq!(s.category(4), Category::AllHad);
    }

    #[test]
    fn a_use_of_several_steps_keeps_the_patient_busy() {
        let durations = [3, 1];
        let shape = Shape {
            k: 2,
            after: &[],
            durations: &durations,
        };
        let s = ResourceState::START.advance_in(shape, Some(0));
        assert_eq!(
            s.have,
            Some(Hold {
                position: 0,
                left: 2
            })
        );
        assert!(s.busy());
        assert_eq!(s.eligible(shape), 0, "busy: nothing eligible");
        let s = s.advance_in(shape, None);
        assert!(s.busy());
        let s = s.advance_in(shape, None);
        assert!(!s.busy(), "the last step of the use");
        assert_eq!(s.eligible(shape), 0b10);
        assert_eq!(s.earliest(shape), 3);
        let s = s.advance_in(shape, None);
        assert_eq!(s.had, 0b1);
        assert_eq!(s.earliest(shape), 4);
    }

    #[test]
    fn the_space_is_the_chain_on_specs_pathway_and_reachable_otherwise() {
        for k in 1..6 {
            let space = Space::of(Shape::chain(k));
            assert_eq!(space.len(), ResourceState::count(k));
            for (i, s) in ResourceState::all(k).enumerate() {
                assert_eq!(space.index(s), Some(i));
                assert_eq!(space.state(i), s);
            }
            // The same chain with durations of one written out explicitly is
            // still the paper's (docs/model.md §11.1).
            let ones = vec![1; k as usize];
            let shape = Shape {
                k,
                after: &[],
                durations: &ones,
            };
            assert!(shape.is_spec());
        }
        // A general chain reaches exactly the chain's states.
        let twos = [1u32, 1, 1];
        let general = Space::of(Shape {
            k: 3,
            after: &[0, 0b1, 0b10],
            durations: &twos,
        });
        assert_eq!(general.len(), ResourceState::count(3));
        // Four unordered positions: every subset had, with any position of
        // the rest held: sum over subsets of (1 + K - |had|) = 48 states.
        let free = Space::of(Shape {
            k: 4,
            after: &[0; 4],
            durations: &[],
        });
        assert_eq!(free.len(), 16 + 32);
        for &s in free.states() {
            assert_eq!(
                free.index(s),
                Some(free.states().binary_search(&s).expect("listed"))
            );
        }
        assert!((free.len() as u128) <= Space::bound(4, 1, false));
        let bound_with_durations = Space::of(Shape {
            k: 4,
            after: &[0; 4],
            durations: &[3, 1, 2, 1],
        });
        assert!((bound_with_durations.len() as u128) <= Space::bound(4, 3, false));
        assert_eq!(free.index(ResourceState::chain(9, false)), None);
    }

    /// Table-driven: which positions are twins, and why the others are not.
    #[test]
    fn twins_are_positions_the_mdp_cannot_tell_apart() {
        let none: &[u64] = &[];
        // (after, durations, resources, copies, the classes)
        type Case<'a> = (&'a [u64], &'a [u32], &'a [ResourceId], &'a [u32], &'a [u64]);
        let cases: Vec<Case> = vec![
            // The paper's chain, and a chain written as an order: no twins
            // (docs/model.md §10.5).
            (&[], &[], &[0, 1, 2], &[], none),
            (&[0, 0b1, 0b10], &[], &[0, 1, 2], &[], none),
            // The empty order: all of them.
            (&[0; 4], &[], &[3, 1, 0, 2], &[], &[0b1111]),
            // A diamond: the two middle positions.
            (&[0, 0b1, 0b1, 0b110], &[], &[0, 1, 2, 3], &[], &[0b0110]),
            // Other durations or other copies tell positions apart.
            (
                &[0; 4],
                &[1, 2, 1, 2],
                &[0, 1, 2, 3],
                &[],
                &[0b0101, 0b1010],
            ),
            (&[0; 3], &[], &[0, 1, 2], &[1, 1, 2], &[0b011]),
            // A position with other copies between two in the order of
            // ties (resource id) splits them: 0 and 2 are not twins, 3 and
            // 4 are.
            (&[0; 5], &[], &[0, 1, 2, 3, 4], &[1, 2, 1, 1, 1], &[0b11100]),
            (&[0; 5], &[], &[0, 4, 1, 2, 3], &[1, 2, 1, 1, 1], &[0b11101]),
            // A repeated resource ties by position.
            (&[0; 3], &[], &[5, 0, 5], &[1, 2, 1], &[0b101]),
        ];
        for (after, durations, resources, copies, classes) in cases {
            let shape = Shape {
                k: resources.len() as u32,
                after,
                durations,
            };
            let twins = Twins::of(shape, resources, copies);
            assert_eq!(
                twins.classes(),
                classes,
                "{after:?} {durations:?} {resources:?} {copies:?}"
            );
        }
    }

    /// The canonical state puts a class's `Had` positions first, then the
    /// held one, then the `Need` ones; the canonical states are one per
    /// class of reachable states, and every reachable state's canonical
    /// state is among them, with the same eligible twins.
    #[test]
    fn canonical_states_are_one_per_class() {
        let after = [0u64; 4];
        let durations = [2, 2, 2, 1];
        let shape = Shape {
            k: 4,
            after: &after,
            durations: &durations,
        };
        let twins = Twins::of(shape, &[0, 1, 2, 3], &[]);
        assert_eq!(twins.classes(), &[0b0111]);
        let s = ResourceState {
            had: 0b1100,
            have: Some(Hold {
                position: 1,
                left: 1,
            }),
        };
        let c = twins.canonical(s);
        assert_eq!(
            c,
            ResourceState {
                had: 0b1001,
                have: Some(Hold {
                    position: 1,
                    left: 1
                }),
            }
        );
        let all = Space::of(shape);
        let solved = Space::of_twins(shape, &twins);
        let classes: std::collections::BTreeSet<_> =
            all.states().iter().map(|&s| twins.canonical(s)).collect();
        assert_eq!(solved.states(), classes.into_iter().collect::<Vec<_>>());
        for &s in all.states() {
            let c = twins.canonical(s);
            assert_eq!(twins.canonical(c), c);
            assert_eq!(
                twins.eligible_from(s, c.eligible(shape)),
                s.eligible(shape),
                "{s:?}"
            );
        }
        // The empty order of ten positions of one step: 6144 states, 21
        // classes (0 to 10 had, with or without one held).
        let after = [0u64; 10];
        let shape = Shape {
            k: 10,
            after: &after,
            durations: &[],
        };
        let twins = Twins::of(shape, &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9], &[]);
        assert_eq!(Space::of(shape).len(), 6144);
        assert_eq!(Space::of_twins(shape, &twins).len(), 21);
    }
}
