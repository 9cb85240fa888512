//! The `scenario` command: runs experiments, single trials, inspections and
//! one-step allocations. It parses arguments, sets up tracing and calls the
//! command's own module (`cli/`); every error is one line naming what was
//! wrong.

mod cli;

use anyhow::Result;
use clap::{Parser, Subcommand};
use protocol::input::InputError;
use scenario::world::trial::FlagError;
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
    Run(cli::run::Args),
    /// Run one trial of one mechanism and print every reward and allocation.
    Simulate(cli::simulate::TrialArgs),
    /// Print one patient's drawn model and its solved MDP.
    Inspect(cli::inspect::Args),
    /// Run one trial as real processes: the auctioneer and N agent
    /// processes over zenoh on this machine. With --json it prints the same
    /// document as `simulate`, then exits non-zero if any process failed.
    Launch(cli::launch::Args),
    /// Write one trial's deployment: DIR/ward.json (the run's public facts,
    /// for the auctioneer), one DIR/patient-<p>.json card per patient (its
    /// private model and health uniforms, for its agent alone, mode 0600),
    /// the credentials (DIR/users.txt, DIR/zenoh/<user>.json5, 0600), the
    /// router's access control (DIR/router.json5), with --tls DIR/tls/, and
    /// DIR/compose.yml (a compose override with one agent service per
    /// patient).
    Deploy(cli::deploy::Args),
    /// Recompute a run from the auctioneer's log and its deployment's
    /// cards alone: play every logged step's rounds again with the
    /// mechanism on the answers the cards give (exit 1 if the log's grants
    /// differ), and print the document `simulate` prints (for a run without
    /// faults, exactly `simulate`'s).
    Replay(cli::replay::Args),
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
    Soak(cli::soak::Args),
    /// Run a plain zenoh router (multicast scouting off) until SIGINT or
    /// SIGTERM, for runs whose processes are its clients.
    Router(cli::router::Args),
    /// Collect a deployed run's reports, as the deployment's `collector`
    /// (`scenario deploy --collector`), reading the auctioneer's log as it
    /// grows; once the log finishes and every report is in, print the
    /// trial (with --json, exactly `scenario simulate --json`'s document
    /// when nothing was lost). Killed and started again mid-run, it still
    /// gets every report: the agents hand theirs over at the end.
    Collect(cli::collect::Args),
    /// Exact optimum and exact mechanism values by dynamic programming over
    /// the joint state, for each size and draw of a small scenario.
    Optimum(cli::optimum::Args),
    /// The Lagrangian upper bound on the optimum, for each size and draw
    /// of any scenario, and every bid mechanism's gap to it.
    Bound(cli::bound::Args),
    /// Allocate one step from an explicit bid matrix (JSON).
    Allocate(cli::allocate::Args),
    /// Wait until the auctioneer's log LOG holds STEPS steps (allocation
    /// records), reading it as it grows, then exit 0: the arrival gate of
    /// the compose deployment, which starts a later patient's container
    /// once the run is at the step before its arrival. A log not there yet
    /// is waited for; a run that finishes first exits 1, saying that the
    /// patient never arrives.
    WaitStep(cli::wait_step::Args),
    /// Merge the shards of `run`, `optimum` or `bound --shard K/N` into
    /// exactly the whole run's document (table or JSON, CSV, figures).
    /// Refused, with exit 2 and one line naming the file, unless every
    /// shard from 0 to N - 1 is there once, all of one scenario and seed.
    Merge(cli::merge::Args),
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
        Command::Run(args) => cli::run::run(args),
        Command::Simulate(args) => cli::simulate::run(args),
        Command::Inspect(args) => cli::inspect::run(args),
        Command::Launch(args) => cli::launch::run(args),
        Command::Deploy(args) => cli::deploy::run(args),
        Command::Replay(args) => cli::replay::run(args),
        Command::Router(args) => cli::router::run(args),
        Command::Collect(args) => cli::collect::run(args),
        Command::Soak(args) => cli::soak::run(args),
        Command::Optimum(args) => cli::optimum::run(args),
        Command::Bound(args) => cli::bound::run(args),
        Command::Allocate(args) => cli::allocate::run(args),
        Command::WaitStep(args) => cli::wait_step::run(args),
        Command::Merge(args) => cli::merge::run(args),
    }
}
