//! `scenario run`: the experiment a scenario file describes, whole or one
//! shard of it.

use super::{
    check_figure, input, load_with_text, print_json, refuse_with_shard, shard_cells, write_shard,
    ShardArgs,
};
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use scenario::output::partial::Results;
use scenario::sim::experiment::ResultRow;
use scenario::sim::shard::Command;
use scenario::{output::report, sim::experiment, Method, Scenario};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// The command's flags.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The scenario file (TOML).
    pub file: PathBuf,
    /// Print exactly one JSON document on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also write the results as CSV to DIR/<scenario name>.csv; with
    /// --shard, the shard's raw results to
    /// DIR/<scenario name>.run.<K>-of-<N>.shard.json instead.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Worker threads (default: one per core). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Draw the paper-style figure (mean ± std per mechanism against the
    /// swept parameter) to FILE (.svg or .png).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// Draw the compute time per allocation step per mechanism to FILE
    /// (.svg or .png).
    #[arg(long, value_name = "FILE")]
    pub plot_time: Option<PathBuf>,
    /// The reference of the paired differences: each method's trials
    /// against this method's same trials (default: regret-iterative, or
    /// the first method listed if the scenario does not list it).
    #[arg(long, value_name = "NAME")]
    pub against: Option<String>,
    /// Draw each method's paired difference from the reference, with its
    /// 95% bootstrap interval, against the swept parameter to FILE (.svg
    /// or .png).
    #[arg(long, value_name = "FILE")]
    pub plot_paired: Option<PathBuf>,
    #[command(flatten)]
    pub shard: ShardArgs,
}

pub fn run(args: Args) -> Result<()> {
    let figures = Figures {
        rewards: args.plot.as_deref(),
        step_times: args.plot_time.as_deref(),
        paired: args.plot_paired.as_deref(),
    };
    run_experiment(
        &args.file,
        args.json,
        args.out.as_deref(),
        args.threads,
        figures,
        args.against.as_deref(),
        &args.shard,
    )
}

/// The figures `scenario run` (and `scenario merge` of its shards) draws
/// after its run.
pub(crate) struct Figures<'a> {
    pub(crate) rewards: Option<&'a Path>,
    pub(crate) step_times: Option<&'a Path>,
    pub(crate) paired: Option<&'a Path>,
}

impl Figures<'_> {
    fn any(&self) -> bool {
        self.rewards.is_some() || self.step_times.is_some() || self.paired.is_some()
    }

    /// Refuses a figure that cannot be drawn, before any work is done.
    pub(crate) fn check_names(&self) -> Result<()> {
        for (flag, path) in [
            ("--plot", self.rewards),
            ("--plot-time", self.step_times),
            ("--plot-paired", self.paired),
        ] {
            check_figure(flag, path)?;
        }
        Ok(())
    }

    /// Refuses a figure the scenario cannot have.
    pub(crate) fn check_scenario(&self, file: &Path, scenario: &Scenario) -> Result<()> {
        if self.paired.is_some() && scenario.mechanisms.len() < 2 {
            bail!(input(format!(
                "--plot-paired: {} lists one mechanism, so there is no difference to draw",
                file.display()
            )));
        }
        if self.any() {
            scenario::output::plot::check_axis(scenario)
                .map_err(|e| input(format!("{}: {e}", file.display())))?;
        }
        Ok(())
    }
}

/// The reference of the paired differences: `--against NAME`, which the
/// scenario must list, or the default (with a note on stderr when the
/// scenario does not list `regret-iterative`).
pub(crate) fn reference(file: &Path, scenario: &Scenario, against: Option<&str>) -> Result<Method> {
    let Some(name) = against else {
        let (method, is_default) = scenario::sim::paired::default_reference(&scenario.mechanisms);
        if !is_default {
            eprintln!(
                "note: {} does not list {}: paired differences are from {method}, the first method listed (--against NAME to choose)",
                file.display(),
                scenario::sim::paired::DEFAULT_REFERENCE
            );
        }
        return Ok(method);
    };
    let method = Method::from_name(name).ok_or_else(|| {
        input(format!(
            "--against: unknown mechanism \"{name}\" (known: {})",
            Method::names().join(", ")
        ))
    })?;
    if !scenario.mechanisms.contains(&method) {
        let listed: Vec<&str> = scenario.mechanisms.iter().map(|m| m.name()).collect();
        bail!(input(format!(
            "--against: \"{name}\" is not among the mechanisms of {} ({})",
            file.display(),
            listed.join(", ")
        )));
    }
    Ok(method)
}

fn run_experiment(
    file: &Path,
    json: bool,
    out: Option<&Path>,
    threads: Option<usize>,
    figures: Figures<'_>,
    against: Option<&str>,
    shard_args: &ShardArgs,
) -> Result<()> {
    let (scenario, text) = load_with_text(file)?;
    let shard = shard_args.resolve()?;
    let against = match shard {
        None => Some(reference(file, &scenario, against)?),
        Some(_) => {
            refuse_with_shard(&[
                ("--json", json),
                ("--plot", figures.rewards.is_some()),
                ("--plot-time", figures.step_times.is_some()),
                ("--plot-paired", figures.paired.is_some()),
                ("--against", against.is_some()),
            ])?;
            if out.is_none() {
                bail!(input(
                    "--shard: needs --out DIR, where the shard's file goes"
                ));
            }
            None
        }
    };
    // Check the figures' names before spending the run's time.
    figures.check_names()?;
    figures.check_scenario(file, &scenario)?;
    if let Some(threads) = threads {
        if threads == 0 {
            bail!(input("--threads: expected at least 1, found 0"));
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
            .context("setting up the worker threads")?;
    }
    let threads_now = rayon::current_num_threads();
    scenario::sim::budget::check_run(file, &scenario, threads_now)?;
    if let Some(note) = scenario::sim::budget::work_note(file, &scenario, threads_now) {
        eprintln!("{note}");
    }
    let cells = shard_cells(file, &scenario, Command::Run, shard);
    let per_draw: u64 = scenario
        .mechanisms
        .iter()
        .map(|&m| u64::from(experiment::method_trials(&scenario, m)))
        .sum();
    let total = cells.len() as u64 * per_draw;
    let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
    if !std::io::stderr().is_terminal() {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} trials, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message(scenario.name.clone());
    let results = experiment::run_cells(&scenario, &cells, &|k| bar.inc(k))?;
    bar.finish_and_clear();
    match (shard, against, out) {
        (Some(shard), _, Some(out)) => write_shard(
            file,
            &text,
            &scenario,
            shard,
            cells,
            Results::Run(results),
            out,
        ),
        (_, Some(against), _) => {
            let rows = experiment::statistics(&scenario, against, &results);
            emit(&scenario, &rows, json, out, &figures)
        }
        _ => unreachable!("a shard has --out; a whole run has a reference"),
    }
}

/// The document of a run from its rows: the CSV with --out, the JSON or
/// the table on stdout, then the figures. `scenario merge` prints a
/// sharded run's with it.
pub(crate) fn emit(
    scenario: &Scenario,
    rows: &[ResultRow],
    json: bool,
    out: Option<&Path>,
    figures: &Figures<'_>,
) -> Result<()> {
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(format!("{}.csv", scenario.name));
        std::fs::write(&path, report::results_csv(rows))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if json {
        print_json(&report::results_json(&scenario.name, rows))?;
    } else {
        print!(
            "{}",
            report::results_table(&scenario.name, &scenario.mechanisms, rows)
        );
    }
    // The figures come last, so that a figure that cannot be written loses
    // none of the results printed above.
    if let Some(p) = figures.rewards {
        scenario::output::plot::plot_rewards(scenario, rows, p)?;
    }
    if let Some(p) = figures.step_times {
        scenario::output::plot::plot_step_times(scenario, rows, p)?;
    }
    if let Some(p) = figures.paired {
        scenario::output::plot::plot_paired(scenario, rows, p)?;
    }
    Ok(())
}
