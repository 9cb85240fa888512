//! The `scenario` command: runs experiments, single trials, inspections and
//! one-step allocations. It parses arguments, sets up tracing and calls the
//! library; every error is one line naming what was wrong.

use agent::belief::BeliefMode;
use anyhow::{bail, Context, Result};
use auctioneer::{Allocator, Mechanism};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use protocol::input::InputError;
use scenario::bids::BidMatrix;
use scenario::trial::{self, FlagError, Sizes, Trial};
use scenario::{experiment, report, Method, Population, Scenario, Simulator};
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Coordinated-MDP resource allocation: patients bid their expected regret
/// for scarce hospital resources, and an auctioneer allocates.
#[derive(Parser, Debug)]
#[command(name = "scenario", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the experiment a scenario file describes and print its table.
    Run {
        /// The scenario file (TOML).
        file: PathBuf,
        /// Print exactly one JSON document on stdout instead of a table.
        #[arg(long)]
        json: bool,
        /// Also write the results as CSV to DIR/<scenario name>.csv.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Worker threads (default: one per core). Results do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// Draw the paper-style figure (mean ± std per mechanism against the
        /// swept parameter) to FILE (.svg or .png).
        #[arg(long, value_name = "FILE")]
        plot: Option<PathBuf>,
        /// Draw the compute time per allocation step per mechanism to FILE
        /// (.svg or .png).
        #[arg(long, value_name = "FILE")]
        plot_time: Option<PathBuf>,
        /// The reference of the paired differences: each method's trials
        /// against this method's same trials (default: regret-iterative, or
        /// the first method listed if the scenario does not list it).
        #[arg(long, value_name = "NAME")]
        against: Option<String>,
        /// Draw each method's paired difference from the reference, with its
        /// 95% bootstrap interval, against the swept parameter to FILE (.svg
        /// or .png).
        #[arg(long, value_name = "FILE")]
        plot_paired: Option<PathBuf>,
    },
    /// Run one trial of one mechanism and print every reward and allocation.
    Simulate(TrialArgs),
    /// Print one patient's drawn model and its solved MDP.
    Inspect {
        file: PathBuf,
        #[command(flatten)]
        size: SizeArgs,
        #[arg(long)]
        draw: u32,
        /// The patient's index, below N.
        #[arg(long)]
        patient: u32,
        #[arg(long)]
        json: bool,
    },
    /// Run one trial as real processes: the auctioneer and N agent
    /// processes over zenoh on this machine. With --json it prints the same
    /// document as `simulate`, then exits non-zero if any process failed.
    Launch(LaunchArgs),
    /// Write one trial's deployment: DIR/ward.json (the run's public facts,
    /// for the auctioneer), one DIR/patient-<p>.json card per patient (its
    /// private model and health uniforms, for its agent alone, mode 0600),
    /// the credentials (DIR/users.txt, DIR/zenoh/<user>.json5, 0600), the
    /// router's access control (DIR/router.json5), with --tls DIR/tls/, and
    /// DIR/compose.yml (a compose override with one agent service per
    /// patient).
    Deploy(DeployArgs),
    /// Recompute a run from the auctioneer's log and its deployment's
    /// cards alone: play every logged step's rounds again with the
    /// mechanism on the answers the cards give (exit 1 if the log's grants
    /// differ), and print the document `simulate` prints (for a run without
    /// faults, exactly `simulate`'s).
    Replay {
        /// The auctioneer's JSON-lines log (`launch --log FILE`, or the
        /// auctioneer's own).
        log: PathBuf,
        /// The deployment the run was started from (`scenario deploy --out
        /// DIR`): DIR/ward.json and DIR/patient-<p>.json.
        #[arg(long = "deploy", value_name = "DIR")]
        deployment: PathBuf,
        /// Print exactly one JSON document (`simulate`'s).
        #[arg(long)]
        json: bool,
    },
    /// Soak the networked system under a nemesis: run wards of the
    /// scenario back to back (trial 0, 1, ... of draw 0, each its own run
    /// through its own `scenario router`) for MINUTES, finishing the run
    /// under way. Runs are back to back because a run ends as soon as every
    /// patient is discharged (each patient's pathway completes), usually far
    /// sooner than the horizon (soak.toml at N = 10: about 20 of 1000 steps;
    /// a patient whose regret stays zero may wait until near the horizon,
    /// which bounds the run). A seeded nemesis SIGKILLs the router, the
    /// auctioneer or an agent about every --fault-every-ms and restarts it
    /// with the same arguments after 200-1000 ms; recovery is the time from
    /// the kill to the log's next allocation in which some patient took
    /// part. Each run's log, collected
    /// rewards and allocations are checked against `scenario replay`'s
    /// outcome and every exit status against 0, and each role's peak RSS in
    /// the last minute against the first (at most 10% growth, for a soak of
    /// 3 minutes or more). Exit 1 if any check fails.
    Soak(SoakArgs),
    /// Run a plain zenoh router (multicast scouting off) until SIGINT or
    /// SIGTERM, for runs whose processes are its clients.
    Router {
        #[command(flatten)]
        zenoh: net::ZenohArgs,
    },
    /// Collect a deployed run's reports, as the deployment's `collector`
    /// (`scenario deploy --collector`), reading the auctioneer's log as it
    /// grows; once the log finishes and every report is in, print the
    /// trial (with --json, exactly `scenario simulate --json`'s document
    /// when nothing was lost). Killed and started again mid-run, it still
    /// gets every report: the agents hand theirs over at the end.
    Collect(CollectArgs),
    /// Exact optimum and exact mechanism values by dynamic programming over
    /// the joint state, for each size and draw of a small scenario.
    Optimum {
        /// The scenario file (TOML); its sizes must be small (N up to 5 with
        /// K = 4: at most 20,000,000 joint states).
        file: PathBuf,
        #[arg(long)]
        json: bool,
        /// Also draw each mechanism's percentage of the optimum against N
        /// (a panel per belief mode and Poisson rate), SVG or PNG.
        #[arg(long, value_name = "FIG")]
        plot: Option<PathBuf>,
    },
    /// The Lagrangian upper bound on the optimum, for each size and draw
    /// of any scenario, and every bid mechanism's gap to it.
    Bound {
        /// The scenario file (TOML).
        file: PathBuf,
        #[arg(long)]
        json: bool,
        /// Also draw each mechanism's mean value against N with the bound
        /// as a line above them (a panel per belief mode and Poisson rate),
        /// SVG or PNG.
        #[arg(long, value_name = "FIG")]
        plot: Option<PathBuf>,
    },
    /// Allocate one step from an explicit bid matrix (JSON).
    Allocate {
        /// The mechanism, by name.
        #[arg(long)]
        mechanism: String,
        /// `{"bids": [[7, 8, 9, 10], [1, 3, null, 7], ...]}`: rows are
        /// patients in arrival order, columns resources, null for no bid.
        file: PathBuf,
        #[arg(long)]
        json: bool,
    },
}

/// The size of the population to draw.
#[derive(clap::Args, Debug)]
struct SizeArgs {
    /// The number of patients N.
    #[arg(long)]
    patients: u32,
    /// The number of resources M; needed only when the scenario sweeps it.
    #[arg(long)]
    resources: Option<u32>,
    /// The pathway length K; needed only when the scenario sweeps it.
    #[arg(long)]
    pathway_length: Option<u32>,
    /// The belief mode (paper, learned, calibrated); needed only when the
    /// scenario sweeps `beliefs`.
    #[arg(long)]
    beliefs: Option<String>,
    /// The Poisson arrival rate, patients per step (any valid rate, like
    /// --patients); needed only when the scenario sweeps `[arrivals] rate`.
    #[arg(long, value_name = "R", allow_negative_numbers = true)]
    rate: Option<f64>,
}

impl SizeArgs {
    fn sizes(&self) -> Result<Sizes, FlagError> {
        let beliefs = match &self.beliefs {
            None => None,
            Some(name) => Some(
                name.parse::<BeliefMode>()
                    .map_err(|e| FlagError(format!("--beliefs: {e}")))?,
            ),
        };
        Ok(Sizes {
            patients: self.patients,
            resources: self.resources,
            pathway_length: self.pathway_length,
            beliefs,
            rate: self.rate,
        })
    }
}

/// An error in what the user gave (a flag, or a flag against the
/// scenario): exit status 2.
fn input(msg: impl Into<String>) -> anyhow::Error {
    FlagError(msg.into()).into()
}

fn main() -> ExitCode {
    net::init_tracing();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            let is_input = e
                .chain()
                .any(|c| c.is::<InputError>() || c.is::<FlagError>());
            ExitCode::from(if is_input { 2 } else { 1 })
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run {
            file,
            json,
            out,
            threads,
            plot,
            plot_time,
            against,
            plot_paired,
        } => run_experiment(
            &file,
            json,
            out.as_deref(),
            threads,
            Figures {
                rewards: plot.as_deref(),
                step_times: plot_time.as_deref(),
                paired: plot_paired.as_deref(),
            },
            against.as_deref(),
        ),
        Command::Simulate(args) => simulate(&args),
        Command::Inspect {
            file,
            size,
            draw,
            patient,
            json,
        } => inspect(&file, &size, draw, patient, json),
        Command::Launch(args) => launch(args),
        Command::Deploy(args) => deploy(&args),
        Command::Replay {
            log,
            deployment,
            json,
        } => replay(&log, &deployment, json),
        Command::Router { zenoh } => router(&zenoh),
        Command::Collect(args) => collect(&args),
        Command::Soak(args) => soak(&args),
        Command::Optimum { file, json, plot } => optimum(&file, json, plot.as_deref()),
        Command::Bound { file, json, plot } => bound(&file, json, plot.as_deref()),
        Command::Allocate {
            mechanism,
            file,
            json,
        } => allocate(&mechanism, &file, json),
    }
}

fn print_json(value: &serde_json::Value) -> Result<()> {
    let mut stdout = std::io::stdout().lock();
    serde_json::to_writer(&mut stdout, value)?;
    writeln!(stdout)?;
    Ok(())
}

/// Refuses a figure `flag` names unless it ends in .svg or .png, before
/// any work is done.
fn check_figure(flag: &str, path: Option<&Path>) -> Result<()> {
    match path {
        Some(p) if !matches!(p.extension().and_then(|e| e.to_str()), Some("svg" | "png")) => {
            bail!(input(format!(
                "{flag}: {} must end in .svg or .png",
                p.display()
            )))
        }
        _ => Ok(()),
    }
}

/// The figures `scenario run` draws after its run.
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
        let (method, is_default) = scenario::paired::default_reference(&scenario.mechanisms);
        if !is_default {
            eprintln!(
                "note: {} does not list {}: paired differences are from {method}, the first method listed (--against NAME to choose)",
                file.display(),
                scenario::paired::DEFAULT_REFERENCE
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
        scenario::plot::check_axis(&scenario)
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
    scenario::budget::check_run(file, &scenario, threads_now)?;
    if let Some(note) = scenario::budget::work_note(file, &scenario, threads_now) {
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
        scenario::plot::plot_rewards(&scenario, &rows, p)?;
    }
    if let Some(p) = plot_time {
        scenario::plot::plot_step_times(&scenario, &rows, p)?;
    }
    if let Some(p) = plot_paired {
        scenario::plot::plot_paired(&scenario, &rows, p)?;
    }
    Ok(())
}

fn method(name: &str) -> Result<Method> {
    Method::from_name(name).ok_or_else(|| {
        input(format!(
            "--mechanism: unknown mechanism \"{name}\" (known: {})",
            Method::names().join(", ")
        ))
    })
}

/// The population for the size flags, checked against the scenario.
fn population(file: &Path, scenario: &Scenario, size: &SizeArgs, draw: u32) -> Result<Population> {
    let point = trial::point(file, scenario, size.sizes()?)?;
    trial::check_draw(file, scenario, draw)?;
    scenario::budget::check_trial(file, scenario, point, true)?;
    scenario::calibrate::draw(scenario.seed, point, &scenario.ward, draw)
        .map_err(|e| input(format!("{}: {e}", file.display())))
}

fn simulate(args: &TrialArgs) -> Result<()> {
    let TrialArgs {
        file,
        size,
        mechanism,
        draw,
        trial,
        json,
        plot,
    } = args;
    let (file, draw, trial, json) = (file.as_path(), *draw, *trial, *json);
    let scenario = Scenario::load(file)?;
    check_figure("--plot", plot.as_deref())?;
    let method = method(mechanism)?;
    trial::check_trial(file, &scenario, trial)?;
    if method == Method::Uct {
        scenario::uct::check_patients(size.patients)
            .map_err(|m| input(format!("--patients: {m}")))?;
    }
    let population = population(file, &scenario, size, draw)?;
    let outcome = Simulator::with_uct(scenario.uct).run(&population, method, trial, true)?;
    if json {
        print_json(&report::simulate_json(
            size.patients,
            method,
            draw,
            trial,
            &outcome,
        ))?;
    } else {
        print!(
            "{}",
            report::trial_text(size.patients, method, draw, trial, &outcome)
        );
    }
    // The figure comes last, so that one that cannot be written loses none
    // of the trial printed above.
    if let Some(fig) = plot {
        let names = (0..population.n_resources())
            .map(|r| scenario.ward.name(r))
            .collect();
        let ward = WardFacts {
            durations: &population.durations,
            arrivals: &population.arrivals,
            names,
        };
        draw_timeline(&population.point, method, draw, trial, &outcome, &ward, fig)?;
    }
    Ok(())
}

/// What a timeline draws of the ward: each resource's duration and label,
/// each patient's arrival (empty: one step each, everybody at step 0).
struct WardFacts<'a> {
    durations: &'a [u32],
    arrivals: &'a [u32],
    names: Vec<String>,
}

/// `--plot FILE` of `simulate` and `launch`: the trial's ward timeline.
fn draw_timeline(
    point: &scenario::SweepPoint,
    method: Method,
    draw: u32,
    trial: u32,
    outcome: &scenario::TrialOutcome,
    ward: &WardFacts,
    fig: &Path,
) -> Result<()> {
    use scenario::timeline::{self, Timeline};
    let mut timeline = Timeline::of_trial(
        point,
        method,
        draw,
        trial,
        outcome,
        ward.durations,
        ward.arrivals,
    );
    if !ward.names.is_empty() {
        timeline.resource_names = ward.names.clone();
    }
    timeline::draw_timeline(&timeline, fig)?;
    Ok(())
}

fn inspect(file: &Path, size: &SizeArgs, draw: u32, patient: u32, json: bool) -> Result<()> {
    let scenario = Scenario::load(file)?;
    if patient >= size.patients {
        bail!(input(format!(
            "--patient: {patient} is out of range for --patients {} (0..{})",
            size.patients, size.patients
        )));
    }
    let population = population(file, &scenario, size, draw)?;
    let doc = report::inspect_json(&population, patient as usize);
    if json {
        print_json(&doc)
    } else {
        println!("{}", serde_json::to_string_pretty(&doc)?);
        Ok(())
    }
}

/// The standard error `scenario optimum` aims for, for the mean over a
/// size's draws, where a mode has no exact value (`beliefs = "learned"`):
/// each draw's Monte Carlo estimate runs until its standard error is below
/// this times the square root of the number of draws (or the most trials
/// allowed).
const OPTIMUM_MC_ERROR: f64 = 0.02;
const OPTIMUM_MC_TRIALS: u32 = 200_000;

/// The bid mechanisms a scenario lists (UCT's policy is randomised: it has
/// no exact value and no place beside a bound).
fn bid_mechanisms(scenario: &Scenario) -> Vec<Mechanism> {
    scenario
        .mechanisms
        .iter()
        .filter_map(|m| match m {
            Method::Auction(m) => Some(*m),
            Method::Uct => None,
        })
        .collect()
}

/// `row(size, draw, first, population)` for each size (once, whatever the
/// belief modes), draw and belief mode, in the order the reports read:
/// by size, then mode, then draw. Within a draw the modes come in file
/// order, and `first` is true for the first, so that what does not depend
/// on the mode is computed once per size and draw. A progress bar counts
/// sizes x draws on a terminal.
fn per_size_draw_mode<R>(
    file: &Path,
    scenario: &Scenario,
    mut row: impl FnMut(scenario::SweepPoint, u32, bool, &Population) -> Result<R>,
) -> Result<Vec<R>> {
    let sizes: Vec<_> = scenario
        .points()
        .into_iter()
        .filter(|p| p.beliefs == scenario.beliefs[0])
        .collect();
    let total = sizes.len() as u64 * u64::from(scenario.draws);
    let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
    if !std::io::stderr().is_terminal() {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    let mut rows = Vec::new();
    for size in &sizes {
        let mut by_mode: Vec<Vec<R>> = (0..scenario.beliefs.len()).map(|_| Vec::new()).collect();
        for draw in 0..scenario.draws {
            for (mi, &mode) in scenario.beliefs.iter().enumerate() {
                let population = scenario::calibrate::draw(
                    scenario.seed,
                    size.with_beliefs(mode),
                    &scenario.ward,
                    draw,
                )
                .map_err(|e| input(format!("{}: {e}", file.display())))?;
                by_mode[mi].push(row(*size, draw, mi == 0, &population)?);
            }
            bar.inc(1);
        }
        rows.extend(by_mode.into_iter().flatten());
    }
    bar.finish_and_clear();
    Ok(rows)
}

/// `scenario bound`: per size, draw and belief mode, the Lagrangian bound
/// (solved once per size and draw: it reads the true models only) and
/// each bid mechanism's Monte Carlo value over the scenario's trials.
fn bound(file: &Path, json: bool, plot: Option<&Path>) -> Result<()> {
    let scenario = Scenario::load(file)?;
    check_figure("--plot", plot)?;
    // One draw's population at a time (the bound's tables are the size of
    // one more policy per patient): refused up front if it cannot fit.
    scenario::budget::check_run(file, &scenario, 1)?;
    let mechanisms = bid_mechanisms(&scenario);
    // The bound reads the true models alone: solved once per size and
    // draw, beside every mode's mechanisms.
    let mut solved = None;
    let rows = per_size_draw_mode(file, &scenario, |size, draw, first, population| {
        if first {
            solved = Some(scenario::bound::lagrangian_bound(population));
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
    if let Some(fig) = plot {
        scenario::plot::plot_bound(&scenario, &rows, fig)?;
    }
    if json {
        return print_json(&report::bound_json(&rows));
    }
    print!("{}", report::bound_table(&scenario, &mechanisms, &rows));
    Ok(())
}

fn optimum(file: &Path, json: bool, plot: Option<&Path>) -> Result<()> {
    use scenario::optimum::{
        check_population, check_size, check_spaces, check_ward_size, expected_average_reward,
        Objective,
    };
    let scenario = Scenario::load(file)?;
    check_figure("--plot", plot)?;
    // Refused before anything runs, point by point so that the first size
    // refused is the one named: a size the solver does not take on, or one
    // this machine cannot hold. Every pathway of K positions has at least
    // the chain's states: on the paper's ward (docs/model.md §1.3) and
    // without named conditions every pathway has K positions; named ones
    // may be shorter. Beyond the paper's ward each draw's own states are then counted, before anything
    // is solved.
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
            let checked =
                match scenario::budget::draw_spaces(&scenario, *point, &per_resource, draw) {
                    Some((spaces, ks)) => {
                        check_spaces(draw, &spaces, &ks).map_err(|e| e.to_string())
                    }
                    // A draw that cannot be made is drawn as the run draws
                    // it, for its error.
                    None => scenario::calibrate::draw(scenario.seed, *point, &scenario.ward, draw)
                        .map_err(|e| e.to_string())
                        .and_then(|p| check_population(&p).map_err(|e| e.to_string())),
                };
            checked.map_err(|e| input(format!("{}: {e}", file.display())))?;
        }
    }
    scenario::budget::check_optimum(file, &scenario)?;
    let mechanisms = bid_mechanisms(&scenario);
    // The optimum does not depend on the belief mode: solve it once per
    // size and draw, and evaluate every mode's policies beside it.
    let mut optimal = f64::NAN;
    let rows = per_size_draw_mode(file, &scenario, |size, draw, first, population| {
        if first {
            optimal = expected_average_reward(population, Objective::Optimal)
                .map_err(|e| input(format!("{}: {e}", file.display())))?;
        }
        let mode = population.point.beliefs;
        let mut values = serde_json::Map::new();
        let mut errors = serde_json::Map::new();
        let per_draw_error = OPTIMUM_MC_ERROR * f64::from(scenario.draws).sqrt();
        for &m in &mechanisms {
            // The heuristics never read a policy: every mode is
            // theirs exactly.
            if mode.stationary() || m.uses_attributes() {
                let v = expected_average_reward(population, Objective::Policy(m))?;
                values.insert(m.name().to_string(), serde_json::json!(v));
            } else {
                let e = experiment::monte_carlo(
                    population,
                    Method::Auction(m),
                    per_draw_error,
                    OPTIMUM_MC_TRIALS,
                )?;
                values.insert(m.name().to_string(), serde_json::json!(e.mean));
                errors.insert(
                    m.name().to_string(),
                    serde_json::json!({"error": e.error, "trials": e.trials}),
                );
            }
        }
        Ok(report::OptimumRow {
            patients: size.point.patients,
            rate: scenario.ward.rate_of(&size),
            beliefs: mode.name().to_string(),
            draw,
            optimal,
            values,
            errors,
        })
    })?;
    if let Some(fig) = plot {
        let points = report::optimum_percentages(&scenario, &mechanisms, &rows);
        scenario::plot::plot_optimum_percent(&scenario, &points, fig)?;
    }
    if json {
        return print_json(&report::optimum_json(&rows));
    }
    print!("{}", report::optimum_table(&scenario, &mechanisms, &rows));
    Ok(())
}

fn allocate(mechanism: &str, file: &Path, json: bool) -> Result<()> {
    let Method::Auction(mechanism) = method(mechanism)? else {
        bail!(input(
            "--mechanism: uct plans over the joint state of a population and cannot allocate from a bid matrix"
        ));
    };
    let matrix = BidMatrix::load(file)?;
    let attributes = match (&matrix.attributes, mechanism) {
        (Some(a), _) => a.clone(),
        (None, Mechanism::SickestFirst) => bail!(input(format!(
            "{}: sickest-first needs an `attributes` list with each patient's health and criticality",
            file.display()
        ))),
        (None, _) => (0..matrix.n_patients as u32)
            .map(|i| protocol::PublicAttributes {
                arrival: i,
                health: protocol::Health::Sick,
                criticality: 1.0,
            })
            .collect(),
    };
    let grants = Allocator::new()
        .allocate(
            mechanism,
            matrix.n_patients,
            matrix.n_resources,
            &matrix.bids,
            &attributes,
        )
        .map_err(|e| input(format!("{}: {e}", file.display())))?
        .to_vec();
    let amount = |g: &protocol::Grant| matrix.amount(g.patient, g.resource).unwrap_or(0.0);
    let total: f64 = grants.iter().map(amount).sum();
    if json {
        let assignment: Vec<_> = grants
            .iter()
            .map(|g| serde_json::json!({"patient": g.patient, "resource": g.resource, "amount": amount(g)}))
            .collect();
        return print_json(&serde_json::json!({
            "mechanism": mechanism.name(),
            "assignment": assignment,
            "total": total,
        }));
    }
    println!("{mechanism}:");
    for g in &grants {
        println!(
            "  patient {} -> resource {} ({})",
            g.patient,
            g.resource,
            amount(g)
        );
    }
    println!("total {total}");
    Ok(())
}

/// One trial of one mechanism on one draw: what `simulate` and `launch` share.
#[derive(clap::Args, Debug)]
struct TrialArgs {
    /// The scenario file (TOML).
    file: PathBuf,
    #[command(flatten)]
    size: SizeArgs,
    /// The mechanism, by name (regret-iterative, fcfs, ...).
    #[arg(long)]
    mechanism: String,
    /// The draw index, below the scenario's `draws`.
    #[arg(long)]
    draw: u32,
    /// The trial index, below the scenario's `trials`.
    #[arg(long)]
    trial: u32,
    /// Print exactly one JSON document (`launch` prints the one `simulate`
    /// prints).
    #[arg(long)]
    json: bool,
    /// Also draw the trial as a ward timeline to FILE (.svg or .png): a row
    /// per patient with its health at each step, its resource uses, its
    /// arrival and its discharge.
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
}

/// `scenario launch`'s flags: the trial, and how the processes connect.
#[derive(clap::Args, Debug)]
struct LaunchArgs {
    #[command(flatten)]
    trial: TrialArgs,
    /// Join this zenoh router (such as tls/HOST:7447) instead of making
    /// the auctioneer the router on a free loopback port. Needs --deploy:
    /// the router enforces that deployment's router.json5.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Option<String>,
    /// The run id (default: a fresh one).
    #[arg(long)]
    run: Option<String>,
    /// Keep the auctioneer's JSON-lines log in FILE.
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// Milliseconds to pause between steps, to watch a run.
    #[arg(long, value_name = "MS", default_value_t = 0)]
    pace_ms: u64,
    /// Milliseconds a round waits for an agent before taking it as resigned.
    #[arg(long, value_name = "MS", default_value_t = 10_000)]
    round_timeout_ms: u64,
    /// Seconds the auctioneer waits for every agent to join.
    #[arg(long, value_name = "SECONDS", default_value_t = 120)]
    join_timeout: u64,
    /// Milliseconds a process may be away (a patient's or the auctioneer's
    /// liveliness token gone) before the others give up on it.
    #[arg(long, value_name = "MS", default_value_t = 30_000)]
    grace_ms: u64,
    /// Seconds the whole run may take before every process is stopped.
    #[arg(long, value_name = "SECONDS", default_value_t = 1800)]
    timeout: u64,
    /// Give patient P the model in FILE (JSON, as a card's `model` field
    /// holds it) instead of the one the scenario draws (repeatable).
    #[arg(long = "model", value_name = "P=FILE")]
    models: Vec<String>,
    /// Run the processes of the deployment in DIR (`scenario deploy
    /// --collector`, with this trial's flags) with its credentials, instead
    /// of deploying into a private temporary directory.
    #[arg(long = "deploy", value_name = "DIR")]
    deployment: Option<PathBuf>,
}

/// `scenario collect`'s flags.
#[derive(clap::Args, Debug)]
struct CollectArgs {
    /// The deployment (`scenario deploy --collector --out DIR`): its
    /// DIR/ward.json, and DIR/zenoh/collector.json5 unless --zenoh-config
    /// names other credentials.
    #[arg(long = "deploy", value_name = "DIR")]
    deployment: PathBuf,
    /// The auctioneer's log (`auctioneer --log FILE`), read as it grows.
    #[arg(long, value_name = "FILE")]
    log: PathBuf,
    /// Print exactly one JSON document (`simulate`'s).
    #[arg(long)]
    json: bool,
    /// Seconds the whole run may take.
    #[arg(long, value_name = "SECONDS", default_value_t = 1800)]
    timeout: u64,
    /// Milliseconds to wait, after the log's finish record, for reports
    /// still missing (the agents' handovers).
    #[arg(long, value_name = "MS", default_value_t = 30_000)]
    grace_ms: u64,
    #[command(flatten)]
    zenoh: net::ZenohArgs,
}

/// `scenario soak`'s flags.
#[derive(clap::Args, Debug)]
struct SoakArgs {
    /// The scenario file (TOML), such as scenarios/soak.toml.
    file: PathBuf,
    #[command(flatten)]
    size: SizeArgs,
    /// How long to start new runs for, in minutes (fractions allowed); the
    /// run under way at the end is finished.
    #[arg(long)]
    minutes: f64,
    /// The bid mechanism (default: the scenario's first bid mechanism).
    #[arg(long)]
    mechanism: Option<String>,
    /// The nemesis's seed (default: the scenario's seed).
    #[arg(long)]
    seed: Option<u64>,
    /// The mean time between faults, in milliseconds, jittered by ±50%;
    /// 0: no nemesis.
    #[arg(long, value_name = "MS", default_value_t = 3000)]
    fault_every_ms: u64,
    /// Seconds one run may take before it is abandoned (a failed check).
    #[arg(long, value_name = "SECONDS", default_value_t = 900)]
    run_timeout: u64,
    /// The auctioneer's round and report deadlines, in milliseconds. A run
    /// whose every fault was shorter is checked against `simulate` too.
    #[arg(long, value_name = "MS", default_value_t = scenario::soak::ROUND_TIMEOUT_MS)]
    round_timeout_ms: u64,
    /// Print exactly one JSON document on stdout instead of a summary.
    #[arg(long)]
    json: bool,
}

/// `scenario deploy`'s flags: the trial, the run id and where to write.
#[derive(clap::Args, Debug)]
struct DeployArgs {
    /// The scenario file (TOML).
    file: PathBuf,
    #[command(flatten)]
    size: SizeArgs,
    /// The mechanism, by name (regret-iterative, fcfs, ...).
    #[arg(long)]
    mechanism: String,
    /// The draw index, below the scenario's `draws`.
    #[arg(long)]
    draw: u32,
    /// The trial index, below the scenario's `trials`.
    #[arg(long)]
    trial: u32,
    /// The run id (default: the scenario's name).
    #[arg(long)]
    run: Option<String>,
    /// The directory to write into (created, mode 0700, if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Give patient P the model in FILE (JSON, as a card's `model` field
    /// holds it) instead of the one the scenario draws (repeatable).
    #[arg(long = "model", value_name = "P=FILE")]
    models: Vec<String>,
    /// Also write credentials for the experimenter's report collector
    /// (`collector`, which may read every report), as `scenario launch
    /// --deploy DIR` needs.
    #[arg(long)]
    collector: bool,
    /// Encrypt every link with TLS: write the run's certificate authority
    /// and the router's certificate; endpoints become tls/HOST:PORT.
    #[arg(long)]
    tls: bool,
    /// Another host name or address the router's certificate is valid for,
    /// besides localhost, 127.0.0.1 and router (repeatable). Needs --tls.
    #[arg(long = "tls-host", value_name = "HOST", requires = "tls")]
    tls_hosts: Vec<String>,
    /// Put the patients from FROM on behind a second router, `router-b`,
    /// on another host, which joins the first over TLS (DIR/router-b.json5,
    /// and docker-compose.hosts.yml). Needs --tls.
    #[arg(long = "second-router", value_name = "FROM", requires = "tls")]
    second_router: Option<u32>,
    /// Another host name or address the second router's certificate is
    /// valid for, besides router-b (repeatable).
    #[arg(
        long = "second-router-host",
        value_name = "HOST",
        requires = "second_router"
    )]
    second_router_hosts: Vec<String>,
}

/// The bid mechanism a networked run uses: UCT reads every model, so it
/// cannot be deployed.
fn bid_mechanism(name: &str) -> Result<(Method, auctioneer::Mechanism)> {
    let method = method(name)?;
    match method {
        Method::Auction(m) => Ok((method, m)),
        Method::Uct => bail!(input(format!(
            "--mechanism: {method} is a centralised planner that reads every patient's model; only the bid mechanisms run as processes"
        ))),
    }
}

fn model_overrides(
    specs: &[String],
    trial: &Trial,
) -> Result<Vec<scenario::deploy::ModelOverride>> {
    let mut out: Vec<scenario::deploy::ModelOverride> = Vec::new();
    for spec in specs {
        let o = scenario::deploy::ModelOverride::parse(spec, trial).map_err(input)?;
        if out.iter().any(|x| x.patient == o.patient) {
            bail!(input(format!(
                "--model: patient {} is given twice",
                o.patient
            )));
        }
        out.push(o);
    }
    Ok(out)
}

fn deploy(args: &DeployArgs) -> Result<()> {
    let scenario = Scenario::load(&args.file)?;
    let (_, mechanism) = bid_mechanism(&args.mechanism)?;
    let run_name = args.run.clone().unwrap_or_else(|| scenario.name.clone());
    let run = protocol::keys::RunId::new(&run_name).map_err(|e| {
        input(format!(
            "--run: {e}{}",
            if args.run.is_none() {
                " (the default is the scenario's name: give --run)"
            } else {
                ""
            }
        ))
    })?;
    let seed = scenario.seed;
    let trial = Trial::resolve(
        &args.file,
        scenario,
        args.size.sizes()?,
        args.draw,
        args.trial,
    )?;
    scenario::budget::check_deploy(&args.file, &trial.scenario, trial.point)?;
    let models = model_overrides(&args.models, &trial)?;
    let trust_options = scenario::deploy::TrustOptions {
        collector: args.collector,
        tls_hosts: args.tls.then(|| {
            let mut hosts = scenario::deploy::default_tls_hosts();
            for h in &args.tls_hosts {
                if !hosts.contains(h) {
                    hosts.push(h.clone());
                }
            }
            hosts
        }),
        second_router: args.second_router.map(|from| {
            let mut hosts = scenario::deploy::default_second_router_hosts();
            for h in &args.second_router_hosts {
                if !hosts.contains(h) {
                    hosts.push(h.clone());
                }
            }
            scenario::deploy::SecondRouterOptions { from, hosts }
        }),
    };
    if let Some(o) = &trust_options.second_router {
        o.check(
            trial.point.point.patients,
            trust_options.tls_hosts.as_deref(),
        )
        .map_err(input)?;
    }
    let deployment = scenario::deploy::build(&trial, mechanism, run, &models, &trust_options)?;
    let written = scenario::deploy::write(&deployment, &args.out)?;
    let n = deployment.cards.len();
    println!(
        "wrote {} (run {}, {} patients, {} resources, horizon {}, {}, {})",
        written.ward.display(),
        deployment.ward.run,
        deployment.ward.patients,
        deployment.ward.resources,
        deployment.ward.horizon,
        deployment.ward.mechanism,
        deployment.ward.digest
    );
    println!(
        "wrote {n} patient cards, mode 0600: {} .. {}",
        written.cards[0].display(),
        written.cards[n - 1].display()
    );
    println!(
        "wrote {} ({} zenoh users) and one zenoh configuration per process, mode 0600, in {}",
        written.users.display(),
        deployment.credentials.users.len(),
        written.dir.join("zenoh").display()
    );
    println!(
        "wrote {} (access control, deny by default{}; scenario router --zenoh-config, zenohd -c)",
        written.router.display(),
        if deployment.tls.is_some() {
            ", TLS"
        } else {
            ""
        }
    );
    if let Some(tls) = &deployment.tls {
        println!(
            "wrote {} (the run's authority; its key was not kept) and the router's certificate for {}",
            written.dir.join("tls/ca.pem").display(),
            tls.hosts.join(", ")
        );
    }
    if let (Some(path), Some(cert)) = (
        &written.second_router,
        deployment.tls.as_ref().and_then(|t| t.second.as_ref()),
    ) {
        let behind = &deployment.behind_second;
        println!(
            "wrote {} (the second router, mode 0600: patients {}..={} connect to it; it joins the first at {}, which its --connect replaces) and its certificate for {}",
            path.display(),
            behind[0],
            behind[behind.len() - 1],
            scenario::deploy::FIRST_ROUTER,
            cert.hosts.join(", ")
        );
        println!(
            "  docker compose -f docker-compose.yml -f docker-compose.hosts.yml -f {} up",
            written.compose.display()
        );
    }
    println!(
        "wrote {} (docker compose -f docker-compose.yml -f {} up)",
        written.compose.display(),
        written.compose.display()
    );
    if let Some(note) = scenario::deploy::weak_seed_note(seed) {
        eprintln!("{note}");
    }
    Ok(())
}

fn launch(args: LaunchArgs) -> Result<()> {
    use scenario::launch::{self, LaunchConfig};
    let scenario = Scenario::load(&args.trial.file)?;
    check_figure("--plot", args.trial.plot.as_deref())?;
    let (method, mechanism) = bid_mechanism(&args.trial.mechanism)?;
    let trial = Trial::resolve(
        &args.trial.file,
        scenario,
        args.trial.size.sizes()?,
        args.trial.draw,
        args.trial.trial,
    )?;
    scenario::budget::check_deploy(&args.trial.file, &trial.scenario, trial.point)?;
    scenario::budget::check_launch(&args.trial.file, &trial.scenario, trial.point)?;
    let models = model_overrides(&args.models, &trial)?;
    let run = match (&args.run, &args.deployment) {
        (Some(r), _) => protocol::keys::RunId::new(r).map_err(|e| input(format!("--run: {e}")))?,
        // A deployment's run is its ward's.
        (None, Some(dir)) => {
            {
                let file = dir.join("ward.json");
                net::read_input(&file).and_then(|t| protocol::ward::Ward::parse(&t, &file))
            }
            .map_err(|e| input(format!("--deploy: {e}")))?
            .run
        }
        (None, None) => launch::fresh_run_id(),
    };
    if let Some(ep) = &args.connect {
        net::ZenohArgs::client(ep)
            .config(net::Mode::Client)
            .map_err(|e| input(e.to_string()))?;
    }
    if args.connect.is_some() && args.deployment.is_none() {
        bail!(input(
            "--connect needs --deploy DIR: the router must enforce that deployment's router.json5 (scenario deploy ... --collector --out DIR; scenario router --zenoh-config DIR/router.json5), since every process authenticates with the deployment's credentials"
        ));
    }
    let config = LaunchConfig {
        trial,
        mechanism,
        models,
        connect: args.connect,
        deployment: args.deployment,
        plain: false,
        run,
        log: args.log,
        bin_dir: launch::default_bin_dir()?,
        pace_ms: args.pace_ms,
        round_timeout_ms: args.round_timeout_ms,
        join_timeout_s: args.join_timeout,
        grace_ms: args.grace_ms,
        timeout: std::time::Duration::from_secs(args.timeout),
        sample_rss: false,
    };
    let out = launch::run(&config)?;
    if !out.finished {
        bail!(
            "the run did not finish: {}",
            if out.failures.is_empty() {
                "the auctioneer's log has no finish line".to_string()
            } else {
                out.failures.join("; ")
            }
        );
    }
    if args.trial.json {
        print_json(&report::simulate_json(
            args.trial.size.patients,
            method,
            args.trial.draw,
            args.trial.trial,
            &out.outcome,
        ))?;
    } else {
        println!(
            "{method}: N = {}, draw {}, trial {}, {} agent processes: average reward per patient {:.3}",
            args.trial.size.patients,
            args.trial.draw,
            args.trial.trial,
            args.trial.size.patients,
            out.outcome.average_reward()
        );
        for (i, r) in out.outcome.rewards.iter().enumerate() {
            println!("  patient {i}: total reward {r}");
        }
        for (t, g) in &out.outcome.allocations {
            println!(
                "  step {t}: resource {} to patient {}",
                g.resource, g.patient
            );
        }
        for (p, t) in &out.departed {
            println!("  patient {p} left at step {t}");
        }
    }
    // The agents' reports are the trace: every patient's health at each
    // step it took part in, as `simulate` records it.
    if let Some(fig) = &args.trial.plot {
        // The ward's durations and arrivals are the deployment's public
        // facts; the labels are the scenario's.
        let w = &out.ward;
        let durations: Vec<u32> = (0..w.resources).map(|r| w.duration_of(r)).collect();
        let arrivals: Vec<u32> = (0..w.patients).map(|p| w.arrival_of(p)).collect();
        let ward = WardFacts {
            durations: &durations,
            arrivals: &arrivals,
            names: (0..config.trial.point.point.resources as usize)
                .map(|r| config.trial.scenario.ward.name(r))
                .collect(),
        };
        draw_timeline(
            &config.trial.point,
            method,
            args.trial.draw,
            args.trial.trial,
            &out.outcome,
            &ward,
            fig,
        )?;
    }
    if !out.failures.is_empty() {
        bail!(
            "{} of the run's processes or reports failed: {}",
            out.failures.len(),
            out.failures.join("; ")
        );
    }
    Ok(())
}

fn soak(args: &SoakArgs) -> Result<()> {
    use scenario::soak::{self, SoakConfig};
    if !(args.minutes.is_finite() && args.minutes > 0.0) {
        bail!(input(format!(
            "--minutes: expected a positive number, found {}",
            args.minutes
        )));
    }
    if args.round_timeout_ms == 0 {
        bail!(input(
            "--round-timeout-ms: expected a positive number of milliseconds, found 0".to_string()
        ));
    }
    // Every ward (arrivals, copies, durations, partial orders, named
    // conditions) and every belief mode where it is defined: the soak starts
    // a later patient's process at its arrival, as `scenario launch` does.
    let scenario = Scenario::load(&args.file)?;
    let mechanism = match &args.mechanism {
        Some(name) => bid_mechanism(name)?.1,
        None => scenario
            .mechanisms
            .iter()
            .find_map(|m| match m {
                Method::Auction(m) => Some(*m),
                Method::Uct => None,
            })
            .ok_or_else(|| {
                input(format!(
                    "{}: no bid mechanism among its mechanisms: give --mechanism",
                    args.file.display()
                ))
            })?,
    };
    // The largest run is every run's size: check it fits before starting.
    let point = trial::point(&args.file, &scenario, args.size.sizes()?)?;
    // The belief modes beyond the paper's are defined for its ward only
    // (the file's `beliefs` is refused so; --beliefs is refused alike).
    if let (Some(feature), mode) = (scenario.ward.feature(), point.beliefs) {
        if mode != BeliefMode::Paper {
            bail!(input(format!(
                "--beliefs: \"{mode}\" is defined for the paper's ward only, and {} has {feature} (docs/model.md \"Where each part stands\")",
                args.file.display()
            )));
        }
    }
    scenario::budget::check_deploy(&args.file, &scenario, point)?;
    scenario::budget::check_launch(&args.file, &scenario, point)?;
    let config = SoakConfig {
        file: args.file.clone(),
        seed: args.seed.unwrap_or(scenario.seed),
        scenario,
        sizes: args.size.sizes()?,
        duration: std::time::Duration::from_secs_f64(args.minutes * 60.0),
        mechanism,
        fault_every: (args.fault_every_ms > 0)
            .then(|| std::time::Duration::from_millis(args.fault_every_ms)),
        run_timeout: std::time::Duration::from_secs(args.run_timeout),
        round_timeout: std::time::Duration::from_millis(args.round_timeout_ms),
        bin_dir: scenario::launch::default_bin_dir()?,
    };
    let report = soak::run(&config, &mut |r| {
        let faults = soak::Kind::ALL
            .map(|k| format!("{} {}", k.name(), r.faults.get(&k).unwrap_or(&0)))
            .join(", ");
        eprintln!(
            "soak: run {} ({}, trial {}): {} steps in {:.1} s, faults: {faults}{}: {}",
            r.index,
            r.run,
            r.trial,
            r.steps,
            r.seconds,
            if r.simulate_checked {
                " (checked against simulate)"
            } else {
                ""
            },
            if r.failures.is_empty() {
                "ok".to_string()
            } else {
                format!(
                    "{} checks failed (kept in {}): {}",
                    r.failures.len(),
                    r.kept
                        .as_ref()
                        .map_or("-".to_string(), |p| p.display().to_string()),
                    r.failures.join("; ")
                )
            }
        );
    })?;
    if args.json {
        print_json(&report.to_json())?;
    } else {
        print!("{}", report.summary());
    }
    if !report.failures.is_empty() {
        bail!(
            "the soak failed {} checks: {}",
            report.failures.len(),
            report.failures.join("; ")
        );
    }
    Ok(())
}

fn router(zenoh: &net::ZenohArgs) -> Result<()> {
    if zenoh.listen.is_empty() && zenoh.zenoh_config.is_none() {
        bail!(input(
            "give --zenoh-config DIR/router.json5 (a deployment's router: its users and access control) or --listen ENDPOINT"
        ));
    }
    zenoh
        .config(net::Mode::Router)
        .map_err(|e| input(e.to_string()))?;
    let runtime = net::runtime(2).context("starting the runtime")?;
    runtime.block_on(scenario::router::run(zenoh))
}

fn collect(args: &CollectArgs) -> Result<()> {
    let dir = &args.deployment;
    let ward_file = dir.join("ward.json");
    let ward =
        net::read_input(&ward_file).and_then(|t| protocol::ward::Ward::parse(&t, &ward_file))?;
    let method = method(&ward.mechanism).map_err(|_| {
        input(format!(
            "{}: unknown mechanism \"{}\"",
            ward_file.display(),
            ward.mechanism
        ))
    })?;
    let mut zenoh = args.zenoh.clone();
    if zenoh.zenoh_config.is_none() {
        let own = scenario::deploy::zenoh_config_path(dir, &scenario::trust::Role::Collector);
        if !own.is_file() {
            bail!(input(format!(
                "--deploy: {} is missing: deploy with --collector, or give --zenoh-config FILE",
                own.display()
            )));
        }
        zenoh = zenoh.with_config(own);
    }
    zenoh
        .config(net::Mode::Client)
        .map_err(|e| input(e.to_string()))?;
    let config = scenario::gather::GatherConfig {
        ward: ward.clone(),
        log: args.log.clone(),
        zenoh,
        timeout: std::time::Duration::from_secs(args.timeout),
        patience: std::time::Duration::from_millis(args.grace_ms),
    };
    let gathered = scenario::gather::gather(&config)?;
    if args.json {
        print_json(&report::simulate_json(
            ward.patients,
            method,
            ward.draw,
            ward.trial,
            &gathered.outcome,
        ))?;
    } else {
        print!(
            "{}",
            report::trial_text(
                ward.patients,
                method,
                ward.draw,
                ward.trial,
                &gathered.outcome
            )
        );
    }
    if gathered.dropped > 0 {
        eprintln!(
            "note: the collector dropped {} bad messages",
            gathered.dropped
        );
    }
    if !gathered.failures.is_empty() {
        bail!(
            "the collected run is not whole: {}",
            gathered.failures.join("; ")
        );
    }
    Ok(())
}

fn replay(log: &Path, dir: &Path, json: bool) -> Result<()> {
    use auctioneer::journal::Journal;
    use scenario::replay::{ReplayError, Subject};
    let text = net::read_input(log)?;
    let journal = Journal::parse(&text)
        .map_err(|e| InputError::file(log, format!("not an auctioneer's log: {e}")))?;
    let ward_file = dir.join("ward.json");
    let ward =
        net::read_input(&ward_file).and_then(|t| protocol::ward::Ward::parse(&t, &ward_file))?;
    let card_file = |p: u32| dir.join(scenario::deploy::card_name(p));
    let cards = (0..ward.patients)
        .map(|p| {
            let file = card_file(p);
            net::read_input(&file).and_then(|t| agent::card::PatientCard::parse(&t, &file))
        })
        .collect::<Result<Vec<_>, _>>()?;
    if let Some((line, bytes)) = journal.torn {
        eprintln!(
            "warning: {}: line {line} is torn ({bytes} bytes, no newline; a crash mid-write): dropped, replaying the {} steps before it",
            log.display(),
            journal.logged()
        );
    }
    match &journal.finish {
        None => eprintln!(
            "note: {}: no finish record (the run was cut off, or is still under way): replaying its {} logged steps",
            log.display(),
            journal.logged()
        ),
        Some(f) if !f.complete => eprintln!(
            "note: {}: the run was cut short ({}): replaying its {} logged steps",
            log.display(),
            f.reason.as_deref().unwrap_or("no reason given"),
            journal.logged()
        ),
        Some(_) => {}
    }
    let replayed = scenario::replay::replay(&journal, &ward, &cards).map_err(|e| match e {
        ReplayError::Input {
            subject,
            field,
            message,
        } => {
            let file = match subject {
                Subject::Log => log.to_path_buf(),
                Subject::Ward => ward_file.clone(),
                Subject::Card(p) => card_file(p),
            };
            anyhow::Error::from(InputError::field(&file, field, message))
        }
        mismatch @ ReplayError::Mismatch { .. } => anyhow::anyhow!(
            "{}: the log disagrees with the mechanism: {mismatch}",
            log.display()
        ),
    })?;
    let outcome = &replayed.outcome;
    if json {
        return print_json(&report::simulate_json(
            replayed.patients,
            replayed.method,
            replayed.draw,
            replayed.trial,
            outcome,
        ));
    }
    print!(
        "{}",
        report::trial_text(
            replayed.patients,
            replayed.method,
            replayed.draw,
            replayed.trial,
            outcome
        )
    );
    Ok(())
}
