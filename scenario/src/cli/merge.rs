//! `scenario merge`: a sharded run's shards put back together into the
//! whole run's document, by the very code the whole run prints it with.

use super::{bound, check_figure, input, optimum, run};
use anyhow::{bail, Result};
use scenario::output::partial::{self, MergedResults};
use scenario::sim::experiment;
use std::path::PathBuf;

/// The command's flags.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The directories holding the shards' files (*.shard.json), every
    /// shard of one sharded run, each exactly once.
    #[arg(required = true, value_name = "DIR")]
    pub dirs: Vec<PathBuf>,
    /// Print exactly one JSON document on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Of `run`'s shards: also write the results as CSV to
    /// DIR/<scenario name>.csv.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// The command's figure (`run`: mean ± std per mechanism; `optimum`:
    /// percentage of the optimum; `bound`: values under the bound), .svg or
    /// .png.
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// Of `run`'s shards: the compute time per allocation step.
    #[arg(long, value_name = "FILE")]
    pub plot_time: Option<PathBuf>,
    /// Of `run`'s shards: the reference of the paired differences, as
    /// `scenario run --against`.
    #[arg(long, value_name = "NAME")]
    pub against: Option<String>,
    /// Of `run`'s shards: the paired differences with their intervals.
    #[arg(long, value_name = "FILE")]
    pub plot_paired: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let figures = run::Figures {
        rewards: args.plot.as_deref(),
        step_times: args.plot_time.as_deref(),
        paired: args.plot_paired.as_deref(),
    };
    figures.check_names()?;
    let merged = partial::merge(&args.dirs)?;
    let scenario = &merged.scenario;
    let file = merged.file.as_path();
    match &merged.results {
        MergedResults::Run(results) => {
            figures.check_scenario(file, scenario)?;
            let against = run::reference(file, scenario, args.against.as_deref())?;
            let rows = experiment::statistics(scenario, against, results);
            run::emit(scenario, &rows, args.json, args.out.as_deref(), &figures)
        }
        MergedResults::Optimum(_) | MergedResults::Bound(_) => {
            let command = match merged.results {
                MergedResults::Optimum(_) => "optimum",
                _ => "bound",
            };
            for (flag, given) in [
                ("--out", args.out.is_some()),
                ("--plot-time", args.plot_time.is_some()),
                ("--plot-paired", args.plot_paired.is_some()),
                ("--against", args.against.is_some()),
            ] {
                if given {
                    bail!(input(format!(
                        "{flag}: only for shards of `scenario run`; these are of `scenario {command}`"
                    )));
                }
            }
            check_figure("--plot", args.plot.as_deref())?;
            match &merged.results {
                MergedResults::Optimum(rows) => {
                    optimum::emit(scenario, rows, args.json, args.plot.as_deref())
                }
                MergedResults::Bound(rows) => {
                    bound::emit(scenario, rows, args.json, args.plot.as_deref())
                }
                MergedResults::Run(_) => unreachable!("matched above"),
            }
        }
    }
}
