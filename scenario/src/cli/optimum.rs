//! `scenario optimum`: the exact optimum and every mechanism's exact
//! value, for each size and draw of a small scenario.

use super::{
    bid_mechanisms, check_figure, load_with_text, print_json, progress, shard_cells, shard_out,
    write_shard, ShardArgs,
};
use anyhow::Result;
use scenario::commands::optimum;
use scenario::output::partial::Results;
use scenario::sim::shard::{in_report_order, Command};
use scenario::{output::report, Scenario};
use std::path::{Path, PathBuf};

/// The command's flags.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The scenario file (TOML); its sizes must be small (N up to 5 with
    /// K = 4: at most 20,000,000 joint states).
    pub file: PathBuf,
    #[arg(long)]
    pub json: bool,
    /// Also draw each mechanism's percentage of the optimum against N
    /// (a panel per belief mode and Poisson rate), SVG or PNG.
    #[arg(long, value_name = "FIG")]
    pub plot: Option<PathBuf>,
    /// With --shard: write the shard's rows to
    /// DIR/<scenario name>.optimum.<K>-of-<N>.shard.json for `scenario merge`.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub shard: ShardArgs,
}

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
    optimum::check(file, &scenario)?;
    let cells = shard_cells(file, &scenario, Command::Optimum, shard);
    let bar = progress(cells.len());
    let tagged = optimum::rows(file, &scenario, &cells, || bar.inc(1))?;
    bar.finish_and_clear();
    if let (Some(shard), Some(out)) = (shard, args.out.as_deref()) {
        let results = Results::Optimum(tagged);
        return write_shard(file, &text, &scenario, shard, cells, results, out);
    }
    emit(&scenario, &in_report_order(tagged), json, plot)
}

/// The document of `scenario optimum` from its rows, in the reports'
/// order: the figure, then the JSON or the table. `scenario merge` prints
/// a sharded run's with it.
pub(crate) fn emit(
    scenario: &Scenario,
    rows: &[report::OptimumRow],
    json: bool,
    plot: Option<&Path>,
) -> Result<()> {
    let mechanisms = bid_mechanisms(scenario);
    if let Some(fig) = plot {
        let points = report::optimum_percentages(scenario, &mechanisms, rows);
        scenario::output::plot::plot_optimum_percent(scenario, &points, fig)?;
    }
    if json {
        return print_json(&report::optimum_json(rows));
    }
    print!("{}", report::optimum_table(scenario, &mechanisms, rows));
    Ok(())
}
