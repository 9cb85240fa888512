//! `agent`: one patient's process. It reads its patient card, sets up
//! tracing and a small runtime, and calls `agent::service::run`. The card
//! is the only thing of the experiment it reads.

use agent::card::PatientCard;
use agent::service::{self, AgentConfig};
use anyhow::Context;
use clap::Parser;
use net::{Mode, ZenohArgs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// One patient agent: plans its own MDP from its card and bids for it.
#[derive(Parser, Debug)]
#[command(name = "agent", version, about)]
struct Cli {
    /// This patient's card (JSON), as `scenario deploy` writes it.
    #[arg(long, value_name = "FILE")]
    card: PathBuf,
    /// Seconds to keep asking the auctioneer for registration.
    #[arg(long, value_name = "SECONDS", default_value_t = 120)]
    join_timeout: u64,
    /// Seconds to wait for the auctioneer's next message before giving up.
    #[arg(long, value_name = "SECONDS", default_value_t = 300)]
    idle_timeout: u64,
    /// Milliseconds the auctioneer may be away (its liveliness token gone:
    /// a restart, a router restart) before this agent gives up; when it
    /// comes back, the agent catches up from its log.
    #[arg(long, value_name = "MS", default_value_t = 30_000)]
    grace_ms: u64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

fn main() -> ExitCode {
    // A patient process is small and mostly idle: zenoh's internal runtimes
    // all run on one thread unless the environment says otherwise (see
    // `AGENT_ZENOH_RUNTIME` for why, and what makes it safe). This runs
    // before any thread exists.
    if std::env::var_os("ZENOH_RUNTIME").is_none() {
        std::env::set_var("ZENOH_RUNTIME", net::AGENT_ZENOH_RUNTIME);
    }
    net::init_tracing();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
        }
    };
    let card = match net::read_input(&cli.card).and_then(|t| PatientCard::parse(&t, &cli.card)) {
        Ok(card) => card,
        Err(e) => {
            eprintln!("error: --card: {e}");
            return ExitCode::from(2);
        }
    };
    // The card's policy must fit: refuse at once, not abort mid-solve.
    let need = agent::Policy::bytes(card.ward.pathway_length, card.ward.horizon)
        + 8 * u64::from(card.ward.horizon);
    let fits = net::MemoryLimit::of_this_machine().and_then(|limit| {
        limit.check(
            &format!(
                "--card: {}: field `ward.horizon` = {}",
                cli.card.display(),
                card.ward.horizon
            ),
            need,
            "its policy and its health uniforms",
        )
    });
    if let Err(e) = fits {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    if let Err(e) = cli
        .zenoh
        .require_credentials("agent")
        .and_then(|()| cli.zenoh.config(Mode::Client).map(|_| ()))
    {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let config = AgentConfig {
        card,
        join_timeout: Duration::from_secs(cli.join_timeout),
        idle_timeout: Duration::from_secs(cli.idle_timeout),
        grace: Duration::from_millis(cli.grace_ms),
    };
    let runtime = match net::runtime(1) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: starting the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result = runtime.block_on(async {
        let session = net::open(&cli.zenoh, Mode::Client).await?;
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
