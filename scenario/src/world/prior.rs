//! The paper's priors (docs/model.md §3): condition profiles and each
//! patient's private model, drawn from a caller's generator.
//!
//! The order of draws is part of the reproducibility contract:
//!
//! - conditions, for `d = 0..D` in order: `c_d ~ Uniform[1, 2]`, then the
//!   pathway as the first `K` entries of a partial Fisher-Yates shuffle of
//!   `0..M`;
//! - a patient: its condition `~ Uniform{0..D}`, then the four health vectors
//!   in [`Category::ALL`] order, then the six obtention draws for `h` in
//!   [`Health::ALL`] order, `First` before `Next`.
//!
//! A scenario that names its conditions (docs/model.md "Named conditions")
//! draws one criticality per condition with [`draw_criticality`] and no
//! pathway, and, when its conditions carry shares, a patient's condition by
//! share from one uniform in `[0, 1)` ([`draw_patient`]); the rest is the
//! same.

use agent::model::{Category, HealthModel, ObtentionModel, PatientModel};
use protocol::{Health, ResourceId};
use rand::seq::SliceRandom;
use rand::Rng;
use rand_distr::{Dirichlet, Distribution};
use serde::{Deserialize, Serialize};

/// A condition (disease): its criticality and its pathway.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConditionProfile {
    /// `c_d ~ Uniform[1, 2]`; 2 is the most critical.
    pub criticality: f64,
    /// `K` distinct resources in the order they must be received (on a
    /// partial order, a linear extension of it).
    pub pathway: Vec<ResourceId>,
    /// Per position, the positions that must precede it (a bit set), on a
    /// partial-order pathway ([`draw_precedence`]). Empty: the paper's
    /// chain (docs/model.md §10.2).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub after: Vec<u64>,
    /// The weight of this condition in a patient's draw, when the scenario
    /// gives one (every condition of a draw has one or none has). `None`:
    /// the paper's uniform `phi_d = 1/D` (docs/model.md §3.2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub share: Option<f64>,
}

/// Why a prior could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PriorError {
    #[error("pathway length {k} is larger than the number of resources {m}")]
    PathwayTooLong { k: u32, m: u32 },
    #[error("there must be at least one {what}, got 0")]
    Zero { what: &'static str },
    #[error("Dirichlet parameters {alpha:?} are not valid")]
    Dirichlet { alpha: [f64; 3] },
    /// A sweep point whose sizes are not those of the scenario's named
    /// conditions (`[[ward.condition]]`), which fix them.
    #[error("resources = {resources} and conditions = {conditions}, but the named conditions fix them to {names} and {named}")]
    NamedSizes {
        resources: u32,
        conditions: u32,
        names: u32,
        named: u32,
    },
}

/// Draws the `D` condition profiles of a population.
pub fn draw_conditions<R: Rng>(
    rng: &mut R,
    n_conditions: u32,
    n_resources: u32,
    pathway_length: u32,
) -> Result<Vec<ConditionProfile>, PriorError> {
    if n_conditions == 0 {
        return Err(PriorError::Zero { what: "condition" });
    }
    if pathway_length == 0 {
        return Err(PriorError::Zero {
            what: "resource on a pathway",
        });
    }
    if pathway_length > n_resources {
        return Err(PriorError::PathwayTooLong {
            k: pathway_length,
            m: n_resources,
        });
    }
    let mut ids: Vec<ResourceId> = Vec::with_capacity(n_resources as usize);
    (0..n_conditions)
        .map(|_| {
            let criticality = draw_criticality(rng);
            ids.clear();
            ids.extend(0..n_resources);
            let (chosen, _) = ids.partial_shuffle(rng, pathway_length as usize);
            Ok(ConditionProfile {
                criticality,
                pathway: chosen.to_vec(),
                after: Vec::new(),
                share: None,
            })
        })
        .collect()
}

/// A condition's criticality `c_d ~ Uniform[1, 2]`, both ends included.
pub fn draw_criticality<R: Rng>(rng: &mut R) -> f64 {
    rng.random_range(1.0..=2.0)
}

/// A patient's condition: `Uniform{0..D}` (docs/model.md §3.2), or, when
/// the conditions (docs/model.md §10.3)
/// carry shares, the first `d` whose cumulative share exceeds `u S`, with
/// `u` one uniform in `[0, 1)` and `S` the sum of the shares (a condition
/// without a share among ones with has weight 0).
fn draw_condition<R: Rng>(rng: &mut R, conditions: &[ConditionProfile]) -> usize {
    if conditions.iter().all(|c| c.share.is_none()) {
        return rng.random_range(0..conditions.len());
    }
    let shares = conditions.iter().map(|c| c.share.unwrap_or(0.0).max(0.0));
    let total: f64 = shares.clone().sum();
    let u: f64 = rng.random();
    let mut cumulative = 0.0;
    let mut last = 0;
    for (d, share) in shares.enumerate() {
        if share > 0.0 {
            cumulative += share;
            last = d;
            if u * total < cumulative {
                return d;
            }
        }
    }
    // Only rounding can get here: the last condition with a share.
    last
}

/// The precedence of a pathway of `k` positions as a partial order
/// (docs/model.md "Pathways as partial orders"): for each pair `i < j`, in
/// the order `(0, 1), (0, 2), .., (1, 2), ..`, position `i` must precede `j`
/// when one uniform from `rng` is below `q`. Returns `after[j]`, the bit set
/// of `j`'s predecessors. With `q >= 1` it is the paper's chain and draws
/// nothing (an empty list).
pub fn draw_precedence<R: Rng>(rng: &mut R, k: u32, q: f64) -> Vec<u64> {
    if q >= 1.0 {
        return Vec::new();
    }
    let mut after = vec![0u64; k as usize];
    for i in 0..k {
        for j in i + 1..k {
            let u: f64 = rng.random();
            if u < q {
                after[j as usize] |= 1 << i;
            }
        }
    }
    after
}

/// `alpha_H` for a category and criticality `c` (docs/model.md §3.3).
pub fn health_alpha(category: Category, c: f64) -> [f64; 3] {
    match category {
        Category::AllHad => [12.0, 4.0 * c, 2.0 * c],
        Category::AllHadOrHave => [12.0, 4.0 * c, 4.0 * c],
        Category::AllNeed => [4.0, 4.0 * c, 10.0 * c],
        Category::Partial => [4.0, 10.0 * c, 10.0 * c],
    }
}

/// `nu'(h) = 1, 5, 10`.
pub fn obtention_weight(health: Health) -> f64 {
    match health {
        Health::Healthy => 1.0,
        Health::Sick => 5.0,
        Health::Critical => 10.0,
    }
}

/// `alpha_R` over `(have, had, need)` for the `First` case (index 0) and the
/// `Next` case (index 1), with `n` patients in the system.
pub fn obtention_alpha(health: Health, first: bool, n_patients: u32) -> [f64; 3] {
    let nu = obtention_weight(health);
    let n = f64::from(n_patients);
    if first {
        [nu, nu, n]
    } else {
        [10.0 * nu, nu, n]
    }
}

fn dirichlet<R: Rng>(rng: &mut R, alpha: [f64; 3]) -> Result<[f64; 3], PriorError> {
    let dist = Dirichlet::new(alpha).map_err(|_| PriorError::Dirichlet { alpha })?;
    Ok(dist.sample(rng))
}

/// Draws one patient: its condition (uniform over `conditions`, or by their
/// shares) and its private health and obtention models.
pub fn draw_patient<R: Rng>(
    rng: &mut R,
    conditions: &[ConditionProfile],
    n_patients: u32,
) -> Result<PatientModel, PriorError> {
    if conditions.is_empty() {
        return Err(PriorError::Zero { what: "condition" });
    }
    if n_patients == 0 {
        return Err(PriorError::Zero { what: "patient" });
    }
    let condition = draw_condition(rng, conditions);
    let profile = &conditions[condition];
    let c = profile.criticality;
    let mut weights = [[0.0; 3]; 4];
    for category in Category::ALL {
        weights[category.index()] = dirichlet(rng, health_alpha(category, c))?;
    }
    let mut p = [[0.0; 2]; 3];
    for health in Health::ALL {
        for (case, first) in [(0, true), (1, false)] {
            p[health.index()][case] =
                dirichlet(rng, obtention_alpha(health, first, n_patients))?[0];
        }
    }
    Ok(PatientModel {
        condition,
        criticality: c,
        pathway: profile.pathway.clone(),
        health: HealthModel { weights },
        obtention: ObtentionModel { p },
        after: profile.after.clone(),
        durations: Vec::new(),
        copies: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn pathways_are_distinct_resources_in_range() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for (m, k) in [(4, 4), (10, 3), (20, 20), (5, 1)] {
            let conditions = draw_conditions(&mut rng, 6, m, k).expect("valid");
            for c in &conditions {
                assert_eq!(c.pathway.len(), k as usize);
                assert!(c.pathway.iter().all(|&r| r < m));
                let mut sorted = c.pathway.clone();
                sorted.sort_unstable();
                sorted.dedup();
                assert_eq!(sorted.len(), k as usize);
                assert!((1.0..=2.0).contains(&c.criticality));
            }
        }
    }

    #[test]
    fn precedence_is_a_partial_order_of_the_drawn_order() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        assert!(
            draw_precedence(&mut rng, 5, 1.0).is_empty(),
            "the paper's chain"
        );
        let none = draw_precedence(&mut rng, 5, 0.0);
        assert_eq!(none, vec![0; 5], "no order at all");
        let mut some = 0;
        for _ in 0..50 {
            let after = draw_precedence(&mut rng, 6, 0.5);
            for (j, &mask) in after.iter().enumerate() {
                // Only earlier positions precede: no cycle.
                assert_eq!(mask >> j, 0, "{after:?}");
                some += mask.count_ones();
            }
        }
        // 15 pairs per pathway, half of them on average.
        assert!((300..450).contains(&some), "{some}");
    }

    #[test]
    fn bad_sizes_are_refused() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert_eq!(
            draw_conditions(&mut rng, 2, 3, 4),
            Err(PriorError::PathwayTooLong { k: 4, m: 3 })
        );
        assert!(draw_conditions(&mut rng, 0, 3, 2).is_err());
        assert!(draw_conditions(&mut rng, 2, 3, 0).is_err());
    }

    #[test]
    fn drawn_models_are_distributions() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let conditions = draw_conditions(&mut rng, 4, 4, 4).expect("valid");
        for _ in 0..50 {
            let m = draw_patient(&mut rng, &conditions, 10).expect("valid");
            assert_eq!(m.pathway, conditions[m.condition].pathway);
            for w in m.health.weights {
                assert!(w.iter().all(|&x| (0.0..=1.0).contains(&x)));
                assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            }
            for row in m.obtention.p {
                assert!(row.iter().all(|&x| (0.0..=1.0).contains(&x)));
            }
        }
    }

    #[test]
    fn the_next_case_is_believed_likelier_than_the_first() {
        // alpha_R puts 10x the mass on `have` in the Next case; over many
        // draws the mean belief must reflect it.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let conditions = draw_conditions(&mut rng, 4, 4, 4).expect("valid");
        let (mut first, mut next) = (0.0, 0.0);
        for _ in 0..2000 {
            let m = draw_patient(&mut rng, &conditions, 4).expect("valid");
            first += m
                .obtention
                .p(Health::Sick, agent::model::ObtentionCase::First);
            next += m
                .obtention
                .p(Health::Sick, agent::model::ObtentionCase::Next);
        }
        // Means: First 5/14 = 0.357, Next 50/59 = 0.847.
        assert!((first / 2000.0 - 5.0 / 14.0).abs() < 0.02, "{first}");
        assert!((next / 2000.0 - 50.0 / 59.0).abs() < 0.02, "{next}");
    }
}
