//! `scenario launch`: one trial as real processes. It deploys the trial
//! (`deploy::build`, `deploy::write`) into a private temporary directory,
//! starts the auctioneer with the ward file and each of N agent processes
//! with its own patient card only, collects the agents' reports with its own
//! zenoh session (the [`Collector`]) and the auctioneer's allocations from
//! its JSON-lines log, and returns the same [`TrialOutcome`] as the
//! in-process simulator.
//!
//! By default the auctioneer is the zenoh router, listening on a free
//! loopback port, and every other process is its client. With `connect`
//! every process, the auctioneer included, is a client of that router
//! instead, which is how a run spans hosts.

use crate::live::collect::Collector;
use crate::live::deploy::{self, ModelOverride, TrustOptions};
use crate::live::log::{parse_log, LogTail};
use crate::live::procs::{binary, Proc};
use crate::live::trust::Role;
use crate::sim::simulate::TrialOutcome;
use crate::world::trial::{FlagError, Trial};
use auctioneer::Mechanism;
use net::{Mode, ZenohArgs};
use protocol::keys::{Keys, RunId};
use protocol::PatientId;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// One launch.
#[derive(Clone, Debug)]
pub struct LaunchConfig {
    pub trial: Trial,
    pub mechanism: Mechanism,
    /// Models given in files instead of the drawn ones (`--model P=FILE`).
    pub models: Vec<ModelOverride>,
    /// A zenoh router to join instead of the embedded default.
    pub connect: Option<String>,
    /// Run the processes of this deployment (`scenario deploy --collector`)
    /// instead of deploying into a private temporary directory: its ward
    /// and cards must be the trial's, and its credentials are used.
    pub deployment: Option<PathBuf>,
    /// Benchmarks only: no credentials and no access control (the
    /// processes' `--insecure`), to measure what the secure default costs.
    pub plain: bool,
    pub run: RunId,
    /// Where to keep the auctioneer's log; by default a temporary file,
    /// removed afterwards.
    pub log: Option<PathBuf>,
    /// The directory holding the `agent` and `auctioneer` binaries.
    pub bin_dir: PathBuf,
    pub pace_ms: u64,
    pub round_timeout_ms: u64,
    pub join_timeout_s: u64,
    /// How long a process may be away before the others give up on it
    /// (`--grace-ms` of the auctioneer and the agents).
    pub grace_ms: u64,
    /// The longest the whole run may take before every process is killed.
    pub timeout: Duration,
    /// Sample each process's resident memory while it runs.
    pub sample_rss: bool,
}

/// What a launch produced.
#[derive(Clone, Debug)]
pub struct LaunchOutcome {
    /// Rewards from the agents' reports, allocations from the auctioneer.
    pub outcome: TrialOutcome,
    pub steps: u32,
    /// The auctioneer logged the run's end: the outcome is the whole run.
    pub finished: bool,
    /// One line per process that failed, or report that is missing.
    pub failures: Vec<String>,
    /// Patients that left during the run, with the step.
    pub departed: Vec<(PatientId, u32)>,
    /// Each step's time, from its first announcement to its allocation.
    pub step_micros: Vec<u64>,
    /// Each agent's largest resident set seen, in KiB (with `sample_rss`).
    pub agent_rss_kib: Vec<u64>,
    pub auctioneer_rss_kib: u64,
    pub dropped_by_collector: u64,
    /// The run's ward (its copies, durations and arrivals among its facts).
    pub ward: protocol::ward::Ward,
}

/// The directory of the running executable, where cargo puts every binary
/// of the workspace; `AUCMDP_BIN_DIR` overrides it.
pub fn default_bin_dir() -> anyhow::Result<PathBuf> {
    if let Some(dir) = std::env::var_os("AUCMDP_BIN_DIR") {
        return Ok(PathBuf::from(dir));
    }
    let exe = std::env::current_exe()?;
    exe.parent()
        .map(Path::to_path_buf)
        .ok_or_else(|| anyhow::anyhow!("{} has no parent directory", exe.display()))
}

/// A run id nobody else is using on this machine.
pub fn fresh_run_id() -> RunId {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    RunId::new(&format!("launch-{}-{nanos}", std::process::id()))
        .expect("letters, digits and '-' make a valid run id")
}

/// A loopback port that was free a moment ago.
pub fn free_port() -> anyhow::Result<u16> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(listener.local_addr()?.port())
}

/// Runs the trial as processes and waits for all of them.
pub fn run(config: &LaunchConfig) -> anyhow::Result<LaunchOutcome> {
    let agent_bin = binary(&config.bin_dir, "agent")?;
    let auctioneer_bin = binary(&config.bin_dir, "auctioneer")?;
    let n = config.trial.point.point.patients as usize;
    let trust_options = TrustOptions {
        collector: true,
        tls_hosts: None,
        second_router: None,
    };
    let deployment = deploy::build(
        &config.trial,
        config.mechanism,
        config.run.clone(),
        &config.models,
        &trust_options,
    )?;
    // By default the deployment lives in a private directory (mode 0700,
    // cards and credentials 0600) removed when the launch ends.
    let _temp_dir;
    let written = match &config.deployment {
        Some(dir) => deploy::open(dir, &deployment).map_err(|e| FlagError(format!("{e:#}")))?,
        None => {
            let dir = tempfile::Builder::new()
                .prefix("aucmdp-launch-")
                .tempdir()
                .map_err(|e| {
                    anyhow::anyhow!("creating a private directory for the deployment: {e}")
                })?;
            let written = deploy::write(&deployment, dir.path())?;
            _temp_dir = dir;
            written
        }
    };
    let credentials = |role: &Role| -> Vec<String> {
        if config.plain {
            vec!["--insecure".to_string()]
        } else {
            vec![
                "--zenoh-config".to_string(),
                written.zenoh_config(role).display().to_string(),
            ]
        }
    };
    let (endpoint, auctioneer_zenoh) = match &config.connect {
        Some(ep) => {
            let mut args = credentials(&Role::Auctioneer);
            args.extend(["--connect".to_string(), ep.clone()]);
            (ep.clone(), args)
        }
        None => {
            // The auctioneer is the router: it enforces the deployment's
            // router configuration, authentication and access control.
            let ep = format!("tcp/127.0.0.1:{}", free_port()?);
            let mut args = if config.plain {
                vec!["--insecure".to_string()]
            } else {
                vec![
                    "--zenoh-config".to_string(),
                    written.router.display().to_string(),
                ]
            };
            args.extend(["--listen".to_string(), ep.clone()]);
            (ep, args)
        }
    };
    // Without --log the log lives in a private directory of its own,
    // removed with it: no name in a shared directory to guess or clobber.
    let log_dir = tempfile::Builder::new()
        .prefix("aucmdp-log-")
        .tempdir()
        .map_err(|e| anyhow::anyhow!("creating a private directory for the log: {e}"))?;
    let log = config
        .log
        .clone()
        .unwrap_or_else(|| log_dir.path().join("allocations.jsonl"));
    // One log holds one run: the auctioneer appends, and the launch reads
    // back every line.
    if log.exists() {
        return Err(FlagError(format!(
            "--log: {} exists: a log holds one run, give a new file",
            log.display()
        ))
        .into());
    }
    let runtime = net::runtime(1)?;

    // The auctioneer first, then agent 0, 1, ...; whatever still runs
    // when the launch is abandoned is killed as `procs` is dropped.
    let mut procs: Vec<Proc> = Vec::with_capacity(n + 1);
    let mut auctioneer = Proc::new("the auctioneer", &auctioneer_bin);
    auctioneer
        .arg("--ward")
        .arg(&written.ward)
        .arg("--log")
        .arg(&log)
        .args(["--wait-collector"])
        .args(["--pace-ms", &config.pace_ms.to_string()])
        .args(["--round-timeout-ms", &config.round_timeout_ms.to_string()])
        .args(["--join-timeout", &config.join_timeout_s.to_string()])
        .args(["--grace-ms", &config.grace_ms.to_string()])
        .args(&auctioneer_zenoh);
    auctioneer.start()?;
    procs.push(auctioneer);

    let keys = Keys::new(&config.run);
    let (session, collector) = runtime.block_on(async {
        let mut args = ZenohArgs::client(&endpoint);
        if !config.plain {
            args = args.with_config(written.zenoh_config(&Role::Collector));
        }
        let session = net::open(&args, Mode::Client).await?;
        let collector = Collector::start(&session, &keys, &deployment.ward).await?;
        anyhow::Ok((session, collector))
    })?;

    let spawn_agent = |i: usize| -> anyhow::Result<Proc> {
        let mut agent = Proc::new(format!("agent {i}"), &agent_bin);
        agent
            .arg("--card")
            .arg(&written.cards[i])
            .args(credentials(&Role::Patient(i as u32)))
            .args(["--join-timeout", &config.join_timeout_s.to_string()])
            .args(["--grace-ms", &config.grace_ms.to_string()])
            .args(["--connect", &endpoint]);
        agent.start()?;
        Ok(agent)
    };
    // A patient's process starts when the patient arrives: those arriving
    // at step 0 now, each later one once the run is at the step before its
    // arrival (the log holds the steps before that), so that it registers
    // in the middle of the run, as a patient walking in would. Arrivals
    // are in patient order.
    // Under priced beliefs every patient answers every solve of the
    // prices from step 0 on, arrived or not (as in the simulator): every
    // process starts at once.
    let priced = deployment.ward.priced.is_some();
    let arrivals: Vec<u32> = (0..n as u32)
        .map(|p| {
            if priced {
                0
            } else {
                deployment.ward.arrival_of(p)
            }
        })
        .collect();
    let mut next_agent = 0;
    while next_agent < n && arrivals[next_agent] == 0 {
        procs.push(spawn_agent(next_agent)?);
        next_agent += 1;
    }
    let mut tail = LogTail::new(&log);

    let started = Instant::now();
    let mut auctioneer_failed_at: Option<Instant> = None;
    loop {
        if next_agent < n {
            let logged = tail.refresh().allocations();
            while next_agent < n && arrivals[next_agent] <= logged + 1 {
                procs.push(spawn_agent(next_agent)?);
                next_agent += 1;
            }
        }
        let mut all_done = true;
        for p in &mut procs {
            if config.sample_rss {
                p.sample();
            }
            all_done &= p.poll().is_some();
        }
        if all_done {
            break;
        }
        // Agents of a failed auctioneer wait for it for their grace period
        // (through a router apart, it may be restarted, and resume from its
        // log); as the router itself, it cannot come back to them: give them
        // a moment to notice, then stop them.
        if procs[0].status().is_some_and(|s| !s.success()) {
            let at = *auctioneer_failed_at.get_or_insert_with(Instant::now);
            let patience = if config.connect.is_some() {
                Duration::from_millis(config.grace_ms) + Duration::from_secs(5)
            } else {
                Duration::from_secs(3)
            };
            if at.elapsed() > patience {
                break;
            }
        }
        if started.elapsed() > config.timeout {
            break;
        }
        std::thread::sleep(Duration::from_millis(if config.sample_rss {
            50
        } else {
            20
        }));
    }
    let timed_out = started.elapsed() > config.timeout;
    for p in &mut procs {
        p.kill();
    }
    let mut failures = summarize(procs.iter().filter_map(Proc::failure).collect());
    if next_agent < n {
        failures.push(format!(
            "agents {next_agent}..{n} were never started: the run did not reach step {}, the step before patient {next_agent}'s arrival",
            arrivals[next_agent].saturating_sub(1)
        ));
    }
    if timed_out {
        failures.push(format!(
            "the run did not finish within {} s",
            config.timeout.as_secs()
        ));
    }

    let text = std::fs::read_to_string(&log).unwrap_or_default();
    let parsed = parse_log(&text);
    if let Some(e) = &parsed.error {
        failures.push(format!("the log {}: {e}", log.display()));
    }
    if let Some(reason) = &parsed.cut_short {
        failures.push(format!("the run was cut short: {reason}"));
    }
    let totals = collector.totals(n, parsed.steps);
    for (p, t) in &totals.gaps {
        if !parsed.departed.iter().any(|(d, _)| d == p) {
            failures.push(format!("no report of patient {p} for step {t}"));
        }
    }
    let dropped_by_collector = collector.dropped();
    drop(collector);
    runtime.block_on(async {
        let _ = session.close().await;
    });
    if !parsed.finished && failures.is_empty() {
        failures.push(format!("the log {} has no finish line", log.display()));
    }
    let mut agent_rss_kib: Vec<u64> = procs[1..].iter().map(Proc::peak_kib).collect();
    agent_rss_kib.resize(n, 0);
    Ok(LaunchOutcome {
        outcome: totals.outcome(parsed.allocations),
        steps: parsed.steps,
        finished: parsed.finished,
        failures,
        departed: parsed.departed,
        step_micros: parsed.step_micros,
        agent_rss_kib,
        auctioneer_rss_kib: procs[0].peak_kib(),
        dropped_by_collector,
        ward: deployment.ward.clone(),
    })
}

/// Keeps a failure list readable when hundreds of agents fail alike: past
/// the first five, one line says how many more there were.
fn summarize(mut failures: Vec<String>) -> Vec<String> {
    const SHOWN: usize = 5;
    if failures.len() > SHOWN + 1 {
        let more = failures.len() - SHOWN;
        failures.truncate(SHOWN);
        failures.push(format!("and {more} more processes failed"));
    }
    failures
}
