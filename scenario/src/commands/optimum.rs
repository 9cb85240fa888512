//! `scenario optimum`: the exact optimum and every mechanism's exact
//! value, for each size and draw of a small scenario.

use super::flags::{bid_mechanisms, input};
use super::sweep::{by_mechanism, per_size_draw_mode, whole};
use crate::output::report::{self, OptimumRow};
use crate::planners::optimum::{
    check_population, check_size, check_spaces, check_ward_size, expected_average_reward, Objective,
};
use crate::sim::experiment::{self, Cell};
use crate::sim::shard::{self, Tagged};
use crate::sim::{budget, calibrate};
use crate::{Method, Scenario};
use anyhow::Result;
use serde_json::Value;
use std::path::Path;

/// The standard error `scenario optimum` aims for, for the mean over a
/// size's draws, where a mode has no exact value (`beliefs = "learned"`):
/// each draw's Monte Carlo estimate runs until its standard error is below
/// this times the square root of the number of draws (or the most trials
/// allowed).
const OPTIMUM_MC_ERROR: f64 = 0.02;
const OPTIMUM_MC_TRIALS: u32 = 200_000;

/// Refused before anything runs, point by point so that the first size
/// refused is the one named: a size the solver does not take on, or one
/// this machine cannot hold. Every pathway of K positions has at least
/// the chain's states: on the paper's ward (docs/model.md §1.3) and
/// without named conditions every pathway has K positions; named ones may
/// be shorter. Beyond the paper's ward each draw's own states are then
/// counted, before anything is solved.
pub fn check(file: &Path, scenario: &Scenario) -> Result<()> {
    let mut counted = std::collections::HashSet::new();
    for point in &scenario.points() {
        // The draws are the sizes' alone (a rate or belief mode is no
        // stream coordinate): each is counted once.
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
            let checked = match budget::draw_spaces(scenario, *point, &per_resource, draw) {
                Some((spaces, ks)) => check_spaces(draw, &spaces, &ks).map_err(|e| e.to_string()),
                // A draw that cannot be made is drawn as the run draws
                // it, for its error.
                None => calibrate::draw(scenario.seed, *point, &scenario.ward, draw)
                    .map_err(|e| e.to_string())
                    .and_then(|p| check_population(&p).map_err(|e| e.to_string())),
            };
            checked.map_err(|e| input(format!("{}: {e}", file.display())))?;
        }
    }
    budget::check_optimum(file, scenario)?;
    Ok(())
}

/// The rows of `cells` (see [`per_size_draw_mode`]), `done` called after
/// each cell.
pub fn rows(
    file: &Path,
    scenario: &Scenario,
    cells: &[Cell],
    done: impl FnMut(),
) -> Result<Vec<Tagged<OptimumRow>>> {
    let mechanisms = bid_mechanisms(scenario);
    // The optimum does not depend on the belief mode: solve it once per
    // size and draw, and evaluate every mode's policies beside it.
    let mut optimal = f64::NAN;
    per_size_draw_mode(
        file,
        scenario,
        cells,
        done,
        |size, draw, first, population| {
            if first {
                optimal = expected_average_reward(population, Objective::Optimal)
                    .map_err(|e| input(format!("{}: {e}", file.display())))?;
            }
            let mode = population.point.beliefs;
            let per_draw_error = OPTIMUM_MC_ERROR * f64::from(scenario.draws).sqrt();
            let (values, errors) = by_mechanism(&mechanisms, |m| {
                // The heuristics never read a policy: every mode is
                // theirs exactly.
                if mode.stationary() || m.uses_attributes() {
                    Ok((
                        expected_average_reward(population, Objective::Policy(m))?,
                        None,
                    ))
                } else {
                    let e = experiment::monte_carlo(
                        population,
                        Method::Auction(m),
                        per_draw_error,
                        OPTIMUM_MC_TRIALS,
                    )?;
                    Ok((
                        e.mean,
                        Some(serde_json::json!({"error": e.error, "trials": e.trials})),
                    ))
                }
            })?;
            Ok(OptimumRow {
                patients: size.point.patients,
                rate: scenario.ward.rate_of(&size),
                beliefs: mode.name().to_string(),
                draw,
                optimal,
                values,
                errors,
            })
        },
    )
}

/// `scenario optimum FILE --json`'s document: the whole sweep, unsharded.
pub fn document(file: &Path) -> Result<Value> {
    whole(
        file,
        shard::Command::Optimum,
        check,
        |file, scenario, cells| rows(file, scenario, cells, || {}),
        report::optimum_json,
    )
}
