//! A patient's private model and its true dynamics (SPEC sections 2 and 3).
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

/// A patient's progress along a linear pathway of `K` resources: the first
/// `had` positions are `Had`, position `had` is `Have` when `have`, the rest
/// are `Need`. These are exactly the `2K + 1` reachable resource states.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ResourceState {
    pub had: u32,
    pub have: bool,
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
    pub const START: ResourceState = ResourceState {
        had: 0,
        have: false,
    };

    /// The number of resource states of a pathway of length `k`: `2k + 1`.
    pub fn count(k: u32) -> usize {
        2 * k as usize + 1
    }

    /// A dense index in `0..count(k)`: `had` for `have = false`, `k + 1 + had`
    /// for `have = true`.
    pub fn index(self, k: u32) -> usize {
        if self.have {
            (k + 1 + self.had) as usize
        } else {
            self.had as usize
        }
    }

    /// The inverse of [`ResourceState::index`].
    pub fn from_index(index: usize, k: u32) -> ResourceState {
        let k = k as usize;
        if index <= k {
            ResourceState {
                had: index as u32,
                have: false,
            }
        } else {
            ResourceState {
                had: (index - k - 1) as u32,
                have: true,
            }
        }
    }

    /// Every resource state of a pathway of length `k`, in index order.
    pub fn all(k: u32) -> impl Iterator<Item = ResourceState> {
        (0..ResourceState::count(k)).map(move |i| ResourceState::from_index(i, k))
    }

    /// The pathway position that can be allocated next, if any.
    pub fn eligible_position(self, k: u32) -> Option<u32> {
        let pos = self.had + u32::from(self.have);
        (pos < k).then_some(pos)
    }

    /// The category the health model reads, of this state.
    pub fn category(self, k: u32) -> Category {
        if self.had == k {
            Category::AllHad
        } else if self.have && self.had + 1 == k {
            Category::AllHadOrHave
        } else if self.had == 0 && !self.have {
            Category::AllNeed
        } else {
            Category::Partial
        }
    }

    /// The obtention case of the eligible resource, if there is one.
    pub fn obtention_case(self, k: u32) -> Option<ObtentionCase> {
        self.eligible_position(k).map(|pos| {
            if pos == 0 {
                ObtentionCase::First
            } else {
                ObtentionCase::Next
            }
        })
    }

    /// The state after one step: a held resource becomes `Had` and an
    /// allocated one becomes `Have`. `allocated` must only be true when a
    /// resource is eligible.
    pub fn advance(self, allocated: bool) -> ResourceState {
        ResourceState {
            had: self.had + u32::from(self.have),
            have: allocated,
        }
    }

    /// True when every position is `Had`: with `Healthy`, the discharge state.
    pub fn complete(self, k: u32) -> bool {
        self.had == k && !self.have
    }

    /// Whether the state can occur at time `t` (everyone starts at
    /// [`ResourceState::START`] at `t = 0`, and at most one resource is
    /// allocated per step): `(0, 0)` always, otherwise `had + 1 <= t`.
    pub fn reachable_at(self, t: u32, k: u32) -> bool {
        if self.had > k || (self.have && self.had >= k) {
            return false;
        }
        (self.had == 0 && !self.have) || self.had < t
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
}

impl PatientModel {
    /// The pathway length `K`.
    pub fn k(&self) -> u32 {
        self.pathway.len() as u32
    }

    /// The resource a patient in `state` can receive, if any.
    pub fn eligible_resource(&self, state: ResourceState) -> Option<ResourceId> {
        state
            .eligible_position(self.k())
            .map(|pos| self.pathway[pos as usize])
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
            let s = ResourceState { had, have };
            assert_eq!(s.category(k), category, "{s:?} k={k}");
            assert_eq!(s.obtention_case(k), case, "{s:?} k={k}");
        }
    }

    #[test]
    fn advance_moves_have_to_had() {
        let s = ResourceState { had: 1, have: true };
        assert_eq!(
            s.advance(false),
            ResourceState {
                had: 2,
                have: false
            }
        );
        assert_eq!(s.advance(true), ResourceState { had: 2, have: true });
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
}
