//! `scenario run`: the experiment a scenario file describes.

use super::{check_figure, input, print_json};
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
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
    /// Also write the results as CSV to DIR/<scenario name>.csv.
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
}

/// The figures `scenario run` draws after its run.
pub fn run(args: Args) -> Result<()> {
    run_experiment(
        &args.file,
        args.json,
        args.out.as_deref(),
        args.threads,
        Figures {
            rewards: args.plot.as_deref(),
            step_times: args.plot_time.as_deref(),
            paired: args.plot_paired.as_deref(),
        },
        args.against.as_deref(),
    )
}

struct Figures<'a> {
    rewards: Option<&'a Path>,
    step_times: Option<&'a Path>,
    paired: Option<&'a Path>,
}

/// The reference of the paired differences: `--against NAME`, which the
/// scenario must list, or the default (with a note on stderr when the
/// scenario does not list `regret-iterative`).
fn reference(file: &Path, scenario: &Scenario, against: Option<&str>) -> Result<Method> {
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
) -> Result<()> {
    let scenario = Scenario::load(file)?;
    let against = reference(file, &scenario, against)?;
    let Figures {
        rewards: plot,
        step_times: plot_time,
        paired: plot_paired,
    } = figures;
    // Check the figures' names before spending the run's time.
    for (flag, path) in [
        ("--plot", plot),
        ("--plot-time", plot_time),
        ("--plot-paired", plot_paired),
    ] {
        check_figure(flag, path)?;
    }
    if plot_paired.is_some() && scenario.mechanisms.len() < 2 {
        bail!(input(format!(
            "--plot-paired: {} lists one mechanism, so there is no difference to draw",
            file.display()
        )));
    }
    if plot.is_some() || plot_time.is_some() || plot_paired.is_some() {
        scenario::output::plot::check_axis(&scenario)
            .map_err(|e| input(format!("{}: {e}", file.display())))?;
    }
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
    let total = experiment::total_trials(&scenario);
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
    let rows = experiment::run_against(&scenario, against, &|k| bar.inc(k))?;
    bar.finish_and_clear();
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(format!("{}.csv", scenario.name));
        std::fs::write(&path, report::results_csv(&rows))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if json {
        print_json(&report::results_json(&scenario.name, &rows))?;
    } else {
        print!(
            "{}",
            report::results_table(&scenario.name, &scenario.mechanisms, &rows)
        );
    }
    // The figures come last, so that a figure that cannot be written loses
    // none of the results printed above.
    if let Some(p) = plot {
        scenario::output::plot::plot_rewards(&scenario, &rows, p)?;
    }
    if let Some(p) = plot_time {
        scenario::output::plot::plot_step_times(&scenario, &rows, p)?;
    }
    if let Some(p) = plot_paired {
        scenario::output::plot::plot_paired(&scenario, &rows, p)?;
    }
    Ok(())
}
