//! The networked system as real processes: `scenario deploy`, `scenario
//! launch`, `scenario router`, `agent` and `auctioneer` on loopback TCP,
//! multicast scouting off, ports from the OS. Every wait has a generous timeout, and nothing
//! here measures speed (that is `netbench`'s job).

use crate::support::{bin, root};
use net::{Mode, ZenohArgs};
use protocol::codec::{encode, HEADER_BYTES, MAX_MESSAGE_BYTES};
use protocol::keys::{Keys, RunId};
use protocol::prices::Prices;
use protocol::wire::{
    Allocation, Announce, Answer, Ask, Demand, Finish, Message, PriceRound, Register, Report,
    Status,
};
use protocol::{Bid, BidKind, Health};
use scenario::live::launch::free_port;
use scenario::live::log::{parse_log, ParsedLog};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::{Session, Wait};

const MECHANISMS: [&str; 5] = [
    "regret-iterative",
    "value-iterative",
    "regret-single",
    "fcfs",
    "sickest-first",
];

/// The longest any one process run may take here, on a loaded 2-core box.
const RUN_TIMEOUT: Duration = Duration::from_secs(300);

fn demo() -> PathBuf {
    root().join("scenarios/demo.toml")
}

fn demo_str() -> String {
    demo().display().to_string()
}

/// A process whose output is read on threads (so a chatty stderr cannot
/// block it) and which is killed if the test ends first.
struct Spawned {
    name: String,
    child: Option<Child>,
    stdout: Option<JoinHandle<Vec<u8>>>,
    stderr: Option<JoinHandle<Vec<u8>>>,
}

fn reader(mut pipe: impl Read + Send + 'static) -> JoinHandle<Vec<u8>> {
    std::thread::spawn(move || {
        let mut buf = Vec::new();
        let _ = pipe.read_to_end(&mut buf);
        buf
    })
}

impl Spawned {
    fn new(name: &str, command: &mut Command) -> Spawned {
        let mut child = command
            .current_dir(root())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        let stdout = child.stdout.take().map(reader);
        let stderr = child.stderr.take().map(reader);
        Spawned {
            name: name.to_string(),
            child: Some(child),
            stdout,
            stderr,
        }
    }

    /// Waits for the process to end, at most `timeout`.
    fn wait(mut self, timeout: Duration) -> Output {
        let mut child = self.child.take().expect("not yet waited");
        let deadline = Instant::now() + timeout;
        let status = loop {
            if let Some(status) = child.try_wait().expect("try_wait") {
                break status;
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                let err = self.stderr.take().map(|h| h.join().unwrap_or_default());
                panic!(
                    "{} did not finish within {timeout:?}; stderr: {}",
                    self.name,
                    String::from_utf8_lossy(&err.unwrap_or_default())
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let join = |h: Option<JoinHandle<Vec<u8>>>| h.map(|h| h.join().unwrap_or_default());
        Output {
            status,
            stdout: join(self.stdout.take()).unwrap_or_default(),
            stderr: join(self.stderr.take()).unwrap_or_default(),
        }
    }
}

impl Spawned {
    /// Kills the process and returns what it wrote.
    fn kill(mut self) -> Output {
        if let Some(child) = &mut self.child {
            let _ = child.kill();
        }
        self.wait(Duration::from_secs(30))
    }
}

impl Drop for Spawned {
    fn drop(&mut self) {
        if let Some(child) = &mut self.child {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A real zenoh router (`scenario router`) on a free loopback port,
/// enforcing a deployment's `router.json5` (its users, its access control).
/// Its access-control decisions are traced to its stderr.
struct Router {
    endpoint: String,
    process: Spawned,
}

impl Router {
    fn start(config: &Path) -> Router {
        Router::start_on("tcp", config)
    }

    fn start_on(scheme: &str, config: &Path) -> Router {
        let port = free_port().expect("free port");
        let endpoint = format!("{scheme}/127.0.0.1:{port}");
        let process = Spawned::new(
            "scenario router",
            Command::new(bin("scenario"))
                .env(
                    "RUST_LOG",
                    "warn,zenoh::net::routing::interceptor::access_control=trace",
                )
                .arg("router")
                .arg("--zenoh-config")
                .arg(config)
                .args(["--listen", &endpoint]),
        );
        Router { endpoint, process }
    }

    /// The address of its tcp endpoint, for a proxy in front of it.
    fn address(&self) -> std::net::SocketAddr {
        self.endpoint
            .strip_prefix("tcp/")
            .and_then(|a| a.parse().ok())
            .expect("a tcp endpoint")
    }

    /// A router on `endpoint` (a restart on the same port).
    fn start_at(endpoint: &str, config: &Path) -> Router {
        let process = Spawned::new(
            "scenario router",
            Command::new(bin("scenario"))
                .arg("router")
                .arg("--zenoh-config")
                .arg(config)
                .args(["--listen", endpoint]),
        );
        Router {
            endpoint: endpoint.to_string(),
            process,
        }
    }

    /// Stops the router and returns what it logged.
    fn stop(self) -> String {
        text(&self.process.kill().stderr)
    }
}

/// A session as `user` of the deployment (its zenoh configuration file).
async fn client(endpoint: &str, dep: &Deployed, user: &str) -> Session {
    tokio::time::timeout(
        Duration::from_secs(60),
        net::open(
            &ZenohArgs::client(endpoint).with_config(dep.zenoh_config(user)),
            Mode::Client,
        ),
    )
    .await
    .expect("connect within 60 s")
    .expect("open a zenoh session")
}

/// Tries to open a session with `config` (or none), giving up after 3 s.
async fn try_client(endpoint: &str, config: Option<&Path>) -> Result<Session, String> {
    let mut args = ZenohArgs::client(endpoint);
    args.connect_timeout_ms = 3000;
    if let Some(c) = config {
        args = args.with_config(c);
    }
    match tokio::time::timeout(Duration::from_secs(20), net::open(&args, Mode::Client)).await {
        Ok(Ok(session)) => Ok(session),
        Ok(Err(e)) => Err(format!("{e:#}")),
        Err(_) => Err("timed out".to_string()),
    }
}

/// The auctioneer's status, if it answers within 2 s.
async fn status(session: &Session, keys: &Keys) -> Option<Status> {
    let replies = session
        .get(keys.status())
        .timeout(Duration::from_secs(2))
        .await
        .ok()?;
    let reply = tokio::time::timeout(Duration::from_secs(3), replies.recv_async())
        .await
        .ok()?
        .ok()?;
    let sample = reply.result().ok()?;
    serde_json::from_slice(&sample.payload().to_bytes()).ok()
}

/// Polls the status until `ready` holds, at most `timeout`.
async fn status_until(
    session: &Session,
    keys: &Keys,
    timeout: Duration,
    ready: impl Fn(&Status) -> bool,
) -> Status {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(s) = status(session, keys).await {
            if ready(&s) {
                return s;
            }
        }
        assert!(
            Instant::now() < deadline,
            "status not reached within {timeout:?}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn simulate(patients: u32, mechanism: &str, draw: u32, trial: u32) -> String {
    simulate_with(patients, mechanism, draw, trial, &[])
}

fn simulate_with(patients: u32, mechanism: &str, draw: u32, trial: u32, extra: &[&str]) -> String {
    let out = Command::new(bin("scenario"))
        .args(["simulate", &demo_str(), "--json", "--mechanism", mechanism])
        .args(["--patients", &patients.to_string()])
        .args(["--draw", &draw.to_string(), "--trial", &trial.to_string()])
        .args(extra)
        .output()
        .expect("simulate runs");
    assert!(out.status.success(), "simulate: {}", text(&out.stderr));
    text(&out.stdout)
}

/// Waits for a spawned process off the async runtime (bounded by
/// `RUN_TIMEOUT`) and returns its output.
async fn wait(process: Spawned) -> Output {
    tokio::task::spawn_blocking(move || process.wait(RUN_TIMEOUT))
        .await
        .expect("join")
}

/// Waits for a spawned process and asserts that it succeeded.
async fn wait_ok(process: Spawned) -> Output {
    let out = wait(process).await;
    assert!(out.status.success(), "{}", text(&out.stderr));
    out
}

/// The allocations an auctioneer logged are exactly `scenario simulate`'s.
fn assert_log_matches_simulate(
    parsed: &ParsedLog,
    patients: u32,
    mechanism: &str,
    draw: u32,
    trial: u32,
) {
    let expected: serde_json::Value =
        serde_json::from_str(&simulate(patients, mechanism, draw, trial)).expect("json");
    let allocations: Vec<serde_json::Value> = parsed
        .allocations
        .iter()
        .map(|(t, g)| serde_json::json!([t, g.patient, g.resource]))
        .collect();
    assert_eq!(
        serde_json::Value::from(allocations),
        expected["allocations"]
    );
}

fn launch(patients: u32, mechanism: &str, draw: u32, trial: u32, extra: &[&str]) -> Spawned {
    Spawned::new(
        "scenario launch",
        Command::new(bin("scenario"))
            .args(["launch", &demo_str(), "--json", "--mechanism", mechanism])
            .args(["--patients", &patients.to_string()])
            .args(["--draw", &draw.to_string(), "--trial", &trial.to_string()])
            .args(extra),
    )
}

fn unique_run(tag: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("test-{tag}-{}-{nanos}", std::process::id())
}

fn keys(run: &str) -> Keys {
    Keys::new(&RunId::new(run).expect("valid run id"))
}

/// The same scenario, N, draw, trial and mechanism give the
/// same document in process and on the wire, with 8 agent processes.
#[test]
fn launch_prints_what_simulate_prints_for_every_mechanism() {
    for (i, mechanism) in MECHANISMS.iter().enumerate() {
        let (draw, trial) = ((i % 2) as u32, 1);
        let expected = simulate(8, mechanism, draw, trial);
        let out = launch(8, mechanism, draw, trial, &[]).wait(RUN_TIMEOUT);
        assert!(out.status.success(), "{mechanism}: {}", text(&out.stderr));
        assert_eq!(text(&out.stdout), expected, "{mechanism}");
    }
}

/// A ward with every feature beyond the paper's (docs/model.md "Wards
/// beyond the paper"), shared with `scenario replay`'s tests: its comments
/// say what it holds.
const WARD_SCENARIO: &str = include_str!("../data/ward-beyond.toml");

/// On a ward with arrivals, copies, durations and
/// partial-order pathways, `launch` prints what `simulate` prints, for
/// every mechanism. The launch starts each later patient's process only
/// when the run reaches the step before its arrival, so that it registers
/// in the middle of the run; the auctioneer waits for it at its arrival
/// step and expects answers only from arrived, non-busy patients. The log
/// shows both: patients 3..6 take part from their arrival on, and the
/// iterative auctions need second rounds.
#[test]
fn launch_prints_what_simulate_prints_on_a_ward_beyond_the_papers() {
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("net-ward.toml");
    std::fs::write(&file, WARD_SCENARIO).expect("write the scenario");
    let f = file.display().to_string();
    let run = |command: &str, mechanism: &str, extra: &[&str]| {
        let mut c = Command::new(bin("scenario"));
        c.args([command, &f, "--json", "--mechanism", mechanism])
            .args(["--patients", "7", "--draw", "0", "--trial", "1"])
            .args(extra);
        c
    };
    let mut second_rounds = 0;
    for mechanism in MECHANISMS.iter().chain(&["regret-matching"]) {
        let out = run("simulate", mechanism, &[]).output().expect("simulate");
        assert!(out.status.success(), "{}", text(&out.stderr));
        let expected = text(&out.stdout);
        let log = dir.path().join(format!("{mechanism}.jsonl"));
        let log_arg = log.display().to_string();
        let out = Spawned::new(
            "scenario launch",
            run("launch", mechanism, &["--log", &log_arg]).env("RUST_LOG", "info"),
        )
        .wait(RUN_TIMEOUT);
        assert!(out.status.success(), "{mechanism}: {}", text(&out.stderr));
        assert_eq!(text(&out.stdout), expected, "{mechanism}");
        // Each later patient registered in the middle of the run: the
        // auctioneer's log line says how many steps were logged by then
        // (patient p's process starts once the steps before a_p - 1 are).
        let err = text(&out.stderr);
        for (p, arrival) in [(3u32, 10u32), (5, 11), (6, 13)] {
            let logged: Vec<u32> = err
                .lines()
                .filter_map(|l| l.split(&format!("registered patient {p} (")).nth(1))
                .filter_map(|rest| rest.split(' ').next()?.parse().ok())
                .collect();
            assert!(
                logged.first().is_some_and(|&l| l + 1 >= arrival && l <= arrival),
                "{mechanism}: patient {p} (arrives at {arrival}) registered with {logged:?} steps logged"
            );
        }
        let journal =
            auctioneer::journal::Journal::parse(&std::fs::read_to_string(&log).expect("the log"))
                .expect("a valid log");
        let arrivals = [0, 0, 1, 10, 10, 11, 13];
        for s in &journal.steps {
            assert!(
                s.active
                    .iter()
                    .all(|&p| arrivals[p as usize] <= s.step && s.step < arrivals[p as usize] + 8),
                "{mechanism}: step {} waits for {:?}, outside their stay",
                s.step,
                s.active
            );
        }
        assert!(
            journal.steps.iter().any(|s| s.active.contains(&6)),
            "{mechanism}: the last patient, started at step 12, took part"
        );
        second_rounds += journal.steps.iter().filter(|s| s.rounds > 1).count();
    }
    assert!(
        second_rounds > 0,
        "the iterative auctions had second rounds"
    );
    // Setup (j)'s emergency department: named conditions, whose pathways
    // have 2 to 5 positions, on cards of a ward whose pathway length is
    // the longest, Poisson arrivals.
    let j = root().join("scenarios/setup-j.toml").display().to_string();
    let trial = ["--patients", "10", "--draw", "0", "--trial", "0"];
    let mechanism = ["--json", "--mechanism", "regret-iterative"];
    let (simulated, launched) = (dir.path().join("sim.svg"), dir.path().join("launch.svg"));
    let out = Command::new(bin("scenario"))
        .args(["simulate", &j])
        .args(mechanism)
        .args(trial)
        .arg("--plot")
        .arg(&simulated)
        .output()
        .expect("simulate");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let expected = text(&out.stdout);
    let out = Spawned::new(
        "scenario launch",
        Command::new(bin("scenario"))
            .args(["launch", &j])
            .args(mechanism)
            .args(trial)
            .arg("--plot")
            .arg(&launched),
    )
    .wait(RUN_TIMEOUT);
    assert!(out.status.success(), "setup (j): {}", text(&out.stderr));
    assert_eq!(text(&out.stdout), expected, "setup (j)");
    // The timeline of the run on the wire, with the ward's durations and
    // arrivals from its public facts, is simulate's, byte for byte.
    let figure = std::fs::read_to_string(&launched).expect("launch drew");
    assert!(figure.contains("triage") && figure.contains("patient 9"));
    assert_eq!(
        figure,
        std::fs::read_to_string(&simulated).expect("simulate drew")
    );
    // Setup (g) sweeps its Poisson rate: `--rate` picks the point, on the
    // wire as in process; without it the launch is refused before any
    // process starts.
    let g = root().join("scenarios/setup-g.toml").display().to_string();
    let trial = [
        "--patients",
        "5",
        "--draw",
        "1",
        "--trial",
        "0",
        "--rate",
        "2",
    ];
    let out = Command::new(bin("scenario"))
        .args(["simulate", &g])
        .args(mechanism)
        .args(trial)
        .output()
        .expect("simulate");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let expected = text(&out.stdout);
    let out = Spawned::new(
        "scenario launch",
        Command::new(bin("scenario"))
            .args(["launch", &g])
            .args(mechanism)
            .args(trial),
    )
    .wait(RUN_TIMEOUT);
    assert!(out.status.success(), "setup (g): {}", text(&out.stderr));
    assert_eq!(text(&out.stdout), expected, "setup (g) at rate 2");
    let out = Command::new(bin("scenario"))
        .args(["launch", &g])
        .args(mechanism)
        .args(&trial[..6])
        .output()
        .expect("launch");
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("--rate is needed") && out.stdout.is_empty(),
        "{}",
        text(&out.stderr)
    );
}

/// A later patient that never registers (its machine died before it
/// arrived) is out for good once the join timeout passes at its arrival
/// step; the others' run goes on and completes (exit 0), and the log says
/// when it left.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_later_patient_that_never_comes_is_out_for_good() {
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("late.toml");
    std::fs::write(
        &file,
        "name = \"late\"\npatients = 2\nresources = 2\nconditions = 1\npathway_length = 2\nhorizon = 6\ndraws = 1\ntrials = 1\nmechanisms = [\"fcfs\"]\nseed = 3\n\n[arrivals]\nsteps = [0, 2]\n",
    )
    .expect("write");
    let out_dir = tempfile::tempdir().expect("temp dir");
    let run = unique_run("late");
    let out = Command::new(bin("scenario"))
        .arg("deploy")
        .arg(&file)
        .args(["--mechanism", "fcfs", "--run", &run, "--patients", "2"])
        .args(["--draw", "0", "--trial", "0", "--out"])
        .arg(out_dir.path())
        .output()
        .expect("deploy runs");
    assert!(out.status.success(), "deploy: {}", text(&out.stderr));
    let dep = Deployed { dir: out_dir, run };
    let log = dir.path().join("alloc.jsonl");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().expect("port"));
    let auctioneer = auctioneer(
        &dep,
        &log,
        &["--listen", &endpoint],
        &["--join-timeout", "2", "--linger-ms", "500"],
    );
    let only = agent(&dep, 0, &endpoint);
    let out = wait(auctioneer).await;
    let err = text(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("patient 1, due by step 2, did not register"),
        "{err}"
    );
    wait_ok(only).await;
    let text_log = std::fs::read_to_string(&log).expect("the log");
    assert!(
        text_log.contains("{\"event\":\"departed\",\"patient\":1,\"step\":2}"),
        "{text_log}"
    );
    let finish = finish_line(&text_log);
    assert_eq!(finish["complete"], serde_json::json!(true), "{finish}");
    assert_eq!(finish["departed"], serde_json::json!([[1, 2]]), "{finish}");
}

/// `launch --plot`: the agents' reports are the trace the ward timeline is
/// drawn from, so the figure of a run on the wire is `simulate --plot`'s,
/// byte for byte, and the JSON is unchanged; a figure that is neither SVG
/// nor PNG is refused before any process starts.
#[test]
fn launch_plot_draws_the_timeline_simulate_draws() {
    let dir = tempfile::tempdir().expect("temp dir");
    let simulated = dir.path().join("simulated.svg");
    let launched = dir.path().join("launched.svg");
    let path = |p: &Path| p.display().to_string();
    let expected = simulate_with(3, "fcfs", 0, 1, &["--plot", &path(&simulated)]);
    assert_eq!(expected, simulate(3, "fcfs", 0, 1));
    let out = launch(3, "fcfs", 0, 1, &["--plot", &path(&launched)]).wait(RUN_TIMEOUT);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout), expected);
    let figure = std::fs::read_to_string(&launched).expect("launch wrote the figure");
    assert!(figure.contains("patient 2") && figure.contains("discharge"));
    assert_eq!(
        figure,
        std::fs::read_to_string(&simulated).expect("simulate wrote the figure")
    );
    let gif = dir.path().join("launched.gif");
    let refused = launch(3, "fcfs", 0, 1, &["--plot", &path(&gif)]).wait(RUN_TIMEOUT);
    assert_eq!(refused.status.code(), Some(2), "{}", text(&refused.stderr));
    let err = text(&refused.stderr);
    assert!(
        err.contains("--plot") && err.contains("launched.gif"),
        "{err}"
    );
    assert!(refused.stdout.is_empty() && !gif.exists());
}

/// With learned beliefs (each agent learns from the market
/// statistics on `aucmdp/<run>/market`) and calibrated ones (the
/// experimenter's fixed point, carried on the cards), the run on the wire
/// is the one in process, for every mechanism.
#[test]
fn launch_prints_what_simulate_prints_with_learned_and_calibrated_beliefs() {
    let mut moved = 0;
    for mode in ["learned", "calibrated"] {
        for (i, mechanism) in MECHANISMS.iter().enumerate() {
            let (draw, trial) = ((i % 2) as u32, 1);
            let flags = ["--beliefs", mode];
            let expected = simulate_with(8, mechanism, draw, trial, &flags);
            if expected != simulate(8, mechanism, draw, trial) {
                moved += 1;
            }
            let out = launch(8, mechanism, draw, trial, &flags).wait(RUN_TIMEOUT);
            assert!(
                out.status.success(),
                "{mode} {mechanism}: {}",
                text(&out.stderr)
            );
            assert_eq!(text(&out.stdout), expected, "{mode} {mechanism}");
        }
    }
    // The modes change what the bid mechanisms do (else this test would
    // not tell them apart from the paper's).
    assert!(
        moved >= 2,
        "only {moved} runs differ from the paper's beliefs"
    );
}

/// A learning run through a real router, checked against
/// `scenario replay`, which recomputes every step's market statistics and
/// every learner's belief from the log and the cards alone.
#[test]
fn a_learned_run_through_a_router_is_its_replay() {
    let dep = deploy_with(
        "learned",
        8,
        "regret-iterative",
        1,
        1,
        &["--beliefs", "learned"],
    );
    let router = Router::start(&dep.router_config());
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let out = launch(
        8,
        "regret-iterative",
        1,
        1,
        &[
            "--beliefs",
            "learned",
            "--deploy",
            &dep.path(),
            "--connect",
            &router.endpoint,
            "--log",
            log.to_str().expect("utf-8 path"),
        ],
    )
    .wait(RUN_TIMEOUT);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(
        text(&out.stdout),
        simulate_with(8, "regret-iterative", 1, 1, &["--beliefs", "learned"])
    );
    assert_launch_is_replay(&out, &log, &dep);
    // Every step's record carries the statistics it published.
    let logged = std::fs::read_to_string(&log).expect("log");
    assert!(
        logged.contains("\"market\":{\"resources\":[{\"bids\":"),
        "{logged}"
    );
}

/// With priced beliefs the auctioneer solves the prices over the wire
/// (each round published on `aucmdp/<run>/prices`, each patient's demand
/// on its own key) and the patients bid from the result: the run is the
/// one in process, bit for bit, and `scenario replay` solves every logged
/// solve again from the cards alone.
#[test]
fn a_priced_run_on_the_wire_is_the_simulators_and_its_replay() {
    let flags = ["--beliefs", "priced"];
    let (patients, draw, trial) = (3, 1, 0);
    let expected = simulate_with(patients, "regret-iterative", draw, trial, &flags);
    assert_ne!(
        expected,
        simulate(patients, "regret-iterative", draw, trial),
        "the prices change the run (else this test would not tell them apart)"
    );
    let dep = deploy_with("priced", patients, "regret-iterative", draw, trial, &flags);
    let router = Router::start(&dep.router_config());
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let out =
        launch_priced(&dep, (patients, draw, trial), &router.endpoint, &log, &[]).wait(RUN_TIMEOUT);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout), expected);
    assert_launch_is_replay(&out, &log, &dep);
    // Every step's solve is logged (the demo's settings solve at every
    // step), none with a demand missing.
    let logged = std::fs::read_to_string(&log).expect("log");
    let solves = logged
        .lines()
        .filter(|l| l.contains("\"event\":\"prices\""))
        .count();
    let steps = logged
        .lines()
        .filter(|l| l.contains("\"event\":\"allocation\""))
        .count();
    assert_eq!(solves, steps, "{logged}");
    assert!(!logged.contains("\"missing\":[["), "{logged}");
    // A log that says patient 0's first demand was missing is not this
    // run's: replay solves step 0 without it and refuses the logged prices.
    let tampered = dir.path().join("tampered.jsonl");
    let edited = logged.replacen("\"missing\":[]", "\"missing\":[[0,0]]", 1);
    std::fs::write(&tampered, edited).expect("write");
    let out = Command::new(bin("scenario"))
        .arg("replay")
        .arg(&tampered)
        .args(["--deploy", &dep.path(), "--json"])
        .output()
        .expect("replay runs");
    let err = text(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("step 0") && err.contains("prices"), "{err}");
}

/// Bad demands on a patient's own key (with its own credentials): of
/// another patient, of a broken shape, out of range, not a message. Each
/// is dropped and counted, the honest demand still counts, and the run is
/// the one in process.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_demands_are_dropped_and_change_nothing() {
    let flags = ["--beliefs", "priced"];
    let (patients, draw, trial) = (3, 1, 0);
    let expected = simulate_with(patients, "regret-iterative", draw, trial, &flags);
    let dep = deploy_with(
        "bad-demand",
        patients,
        "regret-iterative",
        draw,
        trial,
        &flags,
    );
    let router = Router::start(&dep.router_config());
    let keys = dep.keys();
    let as_patient = client(&router.endpoint, &dep, "patient-1").await;
    let demand = |patient, uses: Vec<f64>| {
        encode(&Message::Demand(Demand {
            step: 0,
            round: 0,
            patient,
            uses,
        }))
        .expect("encode")
    };
    let payloads = vec![
        demand(2, vec![0.0; 160]),
        demand(1, vec![0.5; 3]),
        demand(1, vec![2.0; 160]),
        b"AM\x07\x00not a demand".to_vec(),
    ];
    let stop = Arc::new(AtomicBool::new(false));
    let (key, halt) = (keys.demand(1), stop.clone());
    let injector = tokio::spawn(async move {
        while !halt.load(Ordering::Relaxed) {
            for p in &payloads {
                let _ = as_patient.put(&key, p.clone()).await;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    });
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let launched = launch_priced(&dep, (patients, draw, trial), &router.endpoint, &log, &[]);
    let out = wait(launched).await;
    stop.store(true, Ordering::Relaxed);
    tokio::time::timeout(Duration::from_secs(30), injector)
        .await
        .expect("the injector stops")
        .expect("the injector does not panic");
    let err = text(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert_eq!(text(&out.stdout), expected);
    let finish = finish_line(&std::fs::read_to_string(&log).expect("log"));
    assert!(finish["dropped"].as_u64() > Some(0), "{finish}");
    assert!(
        err.contains("dropped message") && err.contains("/demand/1"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

/// Without a router of its own (the auctioneer is the router), with the
/// heuristics too: a mechanism that reads no amount solves no prices,
/// and its run is the paper's, as in process.
#[test]
fn launch_prints_what_simulate_prints_with_priced_beliefs() {
    for mechanism in ["regret-iterative", "fcfs"] {
        let flags = ["--beliefs", "priced"];
        let expected = simulate_with(4, mechanism, 0, 1, &flags);
        let out = launch(4, mechanism, 0, 1, &flags).wait(RUN_TIMEOUT);
        assert!(out.status.success(), "{mechanism}: {}", text(&out.stderr));
        assert_eq!(text(&out.stdout), expected, "{mechanism}");
    }
}

/// A real router enforcing the deployment's
/// router.json5, the auctioneer and the agents as its clients, each with
/// its own credentials, as in the compose file.
#[test]
fn a_run_through_a_real_router_gives_the_same_answer() {
    let dep = deploy("router", 8, "regret-iterative", 1, 0);
    let router = Router::start(&dep.router_config());
    let expected = simulate(8, "regret-iterative", 1, 0);
    let out = launch(
        8,
        "regret-iterative",
        1,
        0,
        &["--deploy", &dep.path(), "--connect", &router.endpoint],
    )
    .wait(RUN_TIMEOUT);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout), expected);
    // Without --deploy there are no credentials the router knows.
    let out = launch(
        8,
        "regret-iterative",
        1,
        0,
        &["--connect", &router.endpoint],
    )
    .wait(RUN_TIMEOUT);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("--connect needs --deploy DIR"));
}

/// With a hundred agents the allocation takes long enough to fan out that
/// the first agents report before the auctioneer's main task hears that the
/// step is done (the allocation goes out from the bid callback): no report
/// may be lost to that race, nor any round wait for a patient whose
/// discharge report was missed. The log shows neither `no-report` nor
/// `silent`, and the run is the simulator's.
#[test]
fn a_hundred_agents_lose_no_report() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let expected = simulate(100, "regret-iterative", 0, 1);
    let out = launch(
        100,
        "regret-iterative",
        0,
        1,
        &["--log", log.to_str().expect("utf-8 path")],
    )
    .wait(RUN_TIMEOUT);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout), expected);
    let log = std::fs::read_to_string(&log).expect("log");
    for line in log.lines() {
        let event: serde_json::Value = serde_json::from_str(line).expect("a JSON line");
        assert!(
            event["event"] != "no-report" && event["event"] != "silent",
            "{line}"
        );
    }
    assert!(parse_log(&log).finished);
}

/// A deployment of the demo ward written by `scenario deploy` into a
/// temporary directory, with a run id of its own.
struct Deployed {
    dir: tempfile::TempDir,
    run: String,
}

impl Deployed {
    fn ward(&self) -> PathBuf {
        self.dir.path().join("ward.json")
    }

    fn card(&self, patient: u32) -> PathBuf {
        self.dir.path().join(format!("patient-{patient}.json"))
    }

    fn keys(&self) -> Keys {
        keys(&self.run)
    }

    fn path(&self) -> String {
        self.dir.path().display().to_string()
    }

    fn zenoh_config(&self, user: &str) -> PathBuf {
        self.dir.path().join("zenoh").join(format!("{user}.json5"))
    }

    fn router_config(&self) -> PathBuf {
        self.dir.path().join("router.json5")
    }
}

/// `scenario launch` of the deployment `dep` of a regret auction with
/// priced beliefs, of (patients, draw, trial) as deployed, through
/// `endpoint`, its log in `log`, with `extra` flags.
fn launch_priced(
    dep: &Deployed,
    (patients, draw, trial): (u32, u32, u32),
    endpoint: &str,
    log: &Path,
    extra: &[&str],
) -> Spawned {
    let deployment = dep.path();
    let mut args = vec!["--beliefs", "priced", "--deploy", &deployment];
    args.extend(["--connect", endpoint]);
    args.extend(["--log", log.to_str().expect("utf-8 path")]);
    args.extend_from_slice(extra);
    launch(patients, "regret-iterative", draw, trial, &args)
}

/// `scenario deploy --collector` of the demo scenario.
fn deploy(tag: &str, patients: u32, mechanism: &str, draw: u32, trial: u32) -> Deployed {
    deploy_with(tag, patients, mechanism, draw, trial, &[])
}

fn deploy_with(
    tag: &str,
    patients: u32,
    mechanism: &str,
    draw: u32,
    trial: u32,
    extra: &[&str],
) -> Deployed {
    let dir = tempfile::tempdir().expect("temp dir");
    let run = unique_run(tag);
    let out = Command::new(bin("scenario"))
        .args(["deploy", &demo_str(), "--mechanism", mechanism])
        .args(["--run", &run, "--collector"])
        .args(["--patients", &patients.to_string()])
        .args(["--draw", &draw.to_string(), "--trial", &trial.to_string()])
        .arg("--out")
        .arg(dir.path())
        .args(extra)
        .output()
        .expect("deploy runs");
    assert!(out.status.success(), "deploy: {}", text(&out.stderr));
    Deployed { dir, run }
}

/// The deployment's auctioneer, as a client of a router (`--connect`), or
/// as the router itself (`--listen`) enforcing the deployment's
/// router.json5.
fn auctioneer(dep: &Deployed, log: &Path, zenoh: &[&str], extra: &[&str]) -> Spawned {
    let config = if zenoh.contains(&"--listen") {
        dep.router_config()
    } else {
        dep.zenoh_config("auctioneer")
    };
    Spawned::new(
        "auctioneer",
        Command::new(bin("auctioneer"))
            .arg("--ward")
            .arg(dep.ward())
            .arg("--zenoh-config")
            .arg(config)
            .arg("--log")
            .arg(log)
            .args(zenoh)
            .args(extra),
    )
}

fn agent(dep: &Deployed, patient: u32, endpoint: &str) -> Spawned {
    Spawned::new(
        &format!("agent {patient}"),
        Command::new(bin("agent"))
            .arg("--card")
            .arg(dep.card(patient))
            .arg("--zenoh-config")
            .arg(dep.zenoh_config(&format!("patient-{patient}")))
            .args(["--connect", endpoint]),
    )
}

/// The auctioneer and the agents run from a deployment alone
/// (the scenario file it came from is gone by then); a second agent with a
/// card already registered is refused, and so is an agent whose card is of
/// another ward; the status queryable answers an outside client.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn registration_takes_each_card_once_and_refuses_another_ward() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    // Deploy from a copy of the scenario, then remove the copy: nothing the
    // processes do can read it.
    let copy = dir.path().join("ward-scenario.toml");
    std::fs::copy(demo(), &copy).expect("copy the scenario");
    let deploy_dir = dir.path().join("deploy");
    let run = unique_run("register");
    let out = Command::new(bin("scenario"))
        .arg("deploy")
        .arg(&copy)
        .args(["--patients", "4", "--mechanism", "regret-iterative"])
        .args(["--draw", "0", "--trial", "0", "--run", &run])
        .arg("--out")
        .arg(&deploy_dir)
        .output()
        .expect("deploy runs");
    assert!(out.status.success(), "{}", text(&out.stderr));
    std::fs::remove_file(&copy).expect("remove the copy");
    let router = Router::start(&deploy_dir.join("router.json5"));
    let card = |p: u32| deploy_dir.join(format!("patient-{p}.json"));
    let creds = |user: &str| deploy_dir.join("zenoh").join(format!("{user}.json5"));
    let keys = keys(&run);
    let ep = router.endpoint.as_str();
    let session = try_client(ep, Some(&creds("observer")))
        .await
        .expect("the observer connects");
    let auctioneer = Spawned::new(
        "auctioneer",
        Command::new(bin("auctioneer"))
            .arg("--ward")
            .arg(deploy_dir.join("ward.json"))
            .arg("--zenoh-config")
            .arg(creds("auctioneer"))
            .arg("--log")
            .arg(&log)
            .args(["--connect", ep, "--pace-ms", "20"]),
    );
    let start = |p: u32, path: &Path| {
        Spawned::new(
            &format!("agent {p}"),
            Command::new(bin("agent"))
                .arg("--card")
                .arg(path)
                .arg("--zenoh-config")
                .arg(creds(&format!("patient-{p}")))
                .args(["--connect", ep]),
        )
    };
    let first = start(0, &card(0));
    let joining = status_until(&session, &keys, Duration::from_secs(120), |s| {
        s.active.contains(&0)
    })
    .await;
    assert_eq!(joining.phase, "joining");
    assert_eq!(joining.mechanism, "regret-iterative");

    // Refused while the first agent's token is there: it asks again for
    // its join timeout, then gives up.
    let duplicate = wait(Spawned::new(
        "agent 0 again",
        Command::new(bin("agent"))
            .arg("--card")
            .arg(card(0))
            .arg("--zenoh-config")
            .arg(creds("patient-0"))
            .args(["--connect", ep, "--join-timeout", "2"]),
    ))
    .await;
    assert_eq!(
        duplicate.status.code(),
        Some(1),
        "{}",
        text(&duplicate.stderr)
    );
    assert!(
        text(&duplicate.stderr).contains("patient 0 is taken"),
        "{}",
        text(&duplicate.stderr)
    );
    // The same run id and sizes, another mechanism: another ward digest.
    // Patient 1's own credentials, with a card of that other ward.
    let other = tempfile::tempdir().expect("temp dir");
    let out = Command::new(bin("scenario"))
        .args([
            "deploy",
            &demo_str(),
            "--patients",
            "4",
            "--mechanism",
            "fcfs",
        ])
        .args(["--draw", "0", "--trial", "0", "--run", &run])
        .arg("--out")
        .arg(other.path())
        .output()
        .expect("deploy runs");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stranger = wait(start(1, &other.path().join("patient-1.json"))).await;
    let err = text(&stranger.stderr);
    assert_eq!(stranger.status.code(), Some(1), "{err}");
    assert!(
        err.contains("refused") && err.contains("ward digest"),
        "{err}"
    );

    let others: Vec<Spawned> = (1..4).map(|p| start(p, &card(p))).collect();
    let running = status_until(&session, &keys, Duration::from_secs(120), |s| {
        s.phase == "running" && s.step >= 2
    })
    .await;
    assert_eq!(running.run, run);
    assert!(!running.allocations.is_empty(), "{running:?}");
    wait_ok(auctioneer).await;
    for a in std::iter::once(first).chain(others) {
        wait_ok(a).await;
    }
    let parsed = parse_log(&std::fs::read_to_string(&log).expect("log"));
    assert_log_matches_simulate(&parsed, 4, "regret-iterative", 0, 0);
    assert!(parsed.finished);
}

/// A flat list (`command:` or `volumes:`) of one service of a compose
/// file. The files are checked by a real parser in CI (`docker-compose
/// config`); this reads only the flat lists they hold, `    KEY:` then
/// `      - item` lines.
fn compose_list(compose: &str, service: &str, key: &str) -> Vec<String> {
    let mut lines = compose
        .lines()
        .skip_while(|l| *l != format!("  {service}:"));
    lines
        .next()
        .unwrap_or_else(|| panic!("no service {service} in {compose}"));
    let mut inside = false;
    let mut out = Vec::new();
    for line in lines {
        if !line.starts_with("    ") && !line.is_empty() {
            break;
        }
        if line.trim() == format!("{key}:") {
            inside = true;
        } else if inside {
            match line.trim().strip_prefix("- ") {
                Some(item) if line.starts_with("      ") => {
                    out.push(item.trim_matches('"').to_string())
                }
                _ => inside = false,
            }
        }
    }
    out
}

/// The compose deployment with real
/// processes on localhost. The router enforces the router.json5 mounted
/// into it (as `zenohd -c` would), and the auctioneer's and each patient
/// service's commands come from the override `scenario deploy` writes,
/// verbatim but for the router's address and the container paths, which
/// become the host paths of their read-only volumes: each patient service
/// sees its own card and credentials and nothing else.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_compose_deployment_runs_on_localhost() {
    let compose = std::fs::read_to_string(root().join("docker-compose.yml")).expect("compose file");
    let data = tempfile::tempdir().expect("temp dir");
    let dep = deploy("compose", 10, "regret-iterative", 0, 0);
    let over = std::fs::read_to_string(dep.dir.path().join("compose.yml")).expect("override");
    // Each service's volumes, `HOST:CONTAINER:ro`, as a path map.
    let volumes = |service: &str| -> Vec<(String, String)> {
        compose_list(&over, service, "volumes")
            .iter()
            .map(|v| {
                let parts: Vec<&str> = v.split(':').collect();
                assert_eq!(parts.len(), 3, "{v}");
                assert_eq!(parts[2], "ro", "{v}: read-only");
                (parts[1].to_string(), parts[0].to_string())
            })
            .collect()
    };
    assert_eq!(
        compose_list(&compose, "router", "command"),
        ["-c", "/etc/zenoh/router.json5"]
    );
    assert_eq!(
        compose_list(&over, "router", "command"),
        [
            "-c",
            "/etc/zenoh/router.json5",
            "--listen",
            "tcp/0.0.0.0:7447"
        ]
    );
    let router_mounts = volumes("router");
    let router_config = router_mounts
        .iter()
        .find(|(inside, _)| inside == "/etc/zenoh/router.json5")
        .map(|(_, host)| PathBuf::from(host))
        .expect("the router's configuration is mounted");
    let router = Router::start(&router_config);
    let fix = |args: Vec<String>, mounts: &[(String, String)]| -> Vec<String> {
        args.into_iter()
            .skip(1)
            .map(|a| {
                let mut a = a
                    .replace("tcp/router:7447", &router.endpoint)
                    .replace("/data/", &format!("{}/", data.path().display()));
                for (inside, host) in mounts {
                    a = a.replace(inside.as_str(), host);
                }
                a
            })
            .collect()
    };
    let auctioneer_cmd = compose_list(&over, "auctioneer", "command");
    assert_eq!(auctioneer_cmd[0], "auctioneer");
    let mounts = volumes("auctioneer");
    let inside: Vec<&str> = mounts.iter().map(|(i, _)| i.as_str()).collect();
    assert_eq!(
        inside,
        ["/ward/ward.json", "/zenoh/auctioneer.json5"],
        "the auctioneer sees the ward and its own credentials only"
    );
    let auctioneer_args = fix(auctioneer_cmd, &mounts);
    let auctioneer = Spawned::new(
        "auctioneer",
        Command::new(bin("auctioneer")).args(&auctioneer_args),
    );
    let mut agents = Vec::new();
    for p in 0..10 {
        let service = format!("patient-{p}");
        let mounts = volumes(&service);
        let hosts: Vec<&str> = mounts.iter().map(|(_, h)| h.as_str()).collect();
        assert_eq!(hosts.len(), 2, "{service}: {hosts:?}");
        assert!(
            hosts[0].ends_with(&format!("/patient-{p}.json")),
            "{hosts:?}"
        );
        assert!(
            hosts[1].ends_with(&format!("/zenoh/patient-{p}.json5")),
            "{hosts:?}"
        );
        let cmd = compose_list(&over, &service, "command");
        assert_eq!(cmd[0], "agent");
        agents.push(Spawned::new(
            &service,
            Command::new(bin("agent")).args(fix(cmd, &mounts)),
        ));
    }
    assert!(
        !over.contains("  agent:"),
        "no scaled agent service is left: {over}"
    );
    wait_ok(auctioneer).await;
    for a in agents {
        wait_ok(a).await;
    }
    let log_flag = auctioneer_args
        .iter()
        .find_map(|a| a.strip_prefix("--log="))
        .expect("--log= in the auctioneer's command");
    let parsed = parse_log(&std::fs::read_to_string(log_flag).expect("the allocation log"));
    assert!(parsed.finished);
    assert_log_matches_simulate(&parsed, 10, "regret-iterative", 0, 0);
    // The image runs as a non-root user, and the router's port is not
    // published to every interface.
    let dockerfile = std::fs::read_to_string(root().join("Dockerfile")).expect("Dockerfile");
    assert!(dockerfile.contains("\nUSER 10001:10001\n"), "{dockerfile}");
    assert!(compose.contains("\"127.0.0.1:7447:7447\""), "{compose}");
}

/// An auctioneer whose agents never come ends with a clear
/// error naming who is missing.
#[test]
fn the_join_timeout_names_the_missing_agents() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().expect("port"));
    let dep = deploy("join", 3, "regret-iterative", 0, 0);
    let out = auctioneer(
        &dep,
        &log,
        &["--listen", &endpoint],
        &["--join-timeout", "1"],
    )
    .wait(RUN_TIMEOUT);
    assert_eq!(out.status.code(), Some(1));
    let err = text(&out.stderr);
    assert!(err.contains("join timeout"), "{err}");
    assert!(err.contains("patients [0, 1, 2]"), "{err}");
}

/// The pid of the agent process of `patient` in `run`, from /proc: an
/// `agent` whose `--card` is that patient's card of that run.
fn agent_pid(run: &str, patient: u32) -> Option<u32> {
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmdline
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let is_agent = args.first().is_some_and(|a| a.ends_with("/agent"));
        let Some(card) = args.windows(2).find(|w| w[0] == "--card").map(|w| &w[1]) else {
            continue;
        };
        let Ok(text) = std::fs::read_to_string(card) else {
            continue;
        };
        let Ok(doc) = serde_json::from_str::<serde_json::Value>(&text) else {
            continue;
        };
        if is_agent && doc["ward"]["run"] == run && doc["patient"] == patient {
            return Some(pid);
        }
    }
    None
}

/// An agent killed with SIGKILL mid-run and not restarted:
/// once away for longer than the grace period it is out for good. The run finishes,
/// that patient takes no more resources, the log records when it left, and
/// the launch reports the failed process with a non-zero exit.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_killed_mid_run_is_out_for_good() {
    let dep = deploy("kill", 8, "regret-iterative", 0, 0);
    let router = Router::start(&dep.router_config());
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let run = dep.run.clone();
    let keys = dep.keys();
    let session = client(&router.endpoint, &dep, "observer").await;
    let log_arg = log.display().to_string();
    let launched = launch(
        8,
        "regret-iterative",
        0,
        0,
        &[
            "--connect",
            &router.endpoint,
            "--deploy",
            &dep.path(),
            "--log",
            &log_arg,
            "--pace-ms",
            "100",
            "--grace-ms",
            "250",
        ],
    );
    status_until(&session, &keys, Duration::from_secs(120), |s| {
        s.phase == "running" && s.step >= 3
    })
    .await;
    let pid = agent_pid(&run, 3).expect("agent 3 runs");
    let kill = Command::new("kill")
        .args(["-KILL", &pid.to_string()])
        .status()
        .expect("kill runs");
    assert!(kill.success());
    let out = wait(launched).await;
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("agent 3 failed"), "{err}");
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON document");
    assert_eq!(doc["rewards"].as_array().map(Vec::len), Some(8));

    let parsed = parse_log(&std::fs::read_to_string(&log).expect("log"));
    assert!(parsed.finished, "the run finished");
    let left: Vec<u32> = parsed
        .departed
        .iter()
        .filter(|(p, _)| *p == 3)
        .map(|(_, t)| *t)
        .collect();
    assert_eq!(left.len(), 1, "{:?}", parsed.departed);
    let left_at = left[0];
    assert!(left_at >= 3, "left at step {left_at}");
    assert!(
        parsed.steps > left_at,
        "the run went on after step {left_at}"
    );
    let late: Vec<_> = parsed
        .allocations
        .iter()
        .filter(|(t, g)| g.patient == 3 && *t > left_at)
        .collect();
    assert!(
        late.is_empty(),
        "patient 3 was granted {late:?} after leaving"
    );
}

/// Payloads that must never do anything but be dropped.
fn bad_payloads(valid: &[u8], wrong_kind: &Message) -> Vec<Vec<u8>> {
    let mut wrong_version = valid.to_vec();
    wrong_version[2] = wrong_version[2].wrapping_add(1);
    let mut oversized = valid[..HEADER_BYTES].to_vec();
    oversized.resize(MAX_MESSAGE_BYTES + 1000, 0xAB);
    vec![
        Vec::new(),
        b"not a message".to_vec(),
        valid[..valid.len() - 1].to_vec(),
        valid[..HEADER_BYTES + 1].to_vec(),
        wrong_version,
        oversized,
        encode(wrong_kind).expect("encode"),
    ]
}

/// Floods every key the auctioneer and the agents read with bad payloads
/// until `stop`, each from a peer the router lets write there: the
/// announcements and allocations as the auctioneer (a second session with
/// its credentials), each patient's bids and reports as that patient.
async fn inject(auctioneer: Session, patients: Vec<Session>, keys: Keys, stop: Arc<AtomicBool>) {
    let n = patients.len() as u32;
    let finish = Message::Finish(Finish {
        steps: 0,
        collector: false,
    });
    let report = Message::Report(Report {
        patient: 0,
        step: 0,
        reward: 1.0,
        health: Health::Sick,
        discharged: false,
    });
    let announce = Message::Announce(Announce {
        step: 0,
        round: 0,
        ask: Ask::Iterative(BidKind::Regret),
        free: vec![0],
        granted: Vec::new(),
    });
    let alloc = Message::Allocation(Allocation {
        step: 0,
        grants: Vec::new(),
    });
    let nan_bid = |p: u32| {
        Message::Answer(Answer {
            step: 0,
            round: 0,
            patient: p,
            bids: vec![Bid {
                patient: p,
                resource: 0,
                amount: f64::NAN,
            }],
            more: false,
            attributes: None,
        })
    };
    // (who writes, key, payloads): None is the auctioneer, Some(p) patient p.
    let mut targets: Vec<(Option<u32>, String, Vec<Vec<u8>>)> = vec![
        // The agents read these two keys.
        (
            None,
            keys.announce(),
            bad_payloads(&encode(&announce).expect("encode"), &report),
        ),
        (
            None,
            keys.alloc(),
            bad_payloads(&encode(&alloc).expect("encode"), &announce),
        ),
    ];
    for p in 0..n {
        let mut bid = bad_payloads(&encode(&nan_bid(p)).expect("encode"), &finish);
        bid.push(encode(&nan_bid(p)).expect("encode"));
        // Another patient's answer on this patient's key.
        bid.push(encode(&nan_bid((p + 1) % n)).expect("encode"));
        targets.push((Some(p), keys.bid(p), bid));
        targets.push((
            Some(p),
            keys.report(p),
            bad_payloads(&encode(&report).expect("encode"), &alloc),
        ));
    }
    let register = Message::Register(Register {
        claim: 0,
        nonce: 1,
        run: protocol::wire::RunCheck {
            ward: [0; 32],
            patients: 0,
            resources: 0,
            pathway_length: 0,
            horizon: 0,
        },
    });
    let register_payloads = bad_payloads(&encode(&register).expect("encode"), &finish);
    // A bogus registrar: every agent's registration query also gets these
    // replies, which it must drop while it takes the auctioneer's.
    let replies = register_payloads.clone();
    let _bogus_registrar = auctioneer
        .declare_queryable(keys.registrations())
        .callback(move |query| {
            for payload in &replies {
                let _ = query
                    .reply(query.key_expr().clone(), payload.clone())
                    .wait();
            }
        })
        .await
        .expect("declare a queryable");

    while !stop.load(Ordering::Relaxed) {
        for (who, key, payloads) in &targets {
            let session = who.map_or(&auctioneer, |p| &patients[p as usize]);
            for payload in payloads {
                let _ = session.put(key, payload.clone()).await;
            }
        }
        for payload in &register_payloads {
            let _ = patients[0]
                .get(keys.register(0))
                .payload(payload.clone())
                .timeout(Duration::from_millis(200))
                .await;
        }
        let _ = patients[1]
            .get(keys.register(1))
            .timeout(Duration::from_millis(200))
            .await;
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
}

/// Runs a paced launch of 8 agents through a router while `inject` runs,
/// and returns its output and the auctioneer's log.
async fn launch_under_fire(mechanism: &str, garbage: bool, replay: bool) -> (Output, String) {
    let dep = deploy("fire", 8, mechanism, 0, 1);
    let router = Router::start(&dep.router_config());
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let keys = dep.keys();
    let as_auctioneer = client(&router.endpoint, &dep, "auctioneer").await;
    let mut as_patients = Vec::new();
    for p in 0..8 {
        as_patients.push(client(&router.endpoint, &dep, &format!("patient-{p}")).await);
    }
    let stop = Arc::new(AtomicBool::new(false));
    let injector = if garbage {
        Some(tokio::spawn(inject(
            as_auctioneer.clone(),
            as_patients.clone(),
            keys.clone(),
            stop.clone(),
        )))
    } else {
        None
    };
    let replayer = if replay {
        Some(tokio::spawn(inject_replays_only(
            as_auctioneer.clone(),
            as_patients.clone(),
            keys.clone(),
            stop.clone(),
        )))
    } else {
        None
    };
    let log_arg = log.display().to_string();
    let launched = launch(
        8,
        mechanism,
        0,
        1,
        &[
            "--connect",
            &router.endpoint,
            "--deploy",
            &dep.path(),
            "--log",
            &log_arg,
            "--pace-ms",
            "15",
        ],
    );
    let out = wait(launched).await;
    stop.store(true, Ordering::Relaxed);
    for task in [injector, replayer].into_iter().flatten() {
        tokio::time::timeout(Duration::from_secs(30), task)
            .await
            .expect("the injector stops")
            .expect("the injector does not panic");
    }
    let text = std::fs::read_to_string(&log).expect("log");
    (out, text)
}

/// Republishes every real bid twice: at once (a duplicate of the current
/// round) and 60 ms later (a bid for an earlier round, by then).
async fn inject_replays_only(
    auctioneer: Session,
    patients: Vec<Session>,
    keys: Keys,
    stop: Arc<AtomicBool>,
) {
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    // Reading the bids takes the auctioneer's credentials; writing a bid
    // takes its patient's.
    let _subscriber = auctioneer
        .declare_subscriber(keys.bids())
        .callback(move |sample| {
            let _ = tx.send((
                sample.key_expr().as_str().to_string(),
                sample.payload().to_bytes().into_owned(),
            ));
        })
        .await
        .expect("subscribe to bids");
    while !stop.load(Ordering::Relaxed) {
        let Ok(Some((key, payload))) =
            tokio::time::timeout(Duration::from_millis(100), rx.recv()).await
        else {
            continue;
        };
        let Some(p) = keys.patient_of(protocol::keys::Family::Bid, &key) else {
            continue;
        };
        let session = &patients[p as usize];
        let _ = session.put(&key, payload.clone()).await;
        let s = session.clone();
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(60)).await;
            let _ = s.put(&key, payload).await;
        });
    }
}

fn finish_line(log: &str) -> serde_json::Value {
    log.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["event"] == "finish")
        .expect("a finish line")
}

/// Malformed, truncated, oversized, wrong-version and
/// wrong-kind payloads on every key the auctioneer and the agents read are
/// logged, counted and dropped; no process crashes and the result is the
/// in-process one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_payloads_on_every_key_are_dropped_and_change_nothing() {
    for mechanism in ["regret-iterative", "sickest-first"] {
        let expected = simulate(8, mechanism, 0, 1);
        let (out, log) = launch_under_fire(mechanism, true, false).await;
        let err = text(&out.stderr);
        assert!(out.status.success(), "{mechanism}: {err}");
        assert_eq!(text(&out.stdout), expected, "{mechanism}");
        let finish = finish_line(&log);
        assert!(finish["dropped"].as_u64() > Some(0), "{finish}");
        // Each reader logged drops on its own keys.
        for key in ["/announce", "/alloc", "/bid/", "/report/", "/register"] {
            assert!(
                err.contains("dropped message") && err.contains(key),
                "{mechanism}: no drop logged on {key}: {err}"
            );
        }
    }
}

/// Registration replies are read by the agents too. An
/// agent that only ever hears a bogus registrar drops every reply, keeps
/// asking, and gives up at its join timeout with a clear error.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_drops_bogus_registration_replies() {
    let dep = deploy("bogus", 4, "regret-iterative", 0, 0);
    let router = Router::start(&dep.router_config());
    let keys = dep.keys();
    // Only the auctioneer's credentials may answer registrations: a peer
    // holding them, without the auctioneer's process.
    let session = client(&router.endpoint, &dep, "auctioneer").await;
    let valid = encode(&Message::Finish(Finish {
        steps: 1,
        collector: false,
    }))
    .expect("encode");
    let replies = bad_payloads(
        &valid,
        &Message::Finish(Finish {
            steps: 1,
            collector: false,
        }),
    );
    let n_replies = replies.len();
    let _bogus = session
        .declare_queryable(keys.registrations())
        .callback(move |query| {
            for payload in &replies {
                let _ = query
                    .reply(query.key_expr().clone(), payload.clone())
                    .wait();
            }
        })
        .await
        .expect("declare a queryable");
    let lone = Spawned::new(
        "agent",
        Command::new(bin("agent"))
            .arg("--card")
            .arg(dep.card(1))
            .arg("--zenoh-config")
            .arg(dep.zenoh_config("patient-1"))
            .args(["--join-timeout", "3"])
            .args(["--connect", &router.endpoint]),
    );
    let out = wait(lone).await;
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("no auctioneer answered"), "{err}");
    // The first few drops of a key are logged in full, then one in a
    // thousand: the count in the last line logged shows they were counted.
    let logged = err.matches("a reply: ").count() + err.matches("in a reply").count();
    assert!(
        logged >= 3,
        "{n_replies} bad replies per query, {logged} logged: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

/// A duplicate bid, and a bid for an earlier round, are
/// ignored and change nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn duplicate_and_late_bids_are_ignored() {
    let expected = simulate(8, "regret-iterative", 0, 1);
    let (out, log) = launch_under_fire("regret-iterative", false, true).await;
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout), expected);
    let finish = finish_line(&log);
    assert!(finish["ignored"].as_u64() > Some(0), "{finish}");
    assert_eq!(finish["dropped"].as_u64(), Some(0), "{finish}");
}

/// Bad flags fail before anything starts, naming the flag and the value.
#[test]
fn bad_launch_and_agent_flags_are_named() {
    let demo = demo_str();
    let dep = deploy("flags", 4, "fcfs", 0, 0);
    let good_card = dep.card(0).display().to_string();
    let good_ward = dep.ward().display().to_string();
    let mut card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dep.card(0)).expect("card")).expect("json");
    card["health_uniforms"][2] = serde_json::json!(7.0);
    let bad_card = dep.dir.path().join("bad-card.json");
    std::fs::write(&bad_card, card.to_string()).expect("write");
    let bad_card = bad_card.display().to_string();
    let mut ward: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dep.ward()).expect("ward")).expect("json");
    ward["horizon"] = serde_json::json!(1000);
    let bad_ward = dep.dir.path().join("bad-ward.json");
    std::fs::write(&bad_ward, ward.to_string()).expect("write");
    let bad_ward = bad_ward.display().to_string();
    let auctioneer_creds = dep.zenoh_config("auctioneer").display().to_string();
    let patient_creds = dep.zenoh_config("patient-0").display().to_string();
    let dep_path = dep.path();
    // The same deployment, copied elsewhere: its router.json5 still names
    // the original's users.txt.
    let copy_root = tempfile::tempdir().expect("temp dir");
    let moved_dir = copy_root.path().join("moved");
    let status = Command::new("cp")
        .arg("-r")
        .arg(dep.dir.path())
        .arg(&moved_dir)
        .status()
        .expect("cp runs");
    assert!(status.success());
    let moved = moved_dir.display().to_string();
    let cases: Vec<(PathBuf, Vec<&str>, &str)> = vec![
        (
            bin("scenario"),
            vec![
                "launch",
                &demo,
                "--patients",
                "2",
                "--mechanism",
                "lottery",
                "--draw",
                "0",
                "--trial",
                "0",
            ],
            "\"lottery\"",
        ),
        (
            bin("scenario"),
            vec![
                "launch",
                &demo,
                "--patients",
                "2",
                "--mechanism",
                "uct",
                "--draw",
                "0",
                "--trial",
                "0",
            ],
            "centralised",
        ),
        (
            bin("scenario"),
            vec![
                "launch",
                &demo,
                "--patients",
                "2",
                "--mechanism",
                "fcfs",
                "--draw",
                "9",
                "--trial",
                "0",
            ],
            "--draw: 9",
        ),
        (
            bin("scenario"),
            vec![
                "launch",
                &demo,
                "--patients",
                "2",
                "--mechanism",
                "fcfs",
                "--draw",
                "0",
                "--trial",
                "0",
                "--connect",
                "localhost",
            ],
            "\"localhost\"",
        ),
        (
            bin("scenario"),
            vec![
                "launch",
                &demo,
                "--patients",
                "2",
                "--mechanism",
                "fcfs",
                "--draw",
                "0",
                "--trial",
                "0",
                "--run",
                "a/b",
            ],
            "--run",
        ),
        (
            bin("agent"),
            vec!["--card", "/nonexistent/patient-0.json"],
            "--card: /nonexistent/patient-0.json: cannot read the file",
        ),
        (
            bin("agent"),
            vec!["--card", &bad_card, "--connect", "tcp/127.0.0.1:1"],
            "field `health_uniforms[2]`: 7 is not in [0, 1)",
        ),
        (
            bin("agent"),
            vec!["--card", &good_card, "--insecure", "--connect", "localhost"],
            "\"localhost\"",
        ),
        (
            bin("agent"),
            vec!["--card", &good_card, "--connect", "tcp/127.0.0.1:1"],
            "--zenoh-config: the agent needs its credentials",
        ),
        (
            bin("auctioneer"),
            vec!["--ward", &good_ward, "--listen", "tcp/127.0.0.1:1"],
            "--zenoh-config: the auctioneer needs its credentials",
        ),
        (
            bin("auctioneer"),
            vec!["--ward", &good_ward, "--insecure"],
            "--listen",
        ),
        (
            // A client's credentials do not make it the router.
            bin("auctioneer"),
            vec!["--ward", &good_ward, "--zenoh-config", &auctioneer_creds],
            "--listen",
        ),
        (
            bin("agent"),
            vec![
                "--card",
                &good_card,
                "--insecure",
                "--zenoh-config",
                &patient_creds,
            ],
            "cannot be used with",
        ),
        (
            bin("scenario"),
            vec!["router"],
            "--zenoh-config DIR/router.json5",
        ),
        (
            bin("scenario"),
            vec![
                "launch",
                &demo,
                "--patients",
                "4",
                "--mechanism",
                "fcfs",
                "--draw",
                "0",
                "--trial",
                "0",
                "--log",
                &good_ward,
            ],
            "exists: a log holds one run",
        ),
        (
            bin("scenario"),
            vec![
                "launch",
                &demo,
                "--patients",
                "4",
                "--mechanism",
                "fcfs",
                "--draw",
                "0",
                "--trial",
                "0",
                "--deploy",
                &moved,
            ],
            "was moved or copied",
        ),
        (
            bin("scenario"),
            vec![
                "launch",
                &demo,
                "--patients",
                "4",
                "--mechanism",
                "fcfs",
                "--draw",
                "1",
                "--trial",
                "0",
                "--deploy",
                &dep_path,
                "--run",
                &dep.run,
            ],
            "is not this trial's ward",
        ),
        (
            bin("auctioneer"),
            vec!["--ward", &bad_ward, "--listen", "tcp/127.0.0.1:1"],
            "field `digest`",
        ),
        (
            bin("auctioneer"),
            vec!["--ward", &good_card, "--listen", "tcp/127.0.0.1:1"],
            "unknown field `ward`",
        ),
    ];
    for (program, args, word) in cases {
        let out = Command::new(&program).args(&args).output().expect("runs");
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(word), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

/// A patient's model can be given as a file (`--model P=FILE`,
/// for `deploy` and `launch`) instead of the one the scenario draws; given
/// the drawn one (a card's `model` field), the run is the in-process one,
/// and a model that does not fit the run is refused, naming the field.
#[test]
fn a_patient_can_be_given_a_model_file() {
    let dep = deploy("model", 2, "regret-iterative", 0, 0);
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dep.card(1)).expect("card")).expect("json");
    let model_file = dep.dir.path().join("model-1.json");
    std::fs::write(&model_file, card["model"].to_string()).expect("write the model");
    let spec = format!("1={}", model_file.display());
    let out = launch(2, "regret-iterative", 0, 0, &["--model", &spec]).wait(RUN_TIMEOUT);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout), simulate(2, "regret-iterative", 0, 0));

    let mut bad = card["model"].clone();
    bad["pathway"][0] = serde_json::json!(9);
    let bad_file = dep.dir.path().join("bad.json");
    std::fs::write(&bad_file, bad.to_string()).expect("write");
    for (spec, word) in [
        (
            format!("1={}", bad_file.display()),
            "field `pathway[0]`: resource 9".to_string(),
        ),
        (
            format!("2={}", model_file.display()),
            "patient \"2\" is not an index below --patients 2".to_string(),
        ),
        ("1".to_string(), "expected PATIENT=FILE".to_string()),
        (
            format!("0={}", dep.card(0).display()),
            "unknown field `format`".to_string(),
        ),
    ] {
        let out = launch(2, "regret-iterative", 0, 0, &["--model", &spec]).wait(RUN_TIMEOUT);
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{spec}: {err}");
        assert!(
            err.contains("--model") && err.contains(&word),
            "{spec}: {err}"
        );
    }
}

/// An agent that is frozen (SIGSTOP) keeps its liveliness
/// token for the link lease, so it is not gone: each round waits for it
/// until the round's deadline, then takes it as resigned. Once thawed it
/// catches up, its late answers are ignored, and the run finishes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frozen_agent_is_resigned_at_the_round_deadline() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let dep = deploy("frozen", 4, "regret-iterative", 0, 0);
    let router = Router::start(&dep.router_config());
    let keys = dep.keys();
    let session = client(&router.endpoint, &dep, "observer").await;
    let ep = router.endpoint.as_str();
    let auctioneer = auctioneer(
        &dep,
        &log,
        &["--connect", ep],
        // Steps at least 100 ms apart: patient 1 (which cannot be discharged
        // before step 4) is still active when it is frozen at step 2 or so.
        &[
            "--round-timeout-ms",
            "300",
            "--report-timeout-ms",
            "300",
            "--pace-ms",
            "100",
        ],
    );
    let agents: Vec<Spawned> = (0..4).map(|p| agent(&dep, p, ep)).collect();
    status_until(&session, &keys, Duration::from_secs(120), |s| {
        s.phase == "running" && s.step >= 2
    })
    .await;
    let pid = agent_pid(&dep.run, 1).expect("agent 1 runs").to_string();
    let signal = |sig: &str| {
        let ok = Command::new("kill")
            .args([sig, &pid])
            .status()
            .expect("kill runs")
            .success();
        assert!(ok, "kill {sig} {pid}");
    };
    signal("-STOP");
    tokio::time::sleep(Duration::from_millis(1500)).await;
    signal("-CONT");
    wait_ok(auctioneer).await;
    for a in agents {
        wait_ok(a).await;
    }
    let j = journal(&log);
    let text = std::fs::read_to_string(&log).expect("log");
    assert!(
        j.steps.iter().any(|s| s.silent.iter().any(|x| x[0] == 1)),
        "{text}"
    );
    // Not long enough for its token to go: never absent.
    assert!(records(&log, "absent").is_empty(), "{text}");
    assert!(j.finish.is_some_and(|f| f.complete));
    // The checker re-runs every step with the silences the log records.
    replay(&log, &dep);
}

/// Counts the samples a subscriber of `key` gets, in the background.
async fn count_samples(
    session: &Session,
    key: String,
) -> (
    zenoh::pubsub::Subscriber<()>,
    Arc<std::sync::atomic::AtomicU64>,
) {
    let count = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let c = count.clone();
    let sub = session
        .declare_subscriber(key)
        .callback(move |_| {
            c.fetch_add(1, Ordering::Relaxed);
        })
        .await
        .expect("a declaration is sent even when the router refuses it");
    (sub, count)
}

/// How many replies a query gets within 2 s.
async fn replies(session: &Session, key: String, payload: Option<Vec<u8>>) -> usize {
    let mut get = session.get(key).timeout(Duration::from_secs(2));
    if let Some(p) = payload {
        get = get.payload(p);
    }
    let Ok(replies) = get.await else {
        return 0;
    };
    let mut n = 0;
    while let Ok(reply) = replies.recv_async().await {
        if reply.result().is_ok() {
            n += 1;
        }
    }
    n
}

/// A real router enforcing the deployment's
/// router.json5. A client with no credentials, or a wrong password, cannot
/// open a session. A client holding patient 3's credentials cannot put on
/// another patient's keys, forge an announcement, an allocation or a
/// finish, read the bids or the reports, claim patient 0 or read the
/// status; it can still write on its own keys. The observer can read the
/// status and nothing else. The run is the in-process one all the same,
/// and the router's log shows each refusal.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_router_holds_every_user_to_its_own_keys() {
    let dep = deploy("acl", 8, "regret-iterative", 0, 1);
    let router = Router::start(&dep.router_config());
    let ep = router.endpoint.clone();
    let keys = dep.keys();
    let run = dep.run.clone();

    let nobody = try_client(&ep, None).await;
    assert!(nobody.is_err(), "a client with no credentials connected");
    let mut wrong: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dep.zenoh_config("patient-3")).expect("config"),
    )
    .expect("json");
    wrong["transport"]["auth"]["usrpwd"]["password"] = serde_json::json!("0".repeat(64));
    let wrong_file = dep.dir.path().join("wrong.json5");
    std::fs::write(&wrong_file, wrong.to_string()).expect("write");
    assert!(
        try_client(&ep, Some(&wrong_file)).await.is_err(),
        "a wrong password connected"
    );

    let mallory = client(&ep, &dep, "patient-3").await;
    let observer = client(&ep, &dep, "observer").await;
    // The readers are sessions of their own: a session hears its own puts
    // without the router.
    let mallory_reads = client(&ep, &dep, "patient-3").await;
    let observer_reads = client(&ep, &dep, "observer").await;
    let mut spies = Vec::new();
    for (who, session) in [("patient-3", &mallory_reads), ("observer", &observer_reads)] {
        for key in [
            format!("{}/bid/**", keys.prefix()),
            format!("{}/report/**", keys.prefix()),
        ] {
            let (sub, count) = count_samples(session, key.clone()).await;
            spies.push((who, key, sub, count));
        }
    }
    let log_dir = tempfile::tempdir().expect("temp dir");
    let log = log_dir.path().join("alloc.jsonl");
    let log_arg = log.display().to_string();
    let launched = launch(
        8,
        "regret-iterative",
        0,
        1,
        &[
            "--deploy",
            &dep.path(),
            "--connect",
            &ep,
            "--log",
            &log_arg,
            "--pace-ms",
            "30",
        ],
    );
    let running = status_until(&observer, &keys, Duration::from_secs(120), |s| {
        s.phase == "running"
    })
    .await;
    assert_eq!(running.run, run);

    // Mallory, as patient 3: every forgery on keys it may not write.
    let forged_report = encode(&Message::Report(Report {
        patient: 0,
        step: 0,
        reward: 15.0,
        health: Health::Healthy,
        discharged: true,
    }))
    .expect("encode");
    let forged_alloc = encode(&Message::Allocation(Allocation {
        step: 1,
        grants: vec![protocol::Grant {
            patient: 3,
            resource: 0,
        }],
    }))
    .expect("encode");
    let forged_announce = encode(&Message::Announce(Announce {
        step: 5,
        round: 0,
        ask: Ask::Iterative(BidKind::Regret),
        free: vec![0],
        granted: Vec::new(),
    }))
    .expect("encode");
    let forged_finish = encode(&Message::Finish(Finish {
        steps: 0,
        collector: false,
    }))
    .expect("encode");
    let garbage = b"not a message".to_vec();
    for _ in 0..20 {
        for (key, payload) in [
            (keys.bid(0), garbage.clone()),
            (keys.report(0), forged_report.clone()),
            (keys.alloc(), forged_alloc.clone()),
            (keys.announce(), forged_announce.clone()),
            (keys.announce(), forged_finish.clone()),
        ] {
            mallory
                .put(key.clone(), payload.clone())
                .await
                .expect("put");
            observer.put(key, payload).await.expect("put");
        }
    }
    // On its own keys patient 3 is heard: 7 bad bids and 5 bad reports,
    // each dropped and counted by the auctioneer.
    for _ in 0..7 {
        mallory
            .put(keys.bid(3), garbage.clone())
            .await
            .expect("put");
    }
    for _ in 0..5 {
        mallory
            .put(keys.report(3), garbage.clone())
            .await
            .expect("put");
    }
    // Patient 3 cannot pose as the auctioneer or as patient 0: a token of
    // theirs, dropped again (which would end every agent, or take patient
    // 0 out), or a queryable answering registrations or the status.
    for key in [keys.auctioneer_token(), keys.agent_token(0)] {
        let token = mallory
            .liveliness()
            .declare_token(key)
            .await
            .expect("a declaration is sent even when the router refuses it");
        tokio::time::sleep(Duration::from_millis(100)).await;
        drop(token);
    }
    let mut fake_queryables = Vec::new();
    for key in [keys.registrations(), keys.status()] {
        fake_queryables.push(
            mallory
                .declare_queryable(key)
                .callback(|_query| {})
                .await
                .expect("a declaration is sent even when the router refuses it"),
        );
    }
    let ward = protocol::ward::Ward::parse(
        &std::fs::read_to_string(dep.ward()).expect("ward"),
        &dep.ward(),
    )
    .expect("ward");
    let claim = encode(&Message::Register(Register {
        claim: 0,
        nonce: 99,
        run: ward.check(),
    }))
    .expect("encode");
    assert_eq!(
        replies(&mallory, keys.register(0), Some(claim.clone())).await,
        0
    );
    assert_eq!(replies(&observer, keys.register(0), Some(claim)).await, 0);
    assert_eq!(replies(&mallory, keys.status(), None).await, 0);
    assert_eq!(replies(&observer, keys.status(), None).await, 1);

    let out = wait(launched).await;
    let err = text(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert_eq!(text(&out.stdout), simulate(8, "regret-iterative", 0, 1));
    let finish = finish_line(&std::fs::read_to_string(&log).expect("log"));
    assert_eq!(
        finish["dropped"], 12,
        "{finish}: only patient 3's own 12 bad messages arrived"
    );
    assert!(
        err.contains(&format!("on aucmdp/{run}/bid/3"))
            && !err.contains(&format!("on aucmdp/{run}/bid/0")),
        "{err}"
    );
    assert!(
        !err.contains(&format!("on aucmdp/{run}/announce"))
            && !err.contains(&format!("on aucmdp/{run}/alloc")),
        "no agent heard a forgery: {err}"
    );
    for (who, key, _sub, count) in &spies {
        assert_eq!(count.load(Ordering::Relaxed), 0, "{who} read {key}");
    }
    let log = router.stop();
    // One refusal line: "<zid> on ...Username(<user>)... is unauthorized
    // to <what> (ingress) on <key>" (or the cached form, "Using cached
    // result: <zid> is unauthorized to ...").
    let refused = |what: &str, key: String| {
        let tail = format!("(ingress) on {key}");
        log.lines().any(|l| {
            l.contains("is unauthorized to") && l.contains(what) && l.trim_end().ends_with(&tail)
        })
    };
    let p = keys.prefix().to_string();
    for (what, key) in [
        ("Put", keys.bid(0)),
        ("Put", keys.report(0)),
        ("Put", keys.announce()),
        ("Put", keys.alloc()),
        ("Subscriber", format!("{p}/bid/**")),
        ("Subscriber", format!("{p}/report/**")),
        ("Query", keys.register(0)),
        ("Query", keys.status()),
        ("Token", keys.auctioneer_token()),
        ("Token", keys.agent_token(0)),
        ("Queryable", keys.registrations()),
        ("Queryable", keys.status()),
    ] {
        assert!(
            refused(what, key.clone()),
            "the router's log has no refusal of {what} on {key}"
        );
    }
    for user in ["Username(patient-3)", "Username(observer)"] {
        assert!(
            log.lines()
                .any(|l| l.contains("is unauthorized to") && l.contains(user)),
            "no refusal of {user}"
        );
    }
}

/// `deploy --tls`: the run crosses a TLS router (its
/// certificate signed by the run's own authority) and equals the in-process
/// run; a plain TCP client cannot connect to the TLS endpoint, nor can a
/// TLS client that trusts another authority.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_links_carry_the_run_and_refuse_plain_tcp() {
    let dep = deploy_with("tls", 4, "regret-iterative", 0, 0, &["--tls"]);
    let ca = std::fs::read_to_string(dep.dir.path().join("tls/ca.pem")).expect("ca");
    assert!(ca.starts_with("-----BEGIN CERTIFICATE-----"));
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dep.router_config()).expect("router"))
            .expect("json");
    assert_eq!(config["listen"]["endpoints"][0], "tls/0.0.0.0:7447");
    let router = Router::start_on("tls", &dep.router_config());
    let logs = tempfile::tempdir().expect("temp dir");
    let log = logs.path().join("alloc.jsonl");
    let log_arg = log.display().to_string();
    let out = launch(
        4,
        "regret-iterative",
        0,
        0,
        &[
            "--deploy",
            &dep.path(),
            "--connect",
            &router.endpoint,
            "--log",
            &log_arg,
        ],
    )
    .wait(RUN_TIMEOUT);
    assert!(out.status.success(), "{}", text(&out.stderr));
    // What the run did is what its log says; on a machine loaded enough
    // for a (debug-built) TLS link to miss a round or its lease, a patient
    // resigns a step, as the log records, and only then does the run
    // differ from the in-process one.
    assert_launch_is_replay(&out, &log, &dep);
    let j = journal(&log);
    let faultless = records(&log, "absent").is_empty()
        && j.steps
            .iter()
            .all(|s| s.silent.is_empty() && s.withdrawn.is_empty());
    if faultless {
        assert_eq!(text(&out.stdout), simulate(4, "regret-iterative", 0, 0));
    } else {
        eprintln!("tls: the run had transient faults (see its log); checked against replay");
    }

    let tcp = router.endpoint.replace("tls/", "tcp/");
    assert!(
        try_client(&tcp, Some(&dep.zenoh_config("observer")))
            .await
            .is_err(),
        "plain TCP reached the TLS endpoint"
    );
    let other = deploy_with("tls-other", 4, "regret-iterative", 0, 0, &["--tls"]);
    let mut foreign: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dep.zenoh_config("observer")).expect("config"),
    )
    .expect("json");
    foreign["transport"]["link"]["tls"]["root_ca_certificate"] =
        serde_json::json!(other.dir.path().join("tls/ca.pem").display().to_string());
    let foreign_file = dep.dir.path().join("foreign.json5");
    std::fs::write(&foreign_file, foreign.to_string()).expect("write");
    assert!(
        try_client(&router.endpoint, Some(&foreign_file))
            .await
            .is_err(),
        "a client trusting another authority connected"
    );
    assert!(
        try_client(&router.endpoint, Some(&dep.zenoh_config("observer")))
            .await
            .is_ok(),
        "the observer connects over TLS"
    );
}

// Nothing lost when a process or the router fails. Each test
// asserts that what the launch printed is what `scenario replay` recomputes
// from the log and the cards alone (the checker: it also re-runs every
// logged step's rounds with the logged participation), that the log holds
// every step once (`Journal::parse` refuses a step logged twice or a gap),
// and the exit status.

/// `scenario replay LOG --deploy DIR --json`: the document.
fn replay(log: &Path, dep: &Deployed) -> serde_json::Value {
    let out = Command::new(bin("scenario"))
        .arg("replay")
        .arg(log)
        .args(["--deploy", &dep.path(), "--json"])
        .output()
        .expect("replay runs");
    assert!(out.status.success(), "replay: {}", text(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("replay prints one JSON document")
}

fn assert_launch_is_replay(launched: &Output, log: &Path, dep: &Deployed) -> serde_json::Value {
    let doc: serde_json::Value = serde_json::from_slice(&launched.stdout).unwrap_or_else(|e| {
        panic!(
            "launch printed no document ({e}): {}",
            text(&launched.stderr)
        )
    });
    let replayed = replay(log, dep);
    assert_eq!(doc, replayed, "launch against replay");
    doc
}

/// The pid of the auctioneer process of the deployment `dep`.
fn auctioneer_pid(dep: &Deployed) -> Option<u32> {
    let ward = dep.ward().display().to_string();
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmdline
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let is_auctioneer = args.first().is_some_and(|a| a.ends_with("/auctioneer"));
        let ward_arg = args.windows(2).find(|w| w[0] == "--ward").map(|w| &w[1]);
        if is_auctioneer
            && ward_arg
                .is_some_and(|w| std::fs::canonicalize(w).ok() == std::fs::canonicalize(&ward).ok())
        {
            return Some(pid);
        }
    }
    None
}

fn signal(pid: u32, sig: &str) {
    let ok = Command::new("kill")
        .args([&format!("-{sig}"), &pid.to_string()])
        .status()
        .expect("kill runs");
    assert!(ok.success(), "kill -{sig} {pid}");
}

/// Sends SIGSTOP and waits until every thread of the process is stopped:
/// the signal is only queued when `kill` returns, and a thread in a system
/// call (a write, a sync) or running on the other core goes on until it
/// takes it. Once all are in state `T`, nothing the process does changes
/// anything until `CONT`.
fn freeze(pid: u32) {
    signal(pid, "STOP");
    let tasks = format!("/proc/{pid}/task");
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let running: Vec<String> = std::fs::read_dir(&tasks)
            .unwrap_or_else(|e| panic!("{tasks}: {e}"))
            .filter_map(|task| std::fs::read_to_string(task.ok()?.path().join("stat")).ok())
            .filter(|stat| {
                // The state follows the thread's name, which is in
                // parentheses and may hold spaces of its own.
                let state = stat
                    .rsplit_once(") ")
                    .and_then(|(_, rest)| rest.chars().next());
                !matches!(state, Some('T' | 't'))
            })
            .collect();
        if running.is_empty() {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "{pid} not stopped 10 s after SIGSTOP: {running:?}"
        );
        std::thread::sleep(Duration::from_micros(200));
    }
}

fn journal(log: &Path) -> auctioneer::journal::Journal {
    let text = std::fs::read_to_string(log).expect("the log");
    auctioneer::journal::Journal::parse(&text).unwrap_or_else(|e| panic!("the log: {e}"))
}

fn records(log: &Path, event: &str) -> Vec<serde_json::Value> {
    assert!(log.is_file(), "no log at {}", log.display());
    records_so_far(log, event)
}

/// The log's records of `event` as it stands: none before the
/// auctioneer has written it.
fn records_so_far(log: &Path, event: &str) -> Vec<serde_json::Value> {
    std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["event"] == event)
        .collect()
}

/// Every step of `j` had every patient it counted: nobody was withdrawn
/// (away past its allowance) or silent (past a round deadline).
fn assert_nobody_withdrawn_or_silent(j: &auctioneer::journal::Journal) {
    assert!(
        j.steps
            .iter()
            .all(|s| s.withdrawn.is_empty() && s.silent.is_empty()),
        "nobody was withdrawn or silent: {:?}",
        j.steps
    );
}

/// Every solve of the prices in `log` had every demand it counted.
fn assert_no_demand_missing(log: &Path) {
    let solves = records(log, "prices");
    assert!(
        solves
            .iter()
            .all(|r| r["missing"].as_array().is_some_and(Vec::is_empty)),
        "no demand missing: {solves:?}"
    );
}

/// What a fault test's launch left: its output, its log and deployment.
struct Faulted {
    out: Output,
    log: PathBuf,
    dep: Deployed,
    _dir: tempfile::TempDir,
}

/// The launch printed exactly what `scenario simulate` prints for the same
/// trial: the fault changed no patient's outcome, rewards included.
fn assert_launch_is_simulate(out: &Output, patients: u32, mechanism: &str, extra: &[&str]) {
    let expected = simulate_with(patients, mechanism, 0, 0, extra);
    assert_eq!(
        text(&out.stdout),
        expected,
        "launch against simulate: {}",
        text(&out.stderr)
    );
}

/// An agent killed (SIGKILL) within a round deadline of being started
/// again from its card: the step under way waits for it, the restarted
/// agent registers, catches up from the log and hears the open round
/// again, and the run is exactly `simulate`'s. The log still says that
/// its token went and came back.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_killed_and_restarted_within_a_round_deadline_changes_nothing() {
    let f = agent_killed_and_restarted("restart-blip", "paper", 300, "10000").await;
    assert_launch_is_simulate(&f.out, 6, "regret-iterative", &["--beliefs", "paper"]);
    assert_launch_is_replay(&f.out, &f.log, &f.dep);
    assert!(records(&f.log, "absent").iter().any(|r| r["patient"] == 2));
    assert!(records(&f.log, "back").iter().any(|r| r["patient"] == 2));
    let j = journal(&f.log);
    assert_nobody_withdrawn_or_silent(&j);
}

/// The same blip under priced beliefs, where each step opens with a solve
/// of the prices: whether the agent went during the solve's rounds or the
/// bids, the round waits for it within its allowance and sends its prices
/// again once it is back, so that no demand is missing and the run is
/// exactly `simulate`'s.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_priced_agent_killed_and_restarted_within_a_round_deadline_changes_nothing() {
    let f = patient_killed_and_restarted("restart-blip-priced", "priced", 300, "10000", 4).await;
    assert_launch_is_simulate(&f.out, 6, "regret-iterative", &["--beliefs", "priced"]);
    assert_launch_is_replay(&f.out, &f.log, &f.dep);
    assert!(records(&f.log, "absent").iter().any(|r| r["patient"] == 4));
    assert!(records(&f.log, "back").iter().any(|r| r["patient"] == 4));
    assert!(!records(&f.log, "prices").is_empty());
    assert_no_demand_missing(&f.log);
    let j = journal(&f.log);
    assert_nobody_withdrawn_or_silent(&j);
}

/// An agent killed with SIGKILL mid-run and started again from its card
/// after more than a round deadline: it is withdrawn from the step under
/// way, absent until it is back, registers again (its old token is gone),
/// catches up from the log, and takes part again; the steps it missed are
/// resignations, as the log says.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_killed_and_restarted_rejoins_the_run() {
    let f = agent_killed_and_restarted("rejoin", "paper", 2500, "1000").await;
    assert_absent_then_back(&f);
}

/// The same with learned beliefs: the restarted agent takes the market
/// totals of the steps it missed from the registration's history, and its
/// bids after its return are the ones `scenario replay` recomputes from
/// the log (which checks every step's market statistics too).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_learning_agent_killed_and_restarted_rejoins_with_the_markets_totals() {
    let f = agent_killed_and_restarted("rejoin-learned", "learned", 2500, "1000").await;
    assert_absent_then_back(&f);
}

/// The same with priced beliefs: while the agent is away its demands are
/// missing from the solves (counted as nothing, and logged so); restarted,
/// it takes the last solve's prices from its registration's history and
/// bids as it would have: the launch is its log's replay, which solves
/// every logged solve again without the missing demands.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_priced_agent_killed_and_restarted_rejoins_with_the_last_solves_prices() {
    // Patient 4 bids to step 37 of this trial (the others are discharged
    // by step 8): it is away in the middle of its stay.
    let f = patient_killed_and_restarted("rejoin-priced", "priced", 2500, "1000", 4).await;
    assert_launch_is_replay(&f.out, &f.log, &f.dep);
    let j = journal(&f.log);
    let away = records(&f.log, "absent");
    let back = records(&f.log, "back");
    assert!(away.iter().any(|r| r["patient"] == 4), "{away:?}");
    let returned = back
        .iter()
        .find(|r| r["patient"] == 4)
        .and_then(|r| r["step"].as_u64())
        .expect("patient 4 came back") as u32;
    assert!(
        j.steps
            .iter()
            .any(|s| s.step > returned && s.active.contains(&4)),
        "patient 4 took part again"
    );
    let solves = records(&f.log, "prices");
    assert!(
        solves.iter().any(|r| r["missing"]
            .as_array()
            .is_some_and(|m| m.iter().any(|pr| pr[0] == 4))),
        "patient 4's demands missing while it was away: {solves:?}"
    );
}

/// The first bytes of step `t`'s solve result as the wire carries it (a
/// `PriceRound` with `last`, up to its prices): no round of a solve has
/// the ward's round count, so these bytes are the result's alone.
fn solve_result_prefix(dep: &Deployed, t: u32) -> Vec<u8> {
    let ward = priced_ward(dep);
    let rounds = ward.priced.as_ref().expect("a priced ward").rounds;
    prices_prefix(&ward, t, rounds, true)
}

/// The encoded start of step `t`'s price round `round`, as
/// [`solve_result_prefix`] finds it.
fn price_round_prefix(dep: &Deployed, t: u32, round: u32) -> Vec<u8> {
    let ward = priced_ward(dep);
    let rounds = ward.priced.as_ref().expect("a priced ward").rounds;
    assert!(round < rounds, "step {t} has no round {round}");
    prices_prefix(&ward, t, round, false)
}

/// The deployment's ward, priced.
fn priced_ward(dep: &Deployed) -> protocol::ward::Ward {
    let path = dep.ward();
    let text = std::fs::read_to_string(&path).expect("the ward file");
    let ward = protocol::ward::Ward::parse(&text, &path).expect("the ward");
    assert!(ward.priced.is_some(), "a priced ward");
    ward
}

/// The bytes every `PriceRound` of step `t`, `round` and `last` starts
/// with, up to its prices' numbers (which come last but one).
fn prices_prefix(ward: &protocol::ward::Ward, t: u32, round: u32, last: bool) -> Vec<u8> {
    let settings = ward.priced.as_ref().expect("a priced ward");
    assert!(settings.resolves_at(t), "step {t} solves no prices");
    let m = ward.all_copies().len() as u32;
    let cells = (ward.run_steps() - t) as usize * m as usize;
    // Two messages that differ from their first price's first byte on.
    let bytes = |fill: u64| {
        encode(&Message::Prices(PriceRound {
            step: t,
            round,
            prices: Prices {
                from: t,
                m,
                prices: vec![f64::from_bits(fill); cells],
            },
            last,
        }))
        .expect("encode")
    };
    let (a, b) = (bytes(0x0101_0101_0101_0101), bytes(0x0202_0202_0202_0202));
    let common = a.iter().zip(&b).take_while(|(x, y)| x == y).count();
    assert_eq!(
        common,
        a.len() - 8 * cells - 1,
        "the prices come last but one"
    );
    a[..common].to_vec()
}

/// Every link through the router cut just as step 3's solve result would
/// reach it: the result, and the announcement after it, die with the
/// links. The agents connect again within a round deadline: each is back
/// in time, hears the result again before the announcement, bids from it,
/// and the run is exactly `simulate`'s, rewards included, nobody silent or
/// withdrawn and no demand missing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn links_cut_as_a_solves_result_goes_out_change_nothing() {
    let flags = ["--beliefs", "priced"];
    let dep = deploy_with("cut-result", 6, "regret-iterative", 0, 0, &flags);
    let router = Router::start(&dep.router_config());
    let upstream = router.address();
    let proxy = crate::proxy::Proxy::cutting(
        "127.0.0.1:0".parse().expect("address"),
        upstream,
        solve_result_prefix(&dep, 3),
    );
    let endpoint = format!("tcp/{}", proxy.addr);
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let out = launch_priced(
        &dep,
        (6, 0, 0),
        &endpoint,
        &log,
        &["--round-timeout-ms", "10000", "--grace-ms", "60000"],
    )
    .wait(RUN_TIMEOUT);
    let err = text(&out.stderr);
    assert!(out.status.success(), "{err}");
    let cuts = proxy.counters.cuts.load(Ordering::SeqCst);
    assert!(cuts >= 1, "a link was cut: {err}");
    assert_launch_is_simulate(&out, 6, "regret-iterative", &flags);
    assert_launch_is_replay(&out, &log, &dep);
    let away = records(&log, "absent");
    let back = records(&log, "back");
    assert!(
        !away.is_empty() && away.iter().all(|r| r["step"] == 3),
        "every cut agent went at step 3: {away:?}"
    );
    assert_eq!(away.len(), back.len(), "and came back: {away:?} {back:?}");
    assert_no_demand_missing(&log);
    let j = journal(&log);
    assert_nobody_withdrawn_or_silent(&j);
    eprintln!(
        "{cuts} links cut at step 3's solve result; {} back",
        back.len()
    );
}

/// One agent's link carries nothing down from the moment step 3's first
/// price round would reach it, for half a round deadline, and is then
/// cut; the agent is turned away until past that round's own deadline,
/// when everyone else has answered. It is back within its allowance (a
/// round deadline from its token's going), hears the round again and
/// answers it: nothing changes.
#[tokio::test(flavor = "multi_thread")]
async fn an_agent_back_after_a_price_rounds_deadline_but_in_its_allowance_changes_nothing() {
    let flags = ["--beliefs", "priced"];
    let dep = deploy_with("late-round", 6, "regret-iterative", 0, 0, &flags);
    let router = Router::start(&dep.router_config());
    let upstream = router.address();
    let round = Duration::from_millis(8000);
    // Cut half a round deadline in; turned away until 1.1 deadlines in:
    // back (an agent tries every second at most, then registers) well
    // before 1.5 deadlines, when its allowance ends.
    let (hold, refuse) = (round / 2, round * 6 / 10);
    let proxy = crate::proxy::Proxy::cutting_one_late(
        "127.0.0.1:0".parse().expect("address"),
        upstream,
        price_round_prefix(&dep, 3, 0),
        hold,
        refuse,
    );
    let endpoint = format!("tcp/{}", proxy.addr);
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let round_ms = round.as_millis().to_string();
    let out = launch_priced(
        &dep,
        (6, 0, 0),
        &endpoint,
        &log,
        &["--round-timeout-ms", &round_ms, "--grace-ms", "60000"],
    )
    .wait(RUN_TIMEOUT);
    let err = text(&out.stderr);
    assert!(out.status.success(), "{err}");
    let cuts = proxy.counters.cuts.load(Ordering::SeqCst);
    let refused = proxy.counters.refused.load(Ordering::SeqCst);
    assert_eq!(cuts, 1, "one link was cut: {err}");
    assert!(refused >= 1, "the agent was turned away: {err}");
    let cut = proxy.cut.as_ref().expect("a cutting proxy");
    let seen = cut.seen.lock().expect("seen").expect("the round went out");
    let back: Vec<Duration> = cut
        .back
        .lock()
        .expect("back")
        .iter()
        .map(|at| at.duration_since(seen))
        .collect();
    assert!(
        !back.is_empty() && back.iter().all(|&b| b > round),
        "the agent came back past the round's own deadline: {back:?}"
    );
    assert_launch_is_simulate(&out, 6, "regret-iterative", &flags);
    assert_launch_is_replay(&out, &log, &dep);
    let away = records(&log, "absent");
    assert!(
        away.len() == 1 && away[0]["step"] == 3,
        "the agent cut went at step 3, and nobody else: {away:?}"
    );
    assert_eq!(records(&log, "back").len(), 1, "and came back");
    // No demand counted as nothing: the agent was waited for past the
    // round's deadline and answered its copy.
    assert_no_demand_missing(&log);
    assert_nobody_withdrawn_or_silent(&journal(&log));
    eprintln!("a link cut in step 3's first price round, {refused} connections turned away, back after {back:?}");
}

/// Kills agent 2 of a 6-patient launch through a router once step 3 is
/// logged, and starts it again `away_ms` later.
async fn agent_killed_and_restarted(
    tag: &str,
    beliefs: &str,
    away_ms: u64,
    round_timeout_ms: &str,
) -> Faulted {
    patient_killed_and_restarted(tag, beliefs, away_ms, round_timeout_ms, 2).await
}

/// The same with patient `p`'s agent.
async fn patient_killed_and_restarted(
    tag: &str,
    beliefs: &str,
    away_ms: u64,
    round_timeout_ms: &str,
    p: u32,
) -> Faulted {
    let dep = deploy_with(tag, 6, "regret-iterative", 0, 0, &["--beliefs", beliefs]);
    let router = Router::start(&dep.router_config());
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let log_arg = log.display().to_string();
    let session = client(&router.endpoint, &dep, "observer").await;
    let launched = launch(
        6,
        "regret-iterative",
        0,
        0,
        &[
            "--beliefs",
            beliefs,
            "--connect",
            &router.endpoint,
            "--deploy",
            &dep.path(),
            "--log",
            &log_arg,
            "--pace-ms",
            "100",
            "--round-timeout-ms",
            round_timeout_ms,
            "--grace-ms",
            "60000",
        ],
    );
    status_until(&session, &dep.keys(), Duration::from_secs(120), |s| {
        s.phase == "running" && s.step >= 3
    })
    .await;
    signal(agent_pid(&dep.run, p).expect("the agent runs"), "KILL");
    tokio::time::sleep(Duration::from_millis(away_ms)).await;
    let restarted = agent(&dep, p, &router.endpoint);
    let restarted = wait(restarted).await;
    assert!(restarted.status.success(), "{}", text(&restarted.stderr));
    let out = wait(launched).await;
    let err = text(&out.stderr);
    // The launch's own agent was killed: it says so, and exits 1.
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains(&format!("agent {p} failed")), "{err}");
    let j = journal(&log);
    let finish = j.finish.as_ref().expect("finished");
    assert!(finish.complete && finish.departed.is_empty(), "{finish:?}");
    assert_eq!(j.logged(), finish.steps);
    Faulted {
        out,
        log,
        dep,
        _dir: dir,
    }
}

/// Patient 2 was away for steps, as resignations, and took part again:
/// the launch is its log's replay.
fn assert_absent_then_back(f: &Faulted) {
    assert_launch_is_replay(&f.out, &f.log, &f.dep);
    let j = journal(&f.log);
    let away = records(&f.log, "absent");
    let back = records(&f.log, "back");
    assert!(away.iter().any(|r| r["patient"] == 2), "{away:?}");
    assert!(back.iter().any(|r| r["patient"] == 2), "{back:?}");
    // Withdrawn from the step under way once its allowance ended.
    let (gone, returned) = (
        away[0]["step"].as_u64().expect("step") as u32,
        back[0]["step"].as_u64().expect("step") as u32,
    );
    assert!(
        j.steps
            .iter()
            .any(|s| s.step == gone && s.withdrawn.iter().any(|w| w[0] == 2)),
        "patient 2 withdrawn from step {gone}"
    );
    // Absent steps are resignations: patient 2 is in no step's `active`
    // between its absence and its return, and in the steps after it.
    assert!(gone < returned, "away at {gone}, back at {returned}");
    for s in &j.steps {
        if s.step > gone && s.step < returned {
            assert!(
                !s.active.contains(&2) && s.grants.iter().all(|g| g[0] != 2),
                "step {} took the absent patient",
                s.step
            );
        }
    }
    assert!(
        j.steps
            .iter()
            .any(|s| s.step > returned && s.active.contains(&2)),
        "patient 2 took part again"
    );
}

/// The auctioneer killed and restarted (as below) under priced beliefs:
/// the resumed auctioneer takes the last solve's prices from its log (the
/// next solve starts from them), solves a step whose solve is not logged
/// again from its first round (the patients' states have not moved, so
/// their demands are the same), and the run is the one `simulate` makes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_priced_auctioneer_killed_and_restarted_resumes_with_its_prices() {
    priced_auctioneer_killed_and_resumed("resume-priced", PricedKill::Running).await;
}

/// The auctioneer killed between a step's solve and its allocation: the
/// `prices` record of step `t` is in its log, synced, and the step's bids
/// are under way. The resumed auctioneer publishes that solve again, does
/// not solve step `t` anew (one `prices` record per step), and holds the
/// step's rounds from the first: the run is `simulate`'s.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_priced_auctioneer_killed_between_a_solve_and_its_allocation_resumes_it() {
    priced_auctioneer_killed_and_resumed("resume-solved", PricedKill::AfterASolve).await;
}

/// When [`priced_auctioneer_killed_and_resumed`] kills the auctioneer.
enum PricedKill {
    /// Once the status says step 10 is under way, whatever it is doing.
    Running,
    /// Frozen (SIGSTOP, waited until it is stopped) once its log ends with
    /// a step's solve, from step 3 on, and killed if the log still does
    /// (the freeze makes the look exact); thawed and tried again at a
    /// later step otherwise.
    AfterASolve,
}

/// The step whose solve ends the log (its last complete line), from step
/// 3 on: its allocation is not logged yet.
fn solve_ends_the_log(log: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(log).ok()?;
    let complete = &text[..text.rfind('\n')?];
    let last = complete.rsplit('\n').next()?;
    let record: serde_json::Value = serde_json::from_str(last).ok()?;
    (record["event"] == "prices")
        .then(|| record["step"].as_u64())
        .flatten()
        .filter(|&t| t >= 3)
}

/// A priced launch of 6 patients whose auctioneer is killed as `kill`
/// says and started again on its log: the resumed run is the simulator's
/// and its log's replay, with a solve before every step.
async fn priced_auctioneer_killed_and_resumed(tag: &str, kill: PricedKill) {
    let flags = ["--beliefs", "priced"];
    let dep = deploy_with(tag, 6, "regret-iterative", 0, 0, &flags);
    let router = Router::start(&dep.router_config());
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let session = client(&router.endpoint, &dep, "observer").await;
    let launched = launch_priced(
        &dep,
        (6, 0, 0),
        &router.endpoint,
        &log,
        &["--pace-ms", "100", "--grace-ms", "60000"],
    );
    let killed_after_solve = match kill {
        PricedKill::Running => {
            status_until(&session, &dep.keys(), Duration::from_secs(120), |s| {
                s.phase == "running" && s.step >= 10
            })
            .await;
            signal(auctioneer_pid(&dep).expect("the auctioneer runs"), "KILL");
            None
        }
        PricedKill::AfterASolve => {
            status_until(&session, &dep.keys(), Duration::from_secs(120), |s| {
                s.phase == "running"
            })
            .await;
            let pid = auctioneer_pid(&dep).expect("the auctioneer runs");
            let give_up = Instant::now() + Duration::from_secs(120);
            let mut tries = 0;
            let t = loop {
                assert!(
                    Instant::now() < give_up,
                    "no step caught between its solve and its allocation in {tries} tries"
                );
                if solve_ends_the_log(&log).is_some() {
                    tries += 1;
                    freeze(pid);
                    if let Some(t) = solve_ends_the_log(&log) {
                        signal(pid, "KILL");
                        break t;
                    }
                    signal(pid, "CONT");
                }
                tokio::time::sleep(Duration::from_millis(1)).await;
            };
            eprintln!("killed after step {t}'s solve, on try {tries}");
            Some(t as u32)
        }
    };
    tokio::time::sleep(Duration::from_millis(500)).await;
    let before = journal(&log);
    assert!(before.finish.is_none());
    match killed_after_solve {
        None => assert!(before.logged() >= 10),
        Some(t) => {
            assert_eq!(before.logged(), t, "step {t} not allocated");
            assert_eq!(before.solves.last().map(|s| s.step), Some(t));
        }
    }
    let resumed = auctioneer(
        &dep,
        &log,
        &["--connect", &router.endpoint],
        &[
            "--wait-collector",
            "--pace-ms",
            "100",
            "--grace-ms",
            "60000",
        ],
    );
    let resumed = wait(resumed).await;
    let err = text(&resumed.stderr);
    assert!(resumed.status.success(), "{err}");
    let out = wait(launched).await;
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("the auctioneer failed"), "{err}");
    assert_launch_is_replay(&out, &log, &dep);
    let j = journal(&log);
    assert_eq!(j.resumes, 1);
    assert!(j.finish.as_ref().is_some_and(|f| f.complete));
    assert_eq!(j.solves.len(), j.steps.len(), "a solve before every step");
    let logged: Vec<u64> = records(&log, "prices")
        .iter()
        .filter_map(|r| r["step"].as_u64())
        .collect();
    assert!(
        logged.windows(2).all(|w| w[0] < w[1]),
        "one prices record per step: {logged:?}"
    );
    assert_launch_is_simulate(&out, 6, "regret-iterative", &flags);
}

/// The auctioneer killed with SIGKILL mid-run, a torn line left at the end
/// of its log (a crash in the middle of a write), and the auctioneer
/// started again with the same ward and log: it drops the torn line and
/// says so, resumes from the first step the log does not hold, the agents
/// wait for it and catch up, and the run completes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_auctioneer_killed_and_restarted_resumes_the_run() {
    let dep = deploy("resume", 6, "regret-iterative", 0, 0);
    let router = Router::start(&dep.router_config());
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let log_arg = log.display().to_string();
    let session = client(&router.endpoint, &dep, "observer").await;
    let launched = launch(
        6,
        "regret-iterative",
        0,
        0,
        &[
            "--connect",
            &router.endpoint,
            "--deploy",
            &dep.path(),
            "--log",
            &log_arg,
            "--pace-ms",
            "100",
            "--grace-ms",
            "60000",
        ],
    );
    status_until(&session, &dep.keys(), Duration::from_secs(120), |s| {
        s.phase == "running" && s.step >= 5
    })
    .await;
    signal(auctioneer_pid(&dep).expect("the auctioneer runs"), "KILL");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let before = journal(&log);
    assert!(before.finish.is_none() && before.logged() >= 5);
    // A torn last line.
    {
        use std::io::Write;
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&log)
            .expect("open the log");
        f.write_all(b"{\"event\":\"allocation\",\"step\":")
            .expect("tear");
    }
    // Another run's log is refused, and the log is left as it was.
    let other = deploy("resume-other", 6, "regret-iterative", 0, 0);
    let refused = wait(auctioneer(
        &other,
        &log,
        &["--connect", &router.endpoint],
        &[],
    ))
    .await;
    assert_eq!(refused.status.code(), Some(2), "{}", text(&refused.stderr));
    assert!(
        text(&refused.stderr).contains("the log is of another run"),
        "{}",
        text(&refused.stderr)
    );
    let resumed = auctioneer(
        &dep,
        &log,
        &["--connect", &router.endpoint],
        &[
            "--wait-collector",
            "--pace-ms",
            "100",
            "--grace-ms",
            "60000",
        ],
    );
    let resumed = wait(resumed).await;
    let err = text(&resumed.stderr);
    assert!(resumed.status.success(), "{err}");
    assert!(err.contains("dropping a torn last line"), "{err}");
    let summary: serde_json::Value =
        serde_json::from_slice(&resumed.stdout).expect("the auctioneer's summary");
    assert_eq!(summary["resumed_at"], before.logged());
    assert_eq!(summary["complete"], true);
    let out = wait(launched).await;
    // The launch's own auctioneer was killed: it says so, and exits 1; its
    // agents finished the run with the resumed one.
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("the auctioneer failed"), "{err}");
    assert!(!err.contains("agent 0 failed"), "{err}");
    let doc = assert_launch_is_replay(&out, &log, &dep);
    let j = journal(&log);
    assert_eq!(j.resumes, 1);
    assert!(j.finish.as_ref().is_some_and(|f| f.complete));
    // Down for less than a round deadline: nobody missed a step, and the
    // run is exactly the one `simulate` makes (a step is decided once, by
    // whoever holds the log).
    assert_eq!(doc, replay(&log, &dep));
    assert_launch_is_simulate(&out, 6, "regret-iterative", &[]);
}

/// A router killed and started again within a round deadline costs no
/// patient anything: every token goes away and comes back, the
/// auctioneer's own deadlines stand still while it has no router, the
/// round under way waits and is heard again, and the run is exactly
/// `simulate`'s. One that stays down past the grace period ends the run,
/// and everybody says why with a non-zero exit.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_router_restart_within_the_grace_period_loses_no_patient() {
    for (down, grace, completes) in [(1000u64, 20_000u64, true), (5000, 1500, false)] {
        let dep = deploy("router-restart", 5, "regret-iterative", 0, 0);
        let router = Router::start(&dep.router_config());
        let endpoint = router.endpoint.clone();
        let dir = tempfile::tempdir().expect("temp dir");
        let log = dir.path().join("alloc.jsonl");
        let log_arg = log.display().to_string();
        let grace_arg = grace.to_string();
        let launched = launch(
            5,
            "regret-iterative",
            0,
            0,
            &[
                "--connect",
                &endpoint,
                "--deploy",
                &dep.path(),
                "--log",
                &log_arg,
                "--pace-ms",
                "100",
                "--grace-ms",
                &grace_arg,
            ],
        );
        // Until a few steps are logged.
        let deadline = Instant::now() + Duration::from_secs(120);
        while std::fs::read_to_string(&log)
            .map(|t| t.matches("\"allocation\"").count())
            .unwrap_or(0)
            < 3
        {
            assert!(Instant::now() < deadline, "the run did not start");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let _ = router.stop();
        tokio::time::sleep(Duration::from_millis(down)).await;
        let scheme_port = endpoint.clone();
        let router = Router::start_at(&scheme_port, &dep.router_config());
        let out = wait(launched).await;
        let err = text(&out.stderr);
        let j = journal(&log);
        let finish = j.finish.clone().expect("the log says how the run ended");
        if completes {
            assert!(out.status.success(), "{err}");
            assert!(finish.complete && finish.departed.is_empty(), "{finish:?}");
            assert_eq!(j.logged(), finish.steps);
            assert!(
                !records(&log, "absent").is_empty(),
                "the outage is in the log"
            );
        } else {
            assert_eq!(out.status.code(), Some(1), "{err}");
            assert!(!finish.complete, "{finish:?}");
            assert!(
                finish
                    .reason
                    .as_deref()
                    .is_some_and(|r| r.contains("longer than the grace period")),
                "{finish:?}"
            );
            assert!(err.contains("cut short"), "{err}");
        }
        if completes {
            // Shorter than a round deadline: every round waited for the
            // patients, who heard it again once back, and the run is
            // exactly `simulate`'s.
            assert_launch_is_replay(&out, &log, &dep);
            assert_launch_is_simulate(&out, 5, "regret-iterative", &[]);
            assert_nobody_withdrawn_or_silent(&j);
        } else {
            // Reports published while the router was down reached nobody,
            // and nobody was left to publish them again: the launch's
            // rewards stop at its gaps. The log, and so replay, still holds
            // every step that was decided.
            let doc: serde_json::Value = serde_json::from_slice(&out.stdout).expect("a document");
            assert_eq!(doc["allocations"], replay(&log, &dep)["allocations"]);
        }
        drop(router);
    }
}

/// `scenario collect`, the statistics collector as a process of its own,
/// for a run deployed by hand.
fn collector(dep: &Deployed, log: &Path, endpoint: &str) -> Spawned {
    Spawned::new(
        "scenario collect",
        Command::new(bin("scenario"))
            .arg("collect")
            .args(["--deploy", &dep.path()])
            .arg("--log")
            .arg(log)
            .args(["--connect", endpoint, "--json"]),
    )
}

/// The statistics collector killed (SIGKILL) mid-run and started again:
/// its book died with it, the auctioneer's rounds never waited for it, and
/// at the end every agent hands its reports over until the collector that
/// answers holds them all. The restarted collector prints exactly
/// `simulate`'s document; a run without the fault prints the same.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_collector_killed_and_restarted_loses_no_report() {
    let dep = deploy("collector-restart", 5, "regret-iterative", 0, 0);
    let router = Router::start(&dep.router_config());
    let ep = router.endpoint.as_str();
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let session = client(ep, &dep, "observer").await;
    let first = collector(&dep, &log, ep);
    let auctioneer = auctioneer(
        &dep,
        &log,
        &["--connect", ep],
        &["--wait-collector", "--pace-ms", "100"],
    );
    let agents: Vec<Spawned> = (0..5).map(|p| agent(&dep, p, ep)).collect();
    status_until(&session, &dep.keys(), Duration::from_secs(120), |s| {
        s.phase == "running" && s.step >= 3
    })
    .await;
    let killed = first.kill();
    assert!(!killed.status.success(), "the collector was killed");
    tokio::time::sleep(Duration::from_millis(300)).await;
    let second = collector(&dep, &log, ep);
    wait_ok(auctioneer).await;
    for a in agents {
        wait_ok(a).await;
    }
    let out = wait_ok(second).await;
    assert_eq!(
        text(&out.stdout),
        simulate(5, "regret-iterative", 0, 0),
        "the restarted collector against simulate: {}",
        text(&out.stderr)
    );
    assert_eq!(
        serde_json::from_slice::<serde_json::Value>(&out.stdout).expect("json"),
        replay(&log, &dep)
    );
}

/// `scenario collect` refuses a deployment without collector credentials,
/// naming the file, with exit 2, and a missing ward likewise.
#[test]
fn scenario_collect_names_what_it_is_missing() {
    let dep = deploy("collector-missing", 3, "fcfs", 0, 0);
    let own = dep.dir.path().join("zenoh").join("collector.json5");
    std::fs::remove_file(&own).expect("remove the collector's credentials");
    let out = Command::new(bin("scenario"))
        .args(["collect", "--deploy", &dep.path(), "--log", "/nonexistent"])
        .args(["--connect", "tcp/127.0.0.1:1"])
        .output()
        .expect("scenario collect runs");
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("collector.json5") && err.contains("--collector"),
        "{err}"
    );
    let empty = tempfile::tempdir().expect("temp dir");
    let out = Command::new(bin("scenario"))
        .arg("collect")
        .arg("--deploy")
        .arg(empty.path())
        .args(["--log", "/nonexistent", "--connect", "tcp/127.0.0.1:1"])
        .output()
        .expect("scenario collect runs");
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("ward.json"), "{err}");
}

/// A discharged patient's agent killed before the run's end and started
/// again only after it: the lingering auctioneer waits for it (it has its
/// reports to hand over and its farewell to say), the new agent registers,
/// hears the finish, and every process exits 0. (Patient 4 of this trial
/// is discharged after step 5 of 12.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_discharged_agent_started_again_after_the_finish_hears_it() {
    let dep = deploy("discharged-restart", 5, "regret-iterative", 0, 0);
    let router = Router::start(&dep.router_config());
    let ep = router.endpoint.as_str();
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let auctioneer = auctioneer(
        &dep,
        &log,
        &["--connect", ep],
        &["--pace-ms", "200", "--grace-ms", "30000"],
    );
    let mut agents: Vec<Option<Spawned>> = (0..5).map(|p| Some(agent(&dep, p, ep))).collect();
    let logged = |event: &str| records_so_far(&log, event);
    let deadline = Instant::now() + Duration::from_secs(120);
    while !logged("discharged").iter().any(|r| r["patient"] == 4) {
        assert!(Instant::now() < deadline, "patient 4 was never discharged");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(logged("finish").is_empty(), "the run ended already");
    let killed = agents[4].take().expect("agent 4").kill();
    assert!(!killed.status.success(), "agent 4 was killed");
    while logged("finish").is_empty() {
        assert!(Instant::now() < deadline, "the run did not finish");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let again = wait(agent(&dep, 4, ep)).await;
    assert!(again.status.success(), "{}", text(&again.stderr));
    for a in agents.into_iter().flatten() {
        wait_ok(a).await;
    }
    // The new agent exited 0: it registered with the lingering auctioneer
    // and heard the finish (with no auctioneer it fails after its join
    // timeout, naming its registration key).
    wait_ok(auctioneer).await;
    assert!(journal(&log).finish.is_some_and(|f| f.complete));
}

/// An agent frozen (SIGSTOP) for less than a round deadline, then thawed
/// (SIGCONT): its token stays, the round waits for it, it answers once
/// thawed, and the run is exactly `simulate`'s.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_frozen_within_a_round_deadline_changes_nothing() {
    let dep = deploy("freeze-blip", 5, "regret-iterative", 0, 0);
    let router = Router::start(&dep.router_config());
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let log_arg = log.display().to_string();
    let session = client(&router.endpoint, &dep, "observer").await;
    let launched = launch(
        5,
        "regret-iterative",
        0,
        0,
        &[
            "--connect",
            &router.endpoint,
            "--deploy",
            &dep.path(),
            "--log",
            &log_arg,
            "--pace-ms",
            "100",
        ],
    );
    status_until(&session, &dep.keys(), Duration::from_secs(120), |s| {
        s.phase == "running" && s.step >= 2
    })
    .await;
    let pid = agent_pid(&dep.run, 1).expect("agent 1 runs");
    signal(pid, "STOP");
    tokio::time::sleep(Duration::from_millis(3000)).await;
    signal(pid, "CONT");
    let out = wait(launched).await;
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_launch_is_replay(&out, &log, &dep);
    assert_launch_is_simulate(&out, 5, "regret-iterative", &[]);
    let j = journal(&log);
    assert_nobody_withdrawn_or_silent(&j);
    // Never long enough for its token to go.
    assert!(records(&log, "absent").is_empty());
}

/// An agent frozen (SIGSTOP) for longer than zenoh's link lease (10 s): the
/// router drops its link, its token goes, and it is absent (resigned) until
/// it is thawed (SIGCONT), reconnects, catches up from the log and takes
/// part again; nobody is out and the run completes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_frozen_past_the_lease_comes_back() {
    let dep = deploy("thaw", 5, "regret-iterative", 0, 0);
    let router = Router::start(&dep.router_config());
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("alloc.jsonl");
    let log_arg = log.display().to_string();
    let session = client(&router.endpoint, &dep, "observer").await;
    let launched = launch(
        5,
        "regret-iterative",
        0,
        0,
        &[
            "--connect",
            &router.endpoint,
            "--deploy",
            &dep.path(),
            "--log",
            &log_arg,
            "--pace-ms",
            "200",
            "--round-timeout-ms",
            "500",
            "--grace-ms",
            "60000",
        ],
    );
    status_until(&session, &dep.keys(), Duration::from_secs(120), |s| {
        s.phase == "running" && s.step >= 2
    })
    .await;
    let pid = agent_pid(&dep.run, 1).expect("agent 1 runs");
    signal(pid, "STOP");
    // Past the lease: the router closes the frozen agent's link.
    let deadline = Instant::now() + Duration::from_secs(60);
    while !records(&log, "absent").iter().any(|r| r["patient"] == 1) {
        assert!(
            Instant::now() < deadline,
            "the frozen agent's token never went"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    signal(pid, "CONT");
    let out = wait(launched).await;
    let err = text(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert_launch_is_replay(&out, &log, &dep);
    let j = journal(&log);
    let finish = j.finish.as_ref().expect("finished");
    assert!(finish.complete && finish.departed.is_empty(), "{finish:?}");
    assert!(
        records(&log, "back").iter().any(|r| r["patient"] == 1),
        "the thawed agent came back"
    );
    // Frozen with its token still there, it was silent at round deadlines
    // first, or, when the freeze came between its answer and its report,
    // the step's report wait gave up on it (the report timeout is about
    // the lease, so no round may have waited for it before it went).
    assert!(
        j.steps.iter().any(|s| s.silent.iter().any(|x| x[0] == 1))
            || records(&log, "no-report").iter().any(|r| r["patient"] == 1),
        "silent, or its report given up, before the lease ended"
    );
}
