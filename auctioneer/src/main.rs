//! `auctioneer`: the auctioneer's process. It reads the ward file (the
//! run's public facts: no model, no seed), sets up tracing and the runtime,
//! and calls `auctioneer::service::run`.

use anyhow::Context;
use auctioneer::service::{self, AuctioneerConfig};
use auctioneer::Mechanism;
use clap::Parser;
use net::{Mode, ZenohArgs};
use protocol::ward::Ward;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// The auctioneer: runs each step's rounds over the agents' bids and
/// publishes the allocations.
#[derive(Parser, Debug)]
#[command(name = "auctioneer", version, about)]
struct Cli {
    /// The ward file (JSON), as `scenario deploy` writes it: the run id,
    /// the sizes, the horizon and the mechanism.
    #[arg(long, value_name = "FILE")]
    ward: PathBuf,
    /// Append every allocation to this JSON-lines file.
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// Seconds to wait for every agent to join.
    #[arg(long, value_name = "SECONDS", default_value_t = 120)]
    join_timeout: u64,
    /// Milliseconds a round waits for an agent before taking it as resigned.
    #[arg(long, value_name = "MS", default_value_t = 10_000)]
    round_timeout_ms: u64,
    /// Milliseconds a step waits for the agents' reports.
    #[arg(long, value_name = "MS", default_value_t = 10_000)]
    report_timeout_ms: u64,
    /// Milliseconds to wait, after the run, for the agents to leave.
    #[arg(long, value_name = "MS", default_value_t = 5_000)]
    linger_ms: u64,
    /// Milliseconds to pause between steps, to watch a run.
    #[arg(long, value_name = "MS", default_value_t = 0)]
    pace_ms: u64,
    /// Do not start before the statistics collector's token is seen.
    #[arg(long)]
    wait_collector: bool,
    /// Milliseconds a patient whose liveliness token went away stays in the
    /// run (absent, resigned) before it is out for good; on a resume, how
    /// long to wait for the agents to register again.
    #[arg(long, value_name = "MS", default_value_t = 30_000)]
    grace_ms: u64,
    #[command(flatten)]
    zenoh: ZenohArgs,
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
    let input = |msg: String| {
        eprintln!("error: {msg}");
        ExitCode::from(2)
    };
    let ward = match net::read_input(&cli.ward).and_then(|t| Ward::parse(&t, &cli.ward)) {
        Ok(w) => w,
        Err(e) => return input(format!("--ward: {e}")),
    };
    let Some(mechanism) = Mechanism::from_name(&ward.mechanism) else {
        let known: Vec<&str> = Mechanism::ALL.iter().map(|m| m.name()).collect();
        return input(format!(
            "--ward: {}: field `mechanism`: unknown mechanism \"{}\" (known: {})",
            cli.ward.display(),
            ward.mechanism,
            known.join(", ")
        ));
    };
    // What grows with the run: the status document keeps every grant, at
    // most one per patient (and per resource) per step.
    let grants = u64::from(ward.horizon) * u64::from(ward.patients.min(ward.resources));
    let need = grants * 12 + u64::from(ward.patients + ward.resources) * 256;
    let fits = net::MemoryLimit::of_this_machine().and_then(|limit| {
        limit.check(
            &format!(
                "--ward: {}: fields `horizon` = {}, `patients` = {}, `resources` = {}",
                cli.ward.display(),
                ward.horizon,
                ward.patients,
                ward.resources
            ),
            need,
            "every grant of the run, kept for the status",
        )
    });
    if let Err(e) = fits {
        return input(e.to_string());
    }
    if let Err(e) = cli.zenoh.require_credentials("auctioneer") {
        return input(e.to_string());
    }
    // Without --listen or --connect the auctioneer is the router on the
    // endpoints of its --zenoh-config, which must then be a router's
    // configuration (DIR/router.json5: mode, dictionary, access control).
    let router_file = cli.zenoh.zenoh_config.as_ref().is_some_and(|f| {
        zenoh::Config::from_file(f)
            .ok()
            .and_then(|c| c.get_json("mode").ok())
            .is_some_and(|m| m.contains("router"))
    });
    if cli.zenoh.connect.is_empty() && cli.zenoh.listen.is_empty() && !router_file {
        return input(
            "give --listen ENDPOINT (the auctioneer is the router), --connect ENDPOINT (join a router), or --zenoh-config DIR/router.json5 (the router, on its endpoints)"
                .to_string(),
        );
    }
    let default_mode = if cli.zenoh.connect.is_empty() {
        Mode::Router
    } else {
        Mode::Client
    };
    if let Err(e) = cli.zenoh.config(default_mode) {
        return input(e.to_string());
    }
    let config = AuctioneerConfig {
        ward,
        mechanism,
        join_timeout: Duration::from_secs(cli.join_timeout),
        round_timeout: Duration::from_millis(cli.round_timeout_ms),
        report_timeout: Duration::from_millis(cli.report_timeout_ms),
        linger: Duration::from_millis(cli.linger_ms),
        pace: Duration::from_millis(cli.pace_ms),
        wait_collector: cli.wait_collector,
        log: cli.log,
        grace: Duration::from_millis(cli.grace_ms),
        through_router: cli.zenoh.mode.unwrap_or(default_mode) == Mode::Client,
    };
    if let Err(e) = service::check_log(&config) {
        return input(e.to_string());
    }
    let runtime = match net::runtime(2) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: starting the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result = runtime.block_on(async {
        let session = net::open(&cli.zenoh, default_mode).await?;
        let outcome = service::run(&session, &config).await;
        let _ = session.close().await;
        outcome.context("auctioneer")
    });
    match result {
        Ok(summary) => {
            println!(
                "{}",
                serde_json::json!({
                    "steps": summary.steps,
                    "resumed_at": summary.resumed_at,
                    "grants": summary.allocations.len(),
                    "departed": summary.departed,
                    "dropped": summary.dropped,
                    "ignored": summary.ignored,
                    "complete": summary.complete,
                    "reason": summary.reason,
                })
            );
            if summary.complete {
                ExitCode::SUCCESS
            } else {
                eprintln!(
                    "error: the run could not complete: {}",
                    summary.reason.as_deref().unwrap_or("unknown")
                );
                ExitCode::FAILURE
            }
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            // A log that is not this run's is bad input.
            let refused = e.chain().any(|c| {
                matches!(
                    c.downcast_ref(),
                    Some(service::AuctioneerError::LogRefused { .. })
                )
            });
            ExitCode::from(if refused { 2 } else { 1 })
        }
    }
}
