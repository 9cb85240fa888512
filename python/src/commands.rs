//! The `scenario` command's documents, built as the command line builds
//! them: the same checks in the same order, so the same one-line error for
//! the same bad input, and the same `serde_json::Value` it prints.
//!
//! The command line's own functions live in the `scenario` binary
//! (`scenario/src/cli/`), which a library cannot call; these are their
//! copies, kept line for line, and the pytest suite holds each against the
//! binary's output. Moving them into the `scenario` library, for both to
//! call, removes the copies.

use agent::belief::BeliefMode;
use anyhow::{bail, Result};
use auctioneer::{Allocator, Mechanism};
use scenario::config::bids::BidMatrix;
use scenario::world::trial::{self, FlagError, Sizes};
use scenario::{output::report, sim::experiment, Method, Population, Scenario, Simulator};
use std::path::Path;

/// The size flags as the command line takes them (`--patients`,
/// `--resources`, `--pathway-length`, `--beliefs`, `--rate`).
#[derive(Clone, Debug, Default)]
pub struct SizeArgs {
    pub patients: u32,
    pub resources: Option<u32>,
    pub pathway_length: Option<u32>,
    pub beliefs: Option<String>,
    pub rate: Option<f64>,
}

impl SizeArgs {
    pub fn sizes(&self) -> Result<Sizes, FlagError> {
        let beliefs = match &self.beliefs {
            None => None,
            Some(name) => Some(
                name.parse::<BeliefMode>()
                    .map_err(|e| FlagError(format!("--beliefs: {e}")))?,
            ),
        };
        Ok(Sizes {
            patients: self.patients,
            resources: self.resources,
            pathway_length: self.pathway_length,
            beliefs,
            rate: self.rate,
        })
    }
}

/// An error in what the user gave: the command line's exit status 2.
pub fn input(msg: impl Into<String>) -> anyhow::Error {
    FlagError(msg.into()).into()
}

/// `--mechanism NAME`, any method.
pub fn method(name: &str) -> Result<Method> {
    Method::from_name(name).ok_or_else(|| {
        input(format!(
            "--mechanism: unknown mechanism \"{name}\" (known: {})",
            Method::names().join(", ")
        ))
    })
}

/// `--mechanism NAME` where only a bid mechanism will do (the ward).
pub fn bid_mechanism(name: &str) -> Result<Mechanism> {
    match method(name)? {
        Method::Auction(m) => Ok(m),
        Method::Uct => bail!(input(
            "--mechanism: uct is a centralised planner that reads every patient's model; the ward runs the bid mechanisms only"
        )),
    }
}

/// The population for the size flags, checked against the scenario.
pub fn population(
    file: &Path,
    scenario: &Scenario,
    size: &SizeArgs,
    draw: u32,
) -> Result<Population> {
    let point = trial::point(file, scenario, size.sizes()?)?;
    trial::check_draw(file, scenario, draw)?;
    scenario::sim::budget::check_trial(file, scenario, point, true)?;
    scenario::sim::calibrate::draw(scenario.seed, point, &scenario.ward, draw)
        .map_err(|e| input(format!("{}: {e}", file.display())))
}

/// The population of the scenario's `index`-th sweep point
/// (`Scenario::points` order).
pub fn population_at(
    file: &Path,
    scenario: &Scenario,
    index: usize,
    draw: u32,
) -> Result<Population> {
    let points = scenario.points();
    let Some(&point) = points.get(index) else {
        bail!(input(format!(
            "point: {index} is out of range: {} has {} sweep points (0..{})",
            file.display(),
            points.len(),
            points.len()
        )));
    };
    trial::check_draw(file, scenario, draw)?;
    scenario::sim::budget::check_trial(file, scenario, point, true)?;
    scenario::sim::calibrate::draw(scenario.seed, point, &scenario.ward, draw)
        .map_err(|e| input(format!("{}: {e}", file.display())))
}

/// `scenario simulate FILE ... --json`.
pub fn simulate(
    file: &Path,
    size: &SizeArgs,
    mechanism: &str,
    draw: u32,
    trial: u32,
) -> Result<serde_json::Value> {
    let scenario = Scenario::load(file)?;
    let method = method(mechanism)?;
    trial::check_trial(file, &scenario, trial)?;
    if method == Method::Uct {
        scenario::planners::uct::check_patients(size.patients)
            .map_err(|m| input(format!("--patients: {m}")))?;
    }
    let population = population(file, &scenario, size, draw)?;
    let outcome = Simulator::with_uct(scenario.uct).run(&population, method, trial, true)?;
    Ok(report::simulate_json(
        size.patients,
        method,
        draw,
        trial,
        &outcome,
    ))
}

/// One trial of a population already drawn: `scenario simulate --json`'s
/// document for it.
pub fn simulate_population(
    population: &Population,
    uct: scenario::planners::uct::UctConfig,
    method: Method,
    trial: u32,
) -> Result<serde_json::Value> {
    if method == Method::Uct {
        scenario::planners::uct::check_patients(population.n_patients() as u32)
            .map_err(|m| input(format!("--patients: {m}")))?;
    }
    let outcome = Simulator::with_uct(uct).run(population, method, trial, true)?;
    Ok(report::simulate_json(
        population.n_patients() as u32,
        method,
        population.draw,
        trial,
        &outcome,
    ))
}

/// `scenario inspect FILE ... --json`.
pub fn inspect(file: &Path, size: &SizeArgs, draw: u32, patient: u32) -> Result<serde_json::Value> {
    let scenario = Scenario::load(file)?;
    if patient >= size.patients {
        bail!(input(format!(
            "--patient: {patient} is out of range for --patients {} (0..{})",
            size.patients, size.patients
        )));
    }
    let population = population(file, &scenario, size, draw)?;
    Ok(report::inspect_json(&population, patient as usize))
}

/// `scenario allocate --mechanism NAME FILE --json`, on a matrix already
/// parsed (`file` names it in errors).
pub fn allocate(mechanism: &str, file: &Path, matrix: &BidMatrix) -> Result<serde_json::Value> {
    let Method::Auction(mechanism) = method(mechanism)? else {
        bail!(input(
            "--mechanism: uct plans over the joint state of a population and cannot allocate from a bid matrix"
        ));
    };
    let attributes = match (&matrix.attributes, mechanism) {
        (Some(a), _) => a.clone(),
        (None, Mechanism::SickestFirst) => bail!(input(format!(
            "{}: sickest-first needs an `attributes` list with each patient's health and criticality",
            file.display()
        ))),
        (None, _) => (0..matrix.n_patients as u32)
            .map(|i| protocol::PublicAttributes {
                arrival: i,
                health: protocol::Health::Sick,
                criticality: 1.0,
            })
            .collect(),
    };
    let grants = Allocator::new()
        .allocate(
            mechanism,
            matrix.n_patients,
            matrix.n_resources,
            &matrix.bids,
            &attributes,
        )
        .map_err(|e| input(format!("{}: {e}", file.display())))?
        .to_vec();
    let amount = |g: &protocol::Grant| matrix.amount(g.patient, g.resource).unwrap_or(0.0);
    let total: f64 = grants.iter().map(amount).sum();
    let assignment: Vec<_> = grants
        .iter()
        .map(|g| serde_json::json!({"patient": g.patient, "resource": g.resource, "amount": amount(g)}))
        .collect();
    Ok(serde_json::json!({
        "mechanism": mechanism.name(),
        "assignment": assignment,
        "total": total,
    }))
}

/// The standard error `scenario optimum` aims for where a mode has no
/// exact value, and the most trials it allows (the command line's
/// constants).
const OPTIMUM_MC_ERROR: f64 = 0.02;
const OPTIMUM_MC_TRIALS: u32 = 200_000;

/// The bid mechanisms a scenario lists.
fn bid_mechanisms(scenario: &Scenario) -> Vec<Mechanism> {
    scenario
        .mechanisms
        .iter()
        .filter_map(|m| match m {
            Method::Auction(m) => Some(*m),
            Method::Uct => None,
        })
        .collect()
}

/// `row(size, draw, first, population)` for each size, draw and belief
/// mode, in the order the reports read: by size, then mode, then draw.
fn per_size_draw_mode<R>(
    file: &Path,
    scenario: &Scenario,
    mut row: impl FnMut(scenario::SweepPoint, u32, bool, &Population) -> Result<R>,
) -> Result<Vec<R>> {
    let sizes: Vec<_> = scenario
        .points()
        .into_iter()
        .filter(|p| p.beliefs == scenario.beliefs[0])
        .collect();
    let mut rows = Vec::new();
    for size in &sizes {
        let mut by_mode: Vec<Vec<R>> = (0..scenario.beliefs.len()).map(|_| Vec::new()).collect();
        for draw in 0..scenario.draws {
            for (mi, &mode) in scenario.beliefs.iter().enumerate() {
                let population = scenario::sim::calibrate::draw(
                    scenario.seed,
                    size.with_beliefs(mode),
                    &scenario.ward,
                    draw,
                )
                .map_err(|e| input(format!("{}: {e}", file.display())))?;
                by_mode[mi].push(row(*size, draw, mi == 0, &population)?);
            }
        }
        rows.extend(by_mode.into_iter().flatten());
    }
    Ok(rows)
}

/// `scenario bound FILE --json`.
pub fn bound(file: &Path) -> Result<serde_json::Value> {
    let scenario = Scenario::load(file)?;
    scenario::sim::budget::check_run(file, &scenario, 1)?;
    let mechanisms = bid_mechanisms(&scenario);
    let mut solved = None;
    let rows = per_size_draw_mode(file, &scenario, |size, draw, first, population| {
        if first {
            solved = Some(scenario::planners::bound::lagrangian_bound(population));
        }
        let Some(bound) = solved.clone() else {
            bail!("the first belief mode of a draw solves its bound");
        };
        let mut values = serde_json::Map::new();
        let mut errors = serde_json::Map::new();
        for &m in &mechanisms {
            let e = experiment::monte_carlo(population, Method::Auction(m), 0.0, scenario.trials)?;
            values.insert(m.name().to_string(), serde_json::json!(e.mean));
            errors.insert(m.name().to_string(), serde_json::json!(e.error));
        }
        Ok(report::BoundRow {
            patients: size.point.patients,
            resources: size.point.resources,
            pathway_length: size.point.pathway_length,
            horizon: size.horizon,
            rate: scenario.ward.rate_of(&size),
            beliefs: population.point.beliefs.name().to_string(),
            draw,
            bound,
            values,
            errors,
        })
    })?;
    Ok(report::bound_json(&rows))
}

/// `scenario optimum FILE --json`.
pub fn optimum(file: &Path) -> Result<serde_json::Value> {
    use scenario::planners::optimum::{
        check_population, check_size, check_spaces, check_ward_size, expected_average_reward,
        Objective,
    };
    let scenario = Scenario::load(file)?;
    let mut counted = std::collections::HashSet::new();
    for point in &scenario.points() {
        if !counted.insert(point.point) {
            continue;
        }
        let n = point.point.patients as usize;
        let shortest = scenario
            .ward
            .conditions
            .iter()
            .map(|c| c.pathway.len() as u32)
            .min();
        match shortest {
            None => check_size(n, point.point.pathway_length),
            Some(shortest) => check_ward_size(n, shortest),
        }
        .map_err(|e| input(format!("{}: {e}", file.display())))?;
        if scenario.ward.is_spec() {
            continue;
        }
        let per_resource = scenario.ward.durations.of(point.point.resources);
        for draw in 0..scenario.draws {
            let checked =
                match scenario::sim::budget::draw_spaces(&scenario, *point, &per_resource, draw) {
                    Some((spaces, ks)) => {
                        check_spaces(draw, &spaces, &ks).map_err(|e| e.to_string())
                    }
                    None => {
                        scenario::sim::calibrate::draw(scenario.seed, *point, &scenario.ward, draw)
                            .map_err(|e| e.to_string())
                            .and_then(|p| check_population(&p).map_err(|e| e.to_string()))
                    }
                };
            checked.map_err(|e| input(format!("{}: {e}", file.display())))?;
        }
    }
    scenario::sim::budget::check_optimum(file, &scenario)?;
    let mechanisms = bid_mechanisms(&scenario);
    let mut optimal = f64::NAN;
    let rows = per_size_draw_mode(file, &scenario, |size, draw, first, population| {
        if first {
            optimal = expected_average_reward(population, Objective::Optimal)
                .map_err(|e| input(format!("{}: {e}", file.display())))?;
        }
        let mode = population.point.beliefs;
        let mut values = serde_json::Map::new();
        let mut errors = serde_json::Map::new();
        let per_draw_error = OPTIMUM_MC_ERROR * f64::from(scenario.draws).sqrt();
        for &m in &mechanisms {
            if mode.stationary() || m.uses_attributes() {
                let v = expected_average_reward(population, Objective::Policy(m))?;
                values.insert(m.name().to_string(), serde_json::json!(v));
            } else {
                let e = experiment::monte_carlo(
                    population,
                    Method::Auction(m),
                    per_draw_error,
                    OPTIMUM_MC_TRIALS,
                )?;
                values.insert(m.name().to_string(), serde_json::json!(e.mean));
                errors.insert(
                    m.name().to_string(),
                    serde_json::json!({"error": e.error, "trials": e.trials}),
                );
            }
        }
        Ok(report::OptimumRow {
            patients: size.point.patients,
            rate: scenario.ward.rate_of(&size),
            beliefs: mode.name().to_string(),
            draw,
            optimal,
            values,
            errors,
        })
    })?;
    Ok(report::optimum_json(&rows))
}
