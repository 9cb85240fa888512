//! `scenario collect`: a deployed run's reports, gathered as its
//! collector.

use super::{input, method, print_json};
use anyhow::{bail, Result};
use scenario::output::report;
use std::path::PathBuf;

/// `scenario collect`'s flags.
#[derive(clap::Args, Debug)]
pub struct Args {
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

pub fn run(args: Args) -> Result<()> {
    let args = &args;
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
        let own =
            scenario::live::deploy::zenoh_config_path(dir, &scenario::live::trust::Role::Collector);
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
    let config = scenario::live::gather::GatherConfig {
        ward: ward.clone(),
        log: args.log.clone(),
        zenoh,
        timeout: std::time::Duration::from_secs(args.timeout),
        patience: std::time::Duration::from_millis(args.grace_ms),
    };
    let gathered = scenario::live::gather::gather(&config)?;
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
