//! The full multiagent MDP (SPEC section 6) as a generative model: the joint
//! state is every patient's [`Patient`] state, a joint action is any feasible
//! allocation (including giving nothing), the transition is the product of
//! the patients' true dynamics (`Patient::step`, the simulator's own code) and
//! the reward is their sum.

use agent::{Patient, PatientModel};
use protocol::{Grant, PatientId, ResourceId};
use rand::Rng;

/// The feasible joint actions of one joint state, enumerated lazily.
///
/// With a linear pathway each active patient has at most one eligible
/// resource, so a feasible allocation is, independently for each resource,
/// either nobody or one of the patients for whom it is eligible. Action
/// `index` is the mixed-radix number whose digit for the `j`-th contested
/// resource is `0` (nobody) or `1 + i` (its `i`-th candidate); there are
/// `prod (1 + candidates)` of them, far too many to list at `N = 30`, so none
/// is built until asked for.
#[derive(Clone, Debug, Default)]
pub struct ActionSpace {
    /// Each resource with at least one candidate, and its candidates in
    /// arrival order.
    contested: Vec<(ResourceId, Vec<PatientId>)>,
    count: u128,
}

impl ActionSpace {
    pub fn new(patients: &[Patient], models: &[PatientModel], n_resources: usize) -> ActionSpace {
        let mut by_resource: Vec<Vec<PatientId>> = vec![Vec::new(); n_resources];
        for (p, model) in patients.iter().zip(models) {
            if let Some(r) = p.eligible(model) {
                by_resource[r as usize].push(p.id);
            }
        }
        let contested: Vec<_> = by_resource
            .into_iter()
            .enumerate()
            .filter(|(_, c)| !c.is_empty())
            .map(|(r, c)| (r as ResourceId, c))
            .collect();
        let count = contested
            .iter()
            .fold(1u128, |acc, (_, c)| acc.saturating_mul(1 + c.len() as u128));
        ActionSpace { contested, count }
    }

    /// The number of feasible joint actions (saturating at `u128::MAX`).
    pub fn count(&self) -> u128 {
        self.count
    }

    /// Action `index` (below [`ActionSpace::count`]) as grants, in resource
    /// order.
    pub fn decode(&self, mut index: u128, out: &mut Vec<Grant>) {
        out.clear();
        for (resource, candidates) in &self.contested {
            let radix = 1 + candidates.len() as u128;
            let digit = (index % radix) as usize;
            index /= radix;
            if digit > 0 {
                out.push(Grant {
                    patient: candidates[digit - 1],
                    resource: *resource,
                });
            }
        }
    }

    /// A uniformly random feasible action: each contested resource's digit
    /// uniform and independent, which is uniform over all actions.
    pub fn sample<R: Rng>(&self, rng: &mut R, out: &mut Vec<Grant>) {
        out.clear();
        for (resource, candidates) in &self.contested {
            let digit = rng.random_range(0..=candidates.len());
            if digit > 0 {
                out.push(Grant {
                    patient: candidates[digit - 1],
                    resource: *resource,
                });
            }
        }
    }
}

/// One step of the joint true dynamics: `grants` applied, each patient's
/// health moved by the uniform `uniform(i)`. Returns the summed reward.
pub fn joint_step(
    patients: &mut [Patient],
    models: &[PatientModel],
    grants: &[Grant],
    mut uniform: impl FnMut(usize) -> f64,
) -> f64 {
    let mut reward = 0.0;
    for (i, (p, model)) in patients.iter_mut().zip(models).enumerate() {
        let u = uniform(i);
        let granted = grants.iter().any(|g| g.patient == p.id);
        reward += p.step(model, granted, u).reward;
    }
    reward
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Population;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn population(n: u32) -> Population {
        let point = crate::SweepPoint::new(n, 4, 2, 4, 10);
        Population::draw(1, point, 0).expect("valid")
    }

    #[test]
    fn every_index_decodes_to_a_distinct_feasible_action() {
        let pop = population(6);
        let patients: Vec<_> = (0..6).map(Patient::admit).collect();
        let space = ActionSpace::new(&patients, &pop.patients, 4);
        let mut seen = std::collections::HashSet::new();
        let mut grants = Vec::new();
        for index in 0..space.count() {
            space.decode(index, &mut grants);
            let mut rs: Vec<_> = grants.iter().map(|g| g.resource).collect();
            rs.dedup();
            assert_eq!(rs.len(), grants.len());
            for g in &grants {
                assert_eq!(
                    patients[g.patient as usize].eligible(&pop.patients[g.patient as usize]),
                    Some(g.resource)
                );
            }
            assert!(seen.insert(grants.clone()));
        }
        // Sampling only ever yields actions of the space.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            space.sample(&mut rng, &mut grants);
            assert!(seen.contains(&grants));
        }
    }

    #[test]
    fn the_empty_action_is_index_zero() {
        let pop = population(3);
        let patients: Vec<_> = (0..3).map(Patient::admit).collect();
        let space = ActionSpace::new(&patients, &pop.patients, 4);
        let mut grants = vec![Grant {
            patient: 9,
            resource: 9,
        }];
        space.decode(0, &mut grants);
        assert!(grants.is_empty());
    }
}
