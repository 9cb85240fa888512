//! The simulator against the exact evaluation: on small draws and wards,
//! its Monte Carlo means agree with the exact values of the same policies,
//! and UCT with a large budget comes near the exact optimum. Tests only:
//! the simulator and the exact evaluation share their step rules
//! (`world::step`), and these check that they share nothing else wrongly.

use crate::config::method::Method;
use crate::planners::optimum::tests::{population, ward_population, wards};
use crate::planners::optimum::{expected_average_reward, Objective};
use crate::planners::uct::{Budget, UctConfig};
use crate::sim::simulate::Simulator;
use crate::world::population::Population;
use auctioneer::Mechanism;

/// Monte Carlo mean and standard error of a method's average reward.
fn monte_carlo(sim: &mut Simulator, pop: &Population, method: Method, trials: u32) -> (f64, f64) {
    let xs: Vec<f64> = (0..trials)
        .map(|t| {
            sim.run(pop, method, t, false)
                .expect("runs")
                .average_reward()
        })
        .collect();
    let (mean, std) = crate::sim::paired::mean_std(&xs);
    (mean, std / f64::from(trials).sqrt())
}

/// The exact policy value agrees with the simulator's Monte Carlo mean
/// within four standard errors, for every mechanism.
#[test]
fn exact_policy_values_match_the_simulator() {
    let mut sim = Simulator::new();
    for (n, tau, draw) in [(2, 12, 0), (3, 9, 1)] {
        let pop = population(n, tau, draw);
        for m in Mechanism::ALL {
            let exact = expected_average_reward(&pop, Objective::Policy(m)).expect("solves");
            let (mean, se) = monte_carlo(&mut sim, &pop, Method::Auction(m), 4000);
            assert!(
                (exact - mean).abs() <= 4.0 * se + 1e-9,
                "N={n} {m}: exact {exact}, simulated {mean} ± {se}"
            );
        }
    }
}

/// UCT with a large rollout budget comes within 5% (of the spread between
/// the optimum and the worst mechanism, or 0.25 reward per patient,
/// whichever is larger) of the exact optimum.
#[test]
fn uct_with_a_large_budget_approaches_the_optimum() {
    for (n, tau, draw, rollouts, trials) in [(1, 8, 0, 3000, 150), (2, 8, 1, 3000, 150)] {
        let pop = population(n, tau, draw);
        let best = expected_average_reward(&pop, Objective::Optimal).expect("solves");
        let worst = Mechanism::ALL
            .iter()
            .map(|&m| expected_average_reward(&pop, Objective::Policy(m)).expect("solves"))
            .fold(f64::INFINITY, f64::min);
        let mut sim = Simulator::with_uct(UctConfig {
            budget: Budget::Rollouts(rollouts),
            exploration: 1.0,
            threads: 1,
            trials: None,
        });
        let (mean, se) = monte_carlo(&mut sim, &pop, Method::Uct, trials);
        let tolerance = (0.05 * (best - worst)).max(0.25) + 3.0 * se;
        assert!(
            mean >= best - tolerance,
            "N={n}: UCT {mean} ± {se}, optimum {best}, worst mechanism {worst}"
        );
    }
}

/// The exact values on the wards agree with the simulator's Monte Carlo
/// mean (its own uniform streams and loop) within four standard errors.
#[test]
fn ward_values_match_the_simulator() {
    let mut sim = Simulator::new();
    for (name, ward) in wards() {
        let pop = ward_population(3, 8, &ward, 1);
        for m in Mechanism::ALL {
            let exact = expected_average_reward(&pop, Objective::Policy(m)).expect("solves");
            let (mean, se) = monte_carlo(&mut sim, &pop, Method::Auction(m), 3000);
            assert!(
                (exact - mean).abs() <= 4.0 * se + 1e-9,
                "{name} {m}: exact {exact}, simulated {mean} ± {se}"
            );
        }
    }
}
