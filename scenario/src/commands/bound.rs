//! `scenario bound`: the Lagrangian upper bound and every bid
//! mechanism's gap to it.

use super::flags::bid_mechanisms;
use super::sweep::{by_mechanism, per_size_draw_mode, whole};
use crate::output::report::{self, BoundRow};
use crate::planners::bound::lagrangian_bound;
use crate::sim::budget;
use crate::sim::experiment::{self, Cell};
use crate::sim::shard::{self, Tagged};
use crate::{Method, Scenario};
use anyhow::{bail, Result};
use serde_json::Value;
use std::path::Path;

/// One draw's population at a time (the bound's tables are the size of
/// one more policy per patient): refused up front if it cannot fit.
pub fn check(file: &Path, scenario: &Scenario) -> Result<()> {
    budget::check_run(file, scenario, 1)?;
    Ok(())
}

/// Per size, draw and belief mode of `cells`, the Lagrangian bound (solved
/// once per size and draw: it reads the true models only) and each bid
/// mechanism's Monte Carlo value over the scenario's trials; `done` called
/// after each cell.
pub fn rows(
    file: &Path,
    scenario: &Scenario,
    cells: &[Cell],
    done: impl FnMut(),
) -> Result<Vec<Tagged<BoundRow>>> {
    let mechanisms = bid_mechanisms(scenario);
    let mut solved = None;
    per_size_draw_mode(
        file,
        scenario,
        cells,
        done,
        |size, draw, first, population| {
            if first {
                solved = Some(lagrangian_bound(population));
            }
            let Some(bound) = solved.clone() else {
                bail!("the first belief mode of a draw solves its bound");
            };
            let (values, errors) = by_mechanism(&mechanisms, |m| {
                let e =
                    experiment::monte_carlo(population, Method::Auction(m), 0.0, scenario.trials)?;
                Ok((e.mean, Some(serde_json::json!(e.error))))
            })?;
            Ok(BoundRow {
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
        },
    )
}

/// `scenario bound FILE --json`'s document: the whole sweep, unsharded.
pub fn document(file: &Path) -> Result<Value> {
    whole(
        file,
        shard::Command::Bound,
        check,
        |file, scenario, cells| rows(file, scenario, cells, || {}),
        report::bound_json,
    )
}
