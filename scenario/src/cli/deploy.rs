//! `scenario deploy`: one trial's deployment written to a folder.

use super::{bid_mechanism, input, model_overrides, SizeArgs};
use anyhow::Result;
use scenario::world::trial::Trial;
use scenario::Scenario;
use std::path::PathBuf;

/// `scenario deploy`'s flags: the trial, the run id and where to write.
#[derive(clap::Args, Debug)]
pub struct Args {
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

pub fn run(args: Args) -> Result<()> {
    let args = &args;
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
    scenario::sim::budget::check_deploy(&args.file, &trial.scenario, trial.point)?;
    let models = model_overrides(&args.models, &trial)?;
    let trust_options = scenario::live::deploy::TrustOptions {
        collector: args.collector,
        tls_hosts: args.tls.then(|| {
            let mut hosts = scenario::live::deploy::default_tls_hosts();
            for h in &args.tls_hosts {
                if !hosts.contains(h) {
                    hosts.push(h.clone());
                }
            }
            hosts
        }),
        second_router: args.second_router.map(|from| {
            let mut hosts = scenario::live::deploy::default_second_router_hosts();
            for h in &args.second_router_hosts {
                if !hosts.contains(h) {
                    hosts.push(h.clone());
                }
            }
            scenario::live::deploy::SecondRouterOptions { from, hosts }
        }),
    };
    if let Some(o) = &trust_options.second_router {
        o.check(
            trial.point.point.patients,
            trust_options.tls_hosts.as_deref(),
        )
        .map_err(input)?;
    }
    let deployment =
        scenario::live::deploy::build(&trial, mechanism, run, &models, &trust_options)?;
    let written = scenario::live::deploy::write(&deployment, &args.out)?;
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
            scenario::live::deploy::FIRST_ROUTER,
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
    if let Some(note) = scenario::live::deploy::weak_seed_note(seed) {
        eprintln!("{note}");
    }
    Ok(())
}
