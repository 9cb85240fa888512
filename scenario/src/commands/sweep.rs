//! The loop of `optimum` and `bound`: each cell (a size and a draw) and
//! each of the scenario's belief modes, one population each.

use super::flags::input;
use crate::sim::experiment::Cell;
use crate::sim::{calibrate, shard::Tagged};
use crate::{Population, Scenario, SweepPoint};
use anyhow::Result;
use std::path::Path;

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
