//! `netbench`: the networked system's benchmark (issue 3, item 9).
//!
//! In one run it measures zenoh's raw round trip between two processes on
//! this machine (a client pinging a router process that echoes), then the
//! time of one step (all rounds, from the first announcement to the
//! allocation, as the auctioneer logs it) with N agent processes, each
//! agent's peak resident memory, and whether runs with larger N complete.
//! It prints a Markdown report on stdout.
//!
//! Build the release binaries first: `cargo build --release --workspace
//! --bins`, then `target/release/netbench`.

use anyhow::{bail, Context, Result};
use auctioneer::Mechanism;
use clap::{Parser, Subcommand};
use scenario::launch::{self, LaunchConfig};
use scenario::net::{Mode, ZenohArgs};
use scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;

#[derive(Parser, Debug)]
#[command(
    name = "netbench",
    about = "Step latency, memory and scale of the networked system"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Sub>,
    /// Agent counts whose step time is measured.
    #[arg(long, value_delimiter = ',', default_value = "10,100")]
    sizes: Vec<u32>,
    /// Launches per measured size (different draws and trials).
    #[arg(long, default_value_t = 6)]
    repeats: u32,
    /// Agent counts tried for the largest run, in order; the bench stops at
    /// the first that fails.
    #[arg(long, value_delimiter = ',', default_value = "200,300")]
    scale: Vec<u32>,
    /// Round trips measured for the raw zenoh figure.
    #[arg(long, default_value_t = 2000)]
    pings: u32,
    /// The mechanism of every launch.
    #[arg(long, default_value = "regret-iterative")]
    mechanism: String,
}

#[derive(Subcommand, Debug)]
enum Sub {
    /// Internal: echo every `bench/ping` back on `bench/pong`.
    Pong {
        #[arg(long)]
        listen: String,
    },
}

/// A scenario for the benchmark: the demo's ward (M = 4, K = 4, D = 4), a
/// horizon of 40 steps, enough draws and trials to repeat.
const BENCH_SCENARIO: &str = r#"
name = "netbench"
patients = 10
resources = 4
conditions = 4
pathway_length = 4
horizon = 40
draws = 20
trials = 20
mechanisms = ["regret-iterative", "regret-single", "value-iterative", "fcfs", "sickest-first"]
seed = 2026
"#;

fn main() -> Result<()> {
    scenario::net::init_tracing();
    let cli = Cli::parse();
    if let Some(Sub::Pong { listen }) = &cli.command {
        return pong(listen);
    }
    let mechanism = Mechanism::from_name(&cli.mechanism)
        .with_context(|| format!("--mechanism: unknown mechanism \"{}\"", cli.mechanism))?;
    let dir = std::env::temp_dir().join(format!("netbench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let scenario_path = dir.join("netbench.toml");
    std::fs::write(&scenario_path, BENCH_SCENARIO)?;
    let scenario = Scenario::load(&scenario_path)?;

    println!("# Networked system benchmarks\n");
    println!(
        "Machine: {} cores; `{}`; every process on this machine, loopback TCP.\n",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        cli.mechanism
    );
    let rtt = ping(cli.pings)?;
    println!("## zenoh raw round trip\n");
    println!(
        "A client process puts a small payload, a router process echoes it: {} round trips.\n",
        rtt.len()
    );
    println!("| p50 | p99 | mean |\n|---|---|---|");
    println!(
        "| {} µs | {} µs | {:.0} µs |\n",
        percentile(&rtt, 50.0),
        percentile(&rtt, 99.0),
        mean(&rtt)
    );
    let rtt_p50 = percentile(&rtt, 50.0).max(1);

    println!("## One step (all rounds, announcement to allocation)\n");
    println!("| N agents | launches | steps | step p50 | step p99 | p50 / raw RTT p50 | agent RSS median | agent RSS max | auctioneer RSS |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for &n in &cli.sizes {
        let mut steps = Vec::new();
        let mut rss = Vec::new();
        let mut auctioneer_rss = 0;
        for r in 0..cli.repeats {
            let out = run_launch(&scenario_path, &scenario, mechanism, n, r % 20, r / 20)?;
            steps.extend(out.step_micros.iter().copied());
            rss.extend(out.agent_rss_kib.iter().copied());
            auctioneer_rss = auctioneer_rss.max(out.auctioneer_rss_kib);
        }
        let p50 = percentile(&steps, 50.0);
        println!(
            "| {n} | {} | {} | {} µs | {} µs | {:.2}x | {:.1} MiB | {:.1} MiB | {:.1} MiB |",
            cli.repeats,
            steps.len(),
            p50,
            percentile(&steps, 99.0),
            p50 as f64 / rtt_p50 as f64,
            percentile(&rss, 50.0) as f64 / 1024.0,
            rss.iter().max().copied().unwrap_or(0) as f64 / 1024.0,
            auctioneer_rss as f64 / 1024.0,
        );
    }

    println!("\n## Largest run\n");
    println!("| N agents | result | steps | wall time | step p50 | step p99 | agent RSS median | agent RSS max |");
    println!("|---|---|---|---|---|---|---|---|");
    for &n in &cli.scale {
        let started = Instant::now();
        let out = run_launch(&scenario_path, &scenario, mechanism, n, 0, 0);
        let wall = started.elapsed();
        match out {
            Ok(out) => {
                println!(
                    "| {n} | completed | {} | {:.1} s | {} µs | {} µs | {:.1} MiB | {:.1} MiB |",
                    out.steps,
                    wall.as_secs_f64(),
                    percentile(&out.step_micros, 50.0),
                    percentile(&out.step_micros, 99.0),
                    percentile(&out.agent_rss_kib, 50.0) as f64 / 1024.0,
                    out.agent_rss_kib.iter().max().copied().unwrap_or(0) as f64 / 1024.0,
                );
            }
            Err(e) => {
                println!(
                    "| {n} | failed: {e:#} | | {:.1} s | | | | |",
                    wall.as_secs_f64()
                );
                break;
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

fn run_launch(
    path: &Path,
    scenario: &Scenario,
    mechanism: Mechanism,
    n: u32,
    draw: u32,
    trial: u32,
) -> Result<launch::LaunchOutcome> {
    let config = LaunchConfig {
        scenario_path: path.to_path_buf(),
        point: scenario.point(n, 4, 4),
        mechanism,
        draw,
        trial,
        connect: None,
        run: launch::fresh_run_id(),
        log: None,
        bin_dir: launch::default_bin_dir()?,
        pace_ms: 0,
        round_timeout_ms: 30_000,
        join_timeout_s: 300,
        timeout: Duration::from_secs(1200),
        sample_rss: true,
    };
    let out = launch::run(&config)?;
    if !out.failures.is_empty() {
        bail!("{}", out.failures.join("; "));
    }
    Ok(out)
}

fn percentile(values: &[u64], p: f64) -> u64 {
    if values.is_empty() {
        return 0;
    }
    let mut v = values.to_vec();
    v.sort_unstable();
    let rank = ((p / 100.0) * (v.len() - 1) as f64).round() as usize;
    v[rank.min(v.len() - 1)]
}

fn mean(values: &[u64]) -> f64 {
    values.iter().sum::<u64>() as f64 / values.len().max(1) as f64
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    Ok(scenario::net::runtime(1)?)
}

/// The echo side of the round trip: a router process.
fn pong(listen: &str) -> Result<()> {
    runtime()?.block_on(async {
        let args = ZenohArgs {
            listen: vec![listen.to_string()],
            ..ZenohArgs::default()
        };
        let session = scenario::net::open(&args, Mode::Router).await?;
        let publisher = session
            .declare_publisher("bench/pong")
            .congestion_control(CongestionControl::Block)
            .express(true)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let subscriber = session
            .declare_subscriber("bench/ping")
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        while let Ok(sample) = subscriber.recv_async().await {
            let payload = sample.payload().to_bytes().into_owned();
            if payload == b"stop" {
                break;
            }
            publisher
                .put(payload)
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        anyhow::Ok(())
    })
}

/// Round trips to a `pong` child process, in microseconds.
fn ping(count: u32) -> Result<Vec<u64>> {
    let endpoint = format!("tcp/127.0.0.1:{}", launch::free_port()?);
    let exe: PathBuf = std::env::current_exe()?;
    let mut child = Command::new(exe)
        .args(["pong", "--listen", &endpoint])
        .stdin(Stdio::null())
        .spawn()
        .context("starting the pong process")?;
    let result = runtime()?.block_on(async {
        let session = scenario::net::open(&ZenohArgs::client(&endpoint), Mode::Client).await?;
        let publisher = session
            .declare_publisher("bench/ping")
            .congestion_control(CongestionControl::Block)
            .express(true)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let subscriber = session
            .declare_subscriber("bench/pong")
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        // Until the echo works, a ping can fall on nobody: retry the first.
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            publisher
                .put(b"warmup".to_vec())
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            if tokio::time::timeout(Duration::from_millis(200), subscriber.recv_async())
                .await
                .is_ok()
            {
                break;
            }
            if Instant::now() > deadline {
                bail!("the pong process did not answer within 30 s");
            }
        }
        while subscriber.try_recv().ok().flatten().is_some() {}
        let mut rtt = Vec::with_capacity(count as usize);
        for i in 0..count + 100 {
            let payload = i.to_le_bytes().to_vec();
            let started = Instant::now();
            publisher
                .put(payload.clone())
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            loop {
                let sample = tokio::time::timeout(Duration::from_secs(5), subscriber.recv_async())
                    .await
                    .context("a ping got no pong within 5 s")?
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
                if sample.payload().to_bytes().as_ref() == payload.as_slice() {
                    break;
                }
            }
            // The first 100 warm the path up.
            if i >= 100 {
                rtt.push(started.elapsed().as_micros() as u64);
            }
        }
        let _ = publisher.put(b"stop".to_vec()).await;
        tokio::time::sleep(Duration::from_millis(100)).await;
        let _ = session.close().await;
        Ok(rtt)
    });
    let _ = child.kill();
    let _ = child.wait();
    result
}
