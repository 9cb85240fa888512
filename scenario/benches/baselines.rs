//! The centralised baselines' cost: UCT iterations per second at N = 3, 10
//! and 30, and the exact optimum's time at N = 2, 3, 4 and 5 (setup (a): M = 4,
//! D = 4, K = 4, tau = 10N). A plain timing binary: these runs take seconds
//! each, too long for criterion's repeated sampling.
//!
//! `cargo bench -p scenario --bench baselines`

use agent::Patient;
use scenario::config::{Horizon, SweepPoint};
use scenario::planners::optimum::{expected_average_reward, Objective};
use scenario::planners::uct::{decide, Budget, UctConfig};
use scenario::Population;
use std::time::Instant;

fn population(n: u32, horizon: Horizon, draw: u32) -> Population {
    let point = SweepPoint::new(n, 4, 4, 4, horizon.steps(n));
    Population::draw(2013, point, draw).expect("valid population")
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

fn main() {
    // `cargo bench` passes `--bench`; nothing to parse.
    println!("UCT, one decision at t = 0 from the start state, root parallelism off");
    println!(
        "{:>4} {:>5} {:>9} {:>14} {:>12}",
        "N", "tau", "rollouts", "seconds", "rollouts/s"
    );
    for (n, horizon, rollouts) in [
        (3, Horizon::PerPatient(10), 200_000u64),
        (10, Horizon::PerPatient(10), 20_000),
        (30, Horizon::Steps(20), 20_000),
    ] {
        let pop = population(n, horizon, 0);
        let patients: Vec<Patient> = (0..n).map(Patient::admit).collect();
        let config = UctConfig {
            budget: Budget::Rollouts(rollouts),
            exploration: 1.0,
            threads: 1,
            trials: None,
        };
        let times: Vec<f64> = (0..3)
            .map(|i| {
                let start = Instant::now();
                let (_, stats) = decide(&config, &patients, &pop.patients, 4, 0, pop.horizon(), i);
                assert_eq!(stats.rollouts, rollouts);
                start.elapsed().as_secs_f64()
            })
            .collect();
        let t = median(times);
        println!(
            "{n:>4} {:>5} {rollouts:>9} {t:>14.3} {:>12.0}",
            pop.horizon(),
            rollouts as f64 / t
        );
    }

    println!();
    println!("Exact optimum (and one mechanism's exact value), setup (a), draw 0, both cores");
    println!(
        "{:>4} {:>5} {:>12} {:>22}",
        "N", "tau", "optimum s", "regret-iterative s"
    );
    for n in [2u32, 3, 4, 5] {
        let pop = population(n, Horizon::PerPatient(10), 0);
        let runs = match n {
            2 | 3 => 5,
            4 => 3,
            _ => 1,
        };
        let opt: Vec<f64> = (0..runs)
            .map(|_| {
                let start = Instant::now();
                expected_average_reward(&pop, Objective::Optimal).expect("solves");
                start.elapsed().as_secs_f64()
            })
            .collect();
        let pol: Vec<f64> = (0..runs)
            .map(|_| {
                let start = Instant::now();
                expected_average_reward(
                    &pop,
                    Objective::Policy(auctioneer::Mechanism::RegretIterative),
                )
                .expect("solves");
                start.elapsed().as_secs_f64()
            })
            .collect();
        println!(
            "{n:>4} {:>5} {:>12.3} {:>22.3}",
            pop.horizon(),
            median(opt),
            median(pol)
        );
    }
}
