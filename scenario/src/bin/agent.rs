//! `agent`: one patient's process. It parses its flags, sets up tracing and a
//! small runtime, and calls `scenario::net::agent::run`.

use anyhow::Context;
use clap::Parser;
use protocol::keys::RunId;
use scenario::net::agent::{self as service, AgentConfig};
use scenario::net::{Mode, RunArgs, ZenohArgs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// One patient agent: computes its own MDP and bids for it.
#[derive(Parser, Debug)]
#[command(name = "agent", version, about)]
struct Cli {
    /// The run id, shared by the auctioneer and every agent of the run.
    #[arg(long)]
    run: RunId,
    #[command(flatten)]
    trial: RunArgs,
    /// This agent's patient index; without it, the auctioneer gives one.
    #[arg(long)]
    patient: Option<u32>,
    /// Plan with the patient model in FILE (JSON, as --print-model writes
    /// it) instead of the one the scenario draws. Needs --patient.
    #[arg(long, value_name = "FILE", requires = "patient")]
    model: Option<PathBuf>,
    /// Print the patient's model (JSON) as the scenario draws it, and exit.
    /// Needs --patient.
    #[arg(long, requires = "patient")]
    print_model: bool,
    /// Seconds to keep asking the auctioneer for registration.
    #[arg(long, value_name = "SECONDS", default_value_t = 120)]
    join_timeout: u64,
    /// Seconds to wait for the auctioneer's next message before giving up.
    #[arg(long, value_name = "SECONDS", default_value_t = 300)]
    idle_timeout: u64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

fn main() -> ExitCode {
    // A patient process is small and mostly idle: zenoh's internal runtimes
    // all run on one thread unless the environment says otherwise (see
    // `AGENT_ZENOH_RUNTIME` for why, and what makes it safe). This runs
    // before any thread exists.
    if std::env::var_os("ZENOH_RUNTIME").is_none() {
        std::env::set_var("ZENOH_RUNTIME", scenario::net::AGENT_ZENOH_RUNTIME);
    }
    scenario::net::init_tracing();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
        }
    };
    let trial = match cli.trial.resolve() {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(2);
        }
    };
    if let Some(p) = cli.patient {
        if p >= trial.point.point.patients {
            eprintln!(
                "error: --patient: {p} is out of range for --patients {} (0..{})",
                trial.point.point.patients, trial.point.point.patients
            );
            return ExitCode::from(2);
        }
    }
    if cli.print_model {
        let patient = cli.patient.unwrap_or(0);
        let model = scenario::population::conditions(trial.scenario.seed, trial.point, trial.draw)
            .and_then(|conditions| {
                scenario::population::patient(
                    trial.scenario.seed,
                    trial.point,
                    trial.draw,
                    &conditions,
                    patient,
                )
            });
        return match model.map(|m| serde_json::to_string_pretty(&m)) {
            Ok(Ok(json)) => {
                println!("{json}");
                ExitCode::SUCCESS
            }
            Ok(Err(e)) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
            Err(e) => {
                eprintln!("error: {}: {e}", cli.trial.scenario.display());
                ExitCode::from(2)
            }
        };
    }
    let model = match &cli.model {
        None => None,
        Some(path) => {
            let parsed = std::fs::read_to_string(path)
                .map_err(|e| format!("cannot read the file: {e}"))
                .and_then(|text| {
                    serde_json::from_str::<agent::PatientModel>(&text)
                        .map_err(|e| format!("not a patient model: {e}"))
                })
                .and_then(|m| service::check_model(&m, &trial.point).map(|()| m));
            match parsed {
                Ok(m) => Some(m),
                Err(e) => {
                    eprintln!("error: --model {}: {e}", path.display());
                    return ExitCode::from(2);
                }
            }
        }
    };
    let config = AgentConfig {
        model,
        run: cli.run,
        seed: trial.scenario.seed,
        point: trial.point,
        draw: trial.draw,
        trial: trial.trial,
        patient: cli.patient,
        join_timeout: Duration::from_secs(cli.join_timeout),
        idle_timeout: Duration::from_secs(cli.idle_timeout),
    };
    let runtime = match scenario::net::runtime(1) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: starting the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result = runtime.block_on(async {
        let session = scenario::net::open(&cli.zenoh, Mode::Client).await?;
        let outcome = service::run(&session, &config).await;
        let _ = session.close().await;
        outcome.context("agent")
    });
    match result {
        Ok(summary) => {
            if summary.dropped > 0 || summary.ignored > 0 {
                tracing::warn!(
                    "patient {}: dropped {} malformed messages and ignored {} stale ones",
                    summary.patient,
                    summary.dropped,
                    summary.ignored
                );
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
