//! The `scenario` command: runs experiments, single trials, inspections and
//! one-step allocations. It parses arguments, sets up tracing and calls the
//! library; every error is one line naming what was wrong.

use anyhow::{bail, Context, Result};
use auctioneer::{Allocator, Mechanism};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use scenario::bids::{BidFileError, BidMatrix};
use scenario::config::ConfigError;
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
    },
    /// Run one trial of one mechanism and print every reward and allocation.
    Simulate {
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
        #[arg(long)]
        json: bool,
    },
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
}

/// An error in what the user gave: exit status 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct InputError(String);

fn input(msg: impl Into<String>) -> anyhow::Error {
    InputError(msg.into()).into()
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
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
                .any(|c| c.is::<InputError>() || c.is::<ConfigError>() || c.is::<BidFileError>());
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
        } => run_experiment(&file, json, out.as_deref(), threads),
        Command::Simulate {
            file,
            size,
            mechanism,
            draw,
            trial,
            json,
        } => simulate(&file, &size, &mechanism, draw, trial, json),
        Command::Inspect {
            file,
            size,
            draw,
            patient,
            json,
        } => inspect(&file, &size, draw, patient, json),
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

fn run_experiment(
    file: &Path,
    json: bool,
    out: Option<&Path>,
    threads: Option<usize>,
) -> Result<()> {
    let scenario = Scenario::load(file)?;
    if let Some(threads) = threads {
        if threads == 0 {
            bail!(input("--threads: expected at least 1, found 0"));
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
            .context("setting up the worker threads")?;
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
    let rows = experiment::run(&scenario, &|k| bar.inc(k))?;
    bar.finish_and_clear();
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(format!("{}.csv", scenario.name));
        std::fs::write(&path, report::results_csv(&rows))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if json {
        print_json(&report::results_json(&scenario.name, &rows))
    } else {
        print!(
            "{}",
            report::results_table(&scenario.name, &scenario.mechanisms, &rows)
        );
        Ok(())
    }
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
    if size.patients == 0 {
        bail!(input("--patients: expected at least 1, found 0"));
    }
    let pick = |flag: &str, given: Option<u32>, values: &[u32]| -> Result<u32> {
        match (given, values) {
            (Some(0), _) => Err(input(format!("--{flag}: expected at least 1, found 0"))),
            (Some(v), _) => Ok(v),
            (None, [only]) => Ok(*only),
            (None, _) => Err(input(format!(
                "--{flag} is needed: {} sweeps it over {values:?}",
                file.display()
            ))),
        }
    };
    let m = pick("resources", size.resources, &scenario.resources)?;
    let k = pick(
        "pathway-length",
        size.pathway_length,
        &scenario.pathway_length,
    )?;
    if k > m {
        bail!(input(format!(
            "--pathway-length: {k} is larger than the number of resources {m}"
        )));
    }
    if draw >= scenario.draws {
        bail!(input(format!(
            "--draw: {draw} is out of range: {} has draws = {} (0..{})",
            file.display(),
            scenario.draws,
            scenario.draws
        )));
    }
    let point = scenario.point(size.patients, m, k);
    Population::draw(scenario.seed, point, draw)
        .map_err(|e| input(format!("{}: {e}", file.display())))
}

fn simulate(
    file: &Path,
    size: &SizeArgs,
    mechanism: &str,
    draw: u32,
    trial: u32,
    json: bool,
) -> Result<()> {
    let scenario = Scenario::load(file)?;
    let method = method(mechanism)?;
    if trial >= scenario.trials {
        bail!(input(format!(
            "--trial: {trial} is out of range: {} has trials = {} (0..{})",
            file.display(),
            scenario.trials,
            scenario.trials
        )));
    }
    let population = population(file, &scenario, size, draw)?;
    let outcome = Simulator::new().run(&population, method, trial, true)?;
    if json {
        return print_json(&report::simulate_json(
            size.patients,
            method,
            draw,
            trial,
            &outcome,
        ));
    }
    println!(
        "{method}: N = {}, draw {draw}, trial {trial}: average reward per patient {:.3}",
        size.patients,
        outcome.average_reward()
    );
    for (i, r) in outcome.rewards.iter().enumerate() {
        println!("  patient {i}: total reward {r}");
    }
    for (t, g) in &outcome.allocations {
        println!(
            "  step {t}: resource {} to patient {}",
            g.resource, g.patient
        );
    }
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

fn allocate(mechanism: &str, file: &Path, json: bool) -> Result<()> {
    let Method::Auction(mechanism) = method(mechanism)?;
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
