//! `scenario launch`: one trial as real processes on this machine.

use super::simulate::{draw_timeline, WardFacts};
use super::{bid_mechanism, check_figure, input, model_overrides, print_json};
use anyhow::{bail, Result};
use scenario::world::trial::Trial;
use scenario::{output::report, Scenario};
use std::path::PathBuf;

/// `scenario launch`'s flags: the trial, and how the processes connect.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    trial: super::simulate::TrialArgs,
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

pub fn run(args: Args) -> Result<()> {
    use scenario::live::launch::{self, LaunchConfig};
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
    scenario::sim::budget::check_deploy(&args.trial.file, &trial.scenario, trial.point)?;
    scenario::sim::budget::check_launch(&args.trial.file, &trial.scenario, trial.point)?;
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
