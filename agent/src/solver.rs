//! Backward induction over a patient's `(t, h, had, have)` states (SPEC
//! section 4), and the regret and value bids read off the solution.

use crate::belief::ObtentionTable;
use crate::model::{is_discharge, PatientModel, ResourceState, REWARD};
use protocol::{BidKind, Health};

/// A patient's solved MDP: `V_t`, the regret and `Q` for every
/// `(t, h, resource state)`.
///
/// Tables are flat, indexed `(t * 3 + h) * S + s` with `S = 2K + 1`
/// resource states in [`ResourceState::index`] order.
#[derive(Clone, Debug)]
pub struct Policy {
    k: u32,
    horizon: u32,
    n_states: usize,
    /// `V_t` for `t = 0..=tau`; `V_tau = 0`.
    value: Vec<f64>,
    /// The regret for `t = 0..tau`; NaN where nothing is eligible.
    regret: Vec<f64>,
    /// `Q` for `t = 0..tau`; NaN where nothing is eligible.
    q: Vec<f64>,
}

impl Policy {
    /// The bytes of a solved policy's tables for pathways of length `k`
    /// over `horizon` steps: `V` for `horizon + 1` steps, the regret and
    /// `Q` for `horizon`, each `3 (2k + 1)` states of `f64`. What a run's
    /// memory is made of (`scenario::budget`).
    pub fn bytes(k: u32, horizon: u32) -> u64 {
        let layer = 3 * ResourceState::count(k) as u64;
        8 * layer * (3 * u64::from(horizon) + 1)
    }

    /// Solves the patient's finite-horizon, undiscounted MDP by backward
    /// induction over every `(t, h, had, have)`.
    pub fn solve(model: &PatientModel, horizon: u32) -> Policy {
        Policy::solve_with(model, horizon, &ObtentionTable::of_model(model))
    }

    /// Solves the MDP with the obtention belief `beliefs` in place of the
    /// model's own (`agent::belief`): `beliefs.p[s][h]` for resource state
    /// `s`. With [`ObtentionTable::of_model`] it is [`Policy::solve`], bit
    /// for bit.
    pub fn solve_with(model: &PatientModel, horizon: u32, beliefs: &ObtentionTable) -> Policy {
        let k = model.k();
        let n_states = ResourceState::count(k);
        let layer = 3 * n_states;
        let tau = horizon as usize;
        let mut value = vec![0.0; (tau + 1) * layer];
        let mut regret = vec![f64::NAN; tau * layer];
        let mut q = vec![f64::NAN; tau * layer];

        // Per resource state, precomputed once: its category's rows, its
        // successors, and the obtention probability of its eligible resource.
        struct StateInfo {
            rows: [[f64; 3]; 3],
            granted: Option<usize>,
            not_granted: usize,
            p: [f64; 3],
        }
        let infos: Vec<StateInfo> = ResourceState::all(k)
            .map(|s| {
                let category = s.category(k);
                let rows = Health::ALL.map(|h| model.health.row(h, category));
                let case = s.obtention_case(k);
                StateInfo {
                    rows,
                    granted: case.map(|_| s.advance(true).index(k)),
                    not_granted: s.advance(false).index(k),
                    p: case.map_or([0.0; 3], |_| beliefs.p[s.index(k)]),
                }
            })
            .collect();
        let discharge = ResourceState {
            had: k,
            have: false,
        }
        .index(k);

        let timed = beliefs.by_step.len() >= tau && tau > 0;
        for t in (0..tau).rev() {
            let (now, next) = value.split_at_mut((t + 1) * layer);
            let now = &mut now[t * layer..];
            let next = &next[..layer];
            // W_{t+1}(h', s'): zero in the discharge state.
            let w = |h2: usize, s2: usize| {
                if h2 == Health::Healthy.index() && s2 == discharge {
                    0.0
                } else {
                    next[h2 * n_states + s2]
                }
            };
            for (h, reward_row) in REWARD.iter().enumerate() {
                for (s, info) in infos.iter().enumerate() {
                    let row = info.rows[h];
                    let n = info.not_granted;
                    let mut resign = 0.0;
                    for (h2, &prob) in row.iter().enumerate() {
                        resign += prob * (reward_row[h2] + w(h2, n));
                    }
                    let idx = h * n_states + s;
                    now[idx] = match info.granted {
                        None => resign,
                        Some(g) => {
                            let mut reg = 0.0;
                            let mut q_val = 0.0;
                            for (h2, &prob) in row.iter().enumerate() {
                                reg += prob * (w(h2, g) - w(h2, n));
                                q_val += prob * (reward_row[h2] + w(h2, g));
                            }
                            regret[t * layer + idx] = reg;
                            q[t * layer + idx] = q_val;
                            let p = if timed {
                                beliefs.by_step[t][s][h]
                            } else {
                                info.p[h]
                            };
                            let bid = resign + p * reg;
                            bid.max(resign)
                        }
                    };
                }
            }
        }
        Policy {
            k,
            horizon,
            n_states,
            value,
            regret,
            q,
        }
    }

    pub fn horizon(&self) -> u32 {
        self.horizon
    }

    pub fn k(&self) -> u32 {
        self.k
    }

    fn idx(&self, t: u32, health: Health, state: ResourceState) -> usize {
        (t as usize * 3 + health.index()) * self.n_states + state.index(self.k)
    }

    /// `V_t(h, s)` for `t` in `0..=tau`, as the backward induction computed
    /// it. In the discharge state the patient earns nothing any more; the
    /// recursion reads it as zero there ([`Policy::earnings`]).
    pub fn value(&self, t: u32, health: Health, state: ResourceState) -> f64 {
        self.value[self.idx(t, health, state)]
    }

    /// What a patient in this state can still expect to earn: `V_t`, or zero
    /// once discharged.
    pub fn earnings(&self, t: u32, health: Health, state: ResourceState) -> f64 {
        if is_discharge(health, state, self.k) {
            0.0
        } else {
            self.value(t, health, state)
        }
    }

    /// The expected regret of not receiving the eligible resource at step
    /// `t < tau`, or `None` when nothing is eligible.
    pub fn regret(&self, t: u32, health: Health, state: ResourceState) -> Option<f64> {
        if t >= self.horizon {
            return None;
        }
        let r = self.regret[self.idx(t, health, state)];
        (!r.is_nan()).then_some(r)
    }

    /// The expected value `Q` of receiving the eligible resource at step
    /// `t < tau`, or `None` when nothing is eligible.
    pub fn q(&self, t: u32, health: Health, state: ResourceState) -> Option<f64> {
        if t >= self.horizon {
            return None;
        }
        let v = self.q[self.idx(t, health, state)];
        (!v.is_nan()).then_some(v)
    }

    /// The agent's bid amount at step `t`: `None` (resign) unless a resource
    /// is eligible and the regret is positive; otherwise the regret or `Q`.
    pub fn bid(&self, kind: BidKind, t: u32, health: Health, state: ResourceState) -> Option<f64> {
        let regret = self.regret(t, health, state)?;
        if regret <= 0.0 {
            return None;
        }
        match kind {
            BidKind::Regret => Some(regret),
            BidKind::Value => self.q(t, health, state),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{HealthModel, ObtentionModel};

    fn tiny(p: f64) -> PatientModel {
        PatientModel {
            condition: 0,
            criticality: 1.5,
            pathway: vec![0],
            health: HealthModel {
                weights: [
                    [0.6, 0.3, 0.1], // AllHad
                    [0.5, 0.3, 0.2], // AllHadOrHave
                    [0.2, 0.3, 0.5], // AllNeed
                    [0.2, 0.4, 0.4], // Partial (unused with K = 1)
                ],
            },
            obtention: ObtentionModel { p: [[p, p]; 3] },
        }
    }

    const NEED: ResourceState = ResourceState {
        had: 0,
        have: false,
    };
    const HAVE: ResourceState = ResourceState { had: 0, have: true };
    const HAD: ResourceState = ResourceState {
        had: 1,
        have: false,
    };

    /// K = 1, tau = 2, worked by hand.
    ///
    /// At t = 1 every W_2 is 0, so V_1 is the expected one-step reward and
    /// the regret is 0. From Sick the AllNeed row is (0.2, 0.3, 0.5), so
    /// V_1(Sick, need) = 0.2*15 + 0.3*0 + 0.5*(-5) = 0.5.
    /// V_1(h, have) uses AllHadOrHave (0.5, 0.3, 0.2) permuted per h:
    ///   Healthy (0.5, 0.2, 0.3): 5 - 1 - 3 = 1.0
    ///   Sick    (0.5, 0.3, 0.2): 7.5 + 0 - 1 = 6.5
    ///   Critical (0.3, 0.5, 0.2): 1.5 + 0 - 1 = 0.5
    /// V_1(h, need) with AllNeed (0.2, 0.3, 0.5):
    ///   Healthy (0.2, 0.5, 0.3): 2 - 2.5 - 3 = -3.5
    ///   Sick    0.5 (above)
    ///   Critical (0.3, 0.2, 0.5): 1.5 + 0 - 2.5 = -1.0
    /// At t = 0 from Sick, need: g = have, n = need;
    ///   regret = 0.2*(1.0 - (-3.5)) + 0.3*(6.5 - 0.5) + 0.5*(0.5 - (-1.0))
    ///          = 0.9 + 1.8 + 0.75 = 3.45
    ///   E_resign = 0.5 + (0.2*(-3.5) + 0.3*0.5 + 0.5*(-1.0)) = 0.5 - 1.05 = -0.55
    ///   Q = E_resign + regret = 2.9
    ///   V_0 = E_resign + p * regret.
    #[test]
    fn hand_computed_values_for_k1_tau2() {
        let p = 0.4;
        let policy = Policy::solve(&tiny(p), 2);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(policy.value(1, Health::Sick, NEED), 0.5));
        assert!(close(policy.value(1, Health::Healthy, HAVE), 1.0));
        assert!(close(policy.value(1, Health::Sick, HAVE), 6.5));
        assert!(close(policy.value(1, Health::Critical, HAVE), 0.5));
        assert!(close(policy.value(1, Health::Healthy, NEED), -3.5));
        assert!(close(policy.value(1, Health::Critical, NEED), -1.0));
        assert_eq!(policy.regret(1, Health::Sick, NEED), Some(0.0));
        let regret = policy.regret(0, Health::Sick, NEED).expect("eligible");
        assert!(close(regret, 3.45), "{regret}");
        let q = policy.q(0, Health::Sick, NEED).expect("eligible");
        assert!(close(q, 2.9), "{q}");
        assert!(close(policy.value(0, Health::Sick, NEED), -0.55 + p * 3.45));
        // Nothing is eligible once the resource is held or had.
        assert_eq!(policy.regret(0, Health::Sick, HAVE), None);
        assert_eq!(policy.q(0, Health::Sick, HAD), None);
        // V_tau = 0.
        assert_eq!(policy.value(2, Health::Sick, NEED), 0.0);
        // The discharge state earns nothing.
        assert_eq!(policy.earnings(1, Health::Healthy, HAD), 0.0);
    }

    #[test]
    fn bids_follow_the_sign_of_the_regret() {
        let policy = Policy::solve(&tiny(0.4), 2);
        assert_eq!(
            policy.bid(BidKind::Regret, 0, Health::Sick, NEED),
            policy.regret(0, Health::Sick, NEED)
        );
        assert_eq!(
            policy.bid(BidKind::Value, 0, Health::Sick, NEED),
            policy.q(0, Health::Sick, NEED)
        );
        // At the last step the regret is zero: resign.
        assert_eq!(policy.bid(BidKind::Regret, 1, Health::Sick, NEED), None);
        assert_eq!(policy.bid(BidKind::Value, 1, Health::Sick, NEED), None);
    }

    fn random_model() -> impl proptest::strategy::Strategy<Value = (PatientModel, u32)> {
        use proptest::prelude::*;
        let simplex = || {
            proptest::array::uniform3(0.01f64..1.0).prop_map(|w| {
                let sum: f64 = w.iter().sum();
                w.map(|x| x / sum)
            })
        };
        (
            1u32..5,
            2u32..12,
            proptest::array::uniform4(simplex()),
            proptest::array::uniform3(proptest::array::uniform2(0.0f64..1.0)),
        )
            .prop_map(|(k, tau, weights, p)| {
                let model = PatientModel {
                    condition: 0,
                    criticality: 1.0,
                    pathway: (0..k).collect(),
                    health: HealthModel { weights },
                    obtention: ObtentionModel { p },
                };
                (model, tau)
            })
    }

    /// `E_resign` straight from SPEC section 4, from `V_{t+1}`.
    fn resign_value(
        policy: &Policy,
        model: &PatientModel,
        t: u32,
        h: Health,
        s: ResourceState,
    ) -> f64 {
        let k = model.k();
        let n = s.advance(false);
        let row = model.health.row(h, s.category(k));
        Health::ALL
            .iter()
            .map(|&h2| {
                row[h2.index()] * (REWARD[h.index()][h2.index()] + policy.earnings(t + 1, h2, n))
            })
            .sum()
    }

    proptest::proptest! {
        /// `Q - regret` is the value of not receiving (`E_resign`), and
        /// `V = max(E_bid, E_resign)` with `E_bid = E_resign + p * regret`.
        #[test]
        fn regret_and_value_are_consistent((model, tau) in random_model()) {
            let policy = Policy::solve(&model, tau);
            let k = model.k();
            for t in 0..tau {
                for h in Health::ALL {
                    for s in ResourceState::all(k) {
                        let resign = resign_value(&policy, &model, t, h, s);
                        let v = policy.value(t, h, s);
                        match (policy.regret(t, h, s), policy.q(t, h, s)) {
                            (Some(regret), Some(q)) => {
                                proptest::prop_assert!((q - regret - resign).abs() < 1e-9);
                                let p = model.obtention.p(h, s.obtention_case(k).expect("eligible"));
                                let bid = resign + p * regret;
                                proptest::prop_assert!((v - bid.max(resign)).abs() < 1e-9);
                            }
                            (None, None) => proptest::prop_assert!((v - resign).abs() < 1e-9),
                            other => proptest::prop_assert!(false, "regret and Q disagree: {:?}", other),
                        }
                    }
                }
            }
        }

        /// With `p = 0` a bid never wins, so bidding and resigning are worth
        /// the same and `V` is the value of resigning everywhere.
        #[test]
        fn zero_obtention_makes_bidding_and_resigning_equal((mut model, tau) in random_model()) {
            model.obtention.p = [[0.0; 2]; 3];
            let policy = Policy::solve(&model, tau);
            for t in 0..tau {
                for h in Health::ALL {
                    for s in ResourceState::all(model.k()) {
                        let resign = resign_value(&policy, &model, t, h, s);
                        proptest::prop_assert!((policy.value(t, h, s) - resign).abs() < 1e-9);
                    }
                }
            }
        }
    }
}
