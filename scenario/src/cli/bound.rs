//! `scenario bound`: the Lagrangian upper bound and every bid
//! mechanism's gap to it.

use super::{
    bid_mechanisms, check_figure, load_with_text, print_json, progress, shard_cells, shard_out,
    write_shard, ShardArgs,
};
use anyhow::Result;
use scenario::commands::bound;
use scenario::output::partial::Results;
use scenario::sim::shard::{in_report_order, Command};
use scenario::{output::report, Scenario};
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
/// and each bid mechanism's Monte Carlo value (`scenario::commands::bound`).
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
    bound::check(file, &scenario)?;
    let cells = shard_cells(file, &scenario, Command::Bound, shard);
    let bar = progress(cells.len());
    let tagged = bound::rows(file, &scenario, &cells, || bar.inc(1))?;
    bar.finish_and_clear();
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
