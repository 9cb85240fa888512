//! The experiment runner: every sweep point x draw x method x trial of a
//! scenario, in parallel, with results that do not depend on the number of
//! threads (every trial's outcome lands in its own slot and sums are taken in
//! a fixed order).
//!
//! A run goes in two stages, so that a sweep split across machines
//! (`crate::sim::shard`) ends in the very same numbers: [`run_cells`] runs
//! cells (a point and a draw) into raw per-trial results ([`CellResult`]),
//! and [`statistics`] turns every cell's raw results into the rows. The
//! whole run is both stages on every cell; `scenario merge` is the second
//! stage on the cells the shards ran.

use crate::config::method::Method;
use crate::config::{Scenario, SweepPoint};
use crate::sim::calibrate::DrawError;
use crate::sim::paired::{self, PairedDifference};
use crate::sim::simulate::Simulator;
use crate::world::population::Population;
use auctioneer::MechanismError;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// One row of a scenario's results: one sweep point and one method.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ResultRow {
    pub patients: u32,
    pub resources: u32,
    pub pathway_length: u32,
    pub horizon: u32,
    /// The Poisson arrival rate, patients per step (`[arrivals] rate`);
    /// absent (and left out of the JSON) without Poisson arrivals.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate: Option<f64>,
    /// The patients' belief mode (`paper`, `learned`, `calibrated`).
    pub beliefs: String,
    pub mechanism: String,
    /// Mean over draws of the draw's mean (over trials) average reward per
    /// patient.
    pub mean: f64,
    /// Sample standard deviation (divisor `draws - 1`) over draws of the same;
    /// 0 with one draw.
    pub std: f64,
    pub draws: u32,
    /// Trials per draw of this method (UCT may run fewer: `[uct] trials`).
    pub trials: u32,
    /// Compute time of this method's trials, summed over draws and trials
    /// (the per-draw MDP solves, shared by every method, are not included).
    pub seconds: f64,
    /// Allocation decisions made in all (one per step until everyone is
    /// discharged).
    pub decisions: u64,
    /// Mean seconds per allocation decision: forming the bids (or UCT's
    /// search) and running the mechanism, without the health moves.
    pub step_seconds: f64,
    /// The reference method of the paired difference (`scenario run
    /// --against`, `regret-iterative` by default).
    pub against: String,
    /// The paired difference from `against`: the mean over draws of the
    /// draw's mean over the trials both ran of (this method's trial reward -
    /// the reference's reward in the same trial). 0 in the reference's own
    /// row. See [`crate::sim::paired`].
    pub diff: f64,
    /// The low end of `diff`'s 95% two-stage bootstrap interval (draws, then
    /// trials within them).
    pub diff_low: f64,
    /// The high end of the same interval.
    pub diff_high: f64,
    /// Trials per draw that `diff` pairs: the fewer of this method's and the
    /// reference's.
    pub diff_trials: u32,
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("drawing the population for N = {patients}, draw {draw}: {source}")]
    Prior {
        patients: u32,
        draw: u32,
        source: DrawError,
    },
    #[error("{method} at N = {patients}, draw {draw}, trial {trial}: {source}")]
    Mechanism {
        method: Method,
        patients: u32,
        draw: u32,
        trial: u32,
        source: MechanismError,
    },
}

/// Trials per draw that `method` runs: all of them, except for UCT when
/// `[uct] trials` says fewer.
pub fn method_trials(scenario: &Scenario, method: Method) -> u32 {
    match (method, scenario.uct.trials) {
        (Method::Uct, Some(t)) => t,
        _ => scenario.trials,
    }
}

/// The number of trials a scenario runs in all, for progress reporting.
pub fn total_trials(scenario: &Scenario) -> u64 {
    let per_draw: u64 = scenario
        .mechanisms
        .iter()
        .map(|&m| u64::from(method_trials(scenario, m)))
        .sum();
    scenario.points().len() as u64 * u64::from(scenario.draws) * per_draw
}

/// One cell of a sweep: a point (its index in [`Scenario::points`]) and a
/// draw. The unit of work a shard takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Cell {
    pub point: usize,
    pub draw: u32,
}

/// Every cell of `scenario run`, in the order [`statistics`] reads them:
/// by point, then draw.
pub fn cells(scenario: &Scenario) -> Vec<Cell> {
    (0..scenario.points().len())
        .flat_map(|point| (0..scenario.draws).map(move |draw| Cell { point, draw }))
        .collect()
}

/// One method's trials in one cell, raw: trial `t` at index `t` of each.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodTrials {
    /// Each trial's average reward per patient.
    pub rewards: Vec<f64>,
    /// Each trial's compute seconds.
    pub seconds: Vec<f64>,
    /// Each trial's allocation decisions.
    pub decisions: Vec<u64>,
    /// Each trial's seconds spent in those decisions.
    pub decision_seconds: Vec<f64>,
}

/// One cell's raw results: per method, in the scenario's order, its trials.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellResult {
    pub cell: Cell,
    pub methods: Vec<MethodTrials>,
}

fn run_draw(
    scenario: &Scenario,
    point: SweepPoint,
    cell: Cell,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<CellResult, RunError> {
    let draw = cell.draw;
    let population = crate::sim::calibrate::draw(scenario.seed, point, &scenario.ward, draw)
        .map_err(|source| RunError::Prior {
            patients: point.point.patients,
            draw,
            source,
        })?;
    let mut methods = Vec::with_capacity(scenario.mechanisms.len());
    for &method in &scenario.mechanisms {
        let n_trials = method_trials(scenario, method);
        let trials: Vec<(f64, f64, (u64, f64))> = (0..n_trials)
            .into_par_iter()
            .map_init(
                || Simulator::with_uct(scenario.uct),
                |sim, trial| {
                    let start = Instant::now();
                    let outcome = sim
                        .run(&population, method, trial, false)
                        .map_err(|source| RunError::Mechanism {
                            method,
                            patients: point.point.patients,
                            draw,
                            trial,
                            source,
                        })?;
                    progress(1);
                    Ok((
                        outcome.average_reward(),
                        start.elapsed().as_secs_f64(),
                        sim.last_decisions(),
                    ))
                },
            )
            .collect::<Result<_, RunError>>()?;
        methods.push(MethodTrials {
            rewards: trials.iter().map(|t| t.0).collect(),
            seconds: trials.iter().map(|t| t.1).collect(),
            decisions: trials.iter().map(|t| t.2 .0).collect(),
            decision_seconds: trials.iter().map(|t| t.2 .1).collect(),
        });
    }
    Ok(CellResult { cell, methods })
}

/// Runs `cells` of the scenario, in parallel, into their raw results (in
/// the order of `cells`). `progress(k)` is called as `k` more trials finish,
/// from any thread.
pub fn run_cells(
    scenario: &Scenario,
    cells: &[Cell],
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Vec<CellResult>, RunError> {
    let points = scenario.points();
    cells
        .par_iter()
        .map(|&cell| run_draw(scenario, points[cell.point], cell, progress))
        .collect()
}

/// Whether `result` has the shape `scenario` gives its cell: one entry per
/// method, each with the method's trials in every list. `None` if so, else
/// what is wrong.
pub fn misshapen(scenario: &Scenario, result: &CellResult) -> Option<String> {
    if result.methods.len() != scenario.mechanisms.len() {
        return Some(format!(
            "{} methods, expected {}",
            result.methods.len(),
            scenario.mechanisms.len()
        ));
    }
    for (m, &method) in result.methods.iter().zip(&scenario.mechanisms) {
        let n = method_trials(scenario, method) as usize;
        let lens = [
            m.rewards.len(),
            m.seconds.len(),
            m.decisions.len(),
            m.decision_seconds.len(),
        ];
        if lens.iter().any(|&l| l != n) {
            return Some(format!("{method} has {lens:?} trials, expected {n}"));
        }
    }
    None
}

/// A Monte Carlo estimate of a policy's value on one draw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    pub mean: f64,
    /// The standard error of `mean`: the sample standard deviation over
    /// trials divided by the square root of their number.
    pub error: f64,
    pub trials: u32,
}

/// Trials per batch of [`monte_carlo`].
pub const MONTE_CARLO_BATCH: u32 = 1000;

/// The mean average reward per patient of `method` on `population`, over
/// trials `0, 1, ...` in batches of [`MONTE_CARLO_BATCH`], until the
/// standard error is below `target` or `max_trials` have run. For policies
/// with no exact value (`beliefs = "learned"`, whose policy depends on the
/// run's history). The same for any thread count.
pub fn monte_carlo(
    population: &Population,
    method: Method,
    target: f64,
    max_trials: u32,
) -> Result<Estimate, MechanismError> {
    let mut values: Vec<f64> = Vec::new();
    loop {
        let start = values.len() as u32;
        let end = (start + MONTE_CARLO_BATCH).min(max_trials.max(2));
        let batch: Vec<f64> = (start..end)
            .into_par_iter()
            .map_init(Simulator::new, |sim, trial| {
                sim.run(population, method, trial, false)
                    .map(|o| o.average_reward())
            })
            .collect::<Result<_, _>>()?;
        values.extend(batch);
        let (mean, std) = mean_std(&values);
        let error = std / (values.len() as f64).sqrt();
        if error < target || values.len() as u32 >= max_trials {
            return Ok(Estimate {
                mean,
                error,
                trials: values.len() as u32,
            });
        }
    }
}

pub use crate::sim::paired::mean_std;

/// Runs the whole scenario, with paired differences from
/// [`paired::default_reference`]. `progress(k)` is called as `k` more trials
/// finish, from any thread.
pub fn run(
    scenario: &Scenario,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Vec<ResultRow>, RunError> {
    let (against, _) = paired::default_reference(&scenario.mechanisms);
    run_against(scenario, against, progress)
}

/// Runs the whole scenario, with every row's paired difference from
/// `against`, which must be one of the scenario's methods.
///
/// # Panics
///
/// If the scenario does not list `against`.
pub fn run_against(
    scenario: &Scenario,
    against: Method,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Vec<ResultRow>, RunError> {
    let results = run_cells(scenario, &cells(scenario), progress)?;
    Ok(statistics(scenario, against, &results))
}

/// The rows of a run from its raw results: `results` holds every cell of
/// [`cells`], in that order, each of the shape the scenario gives it
/// ([`misshapen`]). The one place a run's statistics are computed, whether
/// the cells ran here or in shards.
///
/// # Panics
///
/// If the scenario does not list `against`, or `results` are not every
/// cell in order.
pub fn statistics(scenario: &Scenario, against: Method, results: &[CellResult]) -> Vec<ResultRow> {
    let reference = scenario
        .mechanisms
        .iter()
        .position(|&m| m == against)
        .unwrap_or_else(|| panic!("the scenario does not list {against}"));
    let points = scenario.points();
    let all = cells(scenario);
    assert!(
        results.len() == all.len() && results.iter().zip(&all).all(|(r, c)| r.cell == *c),
        "the results are not every cell of the scenario in order"
    );
    let draws_of =
        |p: usize| &results[p * scenario.draws as usize..(p + 1) * scenario.draws as usize];
    // Every (point, method)'s bootstrap is sequential from the point's own
    // stream, so the intervals do not depend on the thread count either.
    let n_methods = scenario.mechanisms.len();
    let paired_jobs: Vec<(usize, usize)> = (0..points.len())
        .flat_map(|p| (0..n_methods).map(move |mi| (p, mi)))
        .collect();
    let differences: Vec<PairedDifference> = paired_jobs
        .par_iter()
        .map(|&(p, mi)| {
            let draws = draws_of(p);
            let trials_of = |m: usize| -> Vec<&[f64]> {
                draws
                    .iter()
                    .map(|d| d.methods[m].rewards.as_slice())
                    .collect()
            };
            paired::paired_difference(
                &trials_of(mi),
                &trials_of(reference),
                crate::world::seed::bootstrap_rng(scenario.seed, points[p].point),
            )
        })
        .collect();
    let mut rows = Vec::new();
    for (p, point) in points.iter().enumerate() {
        let draws = draws_of(p);
        for (mi, method) in scenario.mechanisms.iter().enumerate() {
            let difference = differences[p * n_methods + mi];
            let n_trials = method_trials(scenario, *method);
            let means: Vec<f64> = draws
                .iter()
                .map(|d| d.methods[mi].rewards.iter().sum::<f64>() / f64::from(n_trials))
                .collect();
            let (mean, std) = mean_std(&means);
            // Per draw, then over draws, as the sums were always taken.
            let (n_decisions, decision_seconds) = draws
                .iter()
                .map(|d| {
                    let m = &d.methods[mi];
                    m.decisions
                        .iter()
                        .zip(&m.decision_seconds)
                        .fold((0, 0.0), |(n, s), (dn, ds)| (n + dn, s + ds))
                })
                .fold((0, 0.0), |(n, s), (dn, ds)| (n + dn, s + ds));
            rows.push(ResultRow {
                patients: point.point.patients,
                resources: point.point.resources,
                pathway_length: point.point.pathway_length,
                horizon: point.horizon,
                rate: scenario.ward.rate_of(point),
                beliefs: point.beliefs.name().to_string(),
                mechanism: method.name().to_string(),
                mean,
                std,
                draws: scenario.draws,
                trials: n_trials,
                seconds: draws
                    .iter()
                    .map(|d| d.methods[mi].seconds.iter().sum::<f64>())
                    .sum(),
                decisions: n_decisions,
                step_seconds: if n_decisions > 0 {
                    decision_seconds / n_decisions as f64
                } else {
                    0.0
                },
                against: against.name().to_string(),
                diff: difference.diff,
                diff_low: difference.low,
                diff_high: difference.high,
                diff_trials: difference.trials,
            });
        }
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// A row's every field but the two clocks (`seconds`, `step_seconds`),
    /// the numbers as bits.
    fn key(r: &ResultRow) -> String {
        let bits = |x: f64| format!("{:016x}", x.to_bits());
        format!(
            "{} {} {} {} {:?} {} {} {} {} {} {} {} {} {} {} {} {}",
            r.patients,
            r.resources,
            r.pathway_length,
            r.horizon,
            r.rate.map(f64::to_bits),
            r.beliefs,
            r.mechanism,
            bits(r.mean),
            bits(r.std),
            r.draws,
            r.trials,
            r.decisions,
            r.against,
            bits(r.diff),
            bits(r.diff_low),
            bits(r.diff_high),
            r.diff_trials
        )
    }

    fn scenario(name: &str, rate: &str) -> Scenario {
        let text = format!(
            r#"
name = "{name}"
patients = [3, 6]
resources = 3
conditions = 2
pathway_length = 2
horizon = 10
draws = 2
trials = 4
mechanisms = ["regret-iterative", "regret-single", "fcfs"]
seed = 41

[arrivals]
rate = {rate}
"#
        );
        Scenario::parse(&text, Path::new("r.toml")).expect("valid")
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let s = crate::sim::simulate::tests::scenario(vec![2, 5, 8], 3, 7);
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool")
                .install(|| super::run(&s, &|_| {}).expect("runs"))
        };
        let one = run(1);
        let three = run(3);
        assert_eq!(one.len(), three.len());
        for (a, b) in one.iter().zip(&three) {
            assert_eq!(
                a.mean.to_bits(),
                b.mean.to_bits(),
                "{} N={}",
                a.mechanism,
                a.patients
            );
            assert_eq!(a.std.to_bits(), b.std.to_bits());
            // The paired bootstrap too: its picks come from the point's
            // stream, not from whichever thread ran the row.
            for (x, y) in [
                (a.diff, b.diff),
                (a.diff_low, b.diff_low),
                (a.diff_high, b.diff_high),
            ] {
                assert_eq!(x.to_bits(), y.to_bits(), "{} N={}", a.mechanism, a.patients);
            }
        }
    }

    /// A swept rate changes no stream: at each rate the sweep's rows are,
    /// bit for bit and in order, those of a file of that rate alone (with
    /// another name: the name enters no stream).
    #[test]
    fn a_swept_rate_gives_each_rate_the_rows_of_its_own_file() {
        let sweep = run(&scenario("sweep", "[0.3, 1.5, 4]"), &|_| {}).expect("runs");
        assert_eq!(sweep.len(), 3 * 2 * 3);
        for (i, rate) in [0.3, 1.5, 4.0].into_iter().enumerate() {
            let single = run(&scenario("single", &format!("{rate:?}")), &|_| {}).expect("runs");
            let block: Vec<String> = sweep[i * 6..(i + 1) * 6].iter().map(key).collect();
            let own: Vec<String> = single.iter().map(key).collect();
            assert_eq!(block, own, "rate {rate}");
            assert!(single.iter().all(|r| r.rate == Some(rate)));
        }
        // The rate matters: the same draws arrive otherwise.
        assert!(
            (0..6).any(|j| sweep[j].mean != sweep[12 + j].mean),
            "the rows at 0.3 and at 4 are alike"
        );
    }

    #[test]
    fn rows_without_poisson_arrivals_have_no_rate() {
        let text = scenario("plain", "1");
        let mut plain = text.clone();
        plain.ward = crate::config::Ward::default();
        let rows = run(&plain, &|_| {}).expect("runs");
        assert!(rows.iter().all(|r| r.rate.is_none()));
        let doc = serde_json::to_value(&rows[0]).expect("json");
        assert!(doc.get("rate").is_none(), "{doc}");
        let rated = serde_json::to_value(&run(&text, &|_| {}).expect("runs")[0]).expect("json");
        assert_eq!(rated["rate"], 1.0);
    }

    #[test]
    fn std_is_the_sample_standard_deviation() {
        assert_eq!(mean_std(&[3.0]), (3.0, 0.0));
        let (mean, std) = mean_std(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(mean, 2.5);
        assert!((std - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
    }
}
