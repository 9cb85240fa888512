//! The patient's belief that a bid wins, and how it is formed
//! (docs/model.md, "Obtention beliefs").
//!
//! - `paper`: docs/model.md §3.4's `p(h, case)`, drawn once from the prior and
//!   fixed for the run (the default, the paper's model bit for bit).
//! - `calibrated`: the same table, replaced before the run by the fixed
//!   point of the experimenter's calibration (`scenario::sim::calibrate`); fixed
//!   during the run, so a patient plans with it exactly as with `paper`.
//! - `learned`: learned during the run from the public market statistics
//!   (`protocol::market`): for a state whose eligible resource is `r`, a
//!   Beta posterior whose prior is the paper's `p(h, case)` with the weight
//!   of [`PRIOR_WEIGHT`] bids, updated by the run's bids `B_r` and grants
//!   `G_r` on `r` so far, quantised to [`QUANTUM`]:
//!   `p(h, s) = round((w p0(h, case) + G_r) / (w + B_r) / q) q`, and `p0`
//!   itself while `B_r = 0`. The patient solves its MDP again whenever the
//!   quantised table changes (`crate::learner::Learner`), so its policy at step `t` is a
//!   function of the totals through step `t - 1` alone: the same in
//!   process, across processes and after a restart.
//! - `priced`: no belief of winning at all: the patient plans as if it
//!   obtained every resource at the prices the run's tâtonnement found
//!   (`crate::priced`), solved again from the current states every few
//!   steps.

use crate::model::{PatientModel, ResourceState, Space};
use protocol::market::MarketTotals;
use protocol::Health;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The weight, in bids, of the paper's prior in the learned posterior.
pub const PRIOR_WEIGHT: f64 = 10.0;

/// The learned belief's grid: `1/64`.
pub const QUANTUM: f64 = 1.0 / 64.0;

/// How a patient forms its obtention belief.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum BeliefMode {
    #[default]
    Paper,
    Learned,
    Calibrated,
    /// The patient plans at the prices the tâtonnement published
    /// (`crate::priced`, docs/model.md "Priced beliefs"): every resource
    /// obtained at its price, its regret read off the priced values.
    Priced,
}

impl BeliefMode {
    pub const ALL: [BeliefMode; 4] = [
        BeliefMode::Paper,
        BeliefMode::Learned,
        BeliefMode::Calibrated,
        BeliefMode::Priced,
    ];

    pub fn name(self) -> &'static str {
        match self {
            BeliefMode::Paper => "paper",
            BeliefMode::Learned => "learned",
            BeliefMode::Calibrated => "calibrated",
            BeliefMode::Priced => "priced",
        }
    }

    /// Whether the belief is fixed for the run, so that the policy is a
    /// function of the joint state and the step (exact evaluation applies).
    pub fn stationary(self) -> bool {
        matches!(self, BeliefMode::Paper | BeliefMode::Calibrated)
    }
}

impl fmt::Display for BeliefMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for BeliefMode {
    type Err = String;
    fn from_str(s: &str) -> Result<BeliefMode, String> {
        BeliefMode::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                format!("unknown belief mode \"{s}\" (known: paper, learned, calibrated, priced)")
            })
    }
}

/// A belief table: `p[s][h]`, the probability a bid wins in resource state
/// `s` (in [`ResourceState::index`] order) at health `h`; 0 where nothing
/// is eligible. When `by_step` is not empty, `by_step[t][s][h]` is the
/// belief at step `t` instead (a time-dependent belief, as the calibration
/// makes it).
#[derive(Clone, Debug, PartialEq)]
pub struct ObtentionTable {
    pub p: Vec<[f64; 3]>,
    pub by_step: Vec<Vec<[f64; 3]>>,
}

impl ObtentionTable {
    /// The model's own table (docs/model.md §3.4: by health and case).
    /// On a pathway beyond the paper's chain, the table is over its [`Space`], each
    /// state's belief for one copy by its case (the solver applies the
    /// copies).
    pub fn of_model(model: &PatientModel) -> ObtentionTable {
        let shape = model.shape();
        let space = Space::of(shape);
        ObtentionTable {
            p: space
                .states()
                .iter()
                .map(|&s| {
                    let eligible = s.eligible(shape) != 0;
                    Health::ALL.map(|h| {
                        if eligible {
                            model.obtention.p(h, s.case())
                        } else {
                            0.0
                        }
                    })
                })
                .collect(),
            by_step: Vec::new(),
        }
    }

    /// The learned table given the run's market totals (module docs).
    pub fn learned(model: &PatientModel, totals: &MarketTotals) -> ObtentionTable {
        let k = model.k();
        ObtentionTable {
            p: ResourceState::all(k)
                .map(|s| {
                    let Some(case) = s.obtention_case(k) else {
                        return [0.0; 3];
                    };
                    let resource = model
                        .eligible_resource(s)
                        .map_or(usize::MAX, |r| r as usize);
                    let bids = totals.bids.get(resource).copied().unwrap_or(0);
                    let grants = totals.grants.get(resource).copied().unwrap_or(0);
                    Health::ALL.map(|h| {
                        let p0 = model.obtention.p(h, case);
                        if bids == 0 {
                            return p0;
                        }
                        let post =
                            (PRIOR_WEIGHT * p0 + grants as f64) / (PRIOR_WEIGHT + bids as f64);
                        ((post / QUANTUM).round() * QUANTUM).clamp(0.0, 1.0)
                    })
                })
                .collect(),
            by_step: Vec::new(),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::model::{HealthModel, ObtentionModel};

    /// A two-position patient the belief and learner tests share.
    pub(crate) fn model() -> PatientModel {
        PatientModel {
            condition: 0,
            criticality: 1.5,
            pathway: vec![2, 0],
            health: HealthModel {
                weights: [
                    [0.6, 0.3, 0.1],
                    [0.5, 0.3, 0.2],
                    [0.2, 0.3, 0.5],
                    [0.3, 0.3, 0.4],
                ],
            },
            obtention: ObtentionModel {
                p: [[0.2, 0.7], [0.3, 0.8], [0.4, 0.9]],
            },
            after: Vec::new(),
            durations: Vec::new(),
            copies: Vec::new(),
        }
    }

    #[test]
    fn learned_beliefs_follow_the_posterior_on_the_grid() {
        let m = model();
        // Resource 2 is position 0 (case First), resource 0 position 1.
        let mut totals = MarketTotals::new(3);
        assert_eq!(
            ObtentionTable::learned(&m, &totals),
            ObtentionTable::of_model(&m)
        );
        totals.bids = vec![30, 0, 10];
        totals.grants = vec![3, 0, 10];
        let t = ObtentionTable::learned(&m, &totals);
        let start = ResourceState::START.index(2);
        // (10 * 0.3 + 10) / 20 = 0.65 -> 42/64 = 0.65625 for Sick, First.
        assert_eq!(t.p[start][Health::Sick.index()], 42.0 / 64.0);
        // Position 1 (resource 0): (10 * 0.9 + 3) / 40 = 0.3 -> 19/64.
        let next = ResourceState::chain(1, false).index(2);
        assert_eq!(t.p[next][Health::Critical.index()], 19.0 / 64.0);
        // Holding position 0, position 1 is eligible: the same belief.
        let holding = ResourceState::chain(0, true).index(2);
        assert_eq!(t.p[holding], t.p[next]);
        // Nothing eligible once every position is had.
        let done = ResourceState::chain(2, false).index(2);
        assert_eq!(t.p[done], [0.0; 3]);
    }

    #[test]
    fn modes_parse_by_name() {
        for m in BeliefMode::ALL {
            assert_eq!(m.name().parse::<BeliefMode>(), Ok(m));
        }
        assert!("lerned"
            .parse::<BeliefMode>()
            .expect_err("unknown mode")
            .contains("lerned"));
    }
}
