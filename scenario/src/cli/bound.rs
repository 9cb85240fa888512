//! `scenario bound`: the Lagrangian upper bound and every bid
//! mechanism's gap to it.

use super::{
    bid_mechanisms, check_figure, load_with_text, per_size_draw_mode, print_json, shard_cells,
    shard_out, write_shard, ShardArgs,
};
use anyhow::Result;
use scenario::output::partial::Results;
use scenario::sim::shard::{in_report_order, Command};
use scenario::{output::report, sim::experiment, Method, Scenario};
use std::path::{Path, PathBuf};

/// The command's flags.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The scenario file (TOML).
    pub file: PathBuf,
    #[arg(long)]
    pub json: bool,
    /// Also draw each mechanism's mean value against N with the bound
    /// as a line above them (a panel per belief mode and Poisson rate),
    /// SVG or PNG.
    #[arg(long, value_name = "FIG")]
    pub plot: Option<PathBuf>,
    /// With --shard: write the shard's rows to
    /// DIR/<scenario name>.bound.<K>-of-<N>.shard.json for `scenario merge`.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub shard: ShardArgs,
}

/// `scenario bound`: per size, draw and belief mode, the Lagrangian bound
/// (solved once per size and draw: it reads the true models only) and
/// each bid mechanism's Monte Carlo value over the scenario's trials.
pub fn run(args: Args) -> Result<()> {
    let (file, json, plot) = (args.file.as_path(), args.json, args.plot.as_deref());
    let (scenario, text) = load_with_text(file)?;
    let shard = args.shard.resolve()?;
    shard_out(
        shard,
        args.out.as_deref(),
        &[("--json", json), ("--plot", plot.is_some())],
    )?;
    check_figure("--plot", plot)?;
    // One draw's population at a time (the bound's tables are the size of
    // one more policy per patient): refused up front if it cannot fit.
    scenario::sim::budget::check_run(file, &scenario, 1)?;
    let mechanisms = bid_mechanisms(&scenario);
    // The bound reads the true models alone: solved once per size and
    // draw, beside every mode's mechanisms.
    let mut solved = None;
    let cells = shard_cells(file, &scenario, Command::Bound, shard);
    let tagged = per_size_draw_mode(file, &scenario, &cells, |size, draw, first, population| {
        if first {
            solved = Some(scenario::planners::bound::lagrangian_bound(population));
        }
        let bound = solved.clone().expect("the first mode solves it");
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
    if let (Some(shard), Some(out)) = (shard, args.out.as_deref()) {
        let results = Results::Bound(tagged);
        return write_shard(file, &text, &scenario, shard, cells, results, out);
    }
    emit(&scenario, &in_report_order(tagged), json, plot)
}

/// The document of `scenario bound` from its rows, in the reports' order:
/// the figure, then the JSON or the table. `scenario merge` prints a
/// sharded run's with it.
pub(crate) fn emit(
    scenario: &Scenario,
    rows: &[report::BoundRow],
    json: bool,
    plot: Option<&Path>,
) -> Result<()> {
    if let Some(fig) = plot {
        scenario::output::plot::plot_bound(scenario, rows, fig)?;
    }
    if json {
        return print_json(&report::bound_json(rows));
    }
    print!(
        "{}",
        report::bound_table(scenario, &bid_mechanisms(scenario), rows)
    );
    Ok(())
}
