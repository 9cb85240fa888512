//! The full multiagent MDP (docs/model.md §6) as a generative model: the joint
//! state is every patient's [`Patient`] state, a joint action is any feasible
//! allocation (including giving nothing), the transition is the product of
//! the patients' true dynamics (`Patient::step_in`, the simulator's own code)
//! and the reward is their sum.
//!
//! In a ward beyond the paper's (docs/model.md "The full MMDP, UCT and the
//! exact optimum") the same holds with: resource `r` granted at most its free copies
//! `f_r(t)` times at step `t`, a busy patient granted nothing, a patient with
//! several eligible resources granted at most one of them, and only the
//! patients taking part at `t` (arrived, within their own horizon, not
//! discharged) granted anything or moved. Each patient's health moves by its
//! own time `t - a_i`; the run lasts `max a_i + tau` steps.

use crate::world::population::Population;
use crate::world::step;
use agent::{Patient, PatientModel};
use protocol::{Grant, PatientId, ResourceId};
use rand::Rng;
use std::borrow::Cow;
use std::collections::HashMap;

/// What the joint dynamics read besides the patients' own states: their
/// models, the ward's copies, each patient's own horizon and the run's
/// length.
#[derive(Clone, Debug)]
pub struct Mmdp<'a> {
    pub models: &'a [PatientModel],
    /// Per resource: its copies.
    pub copies: Cow<'a, [u32]>,
    /// Each patient's own horizon `tau`, from its arrival.
    pub horizon: u32,
    /// The run's steps: the last arrival plus `tau`.
    pub steps: u32,
}

impl<'a> Mmdp<'a> {
    /// The paper's ward (docs/model.md §1.3): one copy of each of
    /// `n_resources` resources, everybody from step 0 for `horizon` steps.
    pub fn spec(models: &'a [PatientModel], n_resources: usize, horizon: u32) -> Mmdp<'a> {
        Mmdp {
            models,
            copies: Cow::Owned(vec![1; n_resources]),
            horizon,
            steps: horizon,
        }
    }

    /// A population's ward.
    pub fn of(population: &'a Population) -> Mmdp<'a> {
        Mmdp {
            models: &population.patients,
            copies: Cow::Borrowed(&population.copies),
            horizon: population.horizon(),
            steps: population.run_steps(),
        }
    }

    pub fn n_resources(&self) -> usize {
        self.copies.len()
    }

    /// True when this is the paper's ward (docs/model.md §1.3) for
    /// `patients`: one copy of every
    /// resource, chains of one-step uses, everybody at step 0.
    pub fn is_spec(&self, patients: &[Patient]) -> bool {
        self.steps == self.horizon
            && self.copies.iter().all(|&c| c == 1)
            && self.models.iter().all(PatientModel::is_spec)
            && patients.iter().all(|p| p.arrival == 0)
    }

    /// Whether patient `p` draws a health uniform at step `t`: from its
    /// arrival to the end of its own horizon, whether or not it is still
    /// active (the simulator's rule).
    pub fn steps_at(&self, p: &Patient, t: u32) -> bool {
        p.is_due(t, self.horizon)
    }

    /// Whether every patient is discharged or has left by step `t`, or the
    /// run is over: nothing can change any more.
    pub fn finished(&self, patients: &[Patient], t: u32) -> bool {
        t >= self.steps
            || patients
                .iter()
                .all(|p| p.discharged || p.has_ended(t, self.horizon))
    }

    /// The free copies of every resource at step `t`
    /// ([`step::free_copies`] over this MMDP's ward).
    pub fn free(&self, patients: &[Patient], t: u32, free: &mut Vec<u32>) {
        step::free_copies(&self.copies, self.models, self.horizon, patients, t, free);
    }

    /// The feasible joint actions at step `t`.
    pub fn actions(&self, patients: &[Patient], t: u32) -> ActionSpace {
        let mut free = Vec::new();
        self.free(patients, t, &mut free);
        ActionSpace::build(patients, self.models, &free, |p| p.present(t, self.horizon))
    }

    /// One step of the joint true dynamics at step `t`: `grants` applied,
    /// each patient that draws a uniform at `t` ([`Mmdp::steps_at`]) moved
    /// by `uniform(i)`, in patient order. Returns the summed reward.
    pub fn step(
        &self,
        patients: &mut [Patient],
        t: u32,
        grants: &[Grant],
        mut uniform: impl FnMut(usize) -> f64,
    ) -> f64 {
        let mut reward = 0.0;
        for (i, (p, model)) in patients.iter_mut().zip(self.models).enumerate() {
            if !self.steps_at(p, t) {
                continue;
            }
            let u = uniform(i);
            let grant = grants
                .iter()
                .find(|g| g.patient == p.id)
                .map(|g| g.resource);
            reward += p.step_in(model, grant, u).reward;
        }
        reward
    }
}

/// The feasible joint actions of one joint state, enumerated lazily.
///
/// Resources linked by a patient for whom both are eligible form a
/// *part*; parts are independent, so action `index` is a mixed-radix number
/// with one digit per part (parts by their smallest resource id, the first
/// the lowest digit). Within a part, an action gives each candidate (in id
/// order) nothing or one of its eligible resources, each resource at most
/// its free copies times; the part's digit ranks these assignments in
/// lexicographic order with the *last* candidate most significant and
/// "nothing" before the resources (by pathway position). With a linear
/// pathway and one copy each, a part is one resource and its digit is `0`
/// (nobody) or `1 + i` (its `i`-th candidate): docs/model.md §6.2's
/// enumeration. There are
/// far too many actions to list at `N = 30`, so none is built until asked
/// for.
#[derive(Clone, Debug, Default)]
pub struct ActionSpace {
    parts: Vec<Part>,
    count: u128,
}

#[derive(Clone, Debug, Default)]
struct Part {
    /// Its resources, ascending, and their free copies (at most the number
    /// of candidates wanting each).
    resources: Vec<ResourceId>,
    copies: Vec<u32>,
    /// Its candidates in id order, each with its eligible resources (indices
    /// into `resources`, by pathway position).
    candidates: Vec<(PatientId, Vec<usize>)>,
    count: u128,
    /// `(i, copies left)`: the assignments of candidates `0..i`
    /// ([`Part::completions`]). Empty for a part of one resource, whose
    /// count has a closed form.
    memo: HashMap<(usize, Vec<u32>), u128>,
}

impl ActionSpace {
    /// The paper's ward (docs/model.md §1.3): one copy of each of
    /// `n_resources` resources, every patient not discharged taking part.
    pub fn new(patients: &[Patient], models: &[PatientModel], n_resources: usize) -> ActionSpace {
        ActionSpace::build(patients, models, &vec![1; n_resources], |p| !p.discharged)
    }

    /// The actions granting each patient for which `present` holds at most
    /// one of its eligible resources, and resource `r` at most `free[r]`
    /// times.
    pub fn build(
        patients: &[Patient],
        models: &[PatientModel],
        free: &[u32],
        present: impl Fn(&Patient) -> bool,
    ) -> ActionSpace {
        let m = free.len();
        // Each candidate's eligible resources with a free copy.
        let mut wanting: Vec<(PatientId, Vec<ResourceId>)> = Vec::new();
        for (p, model) in patients.iter().zip(models) {
            if !present(p) {
                continue;
            }
            let rs: Vec<ResourceId> = p
                .eligible_all(model)
                .filter(|&r| free.get(r as usize).is_some_and(|&f| f > 0))
                .collect();
            if !rs.is_empty() {
                wanting.push((p.id, rs));
            }
        }
        // Parts: the connected components of resources linked by a patient.
        let mut root: Vec<usize> = (0..m).collect();
        fn find(root: &mut [usize], mut r: usize) -> usize {
            while root[r] != r {
                root[r] = root[root[r]];
                r = root[r];
            }
            r
        }
        let mut wanted = vec![0u32; m];
        for (_, rs) in &wanting {
            for &r in rs {
                wanted[r as usize] += 1;
            }
            for w in rs.windows(2) {
                let (a, b) = (
                    find(&mut root, w[0] as usize),
                    find(&mut root, w[1] as usize),
                );
                root[a.max(b)] = a.min(b);
            }
        }
        let mut part_of: Vec<Option<usize>> = vec![None; m];
        let mut parts: Vec<Part> = Vec::new();
        for r in 0..m {
            if wanted[r] == 0 {
                continue;
            }
            let top = find(&mut root, r);
            let index = match part_of[top] {
                Some(i) => i,
                None => {
                    parts.push(Part::default());
                    part_of[top] = Some(parts.len() - 1);
                    parts.len() - 1
                }
            };
            part_of[r] = Some(index);
            parts[index].resources.push(r as ResourceId);
            parts[index].copies.push(free[r].min(wanted[r]));
        }
        for (id, rs) in wanting {
            let index = part_of[rs[0] as usize].expect("a wanted resource has a part");
            let part = &mut parts[index];
            let local = rs
                .iter()
                .map(|r| {
                    part.resources
                        .binary_search(r)
                        .expect("a wanted resource is in its part")
                })
                .collect();
            part.candidates.push((id, local));
        }
        for part in &mut parts {
            part.count = part.count_all();
        }
        let count = parts
            .iter()
            .fold(1u128, |acc, p| acc.saturating_mul(p.count));
        ActionSpace { parts, count }
    }

    /// The number of feasible joint actions (saturating at `u128::MAX`).
    pub fn count(&self) -> u128 {
        self.count
    }

    /// Action `index` (below [`ActionSpace::count`]) as grants, part by
    /// part (on the paper's ward: in resource order, docs/model.md §6.2).
    pub fn decode(&self, mut index: u128, out: &mut Vec<Grant>) {
        out.clear();
        for part in &self.parts {
            let digit = index % part.count;
            index /= part.count;
            part.decode(digit, out);
        }
    }

    /// A uniformly random feasible action: each part's digit uniform and
    /// independent, which is uniform over all actions.
    pub fn sample<R: Rng>(&self, rng: &mut R, out: &mut Vec<Grant>) {
        out.clear();
        for part in &self.parts {
            if part.is_one_of_one() {
                // docs/model.md §6.2's draw: nobody or one of the
                // candidates.
                let digit = rng.random_range(0..=part.candidates.len());
                if digit > 0 {
                    out.push(Grant {
                        patient: part.candidates[digit - 1].0,
                        resource: part.resources[0],
                    });
                }
            } else {
                let digit = rng.random_range(0..part.count);
                part.decode(digit, out);
            }
        }
    }
}

/// `sum_{j <= f} C(n, j)`, saturating: the ways to grant one resource with
/// `f` copies to some of `n` candidates.
fn subsets_up_to(n: usize, f: u32) -> u128 {
    let mut total = 0u128;
    let mut c = 1u128; // C(n, j)
    for j in 0..=(f as usize).min(n) {
        total = total.saturating_add(c);
        c = c.saturating_mul((n - j) as u128) / (j as u128 + 1);
    }
    total
}

impl Part {
    /// One resource with one copy: the paper's part (docs/model.md §6.2).
    fn is_one_of_one(&self) -> bool {
        self.resources.len() == 1 && self.copies[0] == 1
    }

    fn count_all(&mut self) -> u128 {
        if self.resources.len() == 1 {
            return subsets_up_to(self.candidates.len(), self.copies[0]);
        }
        let copies = self.copies.clone();
        self.completions(self.candidates.len(), &copies)
    }

    /// The feasible assignments of candidates `0..i` with `copies` left.
    fn completions(&mut self, i: usize, copies: &[u32]) -> u128 {
        if i == 0 {
            return 1;
        }
        if self.resources.len() == 1 {
            return subsets_up_to(i, copies[0]);
        }
        if let Some(&n) = self.memo.get(&(i, copies.to_vec())) {
            return n;
        }
        let mut total = self.completions(i - 1, copies);
        let eligible = self.candidates[i - 1].1.clone();
        let mut left = copies.to_vec();
        for r in eligible {
            if left[r] > 0 {
                left[r] -= 1;
                total = total.saturating_add(self.completions(i - 1, &left));
                left[r] += 1;
            }
        }
        self.memo.insert((i, copies.to_vec()), total);
        total
    }

    /// [`Part::completions`] of a state [`Part::count_all`] visited.
    fn known(&self, i: usize, copies: &[u32]) -> u128 {
        if i == 0 {
            1
        } else if self.resources.len() == 1 {
            subsets_up_to(i, copies[0])
        } else {
            self.memo.get(&(i, copies.to_vec())).copied().unwrap_or(0)
        }
    }

    /// The part's assignment of rank `digit`, appended to `out` in
    /// (resource, patient) order.
    fn decode(&self, mut digit: u128, out: &mut Vec<Grant>) {
        let start = out.len();
        let mut left = self.copies.clone();
        for i in (0..self.candidates.len()).rev() {
            let (patient, eligible) = &self.candidates[i];
            let none = self.known(i, &left);
            if digit < none {
                continue;
            }
            digit -= none;
            for &r in eligible {
                if left[r] == 0 {
                    continue;
                }
                left[r] -= 1;
                let n = self.known(i, &left);
                if digit < n {
                    out.push(Grant {
                        patient: *patient,
                        resource: self.resources[r],
                    });
                    break;
                }
                digit -= n;
                left[r] += 1;
            }
        }
        out[start..].sort_unstable_by_key(|g| (g.resource, g.patient));
    }
}

/// One step of the joint true dynamics on the paper's ward (docs/model.md
/// §6.1): `grants` applied,
/// each patient's health moved by the uniform `uniform(i)`. Returns the
/// summed reward.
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
    use crate::config::{Arrivals, PerResource, Ward};
    use proptest::prelude::{
        prop_assert, prop_assert_eq, prop_oneof, proptest, Just, ProptestConfig,
    };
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

    /// Every feasible allocation of a joint state by brute force: each
    /// present patient nothing or one of its eligible resources, each
    /// resource at most its free copies.
    fn brute_force(mmdp: &Mmdp, patients: &[Patient], t: u32) -> Vec<Vec<Grant>> {
        let mut free = Vec::new();
        mmdp.free(patients, t, &mut free);
        let mut out = vec![Vec::new()];
        for (p, model) in patients.iter().zip(mmdp.models) {
            let options: Vec<ResourceId> = if p.present(t, mmdp.horizon) {
                p.eligible_all(model).collect()
            } else {
                Vec::new()
            };
            let mut next = Vec::new();
            for a in &out {
                next.push(a.clone());
                for &r in &options {
                    let used = a.iter().filter(|g: &&Grant| g.resource == r).count() as u32;
                    if used < free[r as usize] {
                        let mut b = a.clone();
                        b.push(Grant {
                            patient: p.id,
                            resource: r,
                        });
                        next.push(b);
                    }
                }
            }
            out = next;
        }
        for a in &mut out {
            a.sort_unstable_by_key(|g| (g.resource, g.patient));
        }
        out.sort();
        out
    }

    /// A ward population and a joint state reached by random feasible
    /// allocations for `steps` steps.
    fn ward_state(
        n: u32,
        ward: &Ward,
        draw: u32,
        steps: u32,
        seed: u64,
    ) -> (Population, Vec<Patient>, u32) {
        let point = crate::SweepPoint::new(n, 4, 3, 4, 12);
        let pop = Population::draw_in(5, point, ward, draw).expect("valid");
        let mmdp = Mmdp::of(&pop);
        let mut patients: Vec<_> = (0..n)
            .map(|i| Patient::admit_at(i, pop.arrivals[i as usize]))
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut grants = Vec::new();
        for t in 0..steps {
            mmdp.actions(&patients, t).sample(&mut rng, &mut grants);
            mmdp.step(&mut patients, t, &grants, |_| rng.random());
        }
        (pop, patients, steps)
    }

    fn ward(copies: u32, duration: u32, precedence: f64, arrivals: Vec<u32>) -> Ward {
        Ward {
            copies: PerResource::List(vec![copies, 1, 2, 1]),
            durations: PerResource::List(vec![1, duration, 1, 2]),
            precedence,
            arrivals: if arrivals.is_empty() {
                Arrivals::Together
            } else {
                Arrivals::Fixed(arrivals)
            },
            ..Ward::default()
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        /// On wards with copies, durations, partial orders and arrivals, the
        /// lazily enumerated actions are exactly the feasible allocations:
        /// every index decodes to a distinct one, there are as many as the
        /// brute force finds, and sampling stays inside them.
        #[test]
        fn actions_are_the_feasible_allocations(
            n in 1u32..6,
            copies in 1u32..4,
            duration in 1u32..4,
            precedence in prop_oneof![Just(0.0), Just(0.5), Just(1.0)],
            late in 0u32..4,
            draw in 0u32..3,
            steps in 0u32..8,
            seed in 0u64..1000,
        ) {
            let arrivals: Vec<u32> = (0..n).map(|i| i * late / 2).collect();
            let w = ward(copies, duration, precedence, arrivals);
            let (pop, patients, t) = ward_state(n, &w, draw, steps, seed);
            let mmdp = Mmdp::of(&pop);
            let space = mmdp.actions(&patients, t);
            let all = brute_force(&mmdp, &patients, t);
            prop_assert_eq!(space.count(), all.len() as u128);
            let mut decoded = Vec::new();
            let mut grants = Vec::new();
            for index in 0..space.count() {
                space.decode(index, &mut grants);
                let mut g = grants.clone();
                g.sort_unstable_by_key(|g| (g.resource, g.patient));
                decoded.push(g);
            }
            decoded.sort();
            prop_assert_eq!(&decoded, &all);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            for _ in 0..20 {
                space.sample(&mut rng, &mut grants);
                let mut g = grants.clone();
                g.sort_unstable_by_key(|g| (g.resource, g.patient));
                prop_assert!(all.binary_search(&g).is_ok(), "{:?}", g);
            }
        }
    }

    /// On the paper's ward the general space is docs/model.md §6.2's,
    /// index by index.
    #[test]
    fn the_general_space_is_specs_on_the_papers_ward() {
        let pop = population(6);
        let mmdp = Mmdp::of(&pop);
        let patients: Vec<_> = (0..6).map(Patient::admit).collect();
        let a = ActionSpace::new(&patients, &pop.patients, 4);
        let b = mmdp.actions(&patients, 0);
        assert_eq!(a.count(), b.count());
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for index in 0..a.count() {
            a.decode(index, &mut x);
            b.decode(index, &mut y);
            assert_eq!(x, y);
        }
        assert!(mmdp.is_spec(&patients));
    }
}
