//! `scenario soak`: runs back to back under a seeded nemesis.

use super::{bid_mechanism, input, print_json, SizeArgs};
use agent::belief::BeliefMode;
use anyhow::{bail, Result};
use scenario::world::trial::{self};
use scenario::{Method, Scenario};
use std::path::PathBuf;

/// `scenario soak`'s flags.
#[derive(clap::Args, Debug)]
pub struct Args {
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
    #[arg(long, value_name = "MS", default_value_t = scenario::live::soak::ROUND_TIMEOUT_MS)]
    round_timeout_ms: u64,
    /// Print exactly one JSON document on stdout instead of a summary.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let args = &args;
    use scenario::live::soak::{self, SoakConfig};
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
    scenario::sim::budget::check_deploy(&args.file, &scenario, point)?;
    scenario::sim::budget::check_launch(&args.file, &scenario, point)?;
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
        bin_dir: scenario::live::launch::default_bin_dir()?,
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
