//! The loop of `optimum` and `bound`: each cell (a size and a draw) and
//! each of the scenario's belief modes, one population each; each
//! mechanism's value in a row; and the whole, unsharded document.

use super::flags::input;
use crate::sim::experiment::Cell;
use crate::sim::shard::{self, Command};
use crate::sim::{calibrate, shard::Tagged};
use crate::{Population, Scenario, SweepPoint};
use anyhow::Result;
use auctioneer::Mechanism;
use serde_json::{Map, Value};
use std::path::Path;

/// A command's whole document, unsharded: the scenario loaded and
/// `check`ed, every cell of `command`'s `rows`, in report order, through
/// `json`.
pub fn whole<R>(
    file: &Path,
    command: Command,
    check: impl FnOnce(&Path, &Scenario) -> Result<()>,
    rows: impl FnOnce(&Path, &Scenario, &[Cell]) -> Result<Vec<Tagged<R>>>,
    json: impl FnOnce(&[R]) -> Value,
) -> Result<Value> {
    let scenario = Scenario::load(file)?;
    check(file, &scenario)?;
    let cells = shard::all_cells(&scenario, command);
    let tagged = rows(file, &scenario, &cells)?;
    Ok(json(&shard::in_report_order(tagged)))
}

/// Each mechanism's value, and its error where `value` gives one, as a
/// row's `values` and `errors` maps (by mechanism name).
pub fn by_mechanism(
    mechanisms: &[Mechanism],
    mut value: impl FnMut(Mechanism) -> Result<(f64, Option<Value>)>,
) -> Result<(Map<String, Value>, Map<String, Value>)> {
    let mut values = Map::new();
    let mut errors = Map::new();
    for &m in mechanisms {
        let (v, e) = value(m)?;
        values.insert(m.name().to_string(), serde_json::json!(v));
        if let Some(e) = e {
            errors.insert(m.name().to_string(), e);
        }
    }
    Ok((values, errors))
}

/// `row(size, draw, first, population)` for each of `cells` (a size and
/// a draw, `crate::sim::shard::size_cells`) and each belief mode of the
/// scenario, in file order; `first` is true for the first, so that what
/// does not depend on the mode is computed once per size and draw. Each
/// row is tagged with its cell and mode, for
/// `crate::sim::shard::in_report_order` (the whole run) or a shard's file.
/// `done` is called after each cell (the command line's progress bar).
pub fn per_size_draw_mode<R>(
    file: &Path,
    scenario: &Scenario,
    cells: &[Cell],
    mut done: impl FnMut(),
    mut row: impl FnMut(SweepPoint, u32, bool, &Population) -> Result<R>,
) -> Result<Vec<Tagged<R>>> {
    let points = scenario.points();
    let mut rows = Vec::new();
    for &cell in cells {
        let size = points[cell.point];
        for (mode, &beliefs) in scenario.beliefs.iter().enumerate() {
            let population = calibrate::draw(
                scenario.seed,
                size.with_beliefs(beliefs),
                &scenario.ward,
                cell.draw,
            )
            .map_err(|e| input(format!("{}: {e}", file.display())))?;
            rows.push(Tagged {
                cell,
                mode,
                row: row(size, cell.draw, mode == 0, &population)?,
            });
        }
        done();
    }
    Ok(rows)
}
