//! The Lagrangian (fluid) relaxation's upper bound on the optimum
//! (docs/model.md §6.5): prices `lambda[t][r] >= 0`, one per step and
//! resource, decouple the patients. Under prices each patient solves its own
//! problem with its true health model, as the optimum uses it: at any step
//! it may take any one resource it is eligible for, with no capacity, and
//! pays `lambda[t][r]` for every step `t` a copy of `r` is its own (the step
//! it is granted and each step its use goes on). The dual function
//!
//! `D(lambda) = sum_i V_i(lambda) + sum_{t, r} lambda[t][r] * copies_r`
//!
//! is at least the optimal expected total reward for every `lambda >= 0`
//! (any feasible joint policy uses at most `copies_r` copies of `r` at every
//! step on every path, and its restriction to one patient is one of that
//! patient's policies), so every value the method evaluates is a valid
//! bound, and the bound reported is the least of them, per patient.
//!
//! `D` is convex and piecewise linear. Its subgradient at `lambda` is
//! `copies_r - sum_i E[use_i(t, r)]` under each patient's optimal policy at
//! those prices (ties toward taking nothing, then toward the earlier
//! position), computed by a forward pass over the patient's state
//! distribution. The method is projected subgradient descent with the
//! variable target value step (Polyak's step toward a target `best - delta`,
//! with `delta` halved whenever `PATIENCE` steps bring no improvement):
//! it needs no step-size tuning, and it stops when `delta` falls below
//! [`TOLERANCE`] of the bound's scale, when the projected subgradient is
//! zero (an exact minimum), or after [`MAX_ITERATIONS`].
//!
//! Every patient's problem is solved with the same arithmetic in a fixed
//! order and the values are summed in patient order, so the bound does not
//! depend on the thread count.

use crate::world::population::Population;
use agent::priced::PricedProblem;
use protocol::prices::Prices;
use protocol::Health;
use rayon::prelude::*;
use serde::Serialize;

/// The method stops once its target gap `delta` is below this fraction of
/// `max(1, |D|)` (in total reward), or after [`MAX_ITERATIONS`].
pub const TOLERANCE: f64 = 1e-6;
pub const MAX_ITERATIONS: u32 = 20_000;
/// The rounding of a sum of probabilities: an excess use below it is none.
const ROUNDING: f64 = 1e-9;
/// Steps without improvement before the target gap is halved.
const PATIENCE: u32 = 10;

/// The bound of one draw.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct Bound {
    /// The least `D(lambda) / N` found: an upper bound on the optimal
    /// expected average reward per patient.
    pub bound: f64,
    /// `D(0) / N`: every patient with every resource always free.
    pub unpriced: f64,
    /// Dual evaluations made (each solves every patient's problem once).
    pub iterations: u32,
    /// The target gap when the method stopped, per patient. It shrinks by
    /// halves whether or not the method is near the minimum, so it is no
    /// guarantee of how close the bound is to the relaxation's minimum;
    /// the bound itself is valid whatever it is.
    pub delta: f64,
    /// Whether the projected subgradient was zero: the exact minimum.
    pub exact: bool,
}

/// The Lagrangian bound of one draw (its ward's copies, durations,
/// arrivals and every patient's true model).
pub fn lagrangian_bound(population: &Population) -> Bound {
    let n = population.n_patients();
    let m = population.copies.len();
    let steps = population.run_steps() as usize;
    let horizon = population.horizon();
    // Each patient's priced problem is `agent::priced`'s, the one a
    // patient with `beliefs = "priced"` plans with.
    let patients: Vec<PricedProblem> = population
        .patients
        .iter()
        .zip(&population.arrivals)
        .map(|(model, &a)| PricedProblem::new(model, a, horizon))
        .collect();
    let capacity: Vec<f64> = (0..steps)
        .flat_map(|_| population.copies.iter().map(|&c| f64::from(c)))
        .collect();
    // D(lambda) and its subgradient.
    let evaluate = |prices: &Prices| -> (f64, Vec<f64>) {
        let solved: Vec<(f64, Vec<f64>)> = patients
            .par_iter()
            .map(|p| {
                let mut uses = vec![0.0; steps * m];
                let solution = p.solve(prices, 0);
                p.demand(&solution, p.start(), Health::Sick, prices, &mut uses);
                (p.value(&solution, p.start(), Health::Sick), uses)
            })
            .collect();
        let mut dual = 0.0;
        let mut gradient = capacity.clone();
        for (v, uses) in &solved {
            dual += v;
            for (g, u) in gradient.iter_mut().zip(uses) {
                *g -= u;
            }
        }
        for (price, c) in prices.prices.iter().zip(&capacity) {
            dual += price * c;
        }
        (dual, gradient)
    };
    let mut prices = Prices::zero(0, steps as u32, m as u32);
    let (unpriced, _) = evaluate(&prices);
    let mut best = f64::INFINITY;
    let mut delta = 0.1 * unpriced.abs().max(1.0);
    let mut since = 0;
    let mut iterations = 0;
    let mut exact = false;
    while iterations < MAX_ITERATIONS {
        let (dual, mut gradient) = evaluate(&prices);
        iterations += 1;
        if dual < best {
            best = dual;
            since = 0;
        } else {
            since += 1;
            if since >= PATIENCE {
                delta /= 2.0;
                since = 0;
            }
        }
        // The projection's active bounds: a zero price with spare capacity
        // stays zero. A use of a whole copy adds up probabilities, which
        // may round a hair past the capacity: below `ROUNDING` is none.
        for (g, &p) in gradient.iter_mut().zip(&prices.prices) {
            if p == 0.0 && *g > -ROUNDING {
                *g = 0.0;
            }
        }
        let norm: f64 = gradient.iter().map(|g| g * g).sum();
        if norm == 0.0 {
            exact = true;
            break;
        }
        if delta < TOLERANCE * best.abs().max(1.0) {
            break;
        }
        let step = (dual - (best - delta)) / norm;
        for (p, g) in prices.prices.iter_mut().zip(&gradient) {
            *p = (*p - step * g).max(0.0);
        }
    }
    Bound {
        bound: best / n as f64,
        unpriced: unpriced / n as f64,
        iterations,
        delta: delta / n as f64,
        exact,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Arrivals, PerResource, Ward};
    use crate::planners::optimum::{expected_average_reward, Objective};
    use auctioneer::Mechanism;

    fn population(n: u32, tau: u32, draw: u32) -> Population {
        let point = crate::SweepPoint::new(n, 4, 4, 4, tau);
        Population::draw(2026, point, draw).expect("valid")
    }

    /// At or above the exact optimum, and every mechanism's exact value,
    /// on every draw of small sizes.
    #[test]
    fn the_bound_is_at_least_the_optimum_and_every_mechanism() {
        for (n, tau) in [(2, 20), (3, 30), (4, 12)] {
            for draw in 0..3 {
                let pop = population(n, tau, draw);
                let b = lagrangian_bound(&pop);
                let optimal = expected_average_reward(&pop, Objective::Optimal).expect("solved");
                assert!(
                    b.bound >= optimal - 1e-9,
                    "N = {n}, draw {draw}: bound {} below the optimum {optimal}",
                    b.bound
                );
                assert!(b.bound <= b.unpriced + 1e-12);
                for m in Mechanism::ALL {
                    let v = expected_average_reward(&pop, Objective::Policy(m)).expect("solved");
                    assert!(v <= b.bound + 1e-9, "{m:?}: {v} above {}", b.bound);
                }
            }
        }
    }

    /// Beyond the paper's ward: copies, uses of several steps, partial
    /// orders and arrivals over time, each alone and together. The bound
    /// is at least the exact optimum and every mechanism's exact value on
    /// every draw, so its charges for held copies and its horizons are the
    /// full MMDP's.
    #[test]
    fn the_bound_holds_in_wards_beyond_the_papers() {
        let list = |v: &[u32]| PerResource::List(v.to_vec());
        let wards = [
            Ward {
                copies: list(&[2, 1, 1, 1]),
                ..Ward::default()
            },
            Ward {
                durations: list(&[1, 3, 2, 1]),
                ..Ward::default()
            },
            Ward {
                precedence: 0.5,
                ..Ward::default()
            },
            Ward {
                arrivals: Arrivals::Fixed(vec![0, 2, 5]),
                ..Ward::default()
            },
            Ward {
                copies: list(&[1, 2, 1, 1]),
                durations: list(&[2, 1, 1, 3]),
                precedence: 0.5,
                arrivals: Arrivals::Fixed(vec![0, 1, 3]),
                ..Ward::default()
            },
        ];
        for (w, ward) in wards.iter().enumerate() {
            for draw in 0..3 {
                let point = crate::SweepPoint::new(3, 4, 4, 4, 9);
                let pop = Population::draw_in(2026, point, ward, draw).expect("valid");
                let b = lagrangian_bound(&pop);
                let optimal = expected_average_reward(&pop, Objective::Optimal).expect("solved");
                assert!(
                    b.bound >= optimal - 1e-9,
                    "ward {w}, draw {draw}: bound {} below the optimum {optimal}",
                    b.bound
                );
                for m in Mechanism::ALL {
                    let v = expected_average_reward(&pop, Objective::Policy(m)).expect("solved");
                    assert!(v <= b.bound + 1e-9, "ward {w} {m:?}: {v} above {}", b.bound);
                }
            }
        }
    }

    /// One patient: its own optimum with the resources always free, found
    /// at zero prices, exactly.
    #[test]
    fn one_patient_is_its_own_optimum_with_everything_free() {
        for draw in 0..4 {
            let pop = population(1, 10, draw);
            let b = lagrangian_bound(&pop);
            let optimal = expected_average_reward(&pop, Objective::Optimal).expect("solved");
            assert!(b.exact, "draw {draw}: {b:?}");
            assert_eq!(b.bound, b.unpriced);
            assert!(
                (b.bound - optimal).abs() < 1e-12,
                "{} vs {optimal}",
                b.bound
            );
        }
    }

    /// More copies relax the capacity: the bound never falls when a copy
    /// is added (to within the method's tolerance), and with as many
    /// copies as patients it is the unpriced value.
    #[test]
    fn a_copy_more_never_lowers_the_bound() {
        let point = crate::SweepPoint::new(4, 4, 4, 4, 20);
        let mut last = f64::NEG_INFINITY;
        for copies in 1..=4 {
            let ward = Ward {
                copies: PerResource::All(copies),
                ..Ward::default()
            };
            let pop = Population::draw_in(2026, point, &ward, 0).expect("valid");
            let b = lagrangian_bound(&pop);
            assert!(
                b.bound >= last - 2.0 * b.delta - 1e-9,
                "{copies} copies: {} below {last}",
                b.bound
            );
            last = b.bound;
            if copies == 4 {
                assert!(b.exact);
                assert_eq!(b.bound, b.unpriced);
            }
        }
    }

    #[test]
    fn the_bound_does_not_depend_on_the_thread_count() {
        let pop = population(6, 60, 1);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("pool")
            .install(|| lagrangian_bound(&pop));
        let two = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .expect("pool")
            .install(|| lagrangian_bound(&pop));
        assert_eq!(one, two);
    }
}
