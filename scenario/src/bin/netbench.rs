//! `netbench`: the networked system's benchmark.
//!
//! In one run it measures zenoh's raw round trip between two processes on
//! this machine (a client pinging a router process that echoes), then the
//! time of one step (all rounds, from the first announcement to the
//! allocation, as the auctioneer logs it, its write-ahead log's sync
//! included, which it measures apart too) with N agent processes, each
//! agent's peak resident memory, and whether runs with larger N complete.
//! It prints a Markdown report on stdout.
//!
//! Build the release binaries first: `cargo build --release --workspace
//! --bins`, then `target/release/netbench`.

use anyhow::{bail, Context, Result};
use auctioneer::Mechanism;
use clap::{Parser, Subcommand};
use net::{Mode, ZenohArgs};
use scenario::live::launch::{self, LaunchConfig};
use scenario::Scenario;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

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
    /// Fan-out round trips measured for each size.
    #[arg(long, default_value_t = 1000)]
    fanouts: u32,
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
    /// Internal: a client that answers every `bench/fan/ping` on
    /// `bench/fan/pong/<index>`, from the subscriber's callback, with the
    /// agent's thread layout.
    Echo {
        #[arg(long)]
        connect: String,
        #[arg(long)]
        index: u32,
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

/// Bad flags exit 2 with one line, as every binary of the workspace does;
/// a benchmark that fails exits 1.
fn main() -> std::process::ExitCode {
    net::init_tracing();
    let cli = Cli::parse();
    match bench(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            let is_input = e.chain().any(|c| c.is::<net::FlagError>());
            std::process::ExitCode::from(if is_input { 2 } else { 1 })
        }
    }
}

fn bench(cli: Cli) -> Result<()> {
    match &cli.command {
        Some(Sub::Pong { listen }) => return pong(listen),
        Some(Sub::Echo { connect, index }) => return echo(connect, *index),
        None => {}
    }
    let mechanism = Mechanism::from_name(&cli.mechanism).ok_or_else(|| {
        net::FlagError(format!(
            "--mechanism: unknown mechanism \"{}\"",
            cli.mechanism
        ))
    })?;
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
        "As zenoh's own z_ping and z_pong measure it: a client process puts a 4-byte payload and waits, blocking, for the echo; a router process puts it back from its subscriber's callback (Block, express): {} round trips after 100 of warm-up.\n",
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

    println!("## zenoh raw fan-out round trip\n");
    println!(
        "A router process (the auctioneer's role) puts a 4-byte payload; N client processes, with the agent's thread layout and publisher, put it back from their subscriber's callback; the router's callback counts the echoes and wakes the main task once, when all are back. No protocol, no model: the floor of any step that needs an answer from each of N agents.\n"
    );
    println!(
        "| N echo processes | round trips | p50 | p99 | p50 / raw RTT p50 |\n|---|---|---|---|---|"
    );
    let mut floors = Vec::new();
    for &n in &cli.sizes {
        let times = fanout(n, cli.fanouts)?;
        floors.push(percentile(&times, 50.0).max(1));
        println!(
            "| {n} | {} | {} µs | {} µs | {:.2}x |",
            times.len(),
            percentile(&times, 50.0),
            percentile(&times, 99.0),
            percentile(&times, 50.0) as f64 / rtt_p50 as f64
        );
    }
    println!();

    let syncs = sync_floor(&dir, 500)?;
    let sync_p50 = percentile(&syncs, 50.0);
    println!("## The write-ahead log's sync\n");
    println!(
        "What the auctioneer adds to every step before it publishes the allocation: appending a step record (about 200 bytes) to a log in the same temporary directory and `File::sync_data`, {} times. The step times below include it.\n",
        syncs.len()
    );
    println!("| p50 | p99 | mean |\n|---|---|---|");
    println!(
        "| {} µs | {} µs | {:.0} µs |\n",
        sync_p50,
        percentile(&syncs, 99.0),
        mean(&syncs)
    );

    println!("## One step (all rounds, announcement to allocation)\n");
    println!("| N agents | launches | steps | step p50 | step p99 | p50 / raw RTT p50 | p50 / fan-out p50 | sync p50 / step p50 | agent RSS median | agent RSS max | auctioneer RSS |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for (&n, &floor) in cli.sizes.iter().zip(&floors) {
        let mut steps = Vec::new();
        let mut rss = Vec::new();
        let mut auctioneer_rss = 0;
        for r in 0..cli.repeats {
            let out = run_launch(&scenario, mechanism, n, r % 20, r / 20, false)?;
            steps.extend(out.step_micros.iter().copied());
            rss.extend(out.agent_rss_kib.iter().copied());
            auctioneer_rss = auctioneer_rss.max(out.auctioneer_rss_kib);
        }
        let p50 = percentile(&steps, 50.0);
        println!(
            "| {n} | {} | {} | {} µs | {} µs | {:.2}x | {:.2}x | {:.0}% | {:.1} MiB | {:.1} MiB | {:.1} MiB |",
            cli.repeats,
            steps.len(),
            p50,
            percentile(&steps, 99.0),
            p50 as f64 / rtt_p50 as f64,
            p50 as f64 / floor as f64,
            100.0 * sync_p50 as f64 / p50.max(1) as f64,
            percentile(&rss, 50.0) as f64 / 1024.0,
            rss.iter().max().copied().unwrap_or(0) as f64 / 1024.0,
            auctioneer_rss as f64 / 1024.0,
        );
    }

    println!("\n## The secure default against the plain configuration\n");
    println!(
        "Interleaved launches of the same trials: plain (no credentials, no access control: `--insecure`) and the secure default (every process authenticated by user and password, the auctioneer as the router enforcing access control, deny by default).\n"
    );
    println!("| N agents | configuration | launches | steps | step p50 | step p99 | agent RSS median | auctioneer RSS | secure / plain step p50 |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for &n in &cli.sizes {
        let mut runs: [(Vec<u64>, Vec<u64>, u64); 2] = Default::default();
        for r in 0..cli.repeats {
            for (i, plain) in [true, false].into_iter().enumerate() {
                let out = run_launch(&scenario, mechanism, n, r % 20, r / 20, plain)?;
                runs[i].0.extend(out.step_micros.iter().copied());
                runs[i].1.extend(out.agent_rss_kib.iter().copied());
                runs[i].2 = runs[i].2.max(out.auctioneer_rss_kib);
            }
        }
        let plain_p50 = percentile(&runs[0].0, 50.0).max(1);
        for (i, name) in ["plain", "secure (default)"].into_iter().enumerate() {
            let (steps, rss, auctioneer) = &runs[i];
            let p50 = percentile(steps, 50.0);
            println!(
                "| {n} | {name} | {} | {} | {} µs | {} µs | {:.1} MiB | {:.1} MiB | {} |",
                cli.repeats,
                steps.len(),
                p50,
                percentile(steps, 99.0),
                percentile(rss, 50.0) as f64 / 1024.0,
                *auctioneer as f64 / 1024.0,
                if i == 1 {
                    format!("{:.3}x", p50 as f64 / plain_p50 as f64)
                } else {
                    String::new()
                }
            );
        }
    }

    println!("\n## Largest run\n");
    println!("| N agents | result | steps | wall time | step p50 | step p99 | agent RSS median | agent RSS max |");
    println!("|---|---|---|---|---|---|---|---|");
    for &n in &cli.scale {
        let started = Instant::now();
        let out = run_launch(&scenario, mechanism, n, 0, 0, false);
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
    scenario: &Scenario,
    mechanism: Mechanism,
    n: u32,
    draw: u32,
    trial: u32,
    plain: bool,
) -> Result<launch::LaunchOutcome> {
    let config = LaunchConfig {
        trial: scenario::world::trial::Trial {
            scenario: scenario.clone(),
            point: scenario.point(n, 4, 4),
            draw,
            trial,
        },
        mechanism,
        models: Vec::new(),
        deployment: None,
        plain,
        connect: None,
        run: launch::fresh_run_id(),
        log: None,
        bin_dir: launch::default_bin_dir()?,
        pace_ms: 0,
        round_timeout_ms: 30_000,
        join_timeout_s: 300,
        grace_ms: 30_000,
        timeout: Duration::from_secs(1200),
        sample_rss: true,
    };
    let out = launch::run(&config)?;
    if !out.failures.is_empty() {
        bail!("{}", out.failures.join("; "));
    }
    Ok(out)
}

/// Appends a step-sized record and syncs, `count` times: the log's cost.
fn sync_floor(dir: &std::path::Path, count: u32) -> Result<Vec<u64>> {
    use std::io::Write;
    let path = dir.join("sync-floor.jsonl");
    let mut file = std::fs::File::create(&path)?;
    let line = format!(
        "{{\"event\":\"allocation\",\"pad\":\"{}\"}}\n",
        "x".repeat(160)
    );
    let mut times = Vec::with_capacity(count as usize);
    for _ in 0..count {
        let started = Instant::now();
        file.write_all(line.as_bytes())?;
        file.sync_data()?;
        times.push(started.elapsed().as_micros() as u64);
    }
    let _ = std::fs::remove_file(&path);
    Ok(times)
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
    Ok(net::runtime(1)?)
}

/// The echo side of the raw round trip, as zenoh's own `z_pong` does it: a
/// router process that puts every ping back from the subscriber's
/// callback, with zenoh's default thread layout.
fn pong(listen: &str) -> Result<()> {
    let rt = runtime()?;
    let session = rt.block_on(async {
        let args = ZenohArgs {
            listen: vec![listen.to_string()],
            ..ZenohArgs::default()
        };
        net::open(&args, Mode::Router).await
    })?;
    let publisher = session
        .declare_publisher("bench/pong")
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    let _subscriber = session
        .declare_subscriber("bench/ping")
        .callback(move |sample| {
            let payload = sample.payload().to_bytes().into_owned();
            if payload == b"stop" {
                let _ = tx.send(());
            } else {
                let _ = publisher.put(payload).wait();
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let _ = rx.recv();
    Ok(())
}

/// Round trips to a `pong` child process, in microseconds, as zenoh's own
/// `z_ping` measures them: a client puts and waits, blocking, for the echo.
fn ping(count: u32) -> Result<Vec<u64>> {
    let endpoint = format!("tcp/127.0.0.1:{}", launch::free_port()?);
    let exe: PathBuf = std::env::current_exe()?;
    let mut child = Command::new(exe)
        .args(["pong", "--listen", &endpoint])
        .stdin(Stdio::null())
        .spawn()
        .context("starting the pong process")?;
    let result = (|| {
        let rt = runtime()?;
        let session = rt.block_on(net::open(&ZenohArgs::client(&endpoint), Mode::Client))?;
        let publisher = session
            .declare_publisher("bench/ping")
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let subscriber = session
            .declare_subscriber("bench/pong")
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let put = |payload: Vec<u8>| {
            publisher
                .put(payload)
                .wait()
                .map_err(|e| anyhow::anyhow!("{e}"))
        };
        // Until the echo works, a ping can fall on nobody: retry the first.
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            put(b"warmup".to_vec())?;
            if let Ok(Some(_)) = subscriber.recv_timeout(Duration::from_millis(200)) {
                break;
            }
            if Instant::now() > deadline {
                bail!("the pong process did not answer within 30 s");
            }
        }
        std::thread::sleep(Duration::from_millis(100));
        while subscriber.try_recv().ok().flatten().is_some() {}
        let mut rtt = Vec::with_capacity(count as usize);
        for i in 0..count + 100 {
            let payload = i.to_le_bytes().to_vec();
            let started = Instant::now();
            put(payload.clone())?;
            loop {
                let sample = subscriber
                    .recv_timeout(Duration::from_secs(5))
                    .map_err(|e| anyhow::anyhow!("{e}"))?
                    .context("a ping got no pong within 5 s")?;
                if sample.payload().to_bytes().as_ref() == payload.as_slice() {
                    break;
                }
            }
            // The first 100 warm the path up.
            if i >= 100 {
                rtt.push(started.elapsed().as_micros() as u64);
            }
        }
        let _ = put(b"stop".to_vec());
        std::thread::sleep(Duration::from_millis(100));
        let _ = session.close().wait();
        Ok(rtt)
    })();
    let _ = child.kill();
    let _ = child.wait();
    result
}

/// One echo process of the fan-out measurement.
fn echo(connect: &str, index: u32) -> Result<()> {
    if std::env::var_os("ZENOH_RUNTIME").is_none() {
        std::env::set_var("ZENOH_RUNTIME", net::AGENT_ZENOH_RUNTIME);
    }
    runtime()?.block_on(async {
        let session = net::open(&ZenohArgs::client(connect), Mode::Client).await?;
        // The agent's publisher, on the agent's thread layout.
        let publisher = net::batched_publisher(&session, format!("bench/fan/pong/{index}")).await?;
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<()>();
        let _sub = session
            .declare_subscriber("bench/fan/ping")
            .callback(move |sample| {
                let payload = sample.payload().to_bytes().into_owned();
                if payload == b"stop" {
                    let _ = tx.send(());
                    return;
                }
                let _ = publisher.put(payload).wait();
            })
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let _ = rx.recv().await;
        let _ = session.close().await;
        anyhow::Ok(())
    })
}

/// Round trips from a router to `n` echo client processes: the time from a
/// put until every echo has come back, in microseconds. The floor of one
/// round of the protocol with `n` agents.
fn fanout(n: u32, count: u32) -> Result<Vec<u64>> {
    let endpoint = format!("tcp/127.0.0.1:{}", launch::free_port()?);
    let exe: PathBuf = std::env::current_exe()?;
    runtime()?.block_on(async {
        let args = ZenohArgs {
            listen: vec![endpoint.clone()],
            ..ZenohArgs::default()
        };
        let session = net::open(&args, Mode::Router).await?;
        let publisher = session
            .declare_publisher("bench/fan/ping")
            .congestion_control(CongestionControl::Block)
            .express(true)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        // As the auctioneer does: the callback counts the echoes of the
        // current ping and wakes the main task once, when all are back.
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<u32>();
        let current: Arc<Mutex<(u32, u32)>> = Arc::new(Mutex::new((u32::MAX, 0)));
        let c = current.clone();
        let _sub = session
            .declare_subscriber("bench/fan/pong/*")
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                let Ok(b) = <[u8; 4]>::try_from(bytes.as_ref()) else {
                    return;
                };
                let mut cur = c.lock().unwrap_or_else(|p| p.into_inner());
                if u32::from_le_bytes(b) == cur.0 {
                    cur.1 += 1;
                    if cur.1 == n {
                        let _ = tx.send(cur.0);
                    }
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut children = Vec::new();
        for i in 0..n {
            children.push(
                Command::new(&exe)
                    .args(["echo", "--connect", &endpoint, "--index", &i.to_string()])
                    .stdin(Stdio::null())
                    .spawn()
                    .context("starting an echo process")?,
            );
        }
        let ping = |seq: u32| {
            *current.lock().unwrap_or_else(|p| p.into_inner()) = (seq, 0);
            publisher.put(seq.to_le_bytes().to_vec()).wait()
        };
        // Until every echo answers, repeat a warm-up ping.
        let deadline = Instant::now() + Duration::from_secs(60);
        let mut seq: u32 = u32::MAX - 1;
        loop {
            ping(seq).map_err(|e| anyhow::anyhow!("{e}"))?;
            if let Ok(Some(s)) = tokio::time::timeout(Duration::from_millis(300), rx.recv()).await {
                if s == seq {
                    break;
                }
            }
            if Instant::now() > deadline {
                bail!("the echo processes did not all answer within 60 s");
            }
            seq -= 1;
        }
        // Let stragglers of the warm-up land.
        tokio::time::sleep(Duration::from_millis(100)).await;
        while rx.try_recv().is_ok() {}
        let mut times = Vec::with_capacity(count as usize);
        for i in 0..count + 100 {
            let started = Instant::now();
            ping(i).map_err(|e| anyhow::anyhow!("{e}"))?;
            loop {
                let s = tokio::time::timeout(Duration::from_secs(5), rx.recv())
                    .await
                    .context("an echo did not come back within 5 s")?
                    .context("the echo subscriber closed")?;
                if s == i {
                    break;
                }
            }
            if i >= 100 {
                times.push(started.elapsed().as_micros() as u64);
            }
        }
        let _ = publisher.put(b"stop".to_vec()).await;
        tokio::time::sleep(Duration::from_millis(200)).await;
        for mut c in children {
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = session.close().await;
        Ok(times)
    })
}
